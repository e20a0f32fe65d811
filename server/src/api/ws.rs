//! `/ws`: one task per client. First `hello`, then `state` at the client's rate (latest value
//! only: a slow client skips states, never queues them), `event`s in order from a bounded
//! per-client queue (a client that lets it overflow is closed with 1008), answers to commands
//! and pings. A send that stalls longer than [`SEND_TIMEOUT`] drops the client: it can never
//! hold up the loop or the other clients, which only share the loop's lock-free state cell and a
//! `broadcast` channel of events.

use std::time::Duration;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use pneumarm::protocol::{ClientMsg, ErrorCode, PROTOCOL_VERSION, ServerMsg};
use serde::Deserialize;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{MissedTickBehavior, interval};

use super::AppState;
use super::commands;
use super::error::ApiError;
use crate::runtime::{CommandKind, Event};

/// Default state rate, Hz.
pub const DEFAULT_RATE_HZ: f64 = 30.0;
/// Longest a single send may take before the client is dropped.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(2);
/// Close code for a client that let its event queue overflow (policy violation).
pub const CLOSE_OVERFLOW: u16 = 1008;
/// Read buffer per connection, bytes. Clients send small messages; the library's default
/// (128 KiB) is zero-filled on every read attempt, which with 200 clients at 50 Hz cost more CPU
/// than everything else the server does (measured with `perf` under `bench load`).
pub const READ_BUFFER: usize = 4096;

/// Query of `/ws`.
#[derive(Debug, Deserialize)]
pub struct WsQuery {
    /// The server's token, needed for commands when one is set.
    pub token: Option<String>,
}

/// `GET /ws`: upgrades to a WebSocket.
pub async fn upgrade(
    State(state): State<AppState>,
    Query(q): Query<WsQuery>,
    ws: WebSocketUpgrade,
) -> Response {
    let authorized = commands::authorize(&state, q.token.as_deref()).is_ok();
    let id = state
        .next_client
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    ws.read_buffer_size(READ_BUFFER)
        .on_upgrade(move |socket| client(socket, state, authorized, id))
}

fn text(msg: &ServerMsg) -> Message {
    Message::Text(msg.to_json().into())
}

fn event_msg(e: Event) -> ServerMsg {
    ServerMsg::Event {
        seq: e.seq,
        time_s: e.time_s,
        kind: e.kind,
    }
}

fn period(rate_hz: f64) -> tokio::time::Interval {
    let hz = if rate_hz.is_finite() {
        rate_hz.clamp(1.0, 100.0)
    } else {
        DEFAULT_RATE_HZ
    };
    let mut i = interval(Duration::from_micros((1e6 / hz).round() as u64));
    i.set_missed_tick_behavior(MissedTickBehavior::Skip);
    i
}

