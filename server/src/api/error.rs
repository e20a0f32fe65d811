//! The one API error: every failure becomes `{"error":{"code","message"}}` with a fitting status
//! (and `closest_m` for `unreachable`). WebSocket refusals reuse it as an `error` message.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use pneumarm::protocol::{ErrorBody, ErrorDetail, ServerMsg};

use crate::runtime::planner::{IkFailure, PlanError};
use crate::runtime::{Refusal, SendError};

/// An API failure with its HTTP status and machine-readable code.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Machine-readable code.
    pub code: &'static str,
    /// For a person.
    pub message: String,
    /// For `unreachable`: the closest reachable point, m.
    pub closest_m: Option<[f64; 2]>,
}

impl ApiError {
    /// An error with `status`, `code` and `message`.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
            closest_m: None,
        }
    }

    /// 400 `bad_json`: the body is not JSON.
    pub fn bad_json(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "bad_json", message)
    }

    /// 422 `invalid`: JSON or query of the wrong shape, type or value.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid", message)
    }

    /// 401 `unauthorized`.
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "commands need the server's token (Authorization: Bearer TOKEN, or ?token= on /ws)",
        )
    }

    /// 404 `not_found`.
    pub fn not_found(what: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no such resource: {what}"),
        )
    }

    /// 413 `payload_too_large`: a body over [`super::limits::BODY_LIMIT_BYTES`].
    pub fn payload_too_large() -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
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
            "rate_limited",
            format!(
                "more than {per_s} commands a second on this connection ([server] commands_per_s); \
                 stop and e-stop are never limited"
            ),
        )
    }

    /// 503 `overloaded`: a capacity limit is reached (connections, WebSocket clients, history).
    pub fn overloaded(message: impl Into<String>) -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, "overloaded", message)
    }

    /// 500 `internal`.
    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }

    /// The WebSocket form, echoing `id`.
    pub fn to_ws(&self, id: Option<u64>) -> ServerMsg {
        ServerMsg::Error {
            code: self.code.into(),
            message: self.message.clone(),
            id,
            closest_m: self.closest_m,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code.into(),
                message: self.message,
                closest_m: self.closest_m,
            },
        };
        (self.status, axum::Json(body)).into_response()
    }
}

impl From<PlanError> for ApiError {
    fn from(e: PlanError) -> Self {
        match e {
            PlanError::Unreachable { closest_m } => Self {
                closest_m: Some(closest_m),
                ..Self::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "unreachable",
                    e.to_string(),
                )
            },
            PlanError::Invalid(m) => Self::invalid(m),
            PlanError::Failed(m) => Self::new(StatusCode::UNPROCESSABLE_ENTITY, "ik_failed", m),
        }
    }
}

impl From<IkFailure> for ApiError {
    fn from(e: IkFailure) -> Self {
        PlanError::from(e).into()
    }
}

impl From<SendError> for ApiError {
    fn from(e: SendError) -> Self {
        match e {
            SendError::Busy => Self::new(StatusCode::SERVICE_UNAVAILABLE, "busy", e.to_string()),
            SendError::Stopped => {
                Self::new(StatusCode::SERVICE_UNAVAILABLE, "stopped", e.to_string())
            }
            SendError::Refused(Refusal::Latched(mode)) => Self::new(
                StatusCode::CONFLICT,
                "latched",
                format!("{mode:?} is latched; POST /api/reset first").to_lowercase(),
            ),
            SendError::Refused(Refusal::BadGoal) => Self::invalid(e.to_string()),
        }
    }
}
