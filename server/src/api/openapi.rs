//! The OpenAPI document of the REST API, generated from the handlers' annotations and the wire
//! types (utoipa), served at `/api/openapi.json`.

use axum::Json;
use utoipa::OpenApi;

/// The document's root.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "pneumarm",
        description = "Control of an arm driven by antagonistic pneumatic muscles. \
        Units are SI and in every field name. Errors: {\"error\":{\"code\",\"message\"}}. \
        The WebSocket at /ws speaks ServerMsg / ClientMsg (tagged by \"type\", protocol 1)."
    ),
    paths(
        super::rest::health,
        super::rest::config,
        super::rest::state,
        super::rest::goal,
        super::rest::joints,
        super::rest::ik,
        super::rest::payload,
        super::rest::set_payload,
        super::rest::workspace,
        super::rest::stop,
        super::rest::estop,
        super::rest::reset,
        super::rest::controller,
        super::rest::history,
        super::recording::status,
        super::recording::start,
        super::recording::stop,
        super::recording::replay_status,
        super::recording::replay,
    ),
    components(schemas(
        pneumarm::protocol::ServerMsg,
        pneumarm::protocol::ClientMsg,
        pneumarm::protocol::ErrorBody,
        pneumarm::protocol::ErrorCode,
    ))
)]
pub struct ApiDoc;

/// `GET /api/openapi.json`.
pub async fn document() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
