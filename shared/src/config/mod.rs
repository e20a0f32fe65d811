//! `ArmConfig`: the arm as a TOML file describes it (geometry, limits, control, safety), as plain
//! data at the bottom of the crate: one module per section that has types of its own ([`muscle`],
//! [`joint`], [`limits`], [`gains`], [`sim`]), nothing here builds a model. [`ArmConfig::validate`]
//! checks what the data shows by itself (ranges, lengths, finiteness) and names the field and the
//! bad value; what needs a model (a muscle force map, whether the muscles hold the arm) is checked
//! by the models' constructors and by `crate::limits::check_config`, which every loader of a
//! user's file calls after parsing.
//!
//! Per-joint lists take either one value (applied to every joint) or exactly one per joint.

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub mod gains;
pub mod joint;
pub mod limits;
pub mod muscle;
pub mod sim;

use crate::kinematics::Chain;
use crate::{JointVec, MAX_JOINTS, MIN_JOINTS};

/// The default arm, `assets/arm.toml`, compiled in.
pub const BUILTIN_ARM_TOML: &str = include_str!("../../../assets/arm.toml");

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_M_S2: f64 = 9.806_65;

/// Why a config was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// Not valid TOML, or a field of the wrong type, or an unknown field.
    #[error("config is not valid: {0}")]
    Parse(String),
    /// A field with a value outside its allowed range.
    #[error("config field `{field}` = {value}: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `chain.pitch_m[3]`.
        field: String,
        /// The rejected value, as written.
        value: String,
        /// What the value must be.
        reason: String,
    },
}

impl ConfigError {
    /// Shorthand for an [`ConfigError::Invalid`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// How the base is fixed in the world; sets gravity in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mounting {
    /// Vertical plane, gravity along −y of the base frame (with base 90° the arm stands up).
    #[default]
    Upright,
    /// Vertical plane, base mounted upside down: gravity along +y of the base frame.
    Hanging,
    /// Horizontal plane: gravity is normal to the plane and exerts no joint torque.
    Horizontal,
}

impl Mounting {
    /// Gravity vector in the base frame (m/s²).
    pub fn gravity_in_base_m_s2(self) -> [f64; 2] {
        match self {
            Mounting::Upright => [0.0, -STANDARD_GRAVITY_M_S2],
            Mounting::Hanging => [0.0, STANDARD_GRAVITY_M_S2],
            Mounting::Horizontal => [0.0, 0.0],
        }
    }
}

/// `[chain]`: the planar chain's geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ChainConfig {
    /// Number of segments (= joints), 2..=12.
    pub segments: usize,
    /// Joint-to-joint pitch per segment, m (one value for all, or one per segment).
    pub pitch_m: Vec<f64>,
    /// Base angle φ_base from +x of the base frame, degrees.
    #[serde(default)]
    pub base_deg: f64,
    /// How the base is mounted.
    #[serde(default)]
    pub mounting: Mounting,
}

impl ChainConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let n = self.segments;
        if !(MIN_JOINTS..=MAX_JOINTS).contains(&n) {
            return Err(ConfigError::invalid(
                "chain.segments",
                n,
                format!("must be in {MIN_JOINTS}..={MAX_JOINTS}"),
            ));
        }
        per_joint("chain.pitch_m", &self.pitch_m, n, positive)?;
        if !self.base_deg.is_finite() {
            return Err(ConfigError::invalid(
                "chain.base_deg",
                self.base_deg,
                "must be finite",
            ));
        }
        Ok(())
    }
}

/// `[limits]`: fixed joint limits (the paper's design range) and the mechanical stops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Symmetric design limit q_max per joint for fixed-limit IK, degrees.
    pub qmax_deg: Vec<f64>,
    /// Mechanical stop per joint, degrees (|q| can never exceed it); ≥ `qmax_deg`.
    pub mechanical_deg: Vec<f64>,
}

