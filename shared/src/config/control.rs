//! `[control]`: the loop's rate and timing, the reference margin, the motion limits and the
//! controllers' gains (their types are in [`super::gains`]).

use serde::{Deserialize, Serialize};

use super::{ConfigError, gains, sim};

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
