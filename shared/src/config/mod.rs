//! `ArmConfig`: the arm as a TOML file describes it (geometry, limits, control, safety), as plain
//! data at the bottom of the crate: one module per section that has types of its own ([`muscle`],
//! [`joint`], [`limits`], [`gains`], [`sim`]; `[control]`, `[safety]`, `[recording]` and
//! `[server]` in private modules whose types are re-exported here), nothing here builds a model.
//! [`ArmConfig::validate`] checks what the data shows by itself (ranges, lengths, finiteness) and
//! names the field and the bad value; what needs a model (a muscle force map, whether the muscles
//! hold the arm) is checked by the models' constructors and by `crate::limits::check_config`,
//! which every loader of a user's file calls after parsing.
//!
//! Per-joint lists take either one value (applied to every joint) or exactly one per joint.

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub mod gains;
pub mod joint;
pub mod limits;
pub mod muscle;
pub mod sim;

mod control;
mod recording;
mod safety;
mod server;

pub use control::{ControlConfig, IN_PROCESS_LATENCY_PERIODS, MotionLimits};
pub use recording::{RecordingCompression, RecordingConfig};
pub use safety::{SafeState, SafetyConfig};
pub use server::ServerConfig;

use crate::kinematics::Chain;
use crate::{JointVec, MAX_JOINTS, MIN_JOINTS};

/// The default arm, `assets/arm.toml`, compiled in.
pub const BUILTIN_ARM_TOML: &str = include_str!("../../../assets/arm.toml");

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_M_S2: f64 = 9.806_65;

/// Why a config was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// Not valid TOML, or a field of the wrong type, or an unknown field.
    #[error("config is not valid: {0}")]
    Parse(String),
    /// A field with a value outside its allowed range.
    #[error("config field `{field}` = {value}: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `chain.pitch_m[3]`.
        field: String,
        /// The rejected value, as written.
        value: String,
        /// What the value must be.
        reason: String,
    },
}

impl ConfigError {
    /// Shorthand for an [`ConfigError::Invalid`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// How the base is fixed in the world; sets gravity in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mounting {
    /// Vertical plane, gravity along −y of the base frame (with base 90° the arm stands up).
    #[default]
    Upright,
    /// Vertical plane, base mounted upside down: gravity along +y of the base frame.
    Hanging,
    /// Horizontal plane: gravity is normal to the plane and exerts no joint torque.
    Horizontal,
}

impl Mounting {
    /// Gravity vector in the base frame (m/s²).
    pub fn gravity_in_base_m_s2(self) -> [f64; 2] {
        match self {
            Mounting::Upright => [0.0, -STANDARD_GRAVITY_M_S2],
            Mounting::Hanging => [0.0, STANDARD_GRAVITY_M_S2],
            Mounting::Horizontal => [0.0, 0.0],
        }
    }
}

/// `[chain]`: the planar chain's geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ChainConfig {
    /// Number of segments (= joints), 2..=12.
    pub segments: usize,
    /// Joint-to-joint pitch per segment, m (one value for all, or one per segment).
    pub pitch_m: Vec<f64>,
    /// Base angle φ_base from +x of the base frame, degrees.
    #[serde(default)]
    pub base_deg: f64,
    /// How the base is mounted.
    #[serde(default)]
    pub mounting: Mounting,
}

impl ChainConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let n = self.segments;
        if !(MIN_JOINTS..=MAX_JOINTS).contains(&n) {
            return Err(ConfigError::invalid(
                "chain.segments",
                n,
                format!("must be in {MIN_JOINTS}..={MAX_JOINTS}"),
            ));
        }
        per_joint("chain.pitch_m", &self.pitch_m, n, positive)?;
        if !self.base_deg.is_finite() {
            return Err(ConfigError::invalid(
                "chain.base_deg",
                self.base_deg,
                "must be finite",
            ));
        }
        Ok(())
    }
}

/// `[limits]`: fixed joint limits (the paper's design range) and the mechanical stops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Symmetric design limit q_max per joint for fixed-limit IK, degrees.
    pub qmax_deg: Vec<f64>,
    /// Mechanical stop per joint, degrees (|q| can never exceed it); ≥ `qmax_deg`.
    pub mechanical_deg: Vec<f64>,
}

