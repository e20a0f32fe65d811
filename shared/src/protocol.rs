//! Wire types of the REST API and the `/ws` WebSocket, versioned (docs/design.md §4).
//!
//! Organised by direction: [`ServerMsg`] flows server → client, [`ClientMsg`] client → server.
//! Both are tagged by `"type"`; [`PROTOCOL_VERSION`] is sent in the first message (`hello`).
//! Encode and decode only through [`ServerMsg::to_json`] / [`ServerMsg::from_json`] and the
//! [`ClientMsg`] twins, so both sides agree on one form. Units are SI and in every field name.
//!
//! One piece: this file is the wire vocabulary both the server and the console compile, and a
//! reader checking what a message carries wants every message and the types they embed side by
//! side, with the one encode/decode pair; only [`ErrorCode`], which the whole workspace shares
//! beyond the wire, has a file of its own.

use serde::{Deserialize, Serialize};

mod error_code;

pub use error_code::ErrorCode;

/// The protocol version in `hello`; bump on any incompatible change (2: the token travels in
/// an `auth` message, never in the `/ws` URL).
pub const PROTOCOL_VERSION: u32 = 2;

/// Supervisor mode (docs/design.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Powered, not yet commanded.
    #[default]
    Idle,
    /// Holding a reference.
    Holding,
    /// Following a trajectory.
    Moving,
    /// Following a stream of teleop goals.
    Teleop,
    /// Protective stop: holds the measured position, latched until reset.
    Stopped,
    /// Emergency stop: valves in the safe state, latched until reset.
    Estop,
    /// A fault: valves in the safe state, latched until reset.
    Fault,
}

impl Mode {
    /// True while a stop, e-stop or fault is latched (commands are refused until reset).
    pub fn is_latched(self) -> bool {
        matches!(self, Mode::Stopped | Mode::Estop | Mode::Fault)
    }
}

/// Which joint controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Feed-forward from the torque surface, gain-scheduled PI, delay compensation (section V).
    #[default]
    Proposed,
    /// Biased complementary PI, P_bias = p_max / 2 (the paper's comparison), per-joint gains.
    Baseline,
    /// The paper's own design (Fig. 10): PI per joint, feed-forward from the characteristic
    /// surface, gain scheduling from ∂P/∂θ, transport-delay compensation.
    Paper,
}

impl ControllerKind {
    /// Every kind, in the order reports list them.
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Proposed,
        ControllerKind::Paper,
        ControllerKind::Baseline,
    ];

    /// The name the protocol and the reports use.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Proposed => "proposed",
            ControllerKind::Baseline => "baseline",
            ControllerKind::Paper => "paper",
        }
    }
}

/// A fault as published.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Fault {
    /// What failed, e.g. `can_heartbeat_lost`.
    pub code: ErrorCode,
    /// What happened, for a person.
    pub message: String,
}

/// Control-loop timing as published.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LoopStats {
    /// Configured rate, Hz.
    pub rate_hz: f64,
    /// Median period, µs.
    pub period_p50_us: f64,
    /// 99th-percentile period, µs.
    pub period_p99_us: f64,
    /// Longest period seen, µs.
    pub period_max_us: f64,
    /// 99th-percentile of |period − nominal period|, µs (the timing target of docs/design.md §7).
    #[serde(default)]
    pub period_error_p99_us: f64,
    /// Cycles that missed their deadline.
    pub overruns: u64,
}

