//! The nominal arm model as the controllers and the simulator see it: masses and gravity load,
//! joint torque from muscle pressures, feed-forward pressure pairs, the gain-schedule slopes and
//! the current joint limits. A façade over `masses`, `muscle`, `joint` and `limits`, so the
//! controller and the plant depend on one small interface.

use arrayvec::ArrayVec;
use nalgebra::Vector2;
use thiserror::Error;

use crate::config::ArmConfig;
use crate::kinematics::Chain;
use crate::sim::dynamics::Bodies;
use crate::{JointVec, MAX_JOINTS};

mod standin;

/// Why the nominal model could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// The config does not describe a usable arm.
    #[error("arm model: {0}")]
    Config(String),
}

/// Load-dependent limits per joint, `[lo, hi]` rad.
pub type LimitPairs = ArrayVec<[f64; 2], MAX_JOINTS>;

/// The arm's nominal model.
#[derive(Debug, Clone)]
pub struct NominalModel {
    chain: Chain,
    inner: standin::Model,
}

impl NominalModel {
    /// Builds the model of `cfg`.
    pub fn from_config(cfg: &ArmConfig) -> Result<Self, ModelError> {
        let chain = cfg.chain().map_err(|e| ModelError::Config(e.to_string()))?;
        let inner = standin::Model::from_config(cfg, &chain)?;
        Ok(Self { chain, inner })
    }

    /// The kinematic chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Number of joints.
    pub fn n(&self) -> usize {
        self.chain.n()
    }

    /// Highest working pressure of a muscle, Pa gauge.
    pub fn p_max_pa(&self) -> f64 {
        self.inner.p_max_pa()
    }

    /// Nominal inertial data of the bodies (rod-like segments).
    pub fn bodies(&self) -> Bodies {
        let mass = self.inner.segment_mass_kg();
        Bodies {
            inertia_kg_m2: mass
                .iter()
                .zip(self.chain.link_m())
                .map(|(&m, &l)| Bodies::rod_inertia_kg_m2(m, l))
                .collect(),
            mass_kg: mass,
            com_fraction: self.inner.com_fraction(),
            payload_kg: self.inner.payload_kg(),
            gravity_m_s2: self.inner.gravity_m_s2(),
        }
    }

    /// τ_req(q): the torque the muscles must supply to hold the arm at q, N·m (DESIGN.md §2.2).
    pub fn gravity_torque_nm(&self, q_rad: &[f64]) -> JointVec {
        self.inner.gravity_torque_nm(&self.chain, q_rad)
    }

    /// Net muscle torque of joint `joint` (0-based) at angle θ and pressures `[p1, p2]`, N·m.
    pub fn joint_torque_nm(&self, joint: usize, theta_rad: f64, pressure_pa: [f64; 2]) -> f64 {
        self.inner.torque_nm(joint, theta_rad, pressure_pa)
    }

    /// Lever arms `[d(θ), d(−θ)]` of the two muscles, m.
    pub fn lever_arms_m(&self, joint: usize, theta_rad: f64) -> [f64; 2] {
        self.inner.lever_arms_m(joint, theta_rad)
    }

    /// The minimal-pressure pair that gives torque `torque_nm` at θ (the feed-forward), or `None`
    /// where no pair in the working area does.
    pub fn pressures_for_torque(
        &self,
        joint: usize,
        theta_rad: f64,
        torque_nm: f64,
    ) -> Option<[f64; 2]> {
        self.inner.pressures_for_torque(joint, theta_rad, torque_nm)
    }

    /// Gain-schedule slopes at the working point (θ, pressures), Pa/rad, both ≥ 0:
    /// `[contracting, stretching]` for a move towards +θ: how much muscle 1 must rise, or muscle 2
    /// fall, each alone, to move the torque balance by one radian (−∂τ/∂θ over ∂τ/∂P_m on the
    /// torque surface). The contracting muscle needs more than the stretching one (section V).
    pub fn slopes_pa_per_rad(
        &self,
        joint: usize,
        theta_rad: f64,
        pressure_pa: [f64; 2],
    ) -> [f64; 2] {
        const DTH: f64 = 1e-4;
        const DP: f64 = 1_000.0;
        let [p1, p2] = pressure_pa;
        let tau = |th: f64, a: f64, b: f64| self.joint_torque_nm(joint, th, [a, b]);
        let dtau_dth = (tau(theta_rad + DTH, p1, p2) - tau(theta_rad - DTH, p1, p2)) / (2.0 * DTH);
        let dtau_dp1 = (tau(theta_rad, p1 + DP, p2) - tau(theta_rad, p1, p2)) / DP;
        let dtau_dp2 = (tau(theta_rad, p1, p2) - tau(theta_rad, p1, p2 + DP)) / DP;
        let stiffness = (-dtau_dth).max(1e-3);
        // A slack muscle has no authority (∂τ/∂P ≈ 0): cap the slope at a full working range per
        // 10° so the scheduled gain stays finite.
        let cap = self.p_max_pa() / 10f64.to_radians();
        [
            (stiffness / dtau_dp1.max(1e-12)).min(cap),
            (stiffness / dtau_dp2.max(1e-12)).min(cap),
        ]
    }

    /// Current joint limits at q, `[lo, hi]` rad per joint.
    pub fn limits_rad(&self, q_rad: &[f64]) -> LimitPairs {
        self.inner.limits_rad(&self.chain, q_rad)
    }

    /// Gravity vector in the base frame, m/s².
    pub fn gravity_m_s2(&self) -> Vector2<f64> {
        self.inner.gravity_m_s2()
    }
}
