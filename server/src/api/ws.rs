//! `/ws`: one task per client. First `hello`, then `state` at the client's rate (latest value
//! only: a slow client skips states, never queues them), `event`s in order from a bounded
//! per-client queue (a client that lets it overflow is closed with 1008), answers to commands
//! and pings. A send that stalls longer than [`SEND_TIMEOUT`] drops the client: it can never
//! hold up the loop or the other clients, which only share the loop's lock-free state cell and a
//! `broadcast` channel of events.
//!
//! Limits: at most `[server] max_ws_clients` clients (503 before the upgrade), messages and
//! frames of at most [`WS_MESSAGE_LIMIT_BYTES`] (close 1009, refused from the frame header,
//! before the payload is read), `[server] commands_per_s` commands a second (an `error`
//! `rate_limited`; stop and e-stop are never limited). On shutdown every client is closed with
//! 1001.
//!
//! The token never travels in the URL (a `?token=` query is ignored: it would sit in browser
//! history, proxy logs and `Referer`s). Every connection starts as a watcher; where the server
//! has a token, an `auth` message with it makes the connection's commands count (compared in
//! constant time, [`commands::authorize`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::response::{IntoResponse, Response};
use futures_util::{SinkExt, StreamExt};
use pneumarm::protocol::{ClientMsg, ErrorCode, LeaseReason, PROTOCOL_VERSION, ServerMsg};
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{MissedTickBehavior, interval};

use super::AppState;
use super::commands;
use super::error::ApiError;
use super::lease::LeaseId;
use super::limits::{RateLimit, WS_MESSAGE_LIMIT_BYTES};
use crate::runtime::stop_lane::LaneKind;
use crate::runtime::{CommandKind, Event};

/// Default state rate, Hz.
pub const DEFAULT_RATE_HZ: f64 = 30.0;
/// Longest a single send may take before the client is dropped.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(2);
/// Close code for a client that let its event queue overflow (policy violation).
pub const CLOSE_OVERFLOW: u16 = 1008;
/// Close code for a message over [`WS_MESSAGE_LIMIT_BYTES`] (message too big).
pub const CLOSE_TOO_BIG: u16 = 1009;
/// Close code on server shutdown (going away).
pub const CLOSE_GOING_AWAY: u16 = 1001;
/// Read buffer per connection, bytes. Clients send small messages; the library's default
/// (128 KiB) is zero-filled on every read attempt, which with 200 clients at 50 Hz cost more CPU
/// than everything else the server does (measured with `perf` under `bench load`).
pub const READ_BUFFER: usize = 4096;

/// `GET /ws`: upgrades to a WebSocket (whatever the URL's query says).
pub async fn upgrade(State(state): State<AppState>, ws: WebSocketUpgrade) -> Response {
    let Some(slot) = WsSlot::take(&state.ws_clients, state.cfg.server.max_ws_clients) else {
        return ApiError::too_many_connections(format!(
            "{} WebSocket clients are connected ([server] max_ws_clients)",
            state.cfg.server.max_ws_clients
        ))
        .into_response();
    };
    let id = state
        .next_client
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    ws.read_buffer_size(READ_BUFFER)
        .max_message_size(WS_MESSAGE_LIMIT_BYTES)
        .max_frame_size(WS_MESSAGE_LIMIT_BYTES)
        .on_upgrade(move |socket| async move {
            client(socket, state, id).await;
            drop(slot);
        })
}

/// One of the `[server] max_ws_clients` places, held for the client's life.
struct WsSlot(Arc<AtomicUsize>);

impl WsSlot {
    fn take(count: &Arc<AtomicUsize>, max: usize) -> Option<Self> {
        count
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < max).then_some(n + 1)
            })
            .ok()
            .map(|_| Self(count.clone()))
    }
}

impl Drop for WsSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Resolves once the server shuts down (never if it cannot tell).
async fn shutting_down(rx: &mut tokio::sync::watch::Receiver<bool>) {
    if rx.wait_for(|down| *down).await.is_err() {
        std::future::pending::<()>().await;
    }
}