impl LimitsConfig {
    /// Checks every field for a chain of `n` joints.
    pub fn validate(&self, n: usize) -> Result<(), ConfigError> {
        let qmax = per_joint("limits.qmax_deg", &self.qmax_deg, n, |v| {
            if v > 0.0 && v < 90.0 {
                Ok(())
            } else {
                Err("must be in (0, 90)".into())
            }
        })?;
        let mech = per_joint("limits.mechanical_deg", &self.mechanical_deg, n, |v| {
            if v > 0.0 && v < 180.0 {
                Ok(())
            } else {
                Err("must be in (0, 180)".into())
            }
        })?;
        for (i, (m, q)) in mech.iter().zip(&qmax).enumerate() {
            if m < q {
                return Err(ConfigError::invalid(
                    format!("limits.mechanical_deg[{}]", i + 1),
                    m,
                    format!("must be ≥ limits.qmax_deg[{}] = {q}", i + 1),
                ));
            }
        }
        Ok(())
    }
}

/// `[masses]`: what the muscles must hold (docs/design.md §2.2); read by [`crate::masses::MassModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MassesConfig {
    /// Mass per segment (link, both muscles, fittings, valve block), kg.
    pub segment_kg: Vec<f64>,
    /// Centre of mass of each segment as a fraction of its pitch from its joint, in [0, 1].
    pub com_fraction: Vec<f64>,
    /// Rotational inertia of each segment about its centre of mass, kg·m²; default: a slender rod.
    #[serde(default)]
    pub inertia_kg_m2: Option<Vec<f64>>,
    /// Point mass at the tool, kg.
    #[serde(default)]
    pub payload_kg: f64,
}

/// What the valves do in an e-stop (docs/design.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum SafeState {
    /// Close the valves and keep the enclosed air: an upright arm does not collapse.
    #[default]
    Hold,
    /// Exhaust both muscles: the arm goes limp.
    Vent,
}

/// Speed limits of a trajectory, per joint alike (`[control.motion]` in the arm config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct MotionLimits {
    /// Largest joint speed, rad/s.
    pub max_velocity_rad_s: f64,
    /// Largest joint acceleration, rad/s².
    pub max_acceleration_rad_s2: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        Self {
            max_velocity_rad_s: 0.5,
            max_acceleration_rad_s2: 2.0,
        }
    }
}

/// `[control]`: the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Loop rate in Hz.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// The current joint limits (`NominalModel::current_limits_rad`) keep this far inside the
    /// load-dependent ones, degrees: every goal, path and reference, so the muscles keep some
    /// torque in hand.
    #[serde(default = "default_reference_margin_deg")]
    pub reference_margin_deg: f64,
    /// The loop sleeps until this long before each deadline and busy-waits the rest, µs (the
    /// largest such window when `spin_adaptive`): it buys punctual cycles (a sleep wakes late, by
    /// up to ~1 ms on an idle VM) with this share of a core per period. Chosen from
    /// `pneumarm bench load`'s wake-up figures; 0 = sleep only.
    #[serde(default = "default_spin_us")]
    pub spin_us: f64,
    /// The spin window follows the p99 of the recent wake-up lateness (+ 50 µs), up to
    /// `spin_us`: long only while wake-ups are late.
    #[serde(default = "default_spin_adaptive")]
    pub spin_adaptive: bool,
    /// The sleep before the spin window is taken in slices of at most this, µs (0 = one sleep):
    /// on a VM a vCPU that sleeps briefly is woken sooner than one that sleeps a whole period.
    #[serde(default = "default_sleep_slice_us")]
    pub sleep_slice_us: f64,
    /// The plant's input/output latency in loop periods, on top of the valves' dead time: how
    /// old a measurement is when the command is computed plus how long the command waits to be
    /// applied, plus half a period for holding it. An in-process plant reads now and applies at
    /// once: 0.5. A CAN bus (`serve --plant can-…` sets it) samples on one SYNC and applies on
    /// the next: 1.5. The proposed controller's predictor counts it as dead time.
    #[serde(default = "default_io_latency_periods")]
    pub io_latency_periods: f64,
    /// While the loop runs, idle CPUs may only enter idle states that resume within this many µs
    /// (Linux PM QoS, `/dev/cpu_dma_latency`; 0 = poll, never halt): an idle VM otherwise wakes
    /// the loop's CPU up to milliseconds late. Negative: no request. Where it is not permitted
    /// the loop logs a warning and runs without it.
    #[serde(default = "default_cpu_latency_qos_us")]
    pub cpu_latency_qos_us: i64,
    /// Speed and acceleration limits of planned moves and of teleoperation.
    #[serde(default)]
    pub motion: MotionLimits,
    /// Gains of the biased complementary PI.
    #[serde(default)]
    pub baseline: gains::BaselineGains,
    /// Gains of the paper's controller (Fig. 10).
    #[serde(default)]
    pub paper: gains::PaperGains,
    /// Gains of the proposed controller.
    #[serde(default)]
    pub proposed: gains::ProposedGains,
    /// Gains tuned on the slow valve preset (`[control.slow.*]`); absent: the ones above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slow: Option<gains::GainSet>,
}

