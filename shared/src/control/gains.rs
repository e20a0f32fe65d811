//! Controller gains as `[control.baseline]` and `[control.proposed]` of `assets/arm.toml` hold
//! them (tuned by `pneumarm tune`, see docs/control.md), and the reference margin both use.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Gains of the biased complementary PI (section V's comparison).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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

/// Gains of the proposed controller: a PI in angle units whose output the scheduled ∂P/∂θ slopes
/// turn into pressures, plus the Smith predictor's model lag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProposedGains {
    /// Proportional gain, rad of equilibrium shift per rad of error (dimensionless).
    pub kp: f64,
    /// Integral gain, 1/s.
    pub ki_per_s: f64,
    /// Lag of the predictor's joint model (valve lag plus mechanics), s.
    pub model_lag_s: f64,
    /// Rate feedback on the measured joint rate, rad of shift per rad/s, i.e. s.
    #[serde(default)]
    pub kd_s: f64,
}

impl Default for ProposedGains {
    fn default() -> Self {
        Self {
            kp: 3.0,
            ki_per_s: 1.0,
            model_lag_s: 0.03,
            kd_s: 0.02,
        }
    }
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
        check("control.proposed.kp", self.kp, 0.0, 1e3)?;
        check("control.proposed.ki_per_s", self.ki_per_s, 0.0, 1e4)?;
        check("control.proposed.model_lag_s", self.model_lag_s, 1e-4, 1.0)?;
        check("control.proposed.kd_s", self.kd_s, 0.0, 10.0)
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