/// Whether a receive error is a message or frame over the size limit.
fn is_too_big(e: &axum::Error) -> bool {
    use std::error::Error as _;
    let mut source = e.source();
    while let Some(err) = source {
        if let Some(tokio_tungstenite::tungstenite::Error::Capacity(_)) =
            err.downcast_ref::<tokio_tungstenite::tungstenite::Error>()
        {
            return true;
        }
        source = err.source();
    }
    false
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

/// One `/ws` client: hello, then states at its rate, events and replies until it closes or the
/// server shuts down. One piece: one `select!` over those sources, whose arms share the socket and
/// the client's rate.
async fn client(socket: WebSocket, state: AppState, id: u64) {
    let (mut tx, mut rx) = socket.split();
    // Subscribe before hello so no event after hello is missed.
    let mut events = state.rt.events();
    let hello = ServerMsg::Hello {
        protocol: PROTOCOL_VERSION,
        version: env!("CARGO_PKG_VERSION").into(),
        joints: state.cfg.n(),
        pitch_m: state.planner.chain().link_m().to_vec(),
        base_rad: state.planner.chain().base_rad(),
        token_required: state.token.is_some(),
    };
    // Whether this connection's commands count: at once without a token, else after `auth`.
    let mut authorized = state.token.is_none();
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
    let mut rate = RateLimit::new(state.cfg.server.commands_per_s);
    let mut shutdown = state.shutdown.subscribe();
    // The operator lease this connection holds, returned when it closes.
    let mut lease = BoundLease {
        state: state.clone(),
        id: None,
    };
    let close = |code: u16, reason: &'static str| {
        Message::Close(Some(CloseFrame {
            code,
            reason: reason.into(),
        }))
    };
    loop {
        tokio::select! {
            () = shutting_down(&mut shutdown) => {
                let _ = tokio::time::timeout(
                    SEND_TIMEOUT,
                    tx.send(close(CLOSE_GOING_AWAY, "server shutting down")),
                )
                .await;
                return;
            }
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
                    let (reply, new_rate) =
                        on_text(&state, &mut authorized, id, &mut rate, &mut lease.id, t.as_str()).await;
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
                Some(Err(e)) if is_too_big(&e) => {
                    tracing::warn!("websocket client sent a message over {WS_MESSAGE_LIMIT_BYTES} bytes: closing");
                    let _ = tokio::time::timeout(
                        SEND_TIMEOUT,
                        tx.send(close(CLOSE_TOO_BIG, "message over 65536 bytes")),
                    )
                    .await;
                    return;
                }
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => return,
            },
        }
    }
}

/// The lease a connection holds: returned (a `lease` event, reason `disconnected`) when the
/// connection ends, however it ends.
struct BoundLease {
    state: AppState,
    id: Option<LeaseId>,
}

impl Drop for BoundLease {
    fn drop(&mut self) {
        if let Some(id) = self.id.take() {
            // Taken or stale meanwhile: nothing to return.
            let _ = self
                .state
                .lease_release(Some(&id), LeaseReason::Disconnected);
        }
    }
}

/// Handles one text message: the reply (if any) and a new state rate (if subscribed).
async fn on_text(
    state: &AppState,
    authorized: &mut bool,
    client: u64,
    rate: &mut RateLimit,
    lease: &mut Option<LeaseId>,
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
    let (reply, new_rate) = answer(state, authorized, rate, lease, msg).await;
    super::command_log::record_ws(state, client, &logged, reply.as_ref());
    (reply, new_rate)
}

