//! REST handlers under `/api`. Each is documented for the OpenAPI document ([`super::openapi`]).

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use pneumarm::config::ArmConfig;
use pneumarm::protocol::{
    CommandAccepted, ControllerRequest, ErrorCode, GoalAccepted, GoalRequest, Health, History,
    IkAnswer, JointsRequest, PayloadAnswer, State as ArmState,
};
#[allow(unused_imports)] // named in the OpenAPI annotations
use pneumarm::protocol::{PayloadRequest, WorkspaceAnswer};
use serde::Deserialize;
use utoipa::IntoParams;

use super::AppState;
use super::commands;
use super::error::ApiError;
use super::extract::{ApiJson, ApiQuery};
use super::limits::{HISTORY_ANSWER_BYTES, HISTORY_CONCURRENT};
use crate::runtime::CommandKind;
use crate::runtime::stop_lane::LaneKind;
use crate::runtime::watchdog::Liveness;

/// Liveness of the control loop, and the version.
#[utoipa::path(get, path = "/api/health", tag = "status",
    responses(
        (status = 200, description = "The control loop runs", body = Health),
        (status = 503, description = "The control loop is stalled or stopped", body = Health),
    ))]
pub async fn health(State(s): State<AppState>) -> (StatusCode, Json<Health>) {
    let live = s.rt.liveness();
    let running = live == Liveness::Running;
    let status = if running {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    let body = Health {
        status: if running { "ok" } else { "unavailable" }.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        control_loop: live.as_str().into(),
    };
    (status, Json(body))
}

/// The arm config in use (the TOML of `--config`, as JSON).
#[utoipa::path(get, path = "/api/config", tag = "status",
    responses((status = 200, description = "The arm config (ArmConfig as JSON)", content_type = "application/json")))]
pub async fn config(State(s): State<AppState>) -> Json<ArmConfig> {
    Json((*s.cfg).clone())
}

/// The latest state of the arm.
#[utoipa::path(get, path = "/api/state", tag = "status",
    responses((status = 200, description = "Latest state", body = ArmState)))]
pub async fn state(State(s): State<AppState>) -> Json<ArmState> {
    Json(s.wire_state(&s.rt.latest()))
}

/// Moves the tool to a goal: the adaptive IK solution (inside the load-dependent limits at itself),
/// reached on a joint-space trapezoid within the speed limits, stretched to `duration_s` if longer.
#[utoipa::path(post, path = "/api/goal", tag = "commands", request_body = GoalRequest,
    responses(
        (status = 202, description = "Planned and started", body = GoalAccepted),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 409, description = "A stop, e-stop or fault is latched (`latched`), or the server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "Unreachable (with closest_m), wrong types or values, or a move that would leave the current limits on the way", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop's command queue is full (`busy`) or the loop is not running (`stopped`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn goal(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<GoalRequest>,
) -> Result<(StatusCode, Json<GoalAccepted>), ApiError> {
    let a = commands::goal(&s, req.x_m, req.y_m, req.duration_s, req.clamp).await?;
    Ok((StatusCode::ACCEPTED, Json(a)))
}

/// Moves the joints to a goal on a joint-space trapezoid within the speed limits.
#[utoipa::path(post, path = "/api/joints", tag = "commands", request_body = JointsRequest,
    responses(
        (status = 202, description = "Planned and started", body = GoalAccepted),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 409, description = "A stop, e-stop or fault is latched (`latched`), or the server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "Outside the limits, of the wrong length, or a move that would leave the current limits on the way", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop's command queue is full (`busy`) or the loop is not running (`stopped`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn joints(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<JointsRequest>,
) -> Result<(StatusCode, Json<GoalAccepted>), ApiError> {
    let a = commands::joints(&s, req.q_rad, req.duration_s).await?;
    Ok((StatusCode::ACCEPTED, Json(a)))
}

/// The payload at the tool and the largest one accepted.
#[utoipa::path(get, path = "/api/payload", tag = "status",
    responses((status = 200, description = "Payload now and its bound", body = PayloadAnswer)))]
pub async fn payload(State(s): State<AppState>) -> Json<PayloadAnswer> {
    Json(commands::payload(&s))
}

