//! Controller gains as `[control.baseline]`, `[control.paper]` and `[control.proposed]` of
//! `assets/arm.toml` hold them (tuned by `pneumarm tune`, see docs/control.md).

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// One value per joint, or one value for every joint: in TOML a number or a list.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJoint {
    values: [f64; crate::MAX_JOINTS],
    len: usize,
}

impl PerJoint {
    /// The same value for every joint.
    pub fn all(v: f64) -> Self {
        Self {
            values: [v; crate::MAX_JOINTS],
            len: 1,
        }
    }

    /// One value per joint (at most `MAX_JOINTS`; more are cut off).
    pub fn each(values: &[f64]) -> Self {
        let mut out = Self::all(0.0);
        out.len = values.len().clamp(1, crate::MAX_JOINTS);
        for (o, v) in out.values.iter_mut().zip(values) {
            *o = *v;
        }
        out
    }

    /// Joint `i`'s value (a single value serves every joint; a list too short repeats its
    /// last entry, which the config check rules out).
    pub fn get(&self, i: usize) -> f64 {
        self.values[i.min(self.len - 1)]
    }

    /// The values as given.
    pub fn values(&self) -> &[f64] {
        &self.values[..self.len]
    }

    /// Whether this is one value for every joint.
    pub fn is_single(&self) -> bool {
        self.len == 1
    }
}

/// How [`PerJoint`] is written: a number or a list of numbers.
#[derive(Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(untagged)]
enum PerJointRepr {
    One(f64),
    Each(Vec<f64>),
}

impl Serialize for PerJoint {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.is_single() {
            PerJointRepr::One(self.values[0]).serialize(s)
        } else {
            PerJointRepr::Each(self.values().to_vec()).serialize(s)
        }
    }
}

impl<'de> Deserialize<'de> for PerJoint {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match PerJointRepr::deserialize(d)? {
            PerJointRepr::One(v) => Ok(Self::all(v)),
            PerJointRepr::Each(v) if (1..=crate::MAX_JOINTS).contains(&v.len()) => {
                Ok(Self::each(&v))
            }
            PerJointRepr::Each(v) => Err(serde::de::Error::custom(format!(
                "{} values: give one number or 1 to {} (one per joint)",
                v.len(),
                crate::MAX_JOINTS
            ))),
        }
    }
}

#[cfg(feature = "schema")]
impl schemars::JsonSchema for PerJoint {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "PerJoint".into()
    }
    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        PerJointRepr::json_schema(generator)
    }
}

/// Gains of the biased complementary PI (section V's comparison), per joint: each a number (the
/// same on every joint) or a list with one value per joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct BaselineGains {
    /// Proportional gain, Pa per rad of error.
    pub kp_pa_per_rad: PerJoint,
    /// Integral gain, Pa per rad·s of error.
    pub ki_pa_per_rad_s: PerJoint,
    /// Rate feedback on the measured joint rate, Pa per rad/s (damps the light muscle joint).
    #[serde(default = "zero_per_joint")]
    pub kd_pa_per_rad_s: PerJoint,
}

fn zero_per_joint() -> PerJoint {
    PerJoint::all(0.0)
}

impl Default for BaselineGains {
    fn default() -> Self {
        Self {
            kp_pa_per_rad: PerJoint::all(1.0e5),
            ki_pa_per_rad_s: PerJoint::all(1.0e5),
            kd_pa_per_rad_s: PerJoint::all(2.0e3),
        }
    }
}

impl BaselineGains {
    /// Joint `i`'s (k_p, k_i, k_d).
    pub fn joint(&self, i: usize) -> [f64; 3] {
        [
            self.kp_pa_per_rad.get(i),
            self.ki_pa_per_rad_s.get(i),
            self.kd_pa_per_rad_s.get(i),
        ]
    }

