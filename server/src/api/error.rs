//! The one API error: every failure becomes `{"error":{"code","message"}}` with a fitting status
//! (and `closest_m` for `unreachable`). WebSocket refusals reuse it as an `error` message. The
//! codes are [`ErrorCode`]s.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use pneumarm::protocol::{ErrorBody, ErrorCode, ErrorDetail, LeaseInfo, ServerMsg};

use crate::runtime::planner::PlanError;
use crate::runtime::{Refusal, SendError};

/// An API failure with its HTTP status and machine-readable code.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Why, for a program.
    pub code: ErrorCode,
    /// For a person.
    pub message: String,
    /// For `unreachable`: the closest reachable point, m.
    pub closest_m: Option<[f64; 2]>,
    /// For `lease_held`: who holds the lease.
    pub lease: Option<LeaseInfo>,
}

impl ApiError {
    /// An error with `status`, `code` and `message`.
    pub fn new(status: StatusCode, code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
            closest_m: None,
            lease: None,
        }
    }

    /// 409 `lease_required`: a motion or mode command without the current lease (`info`: who
    /// holds it now).
    pub fn lease_required(info: &LeaseInfo) -> Self {
        let now = match &info.holder {
            Some(h) => format!("`{h}` holds it"),
            None => "it is free".to_owned(),
        };
        Self::new(
            StatusCode::CONFLICT,
            ErrorCode::LeaseRequired,
            format!(
                "motion and mode commands need the operator lease (POST /api/lease, then \
                 X-Pneumarm-Lease: <lease_id>; on /ws lease_acquire); {now}"
            ),
        )
    }

    /// 409 `lease_held`: another client holds the lease (named, with since when, in `lease`).
    pub fn lease_held(info: LeaseInfo) -> Self {
        let holder = info.holder.clone().unwrap_or_default();
        Self {
            lease: Some(info),
            ..Self::new(
                StatusCode::CONFLICT,
                ErrorCode::LeaseHeld,
                format!(
                    "`{holder}` holds the operator lease; POST /api/lease/take takes it from them"
                ),
            )
        }
    }

    /// 400 `bad_json`: the body is not JSON.
    pub fn bad_json(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, ErrorCode::BadJson, message)
    }

    /// 422 `invalid`: JSON or query of the wrong shape, type or value.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            ErrorCode::Invalid,
            message,
        )
    }

    /// 401 `unauthorized`.
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            ErrorCode::Unauthorized,
            "commands need the server's token (REST: Authorization: Bearer TOKEN; /ws: an auth message first)",
        )
    }

    /// 404 `not_found`.
    pub fn not_found(what: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            ErrorCode::NotFound,
            format!("no such resource: {what}"),
        )
    }

    /// 413 `payload_too_large`: a body over [`super::limits::BODY_LIMIT_BYTES`].
    pub fn payload_too_large() -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            ErrorCode::PayloadTooLarge,
            format!(
                "request bodies are limited to {} bytes",
                super::limits::BODY_LIMIT_BYTES
            ),
        )
    }

    /// 429 `rate_limited`: the connection sent more than `per_s` commands a second.
    pub fn rate_limited(per_s: f64) -> Self {
        Self::new(
            StatusCode::TOO_MANY_REQUESTS,
            ErrorCode::RateLimited,
            format!(
                "more than {per_s} commands a second on this connection ([server] commands_per_s); \
                 stop and e-stop are never limited"
            ),
        )
    }

    /// 503 `too_many_connections`: the connection or WebSocket client cap is reached.
    pub fn too_many_connections(message: impl Into<String>) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::TooManyConnections,
            message,
        )
    }

    /// 500 `internal`.
    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            ErrorCode::Internal,
            message,
        )
    }

    /// The WebSocket form, echoing `id`.
    pub fn to_ws(&self, id: Option<u64>) -> ServerMsg {
        ServerMsg::Error {
            code: self.code,
            message: self.message.clone(),
            id,
            closest_m: self.closest_m,
        }
    }
}

/// The code of an error response, attached to it for the command log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorCodeTag(pub ErrorCode);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let code = self.code;
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code,
                message: self.message,
                closest_m: self.closest_m,
                lease: self.lease,
            },
        };
        let mut r = (self.status, axum::Json(body)).into_response();
        r.extensions_mut().insert(ErrorCodeTag(code));
        r
    }
}