/// Changes the payload at the tool: the limits, the feed-forward, the IK and the simulated arm
/// carry it from now on; the workspace is recomputed and a WebSocket `event` of kind `workspace`
/// announces it. At rest only.
#[utoipa::path(put, path = "/api/payload", tag = "commands", request_body = PayloadRequest,
    responses(
        (status = 200, description = "Carried from now on", body = PayloadAnswer),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 409, description = "The arm is moving (`moving`) or latched", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "mass_kg missing, not a number, outside [0, max_kg] (the bound is named), or the pose would leave the new limits (the joint is named); nothing changes", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop's command queue is full (`busy`) or the loop is not running (`stopped`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn set_payload(
    State(s): State<AppState>,
    ApiJson(body): ApiJson<serde_json::Value>,
) -> Result<Json<PayloadAnswer>, ApiError> {
    let kg = commands::payload_mass(&body, s.payloads.max_kg())?;
    Ok(Json(commands::set_payload(&s, kg).await?))
}

/// Where the tool can go under the payload carried now: boundary polygons of the reachable
/// workspace (outer first, holes after), computed once per payload.
#[utoipa::path(get, path = "/api/workspace", tag = "planning",
    responses(
        (status = 200, description = "The region", body = WorkspaceAnswer),
        (status = 500, description = "It could not be computed", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn workspace(State(s): State<AppState>) -> Result<Response, ApiError> {
    let w = commands::workspace(&s).await?;
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        w.json.clone(),
    )
        .into_response())
}

/// Query of `GET /api/ik`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct IkQuery {
    /// Target x, m.
    pub x_m: f64,
    /// Target y, m.
    pub y_m: f64,
}

