//! The OpenAPI document of the REST API, generated from the handlers' annotations and the wire
//! types (utoipa), served at `/api/openapi.json`. Every operation also lists the refusals of the
//! gates that apply to it ([`super::gates::refusals`]), added to its own answers.

use axum::Json;
use axum::extract::State;
use axum::http::Method;
use pneumarm::config::ArmConfig;
use utoipa::Number;
use utoipa::openapi::content::Content;
use utoipa::openapi::path::Operation;
use utoipa::openapi::schema::{OneOf, Schema};
use utoipa::openapi::{RefOr, Response};
use utoipa::{Modify, OpenApi};

use super::gates;

/// The document's root.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "pneumarm",
        description = "Control of an arm driven by antagonistic pneumatic muscles. \
        Units are SI and in every field name. Errors: {\"error\":{\"code\",\"message\"}}. \
        The WebSocket at /ws speaks ServerMsg / ClientMsg (tagged by \"type\", protocol 2)."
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
        super::operator::status,
        super::operator::acquire,
        super::operator::take,
        super::operator::retain,
        super::operator::release,
    ),
    components(schemas(
        pneumarm::protocol::ServerMsg,
        pneumarm::protocol::ClientMsg,
        pneumarm::protocol::ErrorBody,
        pneumarm::protocol::ErrorCode,
    )),
    modifiers(&GateRefusals)
)]
pub struct ApiDoc;

/// Adds the gates' refusals to every operation's responses.
struct GateRefusals;

impl Modify for GateRefusals {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        for (path, item) in &mut doc.paths.paths {
            let ops = [
                (Method::GET, &mut item.get),
                (Method::PUT, &mut item.put),
                (Method::POST, &mut item.post),
                (Method::DELETE, &mut item.delete),
                (Method::PATCH, &mut item.patch),
            ];
            for (method, op) in ops {
                if let Some(op) = op {
                    for r in gates::refusals(&method, path) {
                        add_refusal(op, &r);
                    }
                }
            }
        }
    }
}

/// `r` among `op`'s responses: a new response with the error body, or one more case of the
/// response the operation already has for that status (its body may then also be the error's).
fn add_refusal(op: &mut Operation, r: &gates::Refusal) {
    let error_ref = || RefOr::Ref(utoipa::openapi::Ref::from_schema_name("ErrorBody"));
    let case = format!("`{}`: {}", r.code.as_str(), r.when);
    let key = r.status.as_u16().to_string();
    match op.responses.responses.get_mut(&key) {
        Some(RefOr::T(resp)) => {
            resp.description = format!("{}; or {case}", resp.description);
            let content = resp
                .content
                .entry("application/json".to_owned())
                .or_insert_with(|| Content::new(Some(error_ref())));
            match content.schema.take() {
                Some(RefOr::Ref(existing)) if existing.ref_location.ends_with("/ErrorBody") => {
                    content.schema = Some(RefOr::Ref(existing));
                }
                Some(other) => {
                    let mut one_of = OneOf::new();
                    one_of.items = vec![other, error_ref()];
                    content.schema = Some(RefOr::T(Schema::OneOf(one_of)));
                }
                None => content.schema = Some(error_ref()),
            }
        }
        Some(RefOr::Ref(_)) => {}
        None => {
            let resp = Response::builder()
                .description(case)
                .content("application/json", Content::new(Some(error_ref())))
                .build();
            op.responses.responses.insert(key, RefOr::T(resp));
        }
    }
}

/// `GET /api/openapi.json`.
pub async fn document(State(s): State<super::AppState>) -> Json<utoipa::openapi::OpenApi> {
    Json(for_config(&s.cfg))
}

/// The document with the ranges this server's config sets: `GET /api/history`'s `rate_hz` goes
/// up to the loop rate.
pub fn for_config(cfg: &ArmConfig) -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let history = doc
        .paths
        .paths
        .get_mut("/api/history")
        .and_then(|item| item.get.as_mut())
        .and_then(|op| op.parameters.as_mut());
    for p in history.into_iter().flatten() {
        if p.name == "rate_hz"
            && let Some(RefOr::T(Schema::Object(o))) = &mut p.schema
        {
            o.maximum = Some(Number::Float(cfg.control.rate_hz));
        }
    }
    doc
}