impl From<crate::record::RecordError> for ApiError {
    fn from(e: crate::record::RecordError) -> Self {
        use crate::record::RecordError as E;
        use crate::record::file::FileError as F;
        let (status, code) = match &e {
            E::Active(_) => (StatusCode::CONFLICT, ErrorCode::RecordingActive),
            E::NotRecording => (StatusCode::CONFLICT, ErrorCode::NotRecording),
            E::BadName(_) => (StatusCode::UNPROCESSABLE_ENTITY, ErrorCode::Invalid),
            E::File(F::Exists(_)) => (StatusCode::CONFLICT, ErrorCode::FileExists),
            E::File(_) | E::Thread(_) => (
                StatusCode::INTERNAL_SERVER_ERROR,
                ErrorCode::RecordingFailed,
            ),
        };
        Self::new(status, code, e.to_string())
    }
}

impl From<PlanError> for ApiError {
    fn from(e: PlanError) -> Self {
        match e {
            PlanError::Unreachable { closest_m } => Self {
                closest_m: Some(closest_m),
                ..Self::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    ErrorCode::Unreachable,
                    e.to_string(),
                )
            },
            PlanError::Invalid(m) => Self::invalid(m),
            PlanError::Failed(m) => {
                Self::new(StatusCode::UNPROCESSABLE_ENTITY, ErrorCode::IkFailed, m)
            }
        }
    }
}

impl From<SendError> for ApiError {
    fn from(e: SendError) -> Self {
        match e {
            SendError::Busy => Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                ErrorCode::Busy,
                e.to_string(),
            ),
            SendError::Stopped => Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                ErrorCode::Stopped,
                e.to_string(),
            ),
            SendError::Refused(Refusal::Latched(mode)) => Self::new(
                StatusCode::CONFLICT,
                ErrorCode::Latched,
                format!("{mode:?} is latched; POST /api/reset first").to_lowercase(),
            ),
            SendError::Refused(
                Refusal::BadGoal | Refusal::OutsideLimits { .. } | Refusal::Unholdable(_),
            ) => Self::invalid(e.to_string()),
            SendError::Refused(Refusal::Superseded) => {
                Self::new(StatusCode::CONFLICT, ErrorCode::Latched, e.to_string())
            }
            SendError::Refused(Refusal::Moving(_)) => {
                Self::new(StatusCode::CONFLICT, ErrorCode::Moving, e.to_string())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use axum::body::to_bytes;
    use pneumarm::protocol::Mode;

    use super::*;

    /// Status and wire body of an error as a client receives it.
    async fn wire(e: ApiError) -> (u16, serde_json::Value) {
        let resp = e.into_response();
        let status = resp.status().as_u16();
        let bytes = to_bytes(resp.into_body(), 1 << 16).await.unwrap();
        (status, serde_json::from_slice(&bytes).unwrap())
    }

    /// Every error the API emits keeps its HTTP status and code string: the constructors, the
    /// conversions from the planner's and the runtime's errors, and the WebSocket form.
    #[tokio::test]
    async fn every_error_keeps_its_status_and_code() {
        let cases = [
            (ApiError::bad_json("x"), 400, "bad_json"),
            (ApiError::invalid("x"), 422, "invalid"),
            (ApiError::unauthorized(), 401, "unauthorized"),
            (ApiError::not_found("/x"), 404, "not_found"),
            (ApiError::internal("x"), 500, "internal"),
            (
                ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, ErrorCode::BadBody, "x"),
                413,
                "bad_body",
            ),
            (
                PlanError::Unreachable {
                    closest_m: [0.1, 0.2],
                }
                .into(),
                422,
                "unreachable",
            ),
            (PlanError::Invalid("x".into()).into(), 422, "invalid"),
            (PlanError::Failed("x".into()).into(), 422, "ik_failed"),
            (SendError::Busy.into(), 503, "busy"),
            (SendError::Stopped.into(), 503, "stopped"),
            (
                SendError::Refused(Refusal::Latched(Mode::Estop)).into(),
                409,
                "latched",
            ),
            (SendError::Refused(Refusal::BadGoal).into(), 422, "invalid"),
        ];
        for (e, status, code) in cases {
            let ws = serde_json::to_value(e.to_ws(Some(7))).unwrap();
            assert_eq!(
                (ws["type"].as_str(), ws["code"].as_str(), ws["id"].as_u64()),
                (Some("error"), Some(code), Some(7)),
                "{ws}"
            );
            let (st, v) = wire(e).await;
            assert_eq!(
                (st, v["error"]["code"].as_str()),
                (status, Some(code)),
                "{v}"
            );
            assert!(
                v["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty())
            );
        }
        // The structured detail travels in its field, on both forms.
        let e: ApiError = PlanError::Unreachable {
            closest_m: [0.1, 0.2],
        }
        .into();
        let ws = serde_json::to_value(e.to_ws(None)).unwrap();
        assert_eq!(ws["closest_m"], serde_json::json!([0.1, 0.2]));
        assert_eq!(
            wire(e).await.1["error"]["closest_m"],
            serde_json::json!([0.1, 0.2])
        );
    }
}