/// What a well-formed message gets: a reply (if any) and a new state rate (if subscribed).
///
/// One piece: one arm per client message, each a few lines; the match is the protocol's list of
/// what a client may send.
async fn answer(
    state: &AppState,
    authorized: &mut bool,
    rate: &mut RateLimit,
    lease: &mut Option<LeaseId>,
    msg: ClientMsg,
) -> (Option<ServerMsg>, Option<f64>) {
    let ack = |id: Option<u64>, r: Result<(), ApiError>| match r {
        Ok(()) => ServerMsg::Ack {
            id,
            goal_m: None,
            clamped: None,
            applied_time_s: None,
        },
        Err(e) => e.to_ws(id),
    };
    // As the message found it (an `auth` changes it for the next message).
    let authorized_now = *authorized;
    let needs_auth = |id| {
        if authorized_now {
            None
        } else {
            Some(ApiError::unauthorized().to_ws(id))
        }
    };
    // Motion and mode commands need the token and this connection's lease (which they keep
    // alive).
    let needs_lease = |id, lease: &Option<LeaseId>| {
        needs_auth(id).or_else(|| state.lease_use(lease.as_ref()).err().map(|e| e.to_ws(id)))
    };
    // Commands and token guesses count against the rate; stop, e-stop, pings and subscriptions
    // never do.
    let command_id = match &msg {
        ClientMsg::Auth { id, .. }
        | ClientMsg::Goal { id, .. }
        | ClientMsg::TeleopGoal { id, .. }
        | ClientMsg::Reset { id }
        | ClientMsg::SetController { id, .. } => Some(*id),
        _ => None,
    };
    if let Some(id) = command_id
        && !rate.try_take(state.now_s())
    {
        let e = ApiError::rate_limited(state.cfg.server.commands_per_s);
        return (Some(e.to_ws(id)), None);
    }
    match msg {
        ClientMsg::Auth { token, id } => {
            // A wrong token leaves the connection as it was.
            let r = commands::authorize(state, Some(token.0.as_str()));
            *authorized |= r.is_ok();
            (Some(ack(id, r)), None)
        }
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
            if let Some(e) = needs_lease(id, lease) {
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
            if let Some(e) = needs_lease(id, lease) {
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
        ClientMsg::Stop { id } | ClientMsg::Estop { id } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let kind = match msg {
                ClientMsg::Stop { .. } => LaneKind::Stop,
                _ => LaneKind::Estop,
            };
            let reply = match commands::stop_now(state, kind).await {
                Ok((a, _)) => ServerMsg::Ack {
                    id,
                    goal_m: None,
                    clamped: None,
                    applied_time_s: Some(a.time_s),
                },
                Err(e) => e.to_ws(id),
            };
            (Some(reply), None)
        }
        ClientMsg::Reset { id } => {
            if let Some(e) = needs_lease(id, lease) {
                return (Some(e), None);
            }
            let r = commands::simple(state, CommandKind::Reset)
                .await
                .map(|_| ());
            (Some(ack(id, r)), None)
        }
        ClientMsg::LeaseAcquire { ref client, id } | ClientMsg::LeaseTake { ref client, id } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let take = matches!(msg, ClientMsg::LeaseTake { .. });
            let op = LeaseOp::Grant { client, take };
            (Some(lease_answer(state, lease, op, id)), None)
        }
        ClientMsg::LeaseRelease { id } | ClientMsg::LeaseRetain { id } => {
            if let Some(e) = needs_auth(id) {
                return (Some(e), None);
            }
            let op = if matches!(msg, ClientMsg::LeaseRelease { .. }) {
                LeaseOp::Release
            } else {
                LeaseOp::Retain
            };
            (Some(lease_answer(state, lease, op, id)), None)
        }
        ClientMsg::SetController { kind, id } => {
            if let Some(e) = needs_lease(id, lease) {
                return (Some(e), None);
            }
            let r = commands::simple(state, CommandKind::SetController(kind))
                .await
                .map(|_| ());
            (Some(ack(id, r)), None)
        }
    }
}

/// What a lease message does to this connection's lease.
enum LeaseOp<'a> {
    /// Acquire (or with `take`, take) it under a name.
    Grant { client: &'a str, take: bool },
    /// Return it.
    Release,
    /// Keep it alive.
    Retain,
}

/// The answer to a lease message: `lease_granted` for a grant, `ack` for a release or retain,
/// or the refusal.
fn lease_answer(
    state: &AppState,
    lease: &mut Option<LeaseId>,
    op: LeaseOp<'_>,
    id: Option<u64>,
) -> ServerMsg {
    let ack = ServerMsg::Ack {
        id,
        goal_m: None,
        clamped: None,
        applied_time_s: None,
    };
    let r = match op {
        LeaseOp::Grant { client, take } => state.lease_grant(client, take).map(|(granted, g)| {
            *lease = Some(granted);
            ServerMsg::LeaseGranted {
                id,
                lease_id: g.lease_id,
                epoch: g.epoch,
                holder: g.holder,
                expires_s: g.expires_s,
            }
        }),
        LeaseOp::Release => state
            .lease_release(lease.as_ref(), LeaseReason::Released)
            .map(|_| {
                *lease = None;
                ack
            }),
        LeaseOp::Retain => state.lease_use(lease.as_ref()).map(|_| ack),
    };
    r.unwrap_or_else(|e| e.to_ws(id))
}

/// The answer to a tool goal: where it goes and whether that was moved, or the error.
fn goal_ack(id: Option<u64>, r: Result<([f64; 2], bool), ApiError>) -> ServerMsg {
    match r {
        Ok((goal_m, clamped)) => ServerMsg::Ack {
            id,
            goal_m: Some(goal_m),
            clamped: Some(clamped),
            applied_time_s: None,
        },
        Err(e) => e.to_ws(id),
    }
}
