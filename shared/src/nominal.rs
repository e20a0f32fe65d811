//! The nominal arm model as the controllers and the simulator see it: masses and gravity load,
//! joint torque from muscle pressures, feed-forward pressure pairs, the gain-schedule slopes and
//! the current joint limits. A façade over `masses`, `joint` and `limits`, so the controllers and
//! the plant depend on one small interface.
//!
//! The feed-forward pair and the limits are those of [`crate::limits::LoadLimits`] (minimal
//! pressure with the configured pretension); the slopes are computed here from the same surface.

use std::sync::Arc;

use thiserror::Error;

use crate::JointVec;
use crate::config::ArmConfig;
use crate::dynamics::Bodies;
use crate::ik::limit_fn::LimitFn;
use crate::joint::JointModel;
use crate::kinematics::Chain;
use crate::limits::{LimitError, LoadLimits, symmetric_limit_rad};
use crate::masses::MassModel;

/// Why the nominal model could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// The config does not describe a usable arm.
    #[error("arm model: {0}")]
    Config(#[from] crate::config::ConfigError),
}

pub use crate::limits::LimitPairs;

/// One joint's working point at a reference, as the feed-forward controllers linearise about
/// it ([`NominalModel::holding_points`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldingPoint {
    /// The gravity torque the joint must hold there, τ_req,i(q), N·m.
    pub torque_nm: f64,
    /// How that torque grows as the joint turns, ∂τ_req,i/∂q_i, N·m/rad.
    pub gravity_stiffness_nm_per_rad: f64,
    /// The feed-forward pair that holds `torque_nm` at q_i
    /// ([`NominalModel::pressures_for_torque`]), or the bias pair
    /// ([`NominalModel::bias_pair_pa`]) where none does, Pa.
    pub ff_pa: [f64; 2],
}

/// The arm's nominal model.
#[derive(Debug, Clone)]
pub struct NominalModel {
    chain: Chain,
    masses: MassModel,
    joint: JointModel,
    // Shared: a clone (one per controller, the planner) does not copy or refit it.
    limits: Arc<LoadLimits>,
    qmax_rad: JointVec,
    margin_rad: f64,
}

impl NominalModel {
    /// Builds the model of `cfg`.
    pub fn from_config(cfg: &ArmConfig) -> Result<Self, ModelError> {
        Ok(Self {
            chain: cfg.chain()?,
            masses: MassModel::from_config(cfg)?,
            joint: JointModel::from_config(cfg)?,
            limits: Arc::new(LoadLimits::from_config(cfg)?),
            qmax_rad: cfg.qmax_rad(),
            margin_rad: cfg.control.reference_margin_deg.to_radians(),
        })
    }

    /// The kinematic chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Number of joints.
    pub fn n(&self) -> usize {
        self.chain.n()
    }

    /// The joint model (every joint has the same muscles and geometry).
    pub fn joint(&self) -> &JointModel {
        &self.joint
    }

    /// Highest working pressure of a muscle, Pa gauge.
    pub fn p_max_pa(&self) -> f64 {
        self.joint.muscle().p_max_pa()
    }

    /// Nominal inertial data of the bodies.
    pub fn bodies(&self) -> Bodies {
        Bodies {
            mass_kg: self.masses.segment_mass_kg().iter().copied().collect(),
            com_fraction: self.masses.com_fraction().iter().copied().collect(),
            inertia_kg_m2: self
                .masses
                .inertia_about_com_kg_m2()
                .iter()
                .copied()
                .collect(),
            payload_kg: self.masses.payload_kg(),
            gravity_m_s2: self.masses.gravity_m_s2(),
        }
    }

    /// τ_req(q): the torque the muscles must supply to hold the arm at q, N·m (docs/design.md §2.2).
    pub fn gravity_torque_nm(&self, q_rad: &[f64]) -> JointVec {
        self.masses.gravity_torque_nm(&self.chain, q_rad)
    }

    /// Net muscle torque of a joint at angle θ and pressures `[p1, p2]`, N·m.
    #[inline]
    pub fn joint_torque_nm(&self, _joint: usize, theta_rad: f64, pressure_pa: [f64; 2]) -> f64 {
        self.joint.torque_nm(theta_rad, pressure_pa)
    }

