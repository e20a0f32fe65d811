//! `[safety]`: what the supervisor does on an e-stop and when its watchdogs fire.

use serde::{Deserialize, Serialize};

use super::ConfigError;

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
        Ok(())
    }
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
        }
    }
}
