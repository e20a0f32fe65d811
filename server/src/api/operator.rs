//! `/api/lease`: the operator lease ([`super::lease`]) as the server keeps it: one behind a lock
//! in [`AppState`], on the loop's clock, every change published as a `lease` event in the
//! loop's sequence of events. REST handlers, gate 8's check and the expiry task.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, Method};
use pneumarm::protocol::{EventKind, LeaseGrant, LeaseInfo, LeaseReason, LeaseRequest};

use super::AppState;
use super::error::ApiError;
use super::extract::ApiJson;
use super::lease::{Change, Lease, LeaseId, Refused, valid_client_name};

/// The header that carries the lease id on REST commands.
pub const LEASE_HEADER: &str = "x-pneumarm-lease";

/// The lease of a server, shared by its handlers.
pub type SharedLease = Arc<Mutex<Lease>>;

/// A free lease that goes stale after `[safety] lease_timeout_ms`.
pub fn shared(lease_timeout_ms: f64) -> SharedLease {
    Arc::new(Mutex::new(Lease::new(lease_timeout_ms / 1000.0)))
}

/// Whether `method path` is a motion or mode command: gate 8 lets it through only with the
/// current lease in [`LEASE_HEADER`]. Stop and e-stop never need it.
pub fn needs_lease(method: &Method, path: &str) -> bool {
    matches!(
        (method.as_str(), path),
        (
            "POST",
            "/api/goal" | "/api/joints" | "/api/reset" | "/api/replay"
        ) | ("PUT", "/api/controller" | "/api/payload")
            | ("POST" | "DELETE", "/api/recording")
    )
}

/// The lease id of a request's [`LEASE_HEADER`]; `None` when missing or not an id.
pub fn header_id(headers: &HeaderMap) -> Option<LeaseId> {
    headers
        .get(LEASE_HEADER)
        .and_then(|v| v.to_str().ok())
        .and_then(LeaseId::parse)
}

impl AppState {
    fn lease_lock(&self) -> MutexGuard<'_, Lease> {
        // The lease is plain data: a panic elsewhere while holding the lock left it whole.
        self.lease.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Publishes each change as a `lease` event and in the log.
    fn publish(&self, changes: impl IntoIterator<Item = Change>) {
        for c in changes {
            tracing::info!(
                holder = c.holder.as_deref().unwrap_or("-"),
                previous = c.previous.as_deref().unwrap_or("-"),
                reason = ?c.reason,
                "operator lease"
            );
            self.invalidate_state();
            self.rt.announce(EventKind::Lease {
                holder: c.holder,
                previous: c.previous,
                reason: c.reason,
            });
        }
    }

    /// Who holds the lease now (a stale one freed first).
    pub fn lease_info(&self) -> LeaseInfo {
        let (info, expired) = self.lease_lock().info(self.now_s());
        self.publish(expired);
        info
    }

    /// The holder's name now, for the state (without freeing a stale lease).
    pub fn lease_holder(&self) -> Option<String> {
        self.lease_lock().holder(self.now_s()).map(str::to_owned)
    }

    /// Frees a stale lease (and says so).
    pub fn lease_expire(&self) {
        let expired = self.lease_lock().expire(self.now_s());
        self.publish(expired);
    }

    /// Grants the lease to `client`: if free, or from its holder when `take`. The id with the
    /// grant; 409 `lease_held` when another holds it and not `take`.
    pub fn lease_grant(&self, client: &str, take: bool) -> Result<(LeaseId, LeaseGrant), ApiError> {
        if !valid_client_name(client) {
            return Err(ApiError::invalid(format!(
                "client must be 1-{} characters, each a letter, a digit or one of \"{}\"",
                super::lease::CLIENT_NAME_MAX_CHARS,
                super::lease::CLIENT_NAME_PUNCTUATION
            )));
        }
        let id = LeaseId::random()
            .map_err(|e| ApiError::internal(format!("the OS random source failed: {e}")))?;
        let now_s = self.now_s();
        let r = {
            let mut l = self.lease_lock();
            if take {
                Ok(l.take(client, id, now_s))
            } else {
                l.acquire(client, id, now_s)
            }
        };
        match r {
            Ok((grant, changes)) => {
                self.publish(changes);
                Ok((id, grant))
            }
            Err(Refused::Held(info) | Refused::NotHolder(info)) => Err(ApiError::lease_held(info)),
        }
    }

    /// Checks that `id` is the current lease and keeps it alive: what every command that
    /// needs the lease passes (409 `lease_required` otherwise).
    pub fn lease_use(&self, id: Option<&LeaseId>) -> Result<LeaseInfo, ApiError> {
        let (r, expired) = self.lease_lock().retain(id, self.now_s());
        self.publish(expired);
        r.map_err(required)
    }