impl LimitsConfig {
    /// Checks every field for a chain of `n` joints.
    pub fn validate(&self, n: usize) -> Result<(), ConfigError> {
        let qmax = per_joint("limits.qmax_deg", &self.qmax_deg, n, |v| {
            if v > 0.0 && v < 90.0 {
                Ok(())
            } else {
                Err("must be in (0, 90)".into())
            }
        })?;
        let mech = per_joint("limits.mechanical_deg", &self.mechanical_deg, n, |v| {
            if v > 0.0 && v < 180.0 {
                Ok(())
            } else {
                Err("must be in (0, 180)".into())
            }
        })?;
        for (i, (m, q)) in mech.iter().zip(&qmax).enumerate() {
            if m < q {
                return Err(ConfigError::invalid(
                    format!("limits.mechanical_deg[{}]", i + 1),
                    m,
                    format!("must be ≥ limits.qmax_deg[{}] = {q}", i + 1),
                ));
            }
        }
        Ok(())
    }
}

/// `[masses]`: what the muscles must hold (docs/design.md §2.2); read by [`crate::masses::MassModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MassesConfig {
    /// Mass per segment (link, both muscles, fittings, valve block), kg.
    pub segment_kg: Vec<f64>,
    /// Centre of mass of each segment as a fraction of its pitch from its joint, in [0, 1].
    pub com_fraction: Vec<f64>,
    /// Rotational inertia of each segment about its centre of mass, kg·m²; default: a slender rod.
    #[serde(default)]
    pub inertia_kg_m2: Option<Vec<f64>>,
    /// Point mass at the tool, kg.
    #[serde(default)]
    pub payload_kg: f64,
}

/// The whole arm, as loaded from TOML and validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Geometry.
    pub chain: ChainConfig,
    /// Fixed limits and mechanical stops.
    pub limits: LimitsConfig,
    /// Segment masses and payload.
    pub masses: MassesConfig,
    /// The muscle every joint uses.
    pub muscle: muscle::MuscleConfig,
    /// The attachment geometry every joint shares.
    pub joint: joint::JointConfig,
    /// Pressure-pair and load-dependent limit settings.
    pub load_limits: limits::LoadLimitsConfig,
    /// Control loop.
    #[serde(default)]
    pub control: ControlConfig,
    /// Supervisor.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Plant simulation.
    #[serde(default)]
    pub sim: sim::SimConfig,
    /// MCAP recordings.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// The HTTP side.
    #[serde(default)]
    pub server: ServerConfig,
}

/// Expands a per-joint list (one value for all, or one per joint) and checks every value.
pub fn per_joint(
    field: &str,
    values: &[f64],
    n: usize,
    check: impl Fn(f64) -> Result<(), String>,
) -> Result<JointVec, ConfigError> {
    let out: JointVec = match values.len() {
        1 => std::iter::repeat_n(values[0], n).collect(),
        len if len == n => values.iter().copied().collect(),
        len => {
            return Err(ConfigError::invalid(
                field,
                format!("{len} values"),
                format!("give one value or one per joint ({n})"),
            ));
        }
    };
    for (i, &v) in out.iter().enumerate() {
        if !v.is_finite() {
            return Err(ConfigError::invalid(
                format!("{field}[{}]", i + 1),
                v,
                "must be finite",
            ));
        }
        check(v)
            .map_err(|reason| ConfigError::invalid(format!("{field}[{}]", i + 1), v, reason))?;
    }
    Ok(out)
}

fn positive(v: f64) -> Result<(), String> {
    if v > 0.0 {
        Ok(())
    } else {
        Err("must be > 0".into())
    }
}

impl ArmConfig {
    /// The built-in default arm.
    pub fn builtin() -> Result<Self, ConfigError> {
        Self::from_toml_str(BUILTIN_ARM_TOML)
    }

