//! The gates every request passes before its handler, in one order (docs/api.md, "Gates"):
//!
//! 1. 503 `too_many_connections`: a connection beyond `[server] max_connections` (the headroom) asks for
//!    anything but `POST /api/stop` or `POST /api/estop`;
//! 2. 413 `payload_too_large`: a body over [`BODY_LIMIT_BYTES`], declared or read;
//! 3. 415 `unsupported_media_type`: a non-empty body without `Content-Type: application/json`;
//! 4. 421 `forbidden_host`: a `Host` that is not this server (DNS rebinding);
//! 5. 403 `forbidden_origin`: a write or the `/ws` upgrade from a foreign `Origin`;
//! 6. 429 `rate_limited`: a command over the connection's `[server] commands_per_s`;
//! 7. 401 `unauthorized`: a write without the server's token;
//! 8. 409 `lease_required`: a motion or mode command without the operator's lease;
//!
//! then the handler's own checks (400 `bad_json`, 422 `invalid`) and its answer. Each gate is
//! cheap and none changes any state but the connection's rate bucket.

use std::net::{IpAddr, SocketAddr};

use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body_util::{BodyExt, Limited};
use pneumarm::config::ServerConfig;
use pneumarm::protocol::ErrorCode;

use super::AppState;
use super::commands;
use super::error::ApiError;
use super::limits::{BODY_LIMIT_BYTES, REQUEST_TIMEOUT};
use super::server::ConnInfo;

/// Who may talk to the server: the `Host` and `Origin` rules of `[server]`.
#[derive(Debug, Clone, Default)]
pub struct Policy {
    /// The listening address, once bound (a wildcard address admits the address each
    /// connection arrived on).
    pub bound: Option<SocketAddr>,
    /// `[server] allowed_hosts`, lower case.
    pub hosts: Vec<String>,
    /// `[server] allowed_origins`, normalised ([`normalise_origin`]).
    pub origins: Vec<String>,
}

impl Policy {
    /// The rules of `cfg`, for a server bound to `bound`.
    pub fn new(cfg: &ServerConfig, bound: Option<SocketAddr>) -> Self {
        Self {
            bound,
            hosts: cfg
                .allowed_hosts
                .iter()
                .map(|h| h.trim_end_matches('.').to_ascii_lowercase())
                .collect(),
            origins: cfg
                .allowed_origins
                .iter()
                .filter_map(|o| normalise_origin(o))
                .collect(),
        }
    }

    /// Whether a request with `Host: host` that arrived on local address `local` is for this
    /// server: `localhost`, a loopback address, the bound address (on a wildcard bind: the
    /// address the connection arrived on) or a name of `[server] allowed_hosts`. The port is not
    /// compared.
    pub fn host_allowed(&self, host: &str, local: Option<IpAddr>) -> bool {
        let Some(name) = host_name(host) else {
            return false;
        };
        if name == "localhost" || self.hosts.contains(&name) {
            return true;
        }
        let Ok(ip) = name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
        else {
            return false;
        };
        if ip.is_loopback() {
            return true;
        }
        match self.bound.map(|b| b.ip()) {
            Some(b) if b.is_unspecified() => local == Some(ip),
            Some(b) => b == ip,
            None => false,
        }
    }

    /// Whether `origin` may write: the server's own origin (the scheme `http` or `https` with
    /// the request's `host`) or one of `[server] allowed_origins`. `null` is foreign.
    pub fn origin_allowed(&self, origin: &str, host: Option<&str>) -> bool {
        let Some(o) = normalise_origin(origin) else {
            return false;
        };
        if self.origins.contains(&o) {
            return true;
        }
        let Some(host) = host else {
            return false;
        };
        ["http", "https"].iter().any(|scheme| {
            normalise_origin(&format!("{scheme}://{host}")).is_some_and(|own| own == o)
        })
    }
}

/// The host part of a `Host` value, lower case, without port and trailing dot; `None` if empty.
fn host_name(host: &str) -> Option<String> {
    let host = host.trim();
    let name = if host.starts_with('[') {
        // [v6]:port
        &host[..=host.find(']')?]
    } else {
        match host.rsplit_once(':') {
            Some((h, port)) if port.bytes().all(|b| b.is_ascii_digit()) => h,
            _ => host,
        }
    };
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    (!name.is_empty()).then_some(name)
}