    /// [`AppState::lease_use`] for a REST command: the lease cannot go stale until the returned
    /// guard is dropped (after the answer, or when the request is abandoned), which keeps it
    /// alive from then.
    pub fn lease_begin(&self, id: Option<&LeaseId>) -> Result<LeaseInFlight, ApiError> {
        let (r, expired) = self.lease_lock().begin(id, self.now_s());
        self.publish(expired);
        match (r, id) {
            (Ok(_), Some(id)) => Ok(LeaseInFlight {
                state: self.clone(),
                id: *id,
            }),
            (Err(refused), _) => Err(required(refused)),
            (Ok(info), None) => Err(ApiError::lease_required(&info)),
        }
    }

    /// Returns the lease `id` (409 `lease_required` if it is not the current one).
    pub fn lease_release(
        &self,
        id: Option<&LeaseId>,
        reason: LeaseReason,
    ) -> Result<LeaseInfo, ApiError> {
        let now_s = self.now_s();
        let r = self.lease_lock().release(id, reason, now_s);
        match r {
            Ok(changes) => {
                self.publish(changes);
                Ok(self.lease_info())
            }
            Err(refused) => Err(required(refused)),
        }
    }
}

/// 409 `lease_required` for a command whose lease is not the current one, naming the holder.
fn required(r: Refused) -> ApiError {
    let (Refused::Held(info) | Refused::NotHolder(info)) = r;
    ApiError::lease_required(&info)
}

/// Frees the lease when it goes stale, so the `lease` event goes out then, whoever is asking.
pub async fn expire_stale(state: AppState) {
    // A twentieth of the timeout: the event goes out at most 5 % late.
    let period = Duration::try_from_secs_f64(state.lease_lock().timeout_s() / 20.0)
        .unwrap_or(Duration::from_millis(100))
        .max(Duration::from_millis(10));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        state.lease_expire();
    }
}

/// Who holds the operator lease (never its id).
#[utoipa::path(get, path = "/api/lease", tag = "lease",
    responses((status = 200, description = "The holder, since when and the epoch", body = LeaseInfo)))]
pub async fn status(State(s): State<AppState>) -> Json<LeaseInfo> {
    Json(s.lease_info())
}

/// Acquires the free operator lease: its id goes in `X-Pneumarm-Lease` on every motion and mode
/// command.
#[utoipa::path(post, path = "/api/lease", tag = "lease", request_body = LeaseRequest,
    responses(
        (status = 200, description = "Granted", body = LeaseGrant),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 409, description = "Another client holds it (`lease_held`, with `lease`: the holder and since when)", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "A client name that is not 1-64 letters, digits, spaces and `-_.:@()#+/`", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn acquire(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<LeaseRequest>,
) -> Result<Json<LeaseGrant>, ApiError> {
    Ok(Json(s.lease_grant(&req.client, false)?.1))
}

/// Takes the operator lease by force, from its holder if there is one (the `lease` event names
/// who lost it to whom).
#[utoipa::path(post, path = "/api/lease/take", tag = "lease", request_body = LeaseRequest,
    responses(
        (status = 200, description = "Granted", body = LeaseGrant),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "A client name that is not 1-64 letters, digits, spaces and `-_.:@()#+/`", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn take(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<LeaseRequest>,
) -> Result<Json<LeaseGrant>, ApiError> {
    Ok(Json(s.lease_grant(&req.client, true)?.1))
}

/// Keeps the lease of `X-Pneumarm-Lease` alive (every command carrying it does too).
#[utoipa::path(post, path = "/api/lease/retain", tag = "lease",
    params(("X-Pneumarm-Lease" = String, Header, description = "The lease id")),
    responses(
        (status = 200, description = "Kept alive", body = LeaseInfo),
        (status = 409, description = "Not the current lease (`lease_required`: stale, taken or released)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn retain(
    State(s): State<AppState>,
    headers: HeaderMap,
) -> Result<Json<LeaseInfo>, ApiError> {
    Ok(Json(s.lease_use(header_id(&headers).as_ref())?))
}

/// Returns the lease of `X-Pneumarm-Lease`.
#[utoipa::path(delete, path = "/api/lease", tag = "lease",
    params(("X-Pneumarm-Lease" = String, Header, description = "The lease id")),
    responses(
        (status = 200, description = "Returned; the lease is free", body = LeaseInfo),
        (status = 409, description = "Not the current lease (`lease_required`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn release(
    State(s): State<AppState>,
    headers: HeaderMap,
) -> Result<Json<LeaseInfo>, ApiError> {
    Ok(Json(s.lease_release(
        header_id(&headers).as_ref(),
        LeaseReason::Released,
    )?))
}

/// A REST command carrying the lease, not answered yet ([`AppState::lease_begin`]).
pub struct LeaseInFlight {
    state: AppState,
    id: LeaseId,
}

impl Drop for LeaseInFlight {
    fn drop(&mut self) {
        let now_s = self.state.now_s();
        self.state.lease_lock().end(&self.id, now_s);
    }
}
