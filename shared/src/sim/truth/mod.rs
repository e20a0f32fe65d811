//! The truth plant: effects the simulated arm has and the controllers' nominal model does not
//! (docs/control.md, "Truth plant"). `[sim.truth]` picks, per effect, today's structure (the
//! nominal model's own force fit, play-operator hysteresis, dead time + lag) or a structurally
//! different one, and fixes every parameter of the latter with its source or assumption in
//! `assets/arm.toml`. Only the simulator builds these; nothing here is seen by a controller.
//!
//! - [`tondu::TonduMuscle`]: Tondu-Lopez force F = S·P·((1 − εκ)² − β), fitted to DMSP-10 data
//!   points (`scripts/fit_truth_muscle.py`), not to the nominal fit.
//! - [`maxwell::MaxwellSlip`]: braid friction as a Maxwell-slip force hysteresis on the muscle's
//!   length, its slip forces growing with pressure (the controller inverts a pressure play
//!   operator, not this).
//! - [`flow::FlowValve`]: ISO 6358 mass flow through a proportional pressure regulator into a
//!   muscle whose volume changes with contraction, plus tube dead volume and supply droop.
//! - [`friction::Stribeck`]: joint bearing friction with stiction.

pub mod flow;
pub mod friction;
pub mod maxwell;
pub mod tondu;

use serde::{Deserialize, Serialize};

use super::params::ValvePreset;
use crate::config::ConfigError;

/// Muscle force model of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum MuscleModel {
    /// The nominal model's Sárosi fit (`[muscle]`), scaled by the mismatch.
    Fit,
    /// Tondu-Lopez with the parameters of `[sim.truth.tondu]`.
    #[default]
    Tondu,
}

/// Muscle hysteresis model of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum HysteresisModel {
    /// The pressure play-operator stack the proposed controller inverts (`sim::hysteresis`).
    Play,
    /// Maxwell-slip force hysteresis on the muscle length, `[sim.truth.maxwell]`.
    #[default]
    Maxwell,
}

/// Valve and pressure model of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum PneumaticsModel {
    /// Dead time then first-order lag (`[sim.fast]`, `[sim.slow]`).
    Lag,
    /// Dead time then ISO 6358 mass flow into the changing muscle volume, `[sim.truth.flow]`.
    #[default]
    Flow,
}

/// `[sim.truth.tondu]`: F = S·P·((1 − εκ)² − β) − k_r·κ for κ ≥ 0; in stretch (s = −100κ %)
/// F = S·P·((1 − εκ)² − β) + k_1·s + k_2·s². P gauge, Pa; κ a fraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct TonduParams {
    /// S = A_0·a, m².
    pub area_m2: f64,
    /// β = b/a = 1/(3 cos² α_0).
    pub beta: f64,
    /// ε, the end-effect correction of the contraction.
    pub epsilon: f64,
    /// k_r: the bladder's elastic resistance to contraction, N per unit κ.
    pub rubber_n: f64,
    /// k_1: the braid's passive stretch force, N per % of stretch.
    pub stretch_n_per_pct: f64,
    /// k_2: its quadratic part, N per %².
    pub stretch_n_per_pct2: f64,
}

/// `[sim.truth.maxwell]`: [`maxwell::ELEMENTS`] elasto-slide elements in parallel on the muscle's
/// length; element j breaks away after `(j + 1)/ELEMENTS · breakaway_m` and slips at an equal
/// share of the total slip force, which grows linearly with pressure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MaxwellParams {
    /// Total slip force (half the force band) at `reference_pressure_pa`, N.
    pub slip_force_n: f64,
    /// Total slip force unpressurised, N.
    pub slip_force_floor_n: f64,
    /// Pressure of `slip_force_n`, Pa gauge.
    pub reference_pressure_pa: f64,
    /// Length change after which the last element slips, m.
    pub breakaway_m: f64,
}

/// One valve preset's ISO 6358 data and tubing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct FlowValveParams {
    /// Sonic conductance supply → muscle, m³/(s·Pa) (catalogues: dm³/(s·bar) = 1e-8 m³/(s·Pa)).
    pub fill_conductance_m3_s_pa: f64,
    /// Sonic conductance muscle → atmosphere, m³/(s·Pa).
    pub vent_conductance_m3_s_pa: f64,
    /// Critical pressure ratio b (choked below it).
    pub critical_ratio: f64,
    /// Dead volume of the tube and fittings between valve and muscle, m³.
    pub tube_volume_m3: f64,
}

/// `[sim.truth.flow]`: the regulator, the muscle's geometry for its volume, and the supply.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct FlowParams {
    /// The regulator opens fully at this pressure error (proportional band), Pa.
    pub band_pa: f64,
    /// Polytropic exponent of the air in the muscle (1 isothermal, 1.4 adiabatic).
    pub polytropic: f64,
    /// Air temperature, K.
    pub temperature_k: f64,
    /// Inner radius of the muscle at rest, m.
    pub radius_m: f64,
    /// Braid angle at rest α_0, degrees (the muscle's volume as it contracts).
    pub braid_angle_deg: f64,
    /// Supply pressure drop per kg/s drawn by all valves together, Pa·s/kg.
    pub supply_droop_pa_s_kg: f64,
    /// Fast valves.
    pub fast: FlowValveParams,
    /// The slow (measured) rig.
    pub slow: FlowValveParams,
}

impl FlowParams {
    /// The valve data of a preset.
    pub fn valve(&self, preset: ValvePreset) -> FlowValveParams {
        match preset {
            ValvePreset::Fast => self.fast,
            ValvePreset::Slow => self.slow,
        }
    }
}