/// `scheme://host[:port]` in lower case without a default port or trailing slash; `None` for
/// `null`, other schemes and anything with a path.
pub fn normalise_origin(origin: &str) -> Option<String> {
    let o = origin.trim().trim_end_matches('/').to_ascii_lowercase();
    let (scheme, rest) = o.split_once("://")?;
    let default_port = match scheme {
        "http" => ":80",
        "https" => ":443",
        _ => return None,
    };
    if rest.is_empty() || rest.contains('/') {
        return None;
    }
    let rest = rest.strip_suffix(default_port).unwrap_or(rest);
    Some(format!("{scheme}://{rest}"))
}

/// Whether the request changes anything (what the Origin, rate and token gates guard).
fn is_write(method: &Method) -> bool {
    !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// Whether the request asks for a WebSocket.
fn is_upgrade(headers: &HeaderMap) -> bool {
    headers
        .get(header::UPGRADE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("websocket"))
}

/// Stop and e-stop: served on headroom connections and never rate limited.
fn is_stop(method: &Method, path: &str) -> bool {
    *method == Method::POST && matches!(path, "/api/stop" | "/api/estop")
}

/// Whether a `Content-Type` value is JSON (`application/json`, parameters allowed).
fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|essence| essence.trim().eq_ignore_ascii_case("application/json"))
}

/// Gates 1 to 8, in order; the request goes on with its body read into memory.
pub async fn gates(State(state): State<AppState>, req: Request, next: Next) -> Response {
    match check(&state, req).await {
        // The lease a command carries stays alive until its answer is out.
        Ok((req, _lease)) => next.run(req).await,
        Err(e) => e.into_response(),
    }
}

/// The gates in order on one request, each returning early with its refusal. One piece: the order
/// is the policy (docs/api.md lists it), and it reads top to bottom.
async fn check(
    state: &AppState,
    req: Request,
) -> Result<(Request, Option<super::operator::LeaseInFlight>), ApiError> {
    let conn = req.extensions().get::<ConnInfo>().cloned();
    let (parts, body) = req.into_parts();
    let path = parts.uri.path().to_owned();

    // 1. The headroom answers only stop and e-stop.
    if conn.as_ref().is_some_and(|c| c.headroom) && !is_stop(&parts.method, &path) {
        return Err(ApiError::too_many_connections(
            "the server is at [server] max_connections; only POST /api/stop and /api/estop are \
             answered on further connections",
        ));
    }

    // 2 and 3. The body, at most BODY_LIMIT_BYTES, and JSON if not empty.
    let declared = parts
        .headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > BODY_LIMIT_BYTES as u64) {
        return Err(ApiError::payload_too_large());
    }
    let bytes = if axum::body::HttpBody::size_hint(&body).upper() == Some(0) {
        Bytes::new()
    } else {
        Limited::new(body, BODY_LIMIT_BYTES)
            .collect()
            .await
            .map_err(|e| {
                if e.is::<http_body_util::LengthLimitError>() {
                    ApiError::payload_too_large()
                } else {
                    ApiError::new(
                        StatusCode::BAD_REQUEST,
                        ErrorCode::BadBody,
                        format!("cannot read the body: {e}"),
                    )
                }
            })?
            .to_bytes()
    };
    if !bytes.is_empty() && !is_json(&parts.headers) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ErrorCode::UnsupportedMediaType,
            "a request body must be JSON with Content-Type: application/json (curl --json)",
        ));
    }

    // 4. Host.
    let host = parts
        .headers
        .get(header::HOST)
        .map(|v| v.to_str().unwrap_or_default().to_owned())
        .or_else(|| parts.uri.authority().map(|a| a.as_str().to_owned()));
    // A request without Host comes from no browser, so no page can rebind it; it passes.
    if let Some(h) = &host
        && !state
            .policy
            .host_allowed(h, conn.as_ref().and_then(|c| c.local_ip))
    {
        return Err(ApiError::new(
            StatusCode::MISDIRECTED_REQUEST,
            ErrorCode::ForbiddenHost,
            format!(
                "Host `{h}` is not this server; add the name to [server] allowed_hosts to \
                 serve it"
            ),
        ));
    }

    // 5. Origin, for writes and the WebSocket upgrade (without Origin, as from a script: the
    //    token rules apply).
    let write = is_write(&parts.method);
    if (write || is_upgrade(&parts.headers))
        && let Some(origin) = parts.headers.get(header::ORIGIN)
    {
        let origin = origin.to_str().unwrap_or("null");
        if !state.policy.origin_allowed(origin, host.as_deref()) {
            return Err(ApiError::new(
                StatusCode::FORBIDDEN,
                ErrorCode::ForbiddenOrigin,
                format!(
                    "Origin `{origin}` may not command this server; add it to [server] \
                     allowed_origins to allow it"
                ),
            ));
        }
    }

    // 6. The connection's command rate (stop and e-stop always pass).
    if write
        && !is_stop(&parts.method, &path)
        && let Some(c) = &conn
        && !c.take_command_token(state.now_s())
    {
        return Err(ApiError::rate_limited(state.cfg.server.commands_per_s));
    }

    // 7. The token, for writes under /api.
    if write && path.starts_with("/api/") {
        let given = parts
            .headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        commands::authorize(state, given)?;
    }

    // 8. The lease, for motion and mode commands: `X-Pneumarm-Lease` must be the current lease,
    //    which the command keeps alive (until its answer is out).
    let lease = if super::operator::needs_lease(&parts.method, &path) {
        let id = super::operator::header_id(&parts.headers);
        Some(state.lease_begin(id.as_ref())?)
    } else {
        None
    };

    Ok((Request::from_parts(parts, Body::from(bytes)), lease))
}