impl ControlConfig {
    /// Checks every field for an arm of `n` joints (per-joint gains have one value per joint).
    pub fn validate(&self, n: usize) -> Result<(), ConfigError> {
        let rate = self.rate_hz;
        if !(rate.is_finite() && (1.0..=5000.0).contains(&rate)) {
            return Err(ConfigError::invalid(
                "control.rate_hz",
                rate,
                "must be in 1..=5000",
            ));
        }
        let spin = self.spin_us;
        if !(spin.is_finite() && spin >= 0.0 && spin < 1e6 / rate) {
            return Err(ConfigError::invalid(
                "control.spin_us",
                spin,
                "must be in [0, the loop period 1e6 / control.rate_hz)",
            ));
        }
        let slice = self.sleep_slice_us;
        if !(slice.is_finite() && slice >= 0.0) {
            return Err(ConfigError::invalid(
                "control.sleep_slice_us",
                slice,
                "must be ≥ 0",
            ));
        }
        let qos = self.cpu_latency_qos_us;
        if qos > i64::from(i32::MAX) {
            return Err(ConfigError::invalid(
                "control.cpu_latency_qos_us",
                qos,
                "must be at most 2147483647 (negative: no request)",
            ));
        }
        let lat = self.io_latency_periods;
        if !(lat.is_finite() && (0.0..=20.0).contains(&lat)) {
            return Err(ConfigError::invalid(
                "control.io_latency_periods",
                lat,
                "must be in [0, 20]",
            ));
        }
        let motion = self.motion;
        for (field, v) in [
            (
                "control.motion.max_velocity_rad_s",
                motion.max_velocity_rad_s,
            ),
            (
                "control.motion.max_acceleration_rad_s2",
                motion.max_acceleration_rad_s2,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::invalid(field, v, "must be > 0"));
            }
        }
        let margin = self.reference_margin_deg;
        if !(margin.is_finite() && (0.0..=10.0).contains(&margin)) {
            return Err(ConfigError::invalid(
                "control.reference_margin_deg",
                margin,
                "must be in [0, 10]",
            ));
        }
        self.baseline.validate(n)?;
        self.paper.validate()?;
        self.proposed.validate()?;
        if let Some(set) = &self.slow {
            set.baseline.validate(n)?;
            set.paper.validate()?;
            set.proposed.validate()?;
        }
        Ok(())
    }

    /// The CPU latency request `cpu_latency_qos_us` asks for, µs (`None`: none).
    pub fn cpu_latency_qos(&self) -> Option<u32> {
        u32::try_from(self.cpu_latency_qos_us).ok()
    }

    /// Both controllers' gains for a valve preset: the slow rig has its own tuning.
    pub fn gains(&self, preset: sim::ValvePreset) -> gains::GainSet {
        match (preset, self.slow) {
            (sim::ValvePreset::Slow, Some(set)) => set,
            _ => gains::GainSet {
                baseline: self.baseline,
                paper: self.paper,
                proposed: self.proposed,
            },
        }
    }
}