/// The published state of the arm (REST `GET /api/state`, WebSocket `state`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct State {
    /// Seconds since the server started.
    pub time_s: f64,
    /// The control loop's cycle number (from 1; recordings hold every one).
    #[serde(default)]
    pub cycle: u64,
    /// Supervisor mode.
    pub mode: Mode,
    /// Active controller.
    pub controller: ControllerKind,
    /// Measured joint angles, rad.
    pub q_rad: Vec<f64>,
    /// Joint references, rad.
    pub q_ref_rad: Vec<f64>,
    /// Measured joint rates, rad/s.
    pub qd_rad_s: Vec<f64>,
    /// Current load-dependent limits per joint, `[lo, hi]` rad.
    pub q_limit_rad: Vec<[f64; 2]>,
    /// Measured pressures per joint, `[muscle 1, muscle 2]` Pa (gauge).
    pub pressure_pa: Vec<[f64; 2]>,
    /// Commanded pressures per joint, Pa (gauge).
    pub pressure_ref_pa: Vec<[f64; 2]>,
    /// Tool position in the base frame, m.
    pub tool_m: [f64; 2],
    /// Active end-effector goal, m.
    pub goal_m: Option<[f64; 2]>,
    /// Payload at the tool that the limits, the controllers and the plant carry, kg.
    #[serde(default)]
    pub payload_kg: f64,
    /// Loop timing.
    #[serde(rename = "loop")]
    pub loop_stats: LoopStats,
    /// Active faults.
    pub faults: Vec<Fault>,
    /// The client holding the operator lease (`POST /api/lease`), if any; never its id.
    #[serde(default)]
    pub lease_holder: Option<String>,
}

/// What an event reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// The supervisor changed mode.
    ModeChanged {
        /// Previous mode.
        from: Mode,
        /// New mode.
        to: Mode,
    },
    /// A fault was raised.
    Fault(Fault),
    /// The active controller changed.
    ControllerChanged {
        /// New controller.
        controller: ControllerKind,
    },
    /// A goal was reached (tool within tolerance, arm settled).
    GoalReached {
        /// The goal, m.
        goal_m: [f64; 2],
    },
    /// The reachable workspace changed (the payload did): fetch `GET /api/workspace`.
    Workspace {
        /// The payload it is for, kg.
        payload_kg: f64,
    },
    /// An MCAP recording started (its first file).
    RecordingStarted {
        /// The file written.
        path: String,
    },
    /// An MCAP recording ended: asked to, or because writing failed (`error` says why).
    RecordingStopped {
        /// The last file written.
        path: String,
        /// Why writing failed, if it did (disk full, unwritable path).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
    /// The operator lease changed hands: acquired, taken, released, gone stale or left with its
    /// connection.
    Lease {
        /// The client holding it now (`None`: free).
        holder: Option<String>,
        /// The client that held it before (`None`: it was free).
        previous: Option<String>,
        /// Why it changed.
        reason: LeaseReason,
    },
}

/// Why the operator lease changed (in a `lease` event).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum LeaseReason {
    /// A client acquired the free lease.
    Acquired,
    /// A client took it from its holder by force.
    Taken,
    /// Its holder returned it.
    Released,
    /// Neither a command nor a retain came within `[safety] lease_timeout_ms`: it was freed and
    /// teleop ended (a planned move runs to its end).
    Expired,
    /// The WebSocket connection it was bound to closed.
    Disconnected,
}