/// A refusal that the gates or the layers around every handler can answer on a route, as the
/// OpenAPI document lists it for that route ([`super::openapi`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// The HTTP status.
    pub status: StatusCode,
    /// The error code of the body.
    pub code: ErrorCode,
    /// When it is answered.
    pub when: &'static str,
}

/// The refusals of the gates (in their order), the request timeout and the panic guard that a
/// request `method path` can get: the rules of [`check`], route by route.
pub fn refusals(method: &Method, path: &str) -> Vec<Refusal> {
    let write = is_write(method);
    let stop = is_stop(method, path);
    let r = |status, code, when| Refusal { status, code, when };
    let mut out = Vec::new();
    if !stop {
        out.push(r(
            StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::TooManyConnections,
            "the connection is beyond [server] max_connections (only stop and e-stop are answered there)",
        ));
    }
    out.push(r(
        StatusCode::PAYLOAD_TOO_LARGE,
        ErrorCode::PayloadTooLarge,
        "the body is over 64 KiB",
    ));
    out.push(r(
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ErrorCode::UnsupportedMediaType,
        "a non-empty body without Content-Type: application/json",
    ));
    out.push(r(
        StatusCode::MISDIRECTED_REQUEST,
        ErrorCode::ForbiddenHost,
        "the Host is not this server (DNS rebinding)",
    ));
    if write {
        out.push(r(
            StatusCode::FORBIDDEN,
            ErrorCode::ForbiddenOrigin,
            "a foreign Origin (null included)",
        ));
    }
    if write && !stop {
        out.push(r(
            StatusCode::TOO_MANY_REQUESTS,
            ErrorCode::RateLimited,
            "more than [server] commands_per_s commands on this connection",
        ));
    }
    if write && path.starts_with("/api/") {
        out.push(r(
            StatusCode::UNAUTHORIZED,
            ErrorCode::Unauthorized,
            "no or a wrong token (a server bound beyond loopback, or started with --token)",
        ));
    }
    if super::operator::needs_lease(method, path) {
        out.push(r(
            StatusCode::CONFLICT,
            ErrorCode::LeaseRequired,
            "no X-Pneumarm-Lease, or not the current operator lease (stale, taken or released)",
        ));
    }
    out.push(r(
        StatusCode::BAD_REQUEST,
        ErrorCode::BadBody,
        "the body could not be read (cut off)",
    ));
    out.push(r(
        StatusCode::REQUEST_TIMEOUT,
        ErrorCode::RequestTimeout,
        "the answer took longer than 10 s",
    ));
    out.push(r(
        StatusCode::INTERNAL_SERVER_ERROR,
        ErrorCode::Internal,
        "the server failed (a handler that panics; nothing changes)",
    ));
    out
}