fn default_reference_margin_deg() -> f64 {
    1.0
}

fn default_rate_hz() -> f64 {
    500.0
}

fn default_spin_us() -> f64 {
    1500.0
}

fn default_spin_adaptive() -> bool {
    true
}

fn default_sleep_slice_us() -> f64 {
    0.0
}

fn default_io_latency_periods() -> f64 {
    IN_PROCESS_LATENCY_PERIODS
}

/// [`ControlConfig::io_latency_periods`] of a plant stepped in the loop's own thread: the
/// command computed from a fresh measurement holds for the period that follows.
pub const IN_PROCESS_LATENCY_PERIODS: f64 = 0.5;

fn default_cpu_latency_qos_us() -> i64 {
    0
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            rate_hz: default_rate_hz(),
            reference_margin_deg: default_reference_margin_deg(),
            spin_us: default_spin_us(),
            spin_adaptive: default_spin_adaptive(),
            sleep_slice_us: default_sleep_slice_us(),
            io_latency_periods: default_io_latency_periods(),
            motion: Default::default(),
            cpu_latency_qos_us: default_cpu_latency_qos_us(),
            baseline: Default::default(),
            paper: Default::default(),
            proposed: Default::default(),
            slow: None,
        }
    }
}

/// `[safety]`: supervisor settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Valve state on e-stop.
    #[serde(default)]
    pub safe_state: SafeState,
    /// Teleop goals must arrive at least this often or the arm holds, ms.
    #[serde(default = "default_watchdog_ms")]
    pub teleop_watchdog_ms: f64,
    /// A control loop without a finished cycle for this long is stalled: the watchdog puts the
    /// valves in the safe state through the plant and latches `fault`, ms.
    #[serde(default = "default_loop_watchdog_ms")]
    pub loop_watchdog_ms: f64,
    /// The operator lease goes stale (is freed) this long after the last command or retain
    /// that carried it, ms. Longer than `teleop_watchdog_ms`, so a teleop stream has ended when
    /// its lease goes.
    #[serde(default = "default_lease_timeout_ms")]
    pub lease_timeout_ms: f64,
}

impl SafetyConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let wd = self.teleop_watchdog_ms;
        if !(wd.is_finite() && wd > 0.0) {
            return Err(ConfigError::invalid(
                "safety.teleop_watchdog_ms",
                wd,
                "must be > 0",
            ));
        }
        let lw = self.loop_watchdog_ms;
        if !(lw.is_finite() && (10.0..=10_000.0).contains(&lw)) {
            return Err(ConfigError::invalid(
                "safety.loop_watchdog_ms",
                lw,
                "must be in 10..=10000",
            ));
        }
        let lt = self.lease_timeout_ms;
        if !(lt.is_finite() && lt > wd && lt <= 600_000.0) {
            return Err(ConfigError::invalid(
                "safety.lease_timeout_ms",
                lt,
                "must be in (safety.teleop_watchdog_ms, 600000]",
            ));
        }
        Ok(())
    }
}

fn default_lease_timeout_ms() -> f64 {
    2000.0
}

fn default_watchdog_ms() -> f64 {
    250.0
}

fn default_loop_watchdog_ms() -> f64 {
    200.0
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            safe_state: SafeState::default(),
            teleop_watchdog_ms: default_watchdog_ms(),
            loop_watchdog_ms: default_loop_watchdog_ms(),
            lease_timeout_ms: default_lease_timeout_ms(),
        }
    }
}

/// How recorded chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum RecordingCompression {
    /// Zstandard, the MCAP tools' default.
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// `[recording]`: MCAP recordings of the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Directory of the recordings `POST /api/recording` starts (relative: to the server's
    /// working directory); created when missing.
    #[serde(default = "default_recording_dir")]
    pub dir: String,
    /// Chunk compression.
    #[serde(default)]
    pub compression: RecordingCompression,
    /// A recording continues in a new file once its file passes this size, MB (10⁶ bytes).
    #[serde(default = "default_max_file_mb")]
    pub max_file_mb: f64,
}