    /// Lever arms `[d(θ), d(−θ)]` of the two muscles, m.
    #[inline]
    pub fn lever_arms_m(&self, _joint: usize, theta_rad: f64) -> [f64; 2] {
        self.joint.lever_arms_m(theta_rad)
    }

    /// The minimal-pressure pair that gives torque `torque_nm` at θ (the feed-forward), or `None`
    /// where no pair in the working area does. One muscle stays at the pretension floor, the
    /// other supplies the rest.
    pub fn pressures_for_torque(
        &self,
        joint: usize,
        theta_rad: f64,
        torque_nm: f64,
    ) -> Option<[f64; 2]> {
        self.limits
            .pressures_for_torque(joint, theta_rad, torque_nm)
            .ok()
    }

    /// Half the working pressure in each muscle, Pa: the pair a controller falls back to where no
    /// feed-forward pair holds the load.
    pub fn bias_pair_pa(&self) -> [f64; 2] {
        let bias = 0.5 * self.p_max_pa();
        [bias, bias]
    }

    /// Per joint, the working point at q: the gravity load, its growth with the joint's angle and
    /// the feed-forward pair that holds it (the bias pair where none does). The paper's and the
    /// proposed controller both schedule about it.
    pub fn holding_points(
        &self,
        q_rad: &[f64],
    ) -> arrayvec::ArrayVec<HoldingPoint, { crate::MAX_JOINTS }> {
        let tau = self.gravity_torque_nm(q_rad);
        let gravity_k = self.gravity_stiffness_nm_per_rad(q_rad);
        (0..self.n())
            .map(|i| HoldingPoint {
                torque_nm: tau[i],
                gravity_stiffness_nm_per_rad: gravity_k[i],
                ff_pa: self
                    .pressures_for_torque(i, q_rad[i], tau[i])
                    .unwrap_or(self.bias_pair_pa()),
            })
            .collect()
    }

    /// Each muscle's floor at θ, `[P_1, P_2]` in Pa: the least pressure that keeps it taut at the
    /// pretension (below it the muscle goes slack and has no authority), or `None` where it
    /// cannot be kept taut within p_max.
    pub fn floor_pressures_pa(&self, joint: usize, theta_rad: f64) -> Option<[f64; 2]> {
        self.limits.surface(joint).floor_pressures_pa(theta_rad)
    }

    /// (τ_min, τ_max) the muscles of joint `joint` can give at θ within the working pressures,
    /// N·m (an empty span where a muscle cannot be kept taut).
    pub fn torque_span_nm(&self, joint: usize, theta_rad: f64) -> (f64, f64) {
        self.limits.surface(joint).torque_span_nm(theta_rad)
    }

    /// ∂τ_req,i/∂q_i at q: how the gravity load of each joint changes as it turns, N·m/rad
    /// (negative for an upright arm: gravity helps it lean further).
    pub fn gravity_stiffness_nm_per_rad(&self, q_rad: &[f64]) -> JointVec {
        let jac = self.masses.gravity_torque_jacobian(&self.chain, q_rad);
        (0..self.n()).map(|i| jac[(i, i)]).collect()
    }

    /// ∂τ_req/∂q at q, the whole matrix (symmetric): how each joint's gravity load changes as
    /// any joint turns, N·m/rad (top-left n × n block).
    pub fn gravity_jacobian(&self, q_rad: &[f64]) -> crate::kinematics::JointMatrix {
        self.masses.gravity_torque_jacobian(&self.chain, q_rad)
    }

    /// The joint's net stiffness about its equilibrium at the working point (θ, pressures),
    /// N·m/rad: the muscles' own −∂τ/∂θ plus the growth of the gravity load
    /// `gravity_stiffness_nm_per_rad` (negative for an upright arm). Kept at ≥ ¼ of the muscles'
    /// own, so a joint whose load almost cancels its stiffness does not lose all its gain.
    pub fn net_stiffness_nm_per_rad(
        &self,
        joint: usize,
        theta_rad: f64,
        pressure_pa: [f64; 2],
        gravity_stiffness_nm_per_rad: f64,
    ) -> f64 {
        const DTH: f64 = 1e-4;
        let tau = |th: f64| self.joint_torque_nm(joint, th, pressure_pa);
        let dtau_dth = (tau(theta_rad + DTH) - tau(theta_rad - DTH)) / (2.0 * DTH);
        (-dtau_dth + gravity_stiffness_nm_per_rad)
            .max(-0.25 * dtau_dth)
            .max(1e-3)
    }

