//! The one vocabulary of machine-readable codes: REST errors, WebSocket `error` messages and
//! faults all carry an [`ErrorCode`], serialised as its snake_case name. Clients decide what to
//! show from the code and the structured fields beside it (such as `closest_m`), never from the
//! message text.

use serde::{Deserialize, Serialize};

/// A machine-readable code, on the wire as its snake_case name (`bad_json`, `unreachable`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    // Refusals of a request or message.
    /// 400: the body is not JSON.
    BadJson,
    /// The body was rejected before it was read as JSON (status as the rejection gives it).
    BadBody,
    /// 422: JSON or query of the wrong shape, type or value.
    Invalid,
    /// 422 (WebSocket): not a client message, or a binary one.
    BadMessage,
    /// 401: the server's token is missing or wrong.
    Unauthorized,
    /// 404: no such resource.
    NotFound,
    /// 422: the goal lies outside what the arm reaches; `closest_m` says where it can go.
    Unreachable,
    /// 422: the IK failed for another reason.
    IkFailed,
    /// 409: a latched mode (e-stop, fault) refuses the command until a reset.
    Latched,
    /// 503: the loop's command queue is full.
    Busy,
    /// 503: the control loop is not running.
    Stopped,
    /// 500: the server failed.
    Internal,
    /// 421: the `Host` header is not one of the server's names.
    ForbiddenHost,
    /// 403: the `Origin` header is foreign.
    ForbiddenOrigin,
    /// 415: a JSON body without `Content-Type: application/json`.
    UnsupportedMediaType,
    /// 413: the body is larger than the server accepts.
    PayloadTooLarge,
    /// 408: the request took longer than the server waits.
    RequestTimeout,
    /// 503: the server's connection or WebSocket client cap is reached.
    TooManyConnections,
    /// 503: as many `GET /api/history` answers as allowed are being built.
    HistoryBusy,
    /// 429: the connection sends commands faster than its rate limit.
    RateLimited,
    /// 409: the command needs the operator lease.
    LeaseRequired,
    /// 409: another client holds the operator lease.
    LeaseHeld,
    /// 409: the server replays a recording and refuses arm commands.
    Replay,
    /// 409: a recording is already running.
    RecordingActive,
    /// 409: no recording is running (to stop).
    NotRecording,
    /// 409: the recording's file exists already (recordings never overwrite).
    FileExists,
    /// 500: the recording's file cannot be created or written.
    RecordingFailed,
    /// 409: the arm is moving; the change applies at rest only.
    Moving,
    // Faults (in `Fault::code`).
    /// The plant failed to read or write.
    Plant,
    /// The plant failed to reset.
    PlantReset,
    /// The plant failed to apply the safe state.
    SafeState,
    /// The control loop panicked; the valves are in the safe state and the loop has ended.
    LoopPanic,
    /// The control loop stalled; the watchdog put the valves in the safe state.
    LoopStalled,
    /// The control thread ended unexpectedly; the watchdog put the valves in the safe state.
    LoopDead,
    /// The loop's relay thread panicked delivering an event or a reply.
    RelayPanic,
    /// CAN: a node's heartbeat stopped.
    CanHeartbeatLost,
    /// CAN: a node left the operational state (reset, stop, reboot).
    CanNodeState,
    /// CAN: nodes did not boot or start in time.
    CanStartupTimeout,
    /// CAN: no feedback from a node for too many SYNC periods.
    CanFeedbackStale,
    /// CAN: a feedback counter repeated, went backwards or jumped.
    CanFeedbackOutOfOrder,
    /// CAN: a measured value outside what the hardware can produce.
    CanImplausibleValue,
    /// CAN: a node reports a sensor fault or that it timed out on the master.
    CanNodeFault,
    /// CAN: an EMCY with a non-zero error code.
    CanEmcy,
    /// CAN: the controller went bus-off.
    CanBusOff,
    /// CAN: the controller became error-passive.
    CanErrorPassive,
    /// CAN: the transport failed (send error, queue full, disconnected).
    CanLink,
}

