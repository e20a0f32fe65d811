//! The command log: every command received (REST writes and WebSocket commands), with its source,
//! the request and its outcome, sent to whoever listens ([`AppState::commands`]: a recording,
//! `/foxglove`). Nothing is done while no one listens. Credentials are never part of a record:
//! the token and lease travel in headers, which are not logged, or in fields of WebSocket
//! messages (`auth`'s `token`), which every record drops (`CommandRecord::new`).

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use pneumarm::protocol::{ClientMsg, ErrorCode, ServerMsg};

use super::AppState;
use super::error::{ApiError, ErrorCodeTag};
use crate::record::channels::CommandRecord;

/// Largest REST body the log reads while someone listens, bytes: axum's default body limit, so
/// a body the handlers would take is never refused here.
pub const MAX_LOGGED_BODY: usize = 2 * 1024 * 1024;

/// Middleware: logs every REST command (anything but GET/HEAD) with its outcome.
pub async fn record_rest(State(s): State<AppState>, req: Request, next: Next) -> Response {
    if matches!(*req.method(), Method::GET | Method::HEAD) || s.commands.receiver_count() == 0 {
        return next.run(req).await;
    }
    // Inside `/api` the URI lost its prefix; the original one has it.
    let path = req
        .extensions()
        .get::<axum::extract::OriginalUri>()
        .map_or_else(|| req.uri().path().to_owned(), |u| u.path().to_owned());
    let command = format!("{} {path}", req.method());
    let time_s = s.now_s();
    let (parts, body) = req.into_parts();
    let Ok(bytes) = axum::body::to_bytes(body, MAX_LOGGED_BODY).await else {
        let e = ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            ErrorCode::BadBody,
            format!("the body is larger than {MAX_LOGGED_BODY} bytes"),
        );
        log_rest(
            &s,
            time_s,
            command,
            serde_json::Value::Null,
            Err(e.code),
            e.status,
        );
        return e.into_response();
    };
    let request = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
    let resp = next
        .run(Request::from_parts(parts, Body::from(bytes)))
        .await;
    let status = resp.status();
    let code = resp
        .extensions()
        .get::<ErrorCodeTag>()
        .map_or(ErrorCode::Internal, |t| t.0);
    let outcome = if status.is_success() {
        Ok(())
    } else {
        Err(code)
    };
    log_rest(&s, time_s, command, request, outcome, status);
    resp
}

fn log_rest(
    s: &AppState,
    time_s: f64,
    command: String,
    request: serde_json::Value,
    outcome: Result<(), ErrorCode>,
    status: StatusCode,
) {
    let r = CommandRecord::new(
        time_s,
        "rest".into(),
        command,
        request,
        outcome,
        Some(status.as_u16()),
    );
    log(s, r);
}

/// Logs a WebSocket command of client `client` and the answer it got (`None`: accepted
/// without one). Pings and subscriptions are not commands.
pub fn record_ws(s: &AppState, client: u64, msg: &ClientMsg, reply: Option<&ServerMsg>) {
    if matches!(msg, ClientMsg::Ping { .. } | ClientMsg::Subscribe { .. })
        || s.commands.receiver_count() == 0
    {
        return;
    }
    let request = serde_json::to_value(msg).unwrap_or(serde_json::Value::Null);
    let command = request
        .get("type")
        .and_then(serde_json::Value::as_str)
        .unwrap_or("unknown")
        .to_owned();
    let outcome = match reply {
        Some(ServerMsg::Error { code, .. }) => Err(*code),
        _ => Ok(()),
    };
    log(
        s,
        CommandRecord::new(
            s.now_s(),
            format!("ws:{client}"),
            command,
            request,
            outcome,
            None,
        ),
    );
}

fn log(s: &AppState, record: CommandRecord) {
    // No listener left since the check: nothing to do.
    let _ = s.commands.send(record);
}