impl RecordingConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mb = self.max_file_mb;
        if !(mb.is_finite() && mb >= 1.0) {
            return Err(ConfigError::invalid(
                "recording.max_file_mb",
                mb,
                "must be ≥ 1",
            ));
        }
        if self.dir.is_empty() {
            return Err(ConfigError::invalid(
                "recording.dir",
                "\"\"",
                "must name a directory",
            ));
        }
        Ok(())
    }
}

fn default_recording_dir() -> String {
    "recordings".into()
}

fn default_max_file_mb() -> f64 {
    1024.0
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            dir: default_recording_dir(),
            compression: RecordingCompression::default(),
            max_file_mb: default_max_file_mb(),
        }
    }
}

/// `[server]`: who may talk to `pneumarm serve` and how much of it one peer may take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Web origins (`scheme://host[:port]`) allowed to open `/foxglove` from a browser; the
    /// desktop apps send no `Origin` and are always let in.
    #[serde(default)]
    pub foxglove_origins: Vec<String>,
    /// Highest rate of each `/foxglove` channel, Hz (the loop's states are decimated to it).
    #[serde(default = "default_foxglove_rate_hz")]
    pub foxglove_rate_hz: f64,
    /// Host names (without port) accepted in the `Host` header besides the bound address,
    /// `localhost` and loopback addresses, e.g. the name a reverse proxy forwards.
    #[serde(default)]
    pub allowed_hosts: Vec<String>,
    /// Origins (`scheme://host[:port]`) allowed to write and open `/ws` besides the server's own.
    #[serde(default)]
    pub allowed_origins: Vec<String>,
    /// Open HTTP connections served normally; beyond it only stop and e-stop are answered.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
    /// Open WebSocket clients; a further upgrade is refused with 503.
    #[serde(default = "default_max_ws_clients")]
    pub max_ws_clients: usize,
    /// Commands one connection may send per second (stop and e-stop are never limited).
    #[serde(default = "default_commands_per_s")]
    pub commands_per_s: f64,
}

fn default_foxglove_rate_hz() -> f64 {
    60.0
}

fn default_max_connections() -> usize {
    512
}

fn default_max_ws_clients() -> usize {
    256
}

fn default_commands_per_s() -> f64 {
    100.0
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            foxglove_origins: Vec::new(),
            foxglove_rate_hz: default_foxglove_rate_hz(),
            allowed_hosts: Vec::new(),
            allowed_origins: Vec::new(),
            max_connections: default_max_connections(),
            max_ws_clients: default_max_ws_clients(),
            commands_per_s: default_commands_per_s(),
        }
    }
}

impl ServerConfig {
    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fox_hz = self.foxglove_rate_hz;
        if !(fox_hz.is_finite() && fox_hz > 0.0 && fox_hz <= 1000.0) {
            return Err(ConfigError::invalid(
                "server.foxglove_rate_hz",
                fox_hz,
                "must be in (0, 1000]",
            ));
        }
        for (i, o) in self.foxglove_origins.iter().enumerate() {
            if !(o.starts_with("http://") || o.starts_with("https://")) || o.ends_with('/') {
                return Err(ConfigError::invalid(
                    format!("server.foxglove_origins[{}]", i + 1),
                    o,
                    "must be an origin: http(s)://host[:port], no path",
                ));
            }
        }
        if !(1..=65_536).contains(&self.max_connections) {
            return Err(ConfigError::invalid(
                "server.max_connections",
                self.max_connections,
                "must be in 1..=65536",
            ));
        }
        if !(1..=self.max_connections).contains(&self.max_ws_clients) {
            return Err(ConfigError::invalid(
                "server.max_ws_clients",
                self.max_ws_clients,
                "must be in 1..=server.max_connections",
            ));
        }
        let rate = self.commands_per_s;
        if !(rate.is_finite() && (1.0..=10_000.0).contains(&rate)) {
            return Err(ConfigError::invalid(
                "server.commands_per_s",
                rate,
                "must be in 1..=10000",
            ));
        }
        for (i, h) in self.allowed_hosts.iter().enumerate() {
            let ok = !h.is_empty()
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | ':' | '[' | ']'));
            if !ok {
                return Err(ConfigError::invalid(
                    format!("server.allowed_hosts[{}]", i + 1),
                    h,
                    "must be a host name or address without port, scheme or path",
                ));
            }
        }
        for (i, o) in self.allowed_origins.iter().enumerate() {
            let rest = o
                .strip_prefix("http://")
                .or_else(|| o.strip_prefix("https://"));
            if !rest.is_some_and(|r| !r.is_empty() && !r.contains('/')) {
                return Err(ConfigError::invalid(
                    format!("server.allowed_origins[{}]", i + 1),
                    o,
                    "must be scheme://host[:port] with scheme http or https and no path",
                ));
            }
        }
        Ok(())
    }
}

