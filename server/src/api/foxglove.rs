//! `/foxglove`: the Foxglove WebSocket protocol (subprotocols `foxglove.sdk.v1` and
//! `foxglove.websocket.v1`), read-only, so Foxglove and Lichtblick watch the arm live or a
//! replay: `serverInfo`, `advertise` of the recorded channels plus `/pneumarm/limits` with their
//! JSON Schemas, `subscribe`/`unsubscribe`, and binary message-data frames (opcode 1, subscription
//! id u32 LE, log time ns u64 LE, JSON payload). States are sent at most at
//! `[server] foxglove_rate_hz` per channel; every event and command goes out. Origin policy of
//! its own (docs/api.md): no `Origin` (the desktop apps) connects, a web origin only when listed
//! in `[server] foxglove_origins`. Like `/ws` it only reads the loop's lock-free cells and
//! broadcast channels, so it cannot slow the loop.

use std::collections::HashMap;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::{SinkExt, StreamExt};
use pneumarm::protocol::ErrorCode;
use serde::Deserialize;
use serde_json::json;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{MissedTickBehavior, interval};

use super::AppState;
use super::error::ApiError;
use crate::record::channels::{self, EventRecord, LimitsRecord};
use crate::record::session::log_time_ns;

/// The subprotocols spoken, the newer first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
/// Longest a single send may take before the client is dropped.
const SEND_TIMEOUT: Duration = Duration::from_secs(2);
/// Opcode of a message-data frame.
const OP_MESSAGE_DATA: u8 = 1;

/// Channel ids as advertised.
const STATE: u32 = 1;
const EVENTS: u32 = 2;
const COMMANDS: u32 = 3;
const CONFIG: u32 = 4;
const LIMITS: u32 = 5;

/// `GET /foxglove`: checks the origin and the subprotocol, then upgrades.
pub async fn upgrade(
    State(state): State<AppState>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if let Some(origin) = headers.get(header::ORIGIN) {
        let allowed = origin
            .to_str()
            .is_ok_and(|o| state.cfg.server.foxglove_origins.iter().any(|a| a == o));
        if !allowed {
            return ApiError::new(
                StatusCode::FORBIDDEN,
                ErrorCode::ForbiddenOrigin,
                format!(
                    "origin {origin:?} may not open /foxglove (list it in [server] foxglove_origins)"
                ),
            )
            .into_response();
        }
    }
    let ws = ws.protocols(SUBPROTOCOLS);
    if ws.selected_protocol().is_none() {
        return ApiError::new(
            StatusCode::BAD_REQUEST,
            ErrorCode::BadMessage,
            format!("/foxglove speaks the subprotocols {SUBPROTOCOLS:?}; ask for one"),
        )
        .into_response();
    }
    ws.on_upgrade(move |socket| client(socket, state))
}

/// A client message; anything else gets an error status.
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

#[derive(Debug, Deserialize)]
struct Subscription {
    id: u32,
    #[serde(rename = "channelId")]
    channel_id: u32,
}

fn advertise() -> serde_json::Value {
    let defs = channels::recorded().into_iter().chain([channels::limits()]);
    let ids = [STATE, EVENTS, COMMANDS, CONFIG, LIMITS];
    let list: Vec<_> = ids
        .iter()
        .zip(defs)
        .map(|(id, d)| {
            json!({
                "id": id,
                "topic": d.topic,
                "encoding": channels::ENCODING,
                "schemaName": d.schema_name,
                "schema": d.schema,
                "schemaEncoding": channels::SCHEMA_ENCODING,
            })
        })
        .collect();
    json!({"op": "advertise", "channels": list})
}

fn status(level: u8, message: String) -> Message {
    Message::Text(
        json!({"op": "status", "level": level, "message": message})
            .to_string()
            .into(),
    )
}