    /// Parses and validates a TOML document.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: ArmConfig = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field that the data alone can check, section by section; the first problem
    /// found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.chain.validate()?;
        self.limits.validate(self.n())?;
        self.control.validate(self.n())?;
        self.safety.validate()?;
        self.recording.validate()?;
        self.server.validate()?;
        self.sim.validate()
    }

    /// Number of joints.
    pub fn n(&self) -> usize {
        self.chain.segments
    }

    /// The kinematic chain. Infallible after [`ArmConfig::validate`].
    pub fn chain(&self) -> Result<Chain, ConfigError> {
        let pitch = per_joint("chain.pitch_m", &self.chain.pitch_m, self.n(), positive)?;
        Chain::new(&pitch, self.chain.base_deg.to_radians())
            .map_err(|e| ConfigError::invalid("chain", "", e.to_string()))
    }

    /// Fixed symmetric limits q_max per joint, rad.
    pub fn qmax_rad(&self) -> JointVec {
        self.expand(&self.limits.qmax_deg)
            .iter()
            .map(|d| d.to_radians())
            .collect()
    }

    /// Mechanical stops per joint, rad.
    pub fn mechanical_rad(&self) -> JointVec {
        self.expand(&self.limits.mechanical_deg)
            .iter()
            .map(|d| d.to_radians())
            .collect()
    }

    fn expand(&self, values: &[f64]) -> JointVec {
        let n = self.n();
        if values.len() == 1 {
            std::iter::repeat_n(values[0], n).collect()
        } else {
            values.iter().copied().take(n).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_loads() {
        let cfg = ArmConfig::builtin().unwrap();
        assert_eq!(cfg.n(), 6);
        assert_eq!(cfg.chain().unwrap().n(), 6);
        assert_eq!(cfg.qmax_rad().len(), 6);
    }

    fn with(edit: impl Fn(&mut ArmConfig)) -> Result<(), ConfigError> {
        let mut cfg = ArmConfig::builtin().unwrap();
        edit(&mut cfg);
        cfg.validate()
    }

    #[test]
    fn errors_name_field_and_value() {
        let e = with(|c| c.chain.pitch_m = vec![0.1, 0.1, -0.2, 0.1, 0.1, 0.1]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "config field `chain.pitch_m[3]` = -0.2: must be > 0"
        );
        let e = with(|c| c.chain.segments = 13).unwrap_err();
        assert!(e.to_string().contains("chain.segments` = 13"), "{e}");
        let e = with(|c| c.limits.qmax_deg = vec![30.0, 30.0]).unwrap_err();
        assert!(e.to_string().contains("limits.qmax_deg` = 2 values"), "{e}");
        let e = with(|c| c.limits.mechanical_deg = vec![10.0]).unwrap_err();
        assert!(e.to_string().contains("limits.mechanical_deg[1]"), "{e}");
        // The spin window must leave part of the 2 ms period to sleep in.
        let e = with(|c| c.control.spin_us = 2000.0).unwrap_err();
        assert!(e.to_string().contains("control.spin_us` = 2000"), "{e}");
        assert!(with(|c| c.control.spin_us = f64::NAN).is_err());
        assert!(with(|c| c.control.sleep_slice_us = -1.0).is_err());
        assert!(with(|c| c.control.spin_us = 0.0).is_ok());
        let e = with(|c| c.control.cpu_latency_qos_us = 1 << 40).unwrap_err();
        assert!(e.to_string().contains("control.cpu_latency_qos_us"), "{e}");
        assert!(with(|c| c.control.cpu_latency_qos_us = -1).is_ok());
        let e = with(|c| c.control.motion.max_velocity_rad_s = 0.0).unwrap_err();
        assert!(
            e.to_string()
                .contains("control.motion.max_velocity_rad_s` = 0"),
            "{e}"
        );
        assert!(with(|c| c.control.motion.max_acceleration_rad_s2 = f64::INFINITY).is_err());
        assert!(with(|c| c.control.io_latency_periods = -0.5).is_err());
        assert!(with(|c| c.control.io_latency_periods = f64::NAN).is_err());
        let text =
            BUILTIN_ARM_TOML.replace("max_velocity_rad_s = 0.5", "max_velocity_rad_s = 1.25");
        let faster = ArmConfig::from_toml_str(&text).unwrap();
        assert_eq!(faster.control.motion.max_velocity_rad_s, 1.25);
        let mut off = ControlConfig::default();
        assert_eq!(off.cpu_latency_qos(), Some(0), "the default polls");
        off.cpu_latency_qos_us = -1;
        assert_eq!(off.cpu_latency_qos(), None);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text = BUILTIN_ARM_TOML.replace("[chain]", "[chain]\nsegmnets = 3");
        assert!(
            matches!(ArmConfig::from_toml_str(&text), Err(ConfigError::Parse(m)) if m.contains("segmnets"))
        );
    }
}
