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