/// A binary message-data frame.
fn frame(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Message {
    let mut b = Vec::with_capacity(13 + payload.len());
    b.push(OP_MESSAGE_DATA);
    b.extend_from_slice(&subscription.to_le_bytes());
    b.extend_from_slice(&log_time_ns.to_le_bytes());
    b.extend_from_slice(payload);
    Message::Binary(Bytes::from(b))
}

fn json_bytes(v: &impl serde::Serialize) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

/// One `/foxglove` client: server info and channel advertisements, then the subscribed channels at
/// the configured rate. One piece: one `select!` over the socket, the loop's events and the ticker,
/// whose arms share the subscriptions.
async fn client(socket: WebSocket, state: AppState) {
    let (mut tx, mut rx) = socket.split();
    // Subscribe before the first message so nothing after it is missed.
    let mut events = state.rt.events();
    let mut commands = state.commands.subscribe();
    macro_rules! send {
        ($m:expr) => {
            match tokio::time::timeout(SEND_TIMEOUT, tx.send($m)).await {
                Ok(Ok(())) => {}
                _ => return,
            }
        };
    }
    let info = json!({
        "op": "serverInfo",
        "name": "pneumarm",
        "capabilities": [],
        "metadata": {"version": env!("CARGO_PKG_VERSION")},
        "sessionId": state.utc0_ns.to_string(),
    });
    send!(Message::Text(info.to_string().into()));
    send!(Message::Text(advertise().to_string().into()));
    // Subscription id → channel id.
    let mut subs: HashMap<u32, u32> = HashMap::new();
    let sub_of = |subs: &HashMap<u32, u32>, channel: u32| {
        subs.iter().find(|(_, c)| **c == channel).map(|(s, _)| *s)
    };
    let hz = state.cfg.server.foxglove_rate_hz;
    // The config validates the rate to (0, 1000] Hz.
    let period = Duration::try_from_secs_f64(1.0 / hz).unwrap_or(Duration::from_millis(17));
    let mut ticker = interval(period);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut last_cycle = u64::MAX;
    loop {
        tokio::select! {
            _ = ticker.tick() => {
                let (s_state, s_limits) = (sub_of(&subs, STATE), sub_of(&subs, LIMITS));
                if s_state.is_none() && s_limits.is_none() {
                    continue;
                }
                let snap = state.rt.latest();
                if snap.cycle == last_cycle {
                    continue;
                }
                last_cycle = snap.cycle;
                let st = snap.to_state(&state.rt.faults());
                let t = log_time_ns(state.utc0_ns, st.time_s);
                if let Some(s) = s_state {
                    send!(frame(s, t, &json_bytes(&st)));
                }
                if let Some(s) = s_limits {
                    send!(frame(s, t, &json_bytes(&LimitsRecord::of(&st))));
                }
            }
            ev = events.recv() => match ev {
                Ok(e) => if let Some(s) = sub_of(&subs, EVENTS) {
                    let t = log_time_ns(state.utc0_ns, e.time_s);
                    send!(frame(s, t, &json_bytes(&EventRecord::from(e))));
                },
                Err(RecvError::Lagged(n)) => send!(status(1, format!("{n} events were skipped: the client reads too slowly"))),
                Err(RecvError::Closed) => return,
            },
            c = commands.recv() => match c {
                Ok(c) => if let Some(s) = sub_of(&subs, COMMANDS) {
                    send!(frame(s, log_time_ns(state.utc0_ns, c.time_s), &json_bytes(&c)));
                },
                Err(RecvError::Lagged(n)) => send!(status(1, format!("{n} commands were skipped: the client reads too slowly"))),
                Err(RecvError::Closed) => {}
            },
            msg = rx.next() => match msg {
                Some(Ok(Message::Text(t))) => match serde_json::from_str::<ClientOp>(t.as_str()) {
                    Ok(ClientOp::Subscribe { subscriptions }) => {
                        for s in subscriptions {
                            if !(STATE..=LIMITS).contains(&s.channel_id) {
                                send!(status(2, format!("no channel {}", s.channel_id)));
                                continue;
                            }
                            if subs.contains_key(&s.id) {
                                send!(status(2, format!("subscription id {} is in use", s.id)));
                                continue;
                            }
                            subs.insert(s.id, s.channel_id);
                            if s.channel_id == CONFIG {
                                let t = log_time_ns(state.utc0_ns, 0.0);
                                send!(frame(s.id, t, &json_bytes(&*state.cfg)));
                            }
                            // A new state subscriber gets the latest state at the next tick.
                            last_cycle = u64::MAX;
                        }
                    }
                    Ok(ClientOp::Unsubscribe { subscription_ids }) => {
                        for id in subscription_ids {
                            subs.remove(&id);
                        }
                    }
                    Err(e) => send!(status(2, format!("not understood (this server is read-only: no client publishing, parameters or services): {e}"))),
                },
                Some(Ok(Message::Binary(_))) => send!(status(2, "this server is read-only: no client publishing".into())),
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                Some(Ok(Message::Close(_)) | Err(_)) | None => return,
            },
        }
    }
}
