//! Controller gains as `[control.baseline]` and `[control.proposed]` of `assets/arm.toml` hold
//! them (tuned by `pneumarm tune`, see docs/control.md), and the reference margin both use.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Gains of the biased complementary PI (section V's comparison).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct BaselineGains {
    /// Proportional gain, Pa per rad of error.
    pub kp_pa_per_rad: f64,
    /// Integral gain, Pa per rad·s of error.
    pub ki_pa_per_rad_s: f64,
    /// Rate feedback on the measured joint rate, Pa per rad/s (damps the light muscle joint).
    #[serde(default)]
    pub kd_pa_per_rad_s: f64,
}

impl Default for BaselineGains {
    fn default() -> Self {
        Self {
            kp_pa_per_rad: 1.0e5,
            ki_pa_per_rad_s: 1.0e5,
            kd_pa_per_rad_s: 2.0e3,
        }
    }
}

/// Gains of the proposed controller. They are dimensionless: each joint's PID gains follow from
/// them, the valves' measured timing and the joint's own stiffness and inertia at the working
/// point (`proposed::JointDesign`), so one set serves the heavy proximal and the light distal
/// joints alike.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ProposedGains {
    /// Loop bandwidth × (mean dead time + mean lag of the valves): how far the loop is pushed
    /// against the delay (≈ 0.3-0.8).
    pub bandwidth: f64,
    /// Damping ratio the rate term gives the joint at that bandwidth.
    pub damping: f64,
    /// Integral zero as a fraction of the loop bandwidth.
    pub integral: f64,
}

impl Default for ProposedGains {
    fn default() -> Self {
        Self {
            bandwidth: 0.5,
            damping: 0.7,
            integral: 0.3,
        }
    }
}

/// Both controllers' gains for one valve preset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct GainSet {
    /// Gains of the biased complementary PI.
    #[serde(default)]
    pub baseline: BaselineGains,
    /// Gains of the proposed controller.
    #[serde(default)]
    pub proposed: ProposedGains,
}

impl BaselineGains {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            "control.baseline.kp_pa_per_rad",
            self.kp_pa_per_rad,
            0.0,
            1e9,
        )?;
        check(
            "control.baseline.ki_pa_per_rad_s",
            self.ki_pa_per_rad_s,
            0.0,
            1e10,
        )?;
        check(
            "control.baseline.kd_pa_per_rad_s",
            self.kd_pa_per_rad_s,
            0.0,
            1e8,
        )
    }
}

impl ProposedGains {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check("control.proposed.bandwidth", self.bandwidth, 1e-3, 5.0)?;
        check("control.proposed.damping", self.damping, 0.0, 10.0)?;
        check("control.proposed.integral", self.integral, 0.0, 10.0)
    }
}

fn check(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            v,
            format!("must be in [{lo}, {hi}]"),
        ))
    }
}
