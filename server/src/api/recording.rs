//! `GET|POST|DELETE /api/recording`: MCAP recordings at run time ([`crate::record`]). A remote
//! client names a file only inside `[recording] dir`; starting and stopping are commands (the
//! token where one is set). `GET|POST /api/replay`: play, pause and seek a replay.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use pneumarm::protocol::{
    ErrorCode, RecordingRequest, RecordingStatus, ReplayRequest, ReplayStatus,
};

use super::AppState;
use super::commands::refuse_in_replay;
use super::error::ApiError;
use super::extract::{ApiJson, ApiJsonOrEmpty};

/// The current (or last) recording.
#[utoipa::path(get, path = "/api/recording", tag = "recording",
    responses((status = 200, description = "Recording status", body = RecordingStatus)))]
pub async fn status(State(s): State<AppState>) -> Json<RecordingStatus> {
    Json(s.recorder.status())
}

/// Starts recording every cycle, event and command into a new MCAP file in `[recording] dir`.
#[utoipa::path(post, path = "/api/recording", tag = "recording", request_body = Option<RecordingRequest>,
    responses(
        (status = 200, description = "Recording", body = RecordingStatus),
        (status = 409, description = "A recording runs already (`recording_active`), the file exists (`file_exists`) or the server replays (`replay`)", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "A name that is not a plain file name", body = pneumarm::protocol::ErrorBody),
        (status = 500, description = "The file cannot be created (`recording_failed`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn start(
    State(s): State<AppState>,
    ApiJsonOrEmpty(req): ApiJsonOrEmpty<RecordingRequest>,
) -> Result<Json<RecordingStatus>, ApiError> {
    refuse_in_replay(&s)?;
    let rec = s.recorder.clone();
    let now_unix_s = crate::record::unix_ns_now() / 1_000_000_000;
    let status = tokio::task::spawn_blocking(move || {
        let path = rec.path_for(req.name.as_deref(), now_unix_s)?;
        rec.start(&path)
    })
    .await
    .map_err(|e| ApiError::internal(format!("recorder task: {e}")))??;
    Ok(Json(status))
}

/// Stops the recording: the summary is written, the file is complete.
#[utoipa::path(delete, path = "/api/recording", tag = "recording",
    responses(
        (status = 200, description = "Stopped; the final status", body = RecordingStatus),
        (status = 409, description = "Nothing is being recorded (`not_recording`)", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn stop(State(s): State<AppState>) -> Result<Json<RecordingStatus>, ApiError> {
    let rec = s.recorder.clone();
    let status = tokio::task::spawn_blocking(move || rec.stop())
        .await
        .map_err(|e| ApiError::internal(format!("recorder task: {e}")))??;
    Ok(Json(status))
}

fn player(s: &AppState) -> Result<&crate::record::replay::Player, ApiError> {
    s.replay.as_deref().ok_or_else(|| {
        ApiError::not_found("/api/replay (the server is not replaying; see pneumarm replay)")
    })
}

/// Where the replay stands.
#[utoipa::path(get, path = "/api/replay", tag = "recording",
    responses(
        (status = 200, description = "Replay status", body = ReplayStatus),
        (status = 404, description = "Not replaying", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn replay_status(State(s): State<AppState>) -> Result<Json<ReplayStatus>, ApiError> {
    Ok(Json(player(&s)?.status()))
}

/// Plays, pauses or seeks the replay (`pneumarm replay`), optionally at a new speed.
#[utoipa::path(post, path = "/api/replay", tag = "recording", request_body = ReplayRequest,
    responses(
        (status = 200, description = "Replay status after the request; `GET /api/state` already serves the state due there", body = ReplayStatus),
        (status = 404, description = "Not replaying", body = pneumarm::protocol::ErrorBody),
        (status = 422, description = "A speed outside 0.01-100 or a seek outside the recording", body = pneumarm::protocol::ErrorBody),
    ))]
pub async fn replay(
    State(s): State<AppState>,
    ApiJson(req): ApiJson<ReplayRequest>,
) -> Result<Json<ReplayStatus>, ApiError> {
    player(&s)?
        .control(req.action, req.t_s, req.speed)
        .map(Json)
        .map_err(|e| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                ErrorCode::Invalid,
                e.to_string(),
            )
        })
}
