//! `[joint]`: the attachment geometry (the model is `crate::joint::JointModel`).

use serde::{Deserialize, Serialize};

/// `[joint]`: the attachment geometry every joint shares (the paper's symbols).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// Lateral offset r_u of the upper attachment from the joint axis, m.
    pub r_u_m: f64,
    /// Axial distance l_u from the joint axis to the upper attachment, m.
    pub l_u_m: f64,
    /// Lateral offset r_0 of the lower (moving) attachment, m.
    pub r_0_m: f64,
    /// Axial distance l_0 from the joint axis to the lower attachment, m.
    pub l_0_m: f64,
    /// Contraction of both muscles at θ = 0, %.
    pub precontraction_pct: f64,
}