    /// These gains with joint `i`'s replaced by `g` (k_p, k_i, k_d) for an arm of `n` joints
    /// (a single value becomes one per joint).
    pub fn with_joint(&self, n: usize, i: usize, g: [f64; 3]) -> Self {
        let set = |pj: &PerJoint, v: f64| {
            let mut each: Vec<f64> = (0..n).map(|j| pj.get(j)).collect();
            each[i] = v;
            PerJoint::each(&each)
        };
        Self {
            kp_pa_per_rad: set(&self.kp_pa_per_rad, g[0]),
            ki_pa_per_rad_s: set(&self.ki_pa_per_rad_s, g[1]),
            kd_pa_per_rad_s: set(&self.kd_pa_per_rad_s, g[2]),
        }
    }
}

/// Gains of the paper's controller (Fig. 10): one PI for every joint, in angle units, its output
/// an equilibrium shift that the scheduled slopes turn into pressures (so one set serves every
/// joint, as the paper argues).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PaperGains {
    /// Proportional gain, rad of equilibrium shift per rad of error.
    pub kp: f64,
    /// Integral gain, rad of equilibrium shift per rad·s of error.
    pub ki_per_s: f64,
}

impl Default for PaperGains {
    fn default() -> Self {
        Self {
            kp: 0.5,
            ki_per_s: 5.0,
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
    /// Share of the nominal pressure hysteresis the inverse compensates, 0-1 (1: the nominal
    /// play operator's whole band; a muscle whose hysteresis is not that operator is served
    /// better by less).
    #[serde(default = "full_share")]
    pub hysteresis_share: f64,
    /// Share of the valves' lag (`[sim.fast]` / `[sim.slow]`, measured on 1 bar steps) the
    /// predictor assumes, 0.05-1: a proportional regulator closes a small pressure error
    /// faster than it completes a large step, and the hold is a loop of small errors
    /// (docs/control.md, "Valve lag"). The bandwidth stays in units of the measured lag.
    #[serde(default = "full_share")]
    pub lag_share: f64,
}

fn full_share() -> f64 {
    1.0
}

/// The smallest [`ProposedGains::lag_share`].
pub const MIN_LAG_SHARE: f64 = 0.05;

impl Default for ProposedGains {
    fn default() -> Self {
        Self {
            bandwidth: 0.5,
            damping: 0.7,
            integral: 0.3,
            hysteresis_share: 1.0,
            lag_share: 1.0,
        }
    }
}

/// The three controllers' gains for one valve preset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct GainSet {
    /// Gains of the biased complementary PI.
    #[serde(default)]
    pub baseline: BaselineGains,
    /// Gains of the paper's controller.
    #[serde(default)]
    pub paper: PaperGains,
    /// Gains of the proposed controller.
    #[serde(default)]
    pub proposed: ProposedGains,
}

impl BaselineGains {
    /// Checks every field for an arm of `n` joints (a list has one value per joint).
    pub fn validate(&self, n: usize) -> Result<(), ConfigError> {
        for (name, pj, hi) in [
            ("kp_pa_per_rad", &self.kp_pa_per_rad, 1e9),
            ("ki_pa_per_rad_s", &self.ki_pa_per_rad_s, 1e10),
            ("kd_pa_per_rad_s", &self.kd_pa_per_rad_s, 1e8),
        ] {
            let field = format!("control.baseline.{name}");
            if !pj.is_single() && pj.values().len() != n {
                return Err(ConfigError::invalid(
                    &field,
                    format!("{:?}", pj.values()),
                    format!("give one number or {n} (one per joint)"),
                ));
            }
            for &v in pj.values() {
                check(&field, v, 0.0, hi)?;
            }
        }
        Ok(())
    }
}

impl PaperGains {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check("control.paper.kp", self.kp, 0.0, 100.0)?;
        check("control.paper.ki_per_s", self.ki_per_s, 0.0, 1e4)
    }
}

impl ProposedGains {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check("control.proposed.bandwidth", self.bandwidth, 1e-3, 5.0)?;
        check("control.proposed.damping", self.damping, 0.0, 10.0)?;
        check("control.proposed.integral", self.integral, 0.0, 10.0)?;
        check(
            "control.proposed.hysteresis_share",
            self.hysteresis_share,
            0.0,
            1.0,
        )?;
        check(
            "control.proposed.lag_share",
            self.lag_share,
            MIN_LAG_SHARE,
            1.0,
        )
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
