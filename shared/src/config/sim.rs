//! `[sim]`: the simulated plant's parameters (docs/design.md §2.8), as `assets/arm.toml` states
//! them: valve presets (two side by side so `--valves fast|slow` only picks one), the mismatch of
//! the nominal-structure plant, `[sim.truth]` (the truth plant's structure and parameters, each
//! with its source in `assets/arm.toml`) and `[sim.uncertainty]` (the ranges of drawn plants).
//! The models are in `crate::sim`.

use serde::{Deserialize, Serialize};

use super::ConfigError;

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
    pub truth: TruthConfig,
    /// Ranges of drawn plants (`step-test --plants N`).
    #[serde(default)]
    pub uncertainty: UncertaintyConfig,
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
            angle_resolution_rad: 0.01f64.to_radians(),
            angle_noise_rad: 5e-5,
            pressure_resolution_pa: 100.0,
            pressure_noise_pa: 300.0,
            supply_pa: 700_000.0,
            mismatch: Mismatch::default(),
            truth: TruthConfig::default(),
            uncertainty: UncertaintyConfig::default(),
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
    /// The pressure play-operator stack the proposed controller inverts (`muscle::hysteresis`).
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
    /// The same parameters with the nominal model's own structure: the force fit, the play
    /// operators, dead time plus lag and no Stribeck friction (the second family of plants
    /// the figures and the tuner use, docs/control.md).
    pub fn nominal_structure(&self) -> Self {
        Self {
            muscle: MuscleModel::Fit,
            hysteresis: HysteresisModel::Play,
            pneumatics: PneumaticsModel::Lag,
            stribeck: false,
            ..*self
        }
    }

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

/// `[sim.uncertainty]`: half-widths in % around 1, ranges as `[lo, hi]` factors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct UncertaintyConfig {
    /// Segment mass (and inertia): × 1 ± mass_pct/100.
    pub mass_pct: f64,
    /// Muscle force: × 1 ± force_pct/100.
    pub force_pct: f64,
    /// Valve dead times: × 1 ± delay_pct/100.
    pub delay_pct: f64,
    /// Hysteresis (play offset or Maxwell slip force): × [lo, hi].
    pub hysteresis_scale: [f64; 2],
    /// Joint friction: × [lo, hi].
    pub friction_scale: [f64; 2],
    /// Encoder zero offset: ± angle_offset_deg.
    pub angle_offset_deg: f64,
}

impl Default for UncertaintyConfig {
    fn default() -> Self {
        Self {
            mass_pct: 15.0,
            force_pct: 10.0,
            delay_pct: 30.0,
            hysteresis_scale: [0.5, 2.0],
            friction_scale: [0.5, 2.0],
            angle_offset_deg: 0.2,
        }
    }
}

impl UncertaintyConfig {
    /// Checks every range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, v, hi) in [
            ("mass_pct", self.mass_pct, 90.0),
            ("force_pct", self.force_pct, 90.0),
            ("delay_pct", self.delay_pct, 90.0),
            ("angle_offset_deg", self.angle_offset_deg, 5.0),
        ] {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return Err(ConfigError::invalid(
                    format!("sim.uncertainty.{name}"),
                    v,
                    format!("a half-width: must be in [0, {hi}]"),
                ));
            }
        }
        for (name, [lo, hi]) in [
            ("hysteresis_scale", self.hysteresis_scale),
            ("friction_scale", self.friction_scale),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi && hi <= 10.0) {
                return Err(ConfigError::invalid(
                    format!("sim.uncertainty.{name}"),
                    format!("[{lo}, {hi}]"),
                    "must be [lo, hi] with 0 ≤ lo ≤ hi ≤ 10",
                ));
            }
        }
        Ok(())
    }
}