impl ErrorCode {
    /// Every code, in declaration order (for documentation checks and tests).
    pub const ALL: [ErrorCode; 46] = [
        Self::BadJson,
        Self::BadBody,
        Self::Invalid,
        Self::BadMessage,
        Self::Unauthorized,
        Self::NotFound,
        Self::Unreachable,
        Self::IkFailed,
        Self::Latched,
        Self::Busy,
        Self::Stopped,
        Self::Internal,
        Self::ForbiddenHost,
        Self::ForbiddenOrigin,
        Self::UnsupportedMediaType,
        Self::PayloadTooLarge,
        Self::RequestTimeout,
        Self::TooManyConnections,
        Self::HistoryBusy,
        Self::RateLimited,
        Self::LeaseRequired,
        Self::LeaseHeld,
        Self::Replay,
        Self::RecordingActive,
        Self::NotRecording,
        Self::FileExists,
        Self::RecordingFailed,
        Self::Moving,
        Self::Plant,
        Self::PlantReset,
        Self::SafeState,
        Self::LoopPanic,
        Self::LoopStalled,
        Self::LoopDead,
        Self::RelayPanic,
        Self::CanHeartbeatLost,
        Self::CanNodeState,
        Self::CanStartupTimeout,
        Self::CanFeedbackStale,
        Self::CanFeedbackOutOfOrder,
        Self::CanImplausibleValue,
        Self::CanNodeFault,
        Self::CanEmcy,
        Self::CanBusOff,
        Self::CanErrorPassive,
        Self::CanLink,
    ];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::BadJson => "bad_json",
            Self::BadBody => "bad_body",
            Self::Invalid => "invalid",
            Self::BadMessage => "bad_message",
            Self::Unauthorized => "unauthorized",
            Self::NotFound => "not_found",
            Self::Unreachable => "unreachable",
            Self::IkFailed => "ik_failed",
            Self::Latched => "latched",
            Self::Busy => "busy",
            Self::Stopped => "stopped",
            Self::Internal => "internal",
            Self::ForbiddenHost => "forbidden_host",
            Self::ForbiddenOrigin => "forbidden_origin",
            Self::UnsupportedMediaType => "unsupported_media_type",
            Self::PayloadTooLarge => "payload_too_large",
            Self::RequestTimeout => "request_timeout",
            Self::TooManyConnections => "too_many_connections",
            Self::HistoryBusy => "history_busy",
            Self::RateLimited => "rate_limited",
            Self::LeaseRequired => "lease_required",
            Self::LeaseHeld => "lease_held",
            Self::Replay => "replay",
            Self::RecordingActive => "recording_active",
            Self::NotRecording => "not_recording",
            Self::FileExists => "file_exists",
            Self::RecordingFailed => "recording_failed",
            Self::Moving => "moving",
            Self::Plant => "plant",
            Self::PlantReset => "plant_reset",
            Self::SafeState => "safe_state",
            Self::LoopPanic => "loop_panic",
            Self::LoopStalled => "loop_stalled",
            Self::LoopDead => "loop_dead",
            Self::RelayPanic => "relay_panic",
            Self::CanHeartbeatLost => "can_heartbeat_lost",
            Self::CanNodeState => "can_node_state",
            Self::CanStartupTimeout => "can_startup_timeout",
            Self::CanFeedbackStale => "can_feedback_stale",
            Self::CanFeedbackOutOfOrder => "can_feedback_out_of_order",
            Self::CanImplausibleValue => "can_implausible_value",
            Self::CanNodeFault => "can_node_fault",
            Self::CanEmcy => "can_emcy",
            Self::CanBusOff => "can_bus_off",
            Self::CanErrorPassive => "can_error_passive",
            Self::CanLink => "can_link",
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_names_are_the_serde_names_and_round_trip() {
        let mut seen = std::collections::HashSet::new();
        for code in ErrorCode::ALL {
            let json = serde_json::to_string(&code).unwrap();
            assert_eq!(json, format!("\"{}\"", code.as_str()));
            assert_eq!(serde_json::from_str::<ErrorCode>(&json).unwrap(), code);
            assert!(seen.insert(code.as_str()), "{code} twice");
        }
        assert!(serde_json::from_str::<ErrorCode>("\"no_such_code\"").is_err());
    }
}