/// Server → client WebSocket messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
// `State` is most of the traffic and lives on the stack; boxing it would allocate per state sent.
#[allow(clippy::large_enum_variant)]
pub enum ServerMsg {
    /// First message on every connection.
    Hello {
        /// [`PROTOCOL_VERSION`].
        protocol: u32,
        /// Server version.
        version: String,
        /// Number of joints of the arm in use.
        joints: usize,
        /// Segment pitches, m (for drawing the arm to scale).
        pitch_m: Vec<f64>,
        /// Base angle, rad.
        base_rad: f64,
        /// Whether commands on this connection need the server's token first (an `auth`
        /// message).
        #[serde(default)]
        token_required: bool,
    },
    /// The latest state, at the subscribed rate.
    State(State),
    /// A mode change, fault or similar; never dropped.
    Event {
        /// Monotonic event sequence number.
        seq: u64,
        /// Time of the event, s since start.
        time_s: f64,
        /// What happened.
        #[serde(flatten)]
        kind: EventKind,
    },
    /// Answer to a `ping`.
    Pong {
        /// The ping's id.
        id: u64,
    },
    /// A command was accepted.
    Ack {
        /// The command's id, if it had one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<u64>,
        /// For a tool goal: where the tool goes, m (the closest reachable point when clamped).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        goal_m: Option<[f64; 2]>,
        /// For a tool goal: whether it was moved to the closest reachable point.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clamped: Option<bool>,
        /// Stop and e-stop: the server's monotonic time at which the loop applied it, s.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        applied_time_s: Option<f64>,
    },
    /// The operator lease was granted to this connection (`lease_acquire`, `lease_take`): its id
    /// serves REST commands of the same client too (`X-Pneumarm-Lease`).
    LeaseGranted {
        /// The message's id, if it had one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<u64>,
        /// The lease's id (32 hex digits).
        lease_id: String,
        /// The grant's epoch.
        epoch: u64,
        /// The holder's name.
        holder: String,
        /// Seconds until it goes stale without a command or a retain.
        expires_s: f64,
    },
    /// A message was malformed or refused; the connection stays up.
    Error {
        /// Why (`bad_message`, `unreachable`, `latched`, ...).
        code: ErrorCode,
        /// What was wrong, for a person.
        message: String,
        /// The refused message's id, if it had one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<u64>,
        /// For `unreachable`: the closest reachable point, m.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        closest_m: Option<[f64; 2]>,
    },
}

