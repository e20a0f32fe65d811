//! `[muscle]`: the muscle every joint uses, as `assets/arm.toml` states it (the model is
//! `crate::muscle::Muscle`).

use serde::{Deserialize, Serialize};

/// The coefficients of F_250(p, κ) = (a·p + b)·e^{c·κ} + d·p·κ + e·p + f, p in bar, κ in %, F in N.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ForceFitBarPct {
    /// a, N/bar.
    pub a: f64,
    /// b, N.
    pub b: f64,
    /// c, 1/%.
    pub c: f64,
    /// d, N/(bar·%).
    pub d: f64,
    /// e, N/bar.
    pub e: f64,
    /// f, N.
    pub f: f64,
}

/// One pressure row of the stretch table: forces at given stretches (κ < 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct StretchRow {
    /// Gauge pressure of this row, Pa.
    pub pressure_pa: f64,
    /// Stretch, % of the nominal length (positive numbers: 1.0 means κ = −1 %).
    pub stretch_pct: Vec<f64>,
    /// Measured (or simulated) force at each stretch, N.
    pub force_n: Vec<f64>,
}

/// `[muscle]`: the muscle every joint uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MuscleConfig {
    /// Nominal (relaxed, unpressurised) length l_n, m.
    pub nominal_length_m: f64,
    /// Highest pressure the valves may command, Pa (gauge).
    pub p_max_pa: f64,
    /// Largest allowed stretch, % (3 means κ ≥ −3 %).
    pub max_stretch_pct: f64,
    /// Force fit of the reference muscle.
    pub fit: ForceFitBarPct,
    /// F = force_scale · F_fit(p, contraction_scale · κ): maps the reference muscle to this one.
    pub force_scale: f64,
    /// See `force_scale`.
    pub contraction_scale: f64,
    /// Stretch region, at least two pressure rows.
    pub stretch: Vec<StretchRow>,
    /// Half-width of the inflating/deflating pressure hysteresis band, Pa.
    pub hysteresis_pa: f64,
}