/// The whole arm, as loaded from TOML and validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Geometry.
    pub chain: ChainConfig,
    /// Fixed limits and mechanical stops.
    pub limits: LimitsConfig,
    /// Segment masses and payload.
    pub masses: MassesConfig,
    /// The muscle every joint uses.
    pub muscle: muscle::MuscleConfig,
    /// The attachment geometry every joint shares.
    pub joint: joint::JointConfig,
    /// Pressure-pair and load-dependent limit settings.
    pub load_limits: limits::LoadLimitsConfig,
    /// Control loop.
    #[serde(default)]
    pub control: ControlConfig,
    /// Supervisor.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Plant simulation.
    #[serde(default)]
    pub sim: sim::SimConfig,
    /// MCAP recordings.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// The HTTP side.
    #[serde(default)]
    pub server: ServerConfig,
}

/// Expands a per-joint list (one value for all, or one per joint) and checks every value.
pub fn per_joint(
    field: &str,
    values: &[f64],
    n: usize,
    check: impl Fn(f64) -> Result<(), String>,
) -> Result<JointVec, ConfigError> {
    let out: JointVec = match values.len() {
        1 => std::iter::repeat_n(values[0], n).collect(),
        len if len == n => values.iter().copied().collect(),
        len => {
            return Err(ConfigError::invalid(
                field,
                format!("{len} values"),
                format!("give one value or one per joint ({n})"),
            ));
        }
    };
    for (i, &v) in out.iter().enumerate() {
        if !v.is_finite() {
            return Err(ConfigError::invalid(
                format!("{field}[{}]", i + 1),
                v,
                "must be finite",
            ));
        }
        check(v)
            .map_err(|reason| ConfigError::invalid(format!("{field}[{}]", i + 1), v, reason))?;
    }
    Ok(out)
}

fn positive(v: f64) -> Result<(), String> {
    if v > 0.0 {
        Ok(())
    } else {
        Err("must be > 0".into())
    }
}

impl ArmConfig {
    /// The built-in default arm.
    pub fn builtin() -> Result<Self, ConfigError> {
        Self::from_toml_str(BUILTIN_ARM_TOML)
    }