/// Client → server WebSocket messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    /// The server's token, for commands on this connection (sent first; a `?token=` in the
    /// `/ws` URL authorizes nothing): acked, or an `error` `unauthorized` and the connection
    /// stays a watcher.
    Auth {
        /// The token the server printed at start or was given with `--token`.
        token: Token,
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Set the state rate (1-100 Hz).
    Subscribe {
        /// Requested rate, Hz.
        rate_hz: f64,
    },
    /// Move the tool to a goal along a planned trajectory.
    Goal {
        /// Goal x, m.
        x_m: f64,
        /// Goal y, m.
        y_m: f64,
        /// Outside the reachable region: go to its closest point (inset by 3 mm) instead of
        /// refusing.
        #[serde(default)]
        clamp: bool,
        /// Optional id echoed in the answer.
        #[serde(default)]
        id: Option<u64>,
    },
    /// One goal of a teleop stream (must keep coming, or the arm holds).
    TeleopGoal {
        /// Goal x, m.
        x_m: f64,
        /// Goal y, m.
        y_m: f64,
        /// Outside the reachable region: track its closest point instead (a drag slides along
        /// the boundary).
        #[serde(default)]
        clamp: bool,
        /// Optional id echoed in the answer.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Protective stop.
    Stop {
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Emergency stop.
    Estop {
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Clear a latched stop (never starts motion).
    Reset {
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Choose the controller.
    SetController {
        /// Which.
        kind: ControllerKind,
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Latency probe, answered by `pong`.
    Ping {
        /// Echoed in the pong.
        id: u64,
    },
    /// Acquire the free operator lease for this connection (an `error` `lease_held` when
    /// another client holds it); acked.
    LeaseAcquire {
        /// The name others see as the holder.
        client: String,
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Take the operator lease for this connection, from its holder if need be; acked.
    LeaseTake {
        /// The name others see as the holder.
        client: String,
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Return this connection's lease; acked (an `error` `lease_required` when it holds none).
    LeaseRelease {
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Keep this connection's lease alive (commands do too); acked.
    LeaseRetain {
        /// Optional id.
        #[serde(default)]
        id: Option<u64>,
    },
}

/// The server's token as a client sends it: on the wire a plain string, in `Debug` output
/// (logs) never shown.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(transparent)]
pub struct Token(pub String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl ServerMsg {
    /// Encodes to JSON text.
    pub fn to_json(&self) -> String {
        // Serialising these plain data types cannot fail (no maps with non-string keys).
        serde_json::to_string(self).unwrap_or_else(|e| {
            format!(r#"{{"type":"error","code":"internal","message":"encode: {e}"}}"#)
        })
    }

    /// Decodes JSON text.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

impl ClientMsg {
    /// Encodes to JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Decodes JSON text.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// REST `POST /api/goal` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct GoalRequest {
    /// Goal x, m.
    pub x_m: f64,
    /// Goal y, m.
    pub y_m: f64,
    /// Move duration, s; planned from the velocity limits when absent.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Outside the reachable region: go to its closest point (inset by 3 mm) instead of
    /// answering 422 `unreachable`.
    #[serde(default)]
    pub clamp: bool,
}

/// REST `POST /api/goal` answer (202).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct GoalAccepted {
    /// Planned duration, s.
    pub duration_s: f64,
    /// Joint goal, rad.
    pub q_goal_rad: Vec<f64>,
    /// Where the tool goes, m (for a joint move: where the joint goal puts it).
    pub goal_m: [f64; 2],
    /// Whether the tool goal was moved to the closest reachable point.
    pub clamped: bool,
}

/// REST `PUT /api/payload` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PayloadRequest {
    /// Mass at the tool, kg (0 ..= `max_kg`).
    pub mass_kg: f64,
}

/// REST `GET`/`PUT /api/payload` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct PayloadAnswer {
    /// Mass at the tool now, kg.
    pub mass_kg: f64,
    /// The largest payload the arm can hold (its muscles hold the torques of every pose of the
    /// design range at some angle), kg.
    pub max_kg: f64,
}

/// REST `GET /api/workspace` answer: where the tool can go under the current payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct WorkspaceAnswer {
    /// The payload it is for, kg.
    pub payload_kg: f64,
    /// Boundary rings `[[x_m, y_m], ...]` in the base frame, each keeping the region on its left:
    /// outer boundaries first (counter-clockwise), holes after (clockwise).
    pub polygons: Vec<Vec<[f64; 2]>>,
    /// Area of the region, m².
    pub area_m2: f64,
}

/// REST `POST /api/joints` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct JointsRequest {
    /// Joint goal, rad.
    pub q_rad: Vec<f64>,
    /// Move duration, s; planned when absent.
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// REST `GET /api/ik` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct IkAnswer {
    /// Joint solution, rad.
    pub q_rad: Vec<f64>,
    /// Load-dependent limits at that solution, `[lo, hi]` rad.
    pub q_limit_rad: Vec<[f64; 2]>,
    /// Newton iterations used.
    pub iterations: u32,
}

/// REST `PUT /api/controller` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ControllerRequest {
    /// Which controller.
    pub kind: ControllerKind,
}

/// One recorded loop sample of `GET /api/history`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct HistorySample {
    /// Seconds since the server started.
    pub time_s: f64,
    /// Supervisor mode.
    pub mode: Mode,
    /// Measured joint angles, rad.
    pub q_rad: Vec<f64>,
    /// Joint references, rad.
    pub q_ref_rad: Vec<f64>,
    /// Measured pressures per joint, Pa (gauge).
    pub pressure_pa: Vec<[f64; 2]>,
    /// Commanded pressures per joint, Pa (gauge).
    pub pressure_ref_pa: Vec<[f64; 2]>,
    /// Tool position, m.
    pub tool_m: [f64; 2],
}

/// REST `GET /api/history` answer: samples oldest first, decimated to `rate_hz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct History {
    /// Sample rate of `samples`, Hz.
    pub rate_hz: f64,
    /// The samples, oldest first.
    pub samples: Vec<HistorySample>,
}

/// REST `POST /api/stop|estop|reset` and `PUT /api/controller` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct CommandAccepted {
    /// Mode after the command.
    pub mode: Mode,
    /// Stop and e-stop: the server's monotonic time at which the loop applied it, s (the
    /// clock of the state's `time_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied_time_s: Option<f64>,
    /// Stop and e-stop: the server's time at which the request reached its handler, s (same
    /// clock).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival_time_s: Option<f64>,
}

/// REST `POST /api/recording` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RecordingRequest {
    /// File name inside `[recording] dir` (letters, digits, `-`, `_`, `.`, at most 100, not
    /// starting with `.`; `.mcap` added when missing); default: `pneumarm-<UTC time>.mcap`.
    #[serde(default)]
    #[cfg_attr(
        feature = "openapi",
        schema(pattern = r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}$")
    )]
    pub name: Option<String>,
}