/// The REST request timeout: 408 `timeout` when the answer (body read included) takes longer
/// than [`REQUEST_TIMEOUT`]. The `/ws` upgrade answers at once and is not limited.
pub async fn request_timeout(req: Request, next: Next) -> Response {
    if is_upgrade(req.headers()) {
        return next.run(req).await;
    }
    match tokio::time::timeout(REQUEST_TIMEOUT, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            ErrorCode::RequestTimeout,
            format!(
                "the request was not answered within {} s",
                REQUEST_TIMEOUT.as_secs()
            ),
        )
        .into_response(),
    }
}

/// The answer to a handler that panicked: 500 `internal`; nothing else changes.
pub fn panicked(_: Box<dyn std::any::Any + Send + 'static>) -> Response {
    tracing::error!("a request handler panicked");
    ApiError::internal("the request's handler failed; the server and the arm are unaffected")
        .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(bound: &str, hosts: &[&str], origins: &[&str]) -> Policy {
        let cfg = ServerConfig {
            allowed_hosts: hosts.iter().map(|s| s.to_string()).collect(),
            allowed_origins: origins.iter().map(|s| s.to_string()).collect(),
            ..ServerConfig::default()
        };
        Policy::new(&cfg, Some(bound.parse().unwrap()))
    }

    #[test]
    fn hosts_are_this_server_or_named() {
        let p = policy("127.0.0.1:8080", &["arm.lab"], &[]);
        for ok in [
            "127.0.0.1:8080",
            "127.0.0.1",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "127.0.0.2:9",
            "arm.lab",
            "Arm.Lab.:443",
        ] {
            assert!(p.host_allowed(ok, None), "{ok}");
        }
        for bad in [
            "attacker.example:8080",
            "attacker.example",
            "192.168.1.5:8080",
            "",
            "localhost.attacker.example",
            "arm.lab.attacker.example",
        ] {
            assert!(!p.host_allowed(bad, None), "{bad}");
        }
    }

    #[test]
    fn a_wildcard_bind_admits_the_address_the_connection_arrived_on() {
        let p = policy("0.0.0.0:8080", &[], &[]);
        let local: IpAddr = "192.168.1.5".parse().unwrap();
        assert!(p.host_allowed("192.168.1.5:8080", Some(local)));
        assert!(!p.host_allowed("192.168.1.6:8080", Some(local)));
        assert!(!p.host_allowed("0.0.0.0:8080", Some(local)));
        assert!(!p.host_allowed("evil.example:8080", Some(local)));
        let p = policy("192.168.1.5:8080", &[], &[]);
        assert!(p.host_allowed("192.168.1.5:8080", None));
    }

    #[test]
    fn origins_are_the_servers_own_or_listed() {
        let p = policy("127.0.0.1:8080", &[], &["https://console.lab"]);
        let host = Some("127.0.0.1:8080");
        assert!(p.origin_allowed("http://127.0.0.1:8080", host));
        assert!(p.origin_allowed("https://127.0.0.1:8080", host));
        assert!(p.origin_allowed("https://console.lab", host));
        assert!(p.origin_allowed("https://console.lab:443/", host));
        assert!(p.origin_allowed("http://localhost", Some("localhost:80")));
        for bad in [
            "null",
            "http://evil.example",
            "http://127.0.0.1:8081",
            "http://127.0.0.1:8080.evil.example",
            "file://",
            "ws://127.0.0.1:8080",
            "",
        ] {
            assert!(!p.origin_allowed(bad, host), "{bad}");
        }
        assert!(!p.origin_allowed("http://127.0.0.1:8080", None));
    }
}