/// The adaptive IK solution for a tool target (no motion): the joint goal `POST /api/goal` would
/// move to, self-consistent with the load-dependent limits.
#[utoipa::path(get, path = "/api/ik", tag = "planning", params(IkQuery),
    responses(
        (status = 200, description = "Solution and the limits at it", body = IkAnswer),
        (status = 422, description = "Unreachable (with closest_m) or bad query", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn ik(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<IkQuery>,
) -> Result<Json<IkAnswer>, ApiError> {
    Ok(Json(commands::ik(&s, q.x_m, q.y_m).await?))
}

async fn simple(s: &AppState, kind: CommandKind) -> Result<Json<CommandAccepted>, ApiError> {
    let mode = commands::simple(s, kind).await?;
    Ok(Json(CommandAccepted {
        mode,
        applied_time_s: None,
        arrival_time_s: None,
    }))
}

async fn stop_now(s: &AppState, kind: LaneKind) -> Result<Json<CommandAccepted>, ApiError> {
    let (a, arrival_s) = commands::stop_now(s, kind).await?;
    Ok(Json(CommandAccepted {
        mode: a.mode,
        applied_time_s: Some(a.time_s),
        arrival_time_s: Some(arrival_s),
    }))
}

/// Protective stop: holds the measured position, latched until reset. It takes the loop's stop
/// lane, never the command queue, and answers once the loop has applied it.
#[utoipa::path(post, path = "/api/stop", tag = "commands",
    responses(
        (status = 200, description = "Mode after the stop and applied_time_s, when the loop applied it", body = CommandAccepted),
        (status = 409, description = "The server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop did not apply it within 1 s (`stopped`; it stays latched for the loop)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn stop(State(s): State<AppState>) -> Result<Json<CommandAccepted>, ApiError> {
    stop_now(&s, LaneKind::Stop).await
}

/// Emergency stop: valves to the configured safe state, latched until reset. It takes the
/// loop's stop lane, never the command queue, and answers once the loop has applied it.
#[utoipa::path(post, path = "/api/estop", tag = "commands",
    responses(
        (status = 200, description = "Mode after the e-stop and applied_time_s, when the loop applied it", body = CommandAccepted),
        (status = 409, description = "The server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop did not apply it within 1 s (`stopped`; it stays latched for the loop)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn estop(State(s): State<AppState>) -> Result<Json<CommandAccepted>, ApiError> {
    stop_now(&s, LaneKind::Estop).await
}

/// Clears a latched stop, e-stop or fault; holds where the arm is, never starts motion.
#[utoipa::path(post, path = "/api/reset", tag = "commands",
    responses(
        (status = 200, description = "Mode after the reset", body = CommandAccepted),
        (status = 409, description = "The server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop's command queue is full (`busy`) or the loop is not running (`stopped`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn reset(State(s): State<AppState>) -> Result<Json<CommandAccepted>, ApiError> {
    simple(&s, CommandKind::Reset).await
}

/// Chooses the joint controller (bumpless).
#[utoipa::path(put, path = "/api/controller", tag = "commands", request_body = ControllerRequest,
    responses(
        (status = 200, description = "Switched", body = CommandAccepted),
        (status = 400, description = "Body is not JSON", body = pneumarm::protocol::ErrorBody),
        (status = 409, description = "The server replays a recording (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "Unknown kind", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "The loop's command queue is full (`busy`) or the loop is not running (`stopped`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn controller(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<ControllerRequest>,
) -> Result<Json<CommandAccepted>, ApiError> {
    simple(&s, CommandKind::SetController(req.kind)).await
}

/// Query of `GET /api/history`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// How far back, s (0-60, default 10).
    #[param(exclusive_minimum = 0, maximum = 60)]
    pub seconds: Option<f64>,
    /// Sample rate of the answer, Hz (up to the loop rate, default 50; the served document gives
    /// the loop rate as its maximum).
    #[param(exclusive_minimum = 0)]
    pub rate_hz: Option<f64>,
}

/// Recorded loop samples, decimated. An answer is at most 4 MiB (a query for more samples is
/// refused with 422) and at most 4 are built at a time (503 beyond).
#[utoipa::path(get, path = "/api/history", tag = "status", params(HistoryQuery),
    responses(
        (status = 200, description = "Samples, oldest first", body = History),
        (status = 422, description = "Out-of-range query, or an answer over 4 MiB", body = pneumarm::protocol::ErrorBody),
        (status = 503, description = "4 history answers are being built", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn history(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<HistoryQuery>,
) -> Result<Json<History>, ApiError> {
    let seconds = q.seconds.unwrap_or(10.0);
    let loop_hz = s.cfg.control.rate_hz;
    let rate_hz = q.rate_hz.unwrap_or(50.0_f64.min(loop_hz));
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= crate::runtime::HISTORY_S) {
        return Err(ApiError::invalid(format!(
            "seconds = {seconds} must be in (0, 60]"
        )));
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= loop_hz) {
        return Err(ApiError::invalid(format!(
            "rate_hz = {rate_hz} must be in (0, {loop_hz}] (the loop rate)"
        )));
    }
    let samples = (seconds * rate_hz).ceil();
    let max_samples = history_samples_within(HISTORY_ANSWER_BYTES, s.cfg.n());
    if samples > max_samples as f64 {
        return Err(ApiError::invalid(format!(
            "seconds × rate_hz = {samples} samples; an answer holds at most {max_samples} \
             ({HISTORY_ANSWER_BYTES} bytes): ask for fewer seconds or a lower rate"
        )));
    }
    let Ok(_slot) = s.history_slots.clone().try_acquire_owned() else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::HistoryBusy,
            format!("{HISTORY_CONCURRENT} history answers are being built; try again"),
        ));
    };
    let rt = s.rt.clone();
    let samples = tokio::task::spawn_blocking(move || rt.history(seconds, rate_hz))
        .await
        .map_err(|e| ApiError::internal(format!("history task: {e}")))?;
    Ok(Json(History { rate_hz, samples }))
}

/// How many samples of an `n`-joint arm fit in `bytes` of JSON, counting every number at its
/// longest form (the encoded size of a sample whose every value is the longest `f64`).
pub fn history_samples_within(bytes: usize, n: usize) -> usize {
    let long = -2.2250738585072014e-308_f64;
    let sample = pneumarm::protocol::HistorySample {
        time_s: long,
        mode: pneumarm::protocol::Mode::Estop,
        tool_m: [long; 2],
        q_rad: vec![long; n],
        q_ref_rad: vec![long; n],
        pressure_pa: vec![[long; 2]; n],
        pressure_ref_pa: vec![[long; 2]; n],
    };
    let per = serde_json::to_vec(&sample).map_or(4096, |v| v.len() + 1);
    bytes / per
}