/// REST `GET|POST|DELETE /api/recording` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RecordingStatus {
    /// Whether a recording is being written.
    pub active: bool,
    /// The file being written, or the last one written.
    pub path: Option<String>,
    /// Messages written so far (or in all, once stopped).
    pub messages: u64,
    /// Bytes written so far, across the recording's files.
    pub bytes: u64,
    /// Cycles, events or commands that could not be written (queue full).
    pub dropped: u64,
    /// Why the last recording stopped on its own (disk full, unwritable path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What `POST /api/replay` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ReplayAction {
    /// Play from where it stands.
    Play,
    /// Stop where it stands.
    Pause,
    /// Jump to `t_s`.
    Seek,
}

/// REST `POST /api/replay` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ReplayRequest {
    /// What to do.
    pub action: ReplayAction,
    /// For `seek`: seconds from the recording's start.
    #[serde(default)]
    pub t_s: Option<f64>,
    /// A new speed (0.01-100, 1 = real time).
    #[serde(default)]
    pub speed: Option<f64>,
}

/// REST `GET|POST /api/replay` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReplayStatus {
    /// The recording replayed.
    pub path: String,
    /// Whether it plays.
    pub playing: bool,
    /// Position, s from the recording's start.
    pub t_s: f64,
    /// Length of the recording, s.
    pub duration_s: f64,
    /// Playback speed (1 = real time).
    pub speed: f64,
}

/// REST `POST /api/lease` and `POST /api/lease/take` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct LeaseRequest {
    /// The name others see as the holder (1-64 characters: letters, digits, spaces and
    /// `-_.:@()#+/`, not only spaces).
    #[cfg_attr(
        feature = "openapi",
        schema(
            min_length = 1,
            max_length = 64,
            pattern = r"^[\w .:@()#+/-]*[\w.:@()#+/-][\w .:@()#+/-]*$"
        )
    )]
    pub client: String,
}

/// REST `POST /api/lease` and `POST /api/lease/take` answer: the lease, with its id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LeaseGrant {
    /// The lease's id (32 hex digits, 128 random bits): send it as `X-Pneumarm-Lease` with
    /// every motion and mode command.
    pub lease_id: String,
    /// Counts the grants of this server's lease (from 1); a new holder gets a new epoch.
    pub epoch: u64,
    /// The name of the holder.
    pub holder: String,
    /// Seconds until the lease goes stale without a command or a retain.
    pub expires_s: f64,
}

/// REST `GET|DELETE /api/lease`, `POST /api/lease/retain` answer, and the `lease` of a 409
/// `lease_held`: who holds the lease (never its id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LeaseInfo {
    /// The name of the holder (`None`: free).
    pub holder: Option<String>,
    /// Since when it is held, s on the server's clock (state `time_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since_s: Option<f64>,
    /// The epoch of the last grant (0: never granted).
    pub epoch: u64,
    /// Seconds until it goes stale without a command or a retain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expires_s: Option<f64>,
}

