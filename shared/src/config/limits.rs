//! `[load_limits]` (the model is `crate::limits::LoadLimits`).

use serde::{Deserialize, Serialize};

/// `[load_limits]`: how the pressure pairs and the load-dependent limits are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct LoadLimitsConfig {
    /// Least pressure either muscle is given (keeps its hose filled), Pa.
    pub pretension_floor_pa: f64,
    /// Least force either muscle is kept at (a taut antagonist responds at once), N.
    pub pretension_n: f64,
    /// Torque the muscles must still be able to add in either direction at a limit, N·m.
    pub torque_reserve_nm: f64,
}