    /// Gain-schedule slopes at the working point (θ, pressures), Pa/rad, both ≥ 0,
    /// `[muscle 1, muscle 2]`: how much muscle 1 must rise, or muscle 2 fall, each alone, to move
    /// the joint's equilibrium by one radian towards +θ against its net stiffness
    /// ([`NominalModel::net_stiffness_nm_per_rad`]), i.e. (−∂τ/∂θ + ∂τ_req/∂θ) / |∂τ/∂P_m| on the
    /// torque surface. Which muscle contracts depends on the direction; the two differ away from
    /// θ = 0 (section V).
    pub fn slopes_pa_per_rad(
        &self,
        joint: usize,
        theta_rad: f64,
        pressure_pa: [f64; 2],
        gravity_stiffness_nm_per_rad: f64,
    ) -> [f64; 2] {
        const DP: f64 = 1_000.0;
        let [p1, p2] = pressure_pa;
        let tau = |a: f64, b: f64| self.joint_torque_nm(joint, theta_rad, [a, b]);
        let dtau_dp1 = (tau(p1 + DP, p2) - tau(p1, p2)) / DP;
        let dtau_dp2 = (tau(p1, p2) - tau(p1, p2 + DP)) / DP;
        let stiffness = self.net_stiffness_nm_per_rad(
            joint,
            theta_rad,
            pressure_pa,
            gravity_stiffness_nm_per_rad,
        );
        // A slack muscle has no authority (∂τ/∂P ≈ 0): cap the slope at the full working range
        // per 10° so the scheduled gain stays finite.
        let cap = self.p_max_pa() / 10f64.to_radians();
        [
            (stiffness / dtau_dp1.max(1e-12)).min(cap),
            (stiffness / dtau_dp2.max(1e-12)).min(cap),
        ]
    }

    /// The nominal mass matrix M(q), kg·m² (the top-left n × n block; the rest is zero).
    pub fn mass_matrix(&self, q_rad: &[f64]) -> crate::kinematics::JointMatrix {
        let zeros: JointVec = std::iter::repeat_n(0.0, self.n()).collect();
        crate::dynamics::terms(&self.chain, &self.bodies(), q_rad, &zeros).mass
    }

    /// **The current limits** at q, `[−q_max,i, q_max,i]` rad per joint: the symmetric
    /// load-dependent limit of the torque each joint needs at q, q_max,i = min(−θ_lo, θ_hi) of
    /// its feasible interval (eq. 17; [`LoadLimits::limits_rad`] gives the interval), inside the
    /// fixed design range ±q_max (`limits.qmax_deg`), less `control.reference_margin_deg` (never
    /// below 0): the margin keeps some torque in hand at every pose a motion may reach. An error
    /// names the joint where the muscles cannot hold q at all or the interval excludes 0. The one
    /// definition: the IK and the reachable workspace (through [`LimitFn`]), the planner, the
    /// trajectory checks, the payload check and the controllers' clamp all call it, so a goal
    /// the IK accepts is one the controllers track.
    pub fn current_limits_rad(&self, q_rad: &[f64]) -> Result<LimitPairs, LimitError> {
        let tau = self.limits.torques_nm(&self.chain, q_rad)?;
        tau.iter()
            .zip(&self.qmax_rad)
            .enumerate()
            .map(|(i, (&torque_nm, cap))| {
                let interval = self.limits.limit_for_torque_rad(i, torque_nm)?;
                let m = symmetric_limit_rad(i, torque_nm, interval)?.min(*cap);
                let m = (m - self.margin_rad).max(0.0);
                Ok([-m, m])
            })
            .collect()
    }

    /// [`NominalModel::current_limits_rad`], or the fixed design range where the arm cannot be
    /// held at q at all (for display and clamping; a caller that commits to a pose checks with
    /// `current_limits_rad`).
    pub fn limits_rad(&self, q_rad: &[f64]) -> LimitPairs {
        self.current_limits_rad(q_rad)
            .unwrap_or_else(|_| self.design_limits_rad())
    }

