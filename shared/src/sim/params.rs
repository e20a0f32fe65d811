//! `[sim]`: the plant simulation's parameters (docs/design.md §2.8), as `assets/arm.toml` states them.
//! Two valve presets live side by side so `--valves fast|slow` only picks one.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Which valve set the simulated arm has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ValvePreset {
    /// Fast proportional valves close to the muscles (≈ 10 ms lag, 15-20 ms dead time).
    #[default]
    Fast,
    /// The measured DMSP-10 rig: inflate 44 ms + 50 ms, deflate 96 ms + 84 ms.
    Slow,
}

/// Dead time and first-order lag of one valve, separately for filling and exhausting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ValveTiming {
    /// Transport delay when the pressure rises, s.
    pub inflate_delay_s: f64,
    /// First-order time constant when the pressure rises, s.
    pub inflate_lag_s: f64,
    /// Transport delay when the pressure falls, s.
    pub deflate_delay_s: f64,
    /// First-order time constant when the pressure falls, s.
    pub deflate_lag_s: f64,
}

impl ValveTiming {
    /// The longer of the two dead times, s.
    pub fn max_delay_s(&self) -> f64 {
        self.inflate_delay_s.max(self.deflate_delay_s)
    }

    /// The mean of the two dead times: what a single-delay predictor assumes, s.
    pub fn mean_delay_s(&self) -> f64 {
        0.5 * (self.inflate_delay_s + self.deflate_delay_s)
    }

    /// The mean of the two lags, s.
    pub fn mean_lag_s(&self) -> f64 {
        0.5 * (self.inflate_lag_s + self.deflate_lag_s)
    }

    fn validate(&self, field: &str) -> Result<(), ConfigError> {
        for (name, v, lo) in [
            ("inflate_delay_s", self.inflate_delay_s, 0.0),
            ("inflate_lag_s", self.inflate_lag_s, 1e-4),
            ("deflate_delay_s", self.deflate_delay_s, 0.0),
            ("deflate_lag_s", self.deflate_lag_s, 1e-4),
        ] {
            if !(v.is_finite() && v >= lo && v <= 1.0) {
                return Err(ConfigError::invalid(
                    format!("{field}.{name}"),
                    v,
                    format!("must be in [{lo}, 1] s"),
                ));
            }
        }
        Ok(())
    }
}

/// How the simulated plant differs from the controller's nominal model (docs/design.md §2.8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Mismatch {
    /// Master switch: off makes the plant equal the nominal model (no hysteresis either).
    pub enabled: bool,
    /// Plant muscle force / nominal muscle force.
    pub force_scale: f64,
    /// Plant segment and payload mass / nominal mass.
    pub mass_scale: f64,
    /// Whether the muscles show hysteresis.
    pub hysteresis: bool,
    /// Plant hysteresis offset / nominal offset (the controller inverts the nominal one).
    pub hysteresis_scale: f64,
}

impl Default for Mismatch {
    fn default() -> Self {
        Self {
            enabled: true,
            force_scale: 0.96,
            mass_scale: 1.10,
            hysteresis: true,
            hysteresis_scale: 1.0,
        }
    }
}

/// `[sim]`: the simulated plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Integration sub-step, s; `step(dt)` runs as many as fit.
    pub substep_s: f64,
    /// Valve preset used unless a caller picks another.
    pub valves: ValvePreset,
    /// Timing of the fast preset.
    pub fast: ValveTiming,
    /// Timing of the slow (measured) preset.
    pub slow: ValveTiming,
    /// Viscous joint friction, N·m·s/rad.
    pub viscous_nm_s_rad: f64,
    /// Coulomb joint friction, N·m.
    pub coulomb_nm: f64,
    /// Muscle damping along its length, N·s/m.
    pub muscle_damping_n_s_m: f64,
    /// Angle sensor resolution, rad (0 = exact).
    pub angle_resolution_rad: f64,
    /// Angle sensor noise, standard deviation in rad.
    pub angle_noise_rad: f64,
    /// Pressure sensor resolution, Pa.
    pub pressure_resolution_pa: f64,
    /// Pressure sensor noise, standard deviation in Pa.
    pub pressure_noise_pa: f64,
    /// Supply pressure: no valve can fill a muscle beyond it, Pa gauge.
    pub supply_pa: f64,
    /// Plant/model mismatch.
    #[serde(default)]
    pub mismatch: Mismatch,
    /// The truth plant's structure and parameters.
    #[serde(default)]
    pub truth: super::truth::TruthConfig,
    /// Ranges of drawn plants (`step-test --plants N`).
    #[serde(default)]
    pub uncertainty: super::uncertainty::UncertaintyConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            substep_s: 1e-3,
            valves: ValvePreset::Fast,
            fast: ValveTiming {
                inflate_delay_s: 0.015,
                inflate_lag_s: 0.010,
                deflate_delay_s: 0.018,
                deflate_lag_s: 0.010,
            },
            slow: ValveTiming {
                inflate_delay_s: 0.044,
                inflate_lag_s: 0.050,
                deflate_delay_s: 0.096,
                deflate_lag_s: 0.084,
            },
            viscous_nm_s_rad: 0.05,
            coulomb_nm: 0.005,
            muscle_damping_n_s_m: 300.0,
            angle_resolution_rad: 1.745e-4,
            angle_noise_rad: 5e-5,
            pressure_resolution_pa: 100.0,
            pressure_noise_pa: 300.0,
            supply_pa: 700_000.0,
            mismatch: Mismatch::default(),
            truth: super::truth::TruthConfig::default(),
            uncertainty: super::uncertainty::UncertaintyConfig::default(),
        }
    }
}

impl SimConfig {
    /// The timing of a preset.
    pub fn timing(&self, preset: ValvePreset) -> ValveTiming {
        match preset {
            ValvePreset::Fast => self.fast,
            ValvePreset::Slow => self.slow,
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.substep_s.is_finite() && (1e-5..=2e-3).contains(&self.substep_s)) {
            return Err(ConfigError::invalid(
                "sim.substep_s",
                self.substep_s,
                "must be in [1e-5, 2e-3] s",
            ));
        }
        self.fast.validate("sim.fast")?;
        self.slow.validate("sim.slow")?;
        for (name, v) in [
            ("viscous_nm_s_rad", self.viscous_nm_s_rad),
            ("coulomb_nm", self.coulomb_nm),
            ("muscle_damping_n_s_m", self.muscle_damping_n_s_m),
            ("angle_resolution_rad", self.angle_resolution_rad),
            ("angle_noise_rad", self.angle_noise_rad),
            ("pressure_resolution_pa", self.pressure_resolution_pa),
            ("pressure_noise_pa", self.pressure_noise_pa),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::invalid(
                    format!("sim.{name}"),
                    v,
                    "must be finite and ≥ 0",
                ));
            }
        }
        if !(self.supply_pa.is_finite() && self.supply_pa > 0.0) {
            return Err(ConfigError::invalid(
                "sim.supply_pa",
                self.supply_pa,
                "must be > 0",
            ));
        }
        for (name, v) in [
            ("force_scale", self.mismatch.force_scale),
            ("mass_scale", self.mismatch.mass_scale),
            ("hysteresis_scale", self.mismatch.hysteresis_scale),
        ] {
            if !(v.is_finite() && (0.5..=2.0).contains(&v)) {
                return Err(ConfigError::invalid(
                    format!("sim.mismatch.{name}"),
                    v,
                    "must be in [0.5, 2]",
                ));
            }
        }
        self.truth.validate()?;
        self.uncertainty.validate()
    }
}