/// `[sim.truth.friction]`: Stribeck joint friction with stiction,
/// τ = −(τ_C + (τ_S − τ_C)·e^{−(v/v_S)²})·sign(v), held (stuck) below the static torque.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct FrictionParams {
    /// Coulomb (sliding) torque τ_C, N·m.
    pub coulomb_nm: f64,
    /// Static (breakaway) torque τ_S ≥ τ_C, N·m.
    pub static_nm: f64,
    /// Stribeck velocity v_S, rad/s.
    pub stribeck_rad_s: f64,
}

/// `[sim.truth]` (a key left out keeps its default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct TruthConfig {
    /// Muscle force model.
    pub muscle: MuscleModel,
    /// Hysteresis model.
    pub hysteresis: HysteresisModel,
    /// Valve and pressure model.
    pub pneumatics: PneumaticsModel,
    /// Stribeck friction on (replaces `sim.coulomb_nm`) or off.
    pub stribeck: bool,
    /// Tondu-Lopez parameters.
    pub tondu: TonduParams,
    /// Maxwell-slip parameters.
    pub maxwell: MaxwellParams,
    /// ISO 6358 flow parameters.
    pub flow: FlowParams,
    /// Stribeck friction parameters.
    pub friction: FrictionParams,
}

impl Default for TruthConfig {
    /// The values of `assets/arm.toml` (their sources are stated there).
    fn default() -> Self {
        Self {
            muscle: MuscleModel::Tondu,
            hysteresis: HysteresisModel::Maxwell,
            pneumatics: PneumaticsModel::Flow,
            stribeck: true,
            tondu: TonduParams {
                area_m2: 1.228913e-3,
                beta: 0.377491,
                epsilon: 1.456,
                rubber_n: 1400.9,
                stretch_n_per_pct: 41.6687,
                stretch_n_per_pct2: 11.6781,
            },
            maxwell: MaxwellParams {
                slip_force_n: 8.0,
                slip_force_floor_n: 1.0,
                reference_pressure_pa: 600_000.0,
                breakaway_m: 5e-4,
            },
            flow: FlowParams {
                band_pa: 20_000.0,
                polytropic: 1.2,
                temperature_k: 293.15,
                radius_m: 0.005,
                braid_angle_deg: 20.0,
                supply_droop_pa_s_kg: 5e6,
                fast: FlowValveParams {
                    fill_conductance_m3_s_pa: 4e-9,
                    vent_conductance_m3_s_pa: 4e-9,
                    critical_ratio: 0.3,
                    tube_volume_m3: 1.3e-6,
                },
                slow: FlowValveParams {
                    fill_conductance_m3_s_pa: 2e-9,
                    vent_conductance_m3_s_pa: 1.2e-9,
                    critical_ratio: 0.3,
                    tube_volume_m3: 3.8e-5,
                },
            },
            friction: FrictionParams {
                coulomb_nm: 0.01,
                static_nm: 0.02,
                stribeck_rad_s: 0.01,
            },
        }
    }
}

fn check(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            format!("sim.truth.{field}"),
            v,
            format!("must be in [{lo}, {hi}]"),
        ))
    }
}

impl TruthConfig {
    /// Checks every parameter against a physically meaningful range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.tondu;
        check("tondu.area_m2", t.area_m2, 1e-6, 1e-1)?;
        check("tondu.beta", t.beta, 1.0 / 3.0, 0.99)?;
        check("tondu.epsilon", t.epsilon, 0.1, 20.0)?;
        check("tondu.rubber_n", t.rubber_n, 0.0, 1e5)?;
        check("tondu.stretch_n_per_pct", t.stretch_n_per_pct, 0.0, 1e4)?;
        check("tondu.stretch_n_per_pct2", t.stretch_n_per_pct2, 0.0, 1e4)?;
        let m = &self.maxwell;
        check("maxwell.slip_force_n", m.slip_force_n, 0.0, 500.0)?;
        check(
            "maxwell.slip_force_floor_n",
            m.slip_force_floor_n,
            0.0,
            500.0,
        )?;
        check(
            "maxwell.reference_pressure_pa",
            m.reference_pressure_pa,
            1e4,
            1e6,
        )?;
        check("maxwell.breakaway_m", m.breakaway_m, 1e-6, 0.01)?;
        let f = &self.flow;
        check("flow.band_pa", f.band_pa, 100.0, 1e6)?;
        check("flow.polytropic", f.polytropic, 1.0, 1.4)?;
        check("flow.temperature_k", f.temperature_k, 200.0, 400.0)?;
        check("flow.radius_m", f.radius_m, 1e-4, 0.1)?;
        check("flow.braid_angle_deg", f.braid_angle_deg, 5.0, 54.0)?;
        check(
            "flow.supply_droop_pa_s_kg",
            f.supply_droop_pa_s_kg,
            0.0,
            1e10,
        )?;
        for (name, v) in [("fast", f.fast), ("slow", f.slow)] {
            check(
                &format!("flow.{name}.fill_conductance_m3_s_pa"),
                v.fill_conductance_m3_s_pa,
                1e-12,
                1e-6,
            )?;
            check(
                &format!("flow.{name}.vent_conductance_m3_s_pa"),
                v.vent_conductance_m3_s_pa,
                1e-12,
                1e-6,
            )?;
            check(
                &format!("flow.{name}.critical_ratio"),
                v.critical_ratio,
                0.0,
                0.99,
            )?;
            check(
                &format!("flow.{name}.tube_volume_m3"),
                v.tube_volume_m3,
                0.0,
                1e-3,
            )?;
        }
        let r = &self.friction;
        check("friction.coulomb_nm", r.coulomb_nm, 0.0, 10.0)?;
        check("friction.static_nm", r.static_nm, r.coulomb_nm, 10.0)?;
        check("friction.stribeck_rad_s", r.stribeck_rad_s, 1e-4, 10.0)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