/// REST `GET /api/health` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Health {
    /// `ok` when the control loop runs, else `unavailable` (with HTTP 503).
    pub status: String,
    /// Server version.
    pub version: String,
    /// The control loop: `running`, `stalled` (no cycle for longer than
    /// `[safety] loop_watchdog_ms`) or `stopped`.
    #[serde(rename = "loop")]
    pub control_loop: String,
}

/// The one REST error shape: `{"error":{"code":..,"message":..}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// Inside [`ErrorBody`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ErrorDetail {
    /// Why.
    pub code: ErrorCode,
    /// For a person.
    pub message: String,
    /// For `unreachable`: the closest reachable point, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closest_m: Option<[f64; 2]>,
    /// For `lease_held`: who holds the lease and since when.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lease: Option<LeaseInfo>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_survive_the_json_round_trip_exactly() {
        // Times and their differences as a replay seek sends them: every one parses back to
        // the same f64 (a value one unit in the last place off lands a seek on the state before).
        let mut state = 7u64;
        for _ in 0..20_000 {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let t0 = 1000.0 * (state >> 11) as f64 / (1u64 << 53) as f64;
            let t = t0 + 0.002 * f64::from((state % 5000) as u32);
            let x = t - t0;
            let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x:?} came back as {back:?}");
        }
    }

    #[test]
    fn client_messages_round_trip() {
        let msgs = [
            ClientMsg::Auth {
                token: Token("s3cret".into()),
                id: Some(9),
            },
            ClientMsg::Subscribe { rate_hz: 30.0 },
            ClientMsg::Goal {
                x_m: 0.1,
                y_m: 0.5,
                clamp: true,
                id: Some(3),
            },
            ClientMsg::TeleopGoal {
                x_m: 0.1,
                y_m: 0.5,
                clamp: false,
                id: None,
            },
            ClientMsg::Estop { id: None },
            ClientMsg::Ping { id: 7 },
            ClientMsg::SetController {
                kind: ControllerKind::Baseline,
                id: None,
            },
            ClientMsg::LeaseAcquire {
                client: "console".into(),
                id: Some(1),
            },
            ClientMsg::LeaseTake {
                client: "script".into(),
                id: None,
            },
            ClientMsg::LeaseRelease { id: None },
            ClientMsg::LeaseRetain { id: Some(2) },
        ];
        for m in msgs {
            assert_eq!(ClientMsg::from_json(&m.to_json()).unwrap(), m);
        }
        assert_eq!(
            ClientMsg::from_json(r#"{"type":"ping","id":5}"#).unwrap(),
            ClientMsg::Ping { id: 5 }
        );
        assert!(ClientMsg::from_json(r#"{"type":"goal","x_m":"a","y_m":0}"#).is_err());
        assert_eq!(
            ClientMsg::from_json(r#"{"type":"auth","token":"T"}"#).unwrap(),
            ClientMsg::Auth {
                token: Token("T".into()),
                id: None
            }
        );
    }

    #[test]
    fn a_token_never_shows_in_debug_output() {
        let m = ClientMsg::Auth {
            token: Token("s3cret".into()),
            id: None,
        };
        assert!(!format!("{m:?}").contains("s3cret"));
        assert!(m.to_json().contains(r#""token":"s3cret""#));
    }

    #[test]
    fn server_messages_are_tagged() {
        let s = ServerMsg::State(State {
            mode: Mode::Holding,
            ..State::default()
        })
        .to_json();
        assert!(s.starts_with(r#"{"type":"state","#), "{s}");
        assert!(
            s.contains(r#""mode":"holding""#) && s.contains(r#""loop":{"#),
            "{s}"
        );
        let e = ServerMsg::Event {
            seq: 1,
            time_s: 0.5,
            kind: EventKind::ModeChanged {
                from: Mode::Idle,
                to: Mode::Estop,
            },
        };
        let text = e.to_json();
        assert!(text.contains(r#""kind":"mode_changed""#), "{text}");
        assert_eq!(ServerMsg::from_json(&text).unwrap(), e);
    }
}