    /// The fixed design range ±q_max per joint, rad.
    pub fn design_limits_rad(&self) -> LimitPairs {
        self.qmax_rad.iter().map(|&m| [-m, m]).collect()
    }
}

/// The IK's q_max(q): the upper ends of [`NominalModel::current_limits_rad`] (symmetric), so the
/// IK and the workspace honour exactly the limits motion is checked against.
impl LimitFn for NominalModel {
    fn qmax_rad(&self, q_rad: &[f64]) -> Option<JointVec> {
        let pairs = self.current_limits_rad(q_rad).ok()?;
        pairs
            .iter()
            .map(|[_, hi]| (*hi > 0.0).then_some(*hi))
            .collect()
    }

    /// The values exactly as [`LimitFn::qmax_rad`]; the Jacobian from the fit of the symmetric
    /// limit in |τ| ([`LoadLimits::qmax_with_jacobian`], the same quantity up to the fit error),
    /// 0 in the rows where the fixed ±q_max is the tighter limit.
    fn qmax_with_jacobian(
        &self,
        q_rad: &[f64],
    ) -> Option<(JointVec, crate::kinematics::JointMatrix)> {
        let m = self.qmax_rad(q_rad)?;
        let (xi, mut jac) = self.limits.qmax_with_jacobian(&self.chain, q_rad).ok()?;
        for (i, (x, cap)) in xi.iter().zip(&self.qmax_rad).enumerate() {
            if cap < x {
                for j in 0..q_rad.len() {
                    jac[(i, j)] = 0.0;
                }
            }
        }
        Some((m, jac))
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    use super::*;

    /// A pose the muscles hold (IK, workspace) is exactly one the limit checks (payload change,
    /// planner, trajectories) accept, under several payloads; and the sample holds poses where
    /// the feasible intervals alone would have said otherwise, so the agreement is not vacuous.
    #[test]
    fn the_limits_the_ik_honours_are_the_limits_every_check_uses() {
        let mut rng = StdRng::seed_from_u64(15);
        let mut only_asymmetric = 0;
        for payload_kg in [0.0, 0.2, 0.4] {
            let mut cfg = ArmConfig::builtin().unwrap();
            cfg.masses.payload_kg = payload_kg;
            let model = NominalModel::from_config(&cfg).unwrap();
            let design = model.design_limits_rad();
            for _ in 0..3000 {
                let q: JointVec = design
                    .iter()
                    .map(|[_, m]| (2.0 * rng.random::<f64>() - 1.0) * m)
                    .collect();
                let checked = model
                    .current_limits_rad(&q)
                    .is_ok_and(|l| q.iter().zip(&l).all(|(q, [lo, hi])| (lo..=hi).contains(&q)));
                let ik = LimitFn::qmax_rad(&model, &q)
                    .is_some_and(|m| q.iter().zip(&m).all(|(q, m)| q.abs() <= *m));
                assert_eq!(checked, ik, "{payload_kg} kg at {q:?}");
                let in_intervals = model.limits.limits_rad(&model.chain, &q).is_ok_and(|l| {
                    q.iter()
                        .zip(&l)
                        .zip(&design)
                        .all(|((q, [lo, hi]), [_, m])| (lo.max(-m)..=hi.min(*m)).contains(q))
                });
                assert!(!checked || in_intervals, "{payload_kg} kg at {q:?}");
                only_asymmetric += usize::from(in_intervals && !checked);
            }
        }
        assert!(only_asymmetric > 0, "no pose told the definitions apart");
    }

    /// Where the arm cannot be held, the error names the joint.
    #[test]
    fn an_unholdable_pose_is_an_error_naming_its_joint() {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.masses.payload_kg = crate::limits::max_payload_kg(&cfg, 50.0) * 4.0;
        let model = NominalModel::from_config(&cfg).unwrap();
        let leaning: JointVec = std::iter::repeat_n(0.5, model.n()).collect();
        let e = model.current_limits_rad(&leaning).unwrap_err();
        assert!(e.to_string().contains("joint "), "{e}");
    }
}