    /// Parses and validates a TOML document.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: ArmConfig = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field that the data alone can check, section by section; the first problem
    /// found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.chain.validate()?;
        self.limits.validate(self.n())?;
        self.control.validate(self.n())?;
        self.safety.validate()?;
        self.recording.validate()?;
        self.server.validate()?;
        self.sim.validate()
    }

    /// Number of joints.
    pub fn n(&self) -> usize {
        self.chain.segments
    }

    /// The kinematic chain. Infallible after [`ArmConfig::validate`].
    pub fn chain(&self) -> Result<Chain, ConfigError> {
        let pitch = per_joint("chain.pitch_m", &self.chain.pitch_m, self.n(), positive)?;
        Chain::new(&pitch, self.chain.base_deg.to_radians())
            .map_err(|e| ConfigError::invalid("chain", "", e.to_string()))
    }

    /// Fixed symmetric limits q_max per joint, rad.
    pub fn qmax_rad(&self) -> JointVec {
        self.expand(&self.limits.qmax_deg)
            .iter()
            .map(|d| d.to_radians())
            .collect()
    }

    /// Mechanical stops per joint, rad.
    pub fn mechanical_rad(&self) -> JointVec {
        self.expand(&self.limits.mechanical_deg)
            .iter()
            .map(|d| d.to_radians())
            .collect()
    }

    fn expand(&self, values: &[f64]) -> JointVec {
        let n = self.n();
        if values.len() == 1 {
            std::iter::repeat_n(values[0], n).collect()
        } else {
            values.iter().copied().take(n).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_loads() {
        let cfg = ArmConfig::builtin().unwrap();
        assert_eq!(cfg.n(), 6);
        assert_eq!(cfg.chain().unwrap().n(), 6);
        assert_eq!(cfg.qmax_rad().len(), 6);
    }

    fn with(edit: impl Fn(&mut ArmConfig)) -> Result<(), ConfigError> {
        let mut cfg = ArmConfig::builtin().unwrap();
        edit(&mut cfg);
        cfg.validate()
    }

    #[test]
    fn errors_name_field_and_value() {
        let e = with(|c| c.chain.pitch_m = vec![0.1, 0.1, -0.2, 0.1, 0.1, 0.1]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "config field `chain.pitch_m[3]` = -0.2: must be > 0"
        );
        let e = with(|c| c.chain.segments = 13).unwrap_err();
        assert!(e.to_string().contains("chain.segments` = 13"), "{e}");
        let e = with(|c| c.limits.qmax_deg = vec![30.0, 30.0]).unwrap_err();
        assert!(e.to_string().contains("limits.qmax_deg` = 2 values"), "{e}");
        let e = with(|c| c.limits.mechanical_deg = vec![10.0]).unwrap_err();
        assert!(e.to_string().contains("limits.mechanical_deg[1]"), "{e}");
        // The spin window must leave part of the 2 ms period to sleep in.
        let e = with(|c| c.control.spin_us = 2000.0).unwrap_err();
        assert!(e.to_string().contains("control.spin_us` = 2000"), "{e}");
        assert!(with(|c| c.control.spin_us = f64::NAN).is_err());
        assert!(with(|c| c.control.sleep_slice_us = -1.0).is_err());
        assert!(with(|c| c.control.spin_us = 0.0).is_ok());
        let e = with(|c| c.control.cpu_latency_qos_us = 1 << 40).unwrap_err();
        assert!(e.to_string().contains("control.cpu_latency_qos_us"), "{e}");
        assert!(with(|c| c.control.cpu_latency_qos_us = -1).is_ok());
        let e = with(|c| c.control.motion.max_velocity_rad_s = 0.0).unwrap_err();
        assert!(
            e.to_string()
                .contains("control.motion.max_velocity_rad_s` = 0"),
            "{e}"
        );
        assert!(with(|c| c.control.motion.max_acceleration_rad_s2 = f64::INFINITY).is_err());
        assert!(with(|c| c.control.io_latency_periods = -0.5).is_err());
        assert!(with(|c| c.control.io_latency_periods = f64::NAN).is_err());
        let text =
            BUILTIN_ARM_TOML.replace("max_velocity_rad_s = 0.5", "max_velocity_rad_s = 1.25");
        let faster = ArmConfig::from_toml_str(&text).unwrap();
        assert_eq!(faster.control.motion.max_velocity_rad_s, 1.25);
        let mut off = ControlConfig::default();
        assert_eq!(off.cpu_latency_qos(), Some(0), "the default polls");
        off.cpu_latency_qos_us = -1;
        assert_eq!(off.cpu_latency_qos(), None);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text = BUILTIN_ARM_TOML.replace("[chain]", "[chain]\nsegmnets = 3");
        assert!(
            matches!(ArmConfig::from_toml_str(&text), Err(ConfigError::Parse(m)) if m.contains("segmnets"))
        );
    }
}
