//! The recorded channels: topics, the message types beyond the wire's [`State`], and their JSON
//! Schemas, generated from the same serde types that encode the messages (so a schema cannot
//! drift from what is written). Recordings, replay and `/foxglove` all use these.

use pneumarm::config::ArmConfig;
use pneumarm::protocol::{ErrorCode, EventKind, State};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::runtime::Event;

/// Every control cycle's state, as `GET /api/state` gives it.
pub const STATE: &str = "/pneumarm/state";
/// Every event, as on the WebSocket.
pub const EVENTS: &str = "/pneumarm/events";
/// Every command received, with its source and outcome.
pub const COMMANDS: &str = "/pneumarm/commands";
/// The arm config, once at the start of each file.
pub const CONFIG: &str = "/pneumarm/config";
/// Limits and margins per joint (derived from the state; `/foxglove` only).
pub const LIMITS: &str = "/pneumarm/limits";

/// The message encoding and schema encoding of every channel.
pub const ENCODING: &str = "json";
/// The schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// One recorded event: the WebSocket's `event` message without its `type`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EventRecord {
    /// Sequence number, from 1, without gaps.
    pub seq: u64,
    /// Seconds since the server started.
    pub time_s: f64,
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
}

impl From<Event> for EventRecord {
    fn from(e: Event) -> Self {
        Self {
            seq: e.seq,
            time_s: e.time_s,
            kind: e.kind,
        }
    }
}

impl From<EventRecord> for Event {
    fn from(e: EventRecord) -> Self {
        Self {
            seq: e.seq,
            time_s: e.time_s,
            kind: e.kind,
        }
    }
}

/// One command received: where from, what was asked, what became of it. Credentials (the
/// token, a lease id) travel in headers or the WebSocket URL and are never part of `request`;
/// fields of those names are removed from it all the same ([`CommandRecord::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CommandRecord {
    /// Seconds since the server started, at receipt.
    pub time_s: f64,
    /// `rest` or `ws:<client number>`.
    pub source: String,
    /// `POST /api/goal` and the like, or the WebSocket message's `type`.
    pub command: String,
    /// The request body or message (JSON; `null` when it was not JSON).
    pub request: serde_json::Value,
    /// Whether it was accepted.
    pub accepted: bool,
    /// The error code of a refusal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<ErrorCode>,
    /// The HTTP status of a REST command.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<u16>,
}

/// Keys whose values never enter a recording, at any depth of a request.
const SECRET_KEYS: [&str; 4] = ["token", "lease", "lease_id", "authorization"];

impl CommandRecord {
    /// A record of `request` with every credential-named field removed.
    pub fn new(
        time_s: f64,
        source: String,
        command: String,
        mut request: serde_json::Value,
        outcome: Result<(), ErrorCode>,
        status: Option<u16>,
    ) -> Self {
        scrub(&mut request);
        Self {
            time_s,
            source,
            command,
            request,
            accepted: outcome.is_ok(),
            code: outcome.err(),
            status,
        }
    }
}

fn scrub(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !SECRET_KEYS.contains(&k.to_ascii_lowercase().as_str()));
            map.values_mut().for_each(scrub);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(scrub),
        _ => {}
    }
}

/// Limits and margins per joint at one cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LimitsRecord {
    /// Seconds since the server started.
    pub time_s: f64,
    /// The loop's cycle number.
    pub cycle: u64,
    /// Measured joint angles, rad.
    pub q_rad: Vec<f64>,
    /// Lower current limit per joint, rad.
    pub q_lo_rad: Vec<f64>,
    /// Upper current limit per joint, rad.
    pub q_hi_rad: Vec<f64>,
    /// Distance to the nearer limit per joint, rad (negative: outside).
    pub margin_rad: Vec<f64>,
}

impl LimitsRecord {
    /// The limits and margins of `state`.
    pub fn of(state: &State) -> Self {
        let lo: Vec<f64> = state.q_limit_rad.iter().map(|l| l[0]).collect();
        let hi: Vec<f64> = state.q_limit_rad.iter().map(|l| l[1]).collect();
        let margin_rad = state
            .q_rad
            .iter()
            .zip(&state.q_limit_rad)
            .map(|(q, [l, h])| (q - l).min(h - q))
            .collect();
        Self {
            time_s: state.time_s,
            cycle: state.cycle,
            q_rad: state.q_rad.clone(),
            q_lo_rad: lo,
            q_hi_rad: hi,
            margin_rad,
        }
    }
}

/// A channel's topic, schema name and JSON Schema.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelDef {
    /// The topic.
    pub topic: &'static str,
    /// The schema's name (the Rust type's).
    pub schema_name: &'static str,
    /// The JSON Schema, as JSON text.
    pub schema: String,
}

fn def<T: JsonSchema>(topic: &'static str, schema_name: &'static str) -> ChannelDef {
    let schema = serde_json::to_string(&schemars::schema_for!(T)).unwrap_or_else(|e| {
        // A generated schema is plain JSON; failing to print it is not expected.
        tracing::error!("JSON Schema of {schema_name}: {e}");
        "{}".into()
    });
    ChannelDef {
        topic,
        schema_name,
        schema,
    }
}

/// The channels every recording holds, in the order of their ids (from 1).
pub fn recorded() -> Vec<ChannelDef> {
    vec![
        def::<State>(STATE, "pneumarm.State"),
        def::<EventRecord>(EVENTS, "pneumarm.Event"),
        def::<CommandRecord>(COMMANDS, "pneumarm.Command"),
        def::<ArmConfig>(CONFIG, "pneumarm.ArmConfig"),
    ]
}

/// The limits channel (`/foxglove` derives it from the state).
pub fn limits() -> ChannelDef {
    def::<LimitsRecord>(LIMITS, "pneumarm.Limits")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credentials_never_stay_in_a_request() {
        let r = CommandRecord::new(
            1.0,
            "rest".into(),
            "POST /api/goal".into(),
            serde_json::json!({"x_m": 0.1, "Token": "t", "inner": [{"lease_id": "l", "y": 2}]}),
            Err(ErrorCode::Unauthorized),
            Some(401),
        );
        assert_eq!(
            r.request,
            serde_json::json!({"x_m": 0.1, "inner": [{"y": 2}]})
        );
        assert!(!r.accepted);
        assert_eq!(r.code, Some(ErrorCode::Unauthorized));
    }

    #[test]
    fn margins_are_the_distance_to_the_nearer_limit() {
        let s = State {
            q_rad: vec![0.1, -0.5],
            q_limit_rad: vec![[-0.5, 0.5], [-0.4, 0.4]],
            ..State::default()
        };
        let l = LimitsRecord::of(&s);
        assert!((l.margin_rad[0] - 0.4).abs() < 1e-12);
        assert!((l.margin_rad[1] + 0.1).abs() < 1e-12);
        assert_eq!(l.q_hi_rad, [0.5, 0.4]);
    }

    #[test]
    fn every_channel_has_an_object_schema() {
        for c in recorded().into_iter().chain([limits()]) {
            let v: serde_json::Value = serde_json::from_str(&c.schema).unwrap();
            assert!(v.get("$schema").is_some(), "{}: {v}", c.topic);
            assert!(
                v.get("properties").is_some() || v.get("oneOf").is_some(),
                "{}",
                c.topic
            );
        }
    }
}