async fn client(socket: WebSocket, state: AppState, authorized: bool, id: u64) {
    let (mut tx, mut rx) = socket.split();
    // Subscribe before hello so no event after hello is missed.
    let mut events = state.rt.events();
    let hello = ServerMsg::Hello {
        protocol: PROTOCOL_VERSION,
        version: env!("CARGO_PKG_VERSION").into(),
        joints: state.cfg.n(),
        pitch_m: state.planner.chain().link_m().to_vec(),
        base_rad: state.planner.chain().base_rad(),
        token_required: state.token.is_some() && !authorized,
    };
    macro_rules! send {
        ($m:expr) => {
            match tokio::time::timeout(SEND_TIMEOUT, tx.send($m)).await {
                Ok(Ok(())) => {}
                _ => return,
            }
        };
    }
    send!(text(&hello));
    let mut ticker = period(DEFAULT_RATE_HZ);
    loop {
        tokio::select! {
            _ = ticker.tick() => {
                send!(Message::Text(state.state_json()));
            }
            ev = events.recv() => match ev {
                Ok(e) => send!(text(&event_msg(e))),
                Err(RecvError::Lagged(n)) => {
                    tracing::warn!(missed = n, "websocket client let its event queue overflow: closing");
                    let frame = CloseFrame {
                        code: CLOSE_OVERFLOW,
                        reason: "event queue overflow".into(),
                    };
                    let _ = tokio::time::timeout(SEND_TIMEOUT, tx.send(Message::Close(Some(frame)))).await;
                    return;
                }
                Err(RecvError::Closed) => return,
            },
            msg = rx.next() => match msg {
                Some(Ok(Message::Text(t))) => {
                    let (reply, new_rate) = on_text(&state, authorized, id, t.as_str()).await;
                    if let Some(r) = new_rate {
                        ticker = period(r);
                    }
                    if let Some(r) = reply {
                        send!(text(&r));
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    send!(text(&ApiError::new(
                        axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                        ErrorCode::BadMessage,
                        "binary messages are not understood; send JSON text",
                    ).to_ws(None)));
                }
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => return,
            },
        }
    }
}

/// Handles one text message: the reply (if any) and a new state rate (if subscribed).
async fn on_text(
    state: &AppState,
    authorized: bool,
    client: u64,
    text: &str,
) -> (Option<ServerMsg>, Option<f64>) {
    let msg = match ClientMsg::from_json(text) {
        Ok(m) => m,
        Err(e) => {
            let id = serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| v.get("id").and_then(serde_json::Value::as_u64));
            let err = ApiError::new(
                axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                ErrorCode::BadMessage,
                format!("not a client message: {e}"),
            );
            return (Some(err.to_ws(id)), None);
        }
    };
    let logged = msg.clone();
    let (reply, rate) = answer(state, authorized, msg).await;
    super::command_log::record_ws(state, client, &logged, reply.as_ref());
    (reply, rate)
}

/// What a well-formed message gets: a reply (if any) and a new state rate (if subscribed).
async fn answer(
    state: &AppState,
    authorized: bool,
    msg: ClientMsg,
) -> (Option<ServerMsg>, Option<f64>) {
    let ack = |id: Option<u64>, r: Result<(), ApiError>| match r {
        Ok(()) => ServerMsg::Ack {
            id,
            goal_m: None,
            clamped: None,
        },
        Err(e) => e.to_ws(id),
    };
    let needs_auth = |id| {
        if authorized {
            None
        } else {
            Some(ApiError::unauthorized().to_ws(id))
        }
    };
    match msg {
        ClientMsg::Ping { id } => (Some(ServerMsg::Pong { id }), None),
        ClientMsg::Subscribe { rate_hz } => match commands::check_subscribe_rate(rate_hz) {
            Ok(r) => (None, Some(r)),
            Err(e) => (Some(e.to_ws(None)), None),
        },
        ClientMsg::Goal {
            x_m,
            y_m,
            clamp,
            id,
        } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let r = commands::goal(state, x_m, y_m, None, clamp).await;
            (Some(goal_ack(id, r.map(|a| (a.goal_m, a.clamped)))), None)
        }
        ClientMsg::TeleopGoal {
            x_m,
            y_m,
            clamp,
            id,
        } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let r = commands::teleop(state, x_m, y_m, clamp).await;
            // A teleop stream is high-rate: only failures, clamped goals and explicit ids get an
            // answer.
            match (r, id) {
                (Ok((_, false)), None) => (None, None),
                (r, id) => (Some(goal_ack(id, r)), None),
            }
        }
        ClientMsg::Stop { id } | ClientMsg::Estop { id } | ClientMsg::Reset { id } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let kind = match msg {
                ClientMsg::Stop { .. } => CommandKind::Stop,
                ClientMsg::Estop { .. } => CommandKind::Estop,
                _ => CommandKind::Reset,
            };
            let r = commands::simple(state, kind).await.map(|_| ());
            (Some(ack(id, r)), None)
        }
        ClientMsg::SetController { kind, id } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let r = commands::simple(state, CommandKind::SetController(kind))
                .await
                .map(|_| ());
            (Some(ack(id, r)), None)
        }
    }
}

/// The answer to a tool goal: where it goes and whether that was moved, or the error.
fn goal_ack(id: Option<u64>, r: Result<([f64; 2], bool), ApiError>) -> ServerMsg {
    match r {
        Ok((goal_m, clamped)) => ServerMsg::Ack {
            id,
            goal_m: Some(goal_m),
            clamped: Some(clamped),
        },
        Err(e) => e.to_ws(id),
    }
}
