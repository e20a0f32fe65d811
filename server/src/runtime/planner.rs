//! Planning off the loop thread: IK for end-effector goals, limit checks for joint goals, move
//! durations from the speed limits. The loop receives finished plans ([`Plan`]).
//!
//! Seams: [`IkSolver`] is [`KktIk`] (`pneumarm::ik`'s KKT Newton with the barrier cost, made
//! self-consistent with the load-dependent limits by tightening q_max and re-solving; falls back to
//! [`StandInIk`], damped least squares, when Newton does not converge) and [`Planner::limits_rad`]
//! (`pneumarm::limits::LoadLimits` at the pose, inside the fixed ±q_max). When the adaptive
//! (continuation) solver of eq. 18 lands, it replaces the tightening loop in [`KktIk::solve`].

use std::sync::{Arc, Mutex};

use arrayvec::ArrayVec;
use nalgebra::Vector2;
use pneumarm::config::ArmConfig;
use pneumarm::ik::{self, IkError};
use pneumarm::kinematics::Chain;
use pneumarm::limits::LoadLimits;
use pneumarm::{JointVec, MAX_JOINTS};

use super::trajectory::{MAX_DURATION_S, min_duration_s};

/// One `[lo, hi]` pair per joint, rad.
pub type LimitVec = ArrayVec<[f64; 2], MAX_JOINTS>;

/// An IK answer.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint angles, rad.
    pub q_rad: JointVec,
    /// Iterations used.
    pub iterations: u32,
}

/// Why IK gave no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkFailure {
    /// The target is outside the workspace within the limits.
    #[error("target is unreachable; closest reachable point ({:.4}, {:.4}) m", closest_m[0], closest_m[1])]
    Unreachable {
        /// Closest reachable tool position, m.
        closest_m: [f64; 2],
    },
    /// The solver failed for another reason.
    #[error("ik failed: {0}")]
    Failed(String),
}

/// The IK seam: target in the base frame, seed joint vector, solution within the limits.
pub trait IkSolver: Send + Sync {
    /// Solves for `target_m` starting from `seed_rad`.
    fn solve(&self, target_m: [f64; 2], seed_rad: &[f64]) -> Result<IkSolution, IkFailure>;
}

/// Stand-in IK: damped least squares with an active set on the fixed limits, a small null-space
/// pull towards q = 0, and restarts from bent seeds (the straight chain is singular).
#[derive(Debug, Clone)]
pub struct StandInIk {
    chain: Chain,
    lim_rad: JointVec,
}

const TOL_M: f64 = 1e-7;
const ACCEPT_M: f64 = 1e-6;
const MAX_ITER: u32 = 400;

impl StandInIk {
    /// A solver for `chain` with symmetric limits ±`qmax_rad` (kept 2 % inside).
    pub fn new(chain: Chain, qmax_rad: &[f64]) -> Self {
        Self {
            chain,
            lim_rad: qmax_rad.iter().map(|q| 0.98 * q).collect(),
        }
    }

    fn clamp(&self, q: &mut JointVec) {
        for (v, l) in q.iter_mut().zip(&self.lim_rad) {
            *v = v.clamp(-l, *l);
        }
    }

    fn run(&self, target: Vector2<f64>, seed: &[f64]) -> (JointVec, f64, u32) {
        let n = self.chain.n();
        let mut q: JointVec = (0..n)
            .map(|i| seed.get(i).copied().unwrap_or(0.0))
            .collect();
        self.clamp(&mut q);
        let lambda2 = 1e-6;
        for it in 0..MAX_ITER {
            let e = target - self.chain.forward(&q).coords;
            if e.norm() < TOL_M {
                return (q, e.norm(), it);
            }
            let cols = self.chain.jacobian(&q);
            // Active set: a joint at its limit that the error pushes further out is frozen.
            let free: ArrayVec<bool, MAX_JOINTS> = (0..n)
                .map(|j| {
                    let g = cols[j].dot(&e);
                    !((q[j] >= self.lim_rad[j] - 1e-12 && g > 0.0)
                        || (q[j] <= -self.lim_rad[j] + 1e-12 && g < 0.0))
                })
                .collect();
            let mut a = nalgebra::Matrix2::<f64>::identity() * lambda2;
            for j in (0..n).filter(|&j| free[j]) {
                a += cols[j] * cols[j].transpose();
            }
            let Some(a_inv) = a.try_inverse() else {
                break;
            };
            let y = a_inv * e;
            // Null-space pull towards the centre, projected so it does not disturb the task.
            let z: JointVec = (0..n)
                .map(|j| if free[j] { -0.05 * q[j] } else { 0.0 })
                .collect();
            let jz: Vector2<f64> = (0..n).map(|j| cols[j] * z[j]).sum();
            let w = a_inv * jz;
            let mut dq: JointVec = (0..n)
                .map(|j| {
                    if free[j] {
                        cols[j].dot(&y) + z[j] - cols[j].dot(&w)
                    } else {
                        0.0
                    }
                })
                .collect();
            let big = dq.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            if big > 0.3 {
                dq.iter_mut().for_each(|v| *v *= 0.3 / big);
            }
            if big < 1e-14 {
                return (q, e.norm(), it);
            }
            for (v, d) in q.iter_mut().zip(&dq) {
                *v += d;
            }
            self.clamp(&mut q);
        }
        let err = (target - self.chain.forward(&q).coords).norm();
        (q, err, MAX_ITER)
    }
}

impl IkSolver for StandInIk {
    fn solve(&self, target_m: [f64; 2], seed_rad: &[f64]) -> Result<IkSolution, IkFailure> {
        if !(target_m[0].is_finite() && target_m[1].is_finite()) {
            return Err(IkFailure::Failed("target is not finite".into()));
        }
        let target = Vector2::new(target_m[0], target_m[1]);
        let n = self.chain.n();
        let bent = |b: f64| -> JointVec { std::iter::repeat_n(b, n).collect() };
        let seeds = [seed_rad.iter().copied().collect(), bent(0.2), bent(-0.2)];
        let mut best: Option<(JointVec, f64)> = None;
        let mut iterations = 0;
        for s in &seeds {
            let (q, err, it) = self.run(target, s);
            iterations += it;
            if err < ACCEPT_M {
                return Ok(IkSolution {
                    q_rad: q,
                    iterations,
                });
            }
            if best.as_ref().is_none_or(|(_, e)| err < *e) {
                best = Some((q, err));
            }
        }
        let closest = best
            .map(|(q, _)| self.chain.forward(&q))
            .unwrap_or_else(nalgebra::Point2::origin);
        Err(IkFailure::Unreachable {
            closest_m: [closest.x, closest.y],
        })
    }
}

/// Load-dependent limits at `q`, intersected with the fixed ±q_max; the fixed ones when the
/// muscles cannot hold the pose at all or no load model is configured.
pub fn current_limits(
    load: Option<&LoadLimits>,
    chain: &Chain,
    qmax_rad: &[f64],
    q_rad: &[f64],
) -> LimitVec {
    let fixed = || qmax_rad.iter().map(|&m| [-m, m]).collect::<LimitVec>();
    let Some(load) = load else {
        return fixed();
    };
    match load.limits_rad(chain, q_rad) {
        Ok(pairs) => pairs
            .iter()
            .zip(qmax_rad)
            .map(|([lo, hi], m)| [lo.max(-m), hi.min(*m)])
            .collect(),
        Err(_) => fixed(),
    }
}

/// The real IK: KKT Newton on the barrier cost (`pneumarm::ik`), iterated until the solution lies
/// inside the load-dependent limits at itself (each round tightens q_max to what the limits allow
/// there), with the stand-in as a fallback when Newton does not converge.
pub struct KktIk {
    chain: Chain,
    qmax_rad: JointVec,
    load: Option<Arc<LoadLimits>>,
    opts: ik::Options,
    fallback: StandInIk,
}

/// Rounds of tightening before giving up on self-consistency.
const CONSISTENCY_ROUNDS: usize = 6;

impl KktIk {
    /// A solver for `chain` inside ±`qmax_rad`, and inside `load`'s limits when given.
    pub fn new(chain: Chain, qmax_rad: &[f64], load: Option<Arc<LoadLimits>>) -> Self {
        Self {
            fallback: StandInIk::new(chain.clone(), qmax_rad),
            chain,
            qmax_rad: qmax_rad.iter().copied().collect(),
            load,
            opts: ik::Options::default(),
        }
    }

    fn newton(
        &self,
        target_m: [f64; 2],
        seed: &[f64],
        qmax: &[f64],
    ) -> Result<IkSolution, IkFailure> {
        // The barrier needs a seed strictly inside the limits.
        let inside: JointVec = seed
            .iter()
            .zip(qmax)
            .map(|(q, m)| {
                if q.is_finite() {
                    q.clamp(-0.9 * m, 0.9 * m)
                } else {
                    0.0
                }
            })
            .collect();
        let first = ik::solve(&self.chain, qmax, target_m, &inside, &self.opts);
        let result = match first {
            Err(IkError::NotConverged { .. }) => {
                // A fresh start from the centre often converges where a warm start did not.
                let zeros = vec![0.0; self.chain.n()];
                ik::solve(&self.chain, qmax, target_m, &zeros, &self.opts)
            }
            other => other,
        };
        match result {
            Ok(sol) => Ok(IkSolution {
                q_rad: sol.q_rad,
                iterations: u32::try_from(sol.iterations).unwrap_or(u32::MAX),
            }),
            Err(IkError::Unreachable { closest_m, .. }) => {
                Err(IkFailure::Unreachable { closest_m })
            }
            Err(IkError::NotConverged { .. }) => self.fallback.solve(target_m, seed),
            Err(IkError::InvalidInput(e)) => Err(IkFailure::Failed(e.to_string())),
            Err(e @ IkError::LimitsUnavailable) => Err(IkFailure::Failed(e.to_string())),
        }
    }
}

impl IkSolver for KktIk {
    fn solve(&self, target_m: [f64; 2], seed_rad: &[f64]) -> Result<IkSolution, IkFailure> {
        let mut qmax = self.qmax_rad.clone();
        let mut iterations = 0;
        let mut seed: JointVec = seed_rad.iter().copied().collect();
        for _ in 0..CONSISTENCY_ROUNDS {
            let sol = self.newton(target_m, &seed, &qmax)?;
            iterations += sol.iterations;
            let lim = current_limits(
                self.load.as_deref(),
                &self.chain,
                &self.qmax_rad,
                &sol.q_rad,
            );
            let inside = sol
                .q_rad
                .iter()
                .zip(&lim)
                .all(|(q, [lo, hi])| *q >= *lo && *q <= *hi);
            if inside {
                return Ok(IkSolution {
                    q_rad: sol.q_rad,
                    iterations,
                });
            }
            // Tighten each joint's q_max to 98 % of the symmetric limit found at the solution.
            for (m, [lo, hi]) in qmax.iter_mut().zip(&lim) {
                *m = m.min(0.98 * (-lo).min(*hi)).max(1e-3);
            }
            seed = sol.q_rad;
        }
        // Not self-consistent: the target is not reachable within the load-dependent limits.
        let closest = self.chain.forward(&seed);
        Err(IkFailure::Unreachable {
            closest_m: [closest.x, closest.y],
        })
    }
}

/// A finished plan for the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Joint goal, rad.
    pub q_goal_rad: JointVec,
    /// Move duration, s.
    pub duration_s: f64,
}

/// Why a goal was not planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// IK found the target unreachable.
    #[error("goal is unreachable; closest reachable point ({:.4}, {:.4}) m", closest_m[0], closest_m[1])]
    Unreachable {
        /// Closest reachable tool position, m.
        closest_m: [f64; 2],
    },
    /// A value out of range (joint outside its limits, wrong length, bad duration).
    #[error("{0}")]
    Invalid(String),
    /// IK failed otherwise.
    #[error("{0}")]
    Failed(String),
}

impl From<IkFailure> for PlanError {
    fn from(e: IkFailure) -> Self {
        match e {
            IkFailure::Unreachable { closest_m } => PlanError::Unreachable { closest_m },
            IkFailure::Failed(m) => PlanError::Failed(m),
        }
    }
}

/// Plans goals; shared by every API task (it is `Sync`), called on blocking threads.
pub struct Planner {
    ik: Box<dyn IkSolver>,
    chain: Chain,
    qmax_rad: JointVec,
    load: Option<Arc<LoadLimits>>,
    teleop_seed: Mutex<Option<JointVec>>,
}

impl Planner {
    /// A planner for the arm (the one place to plug in the real IK and limits).
    pub fn new(cfg: &ArmConfig) -> Result<Self, pneumarm::config::ConfigError> {
        let chain = cfg.chain()?;
        let qmax = cfg.qmax_rad();
        let load = Some(Arc::new(LoadLimits::from_config(cfg)?));
        Ok(Self {
            ik: Box::new(KktIk::new(chain.clone(), &qmax, load.clone())),
            chain,
            qmax_rad: qmax,
            load,
            teleop_seed: Mutex::new(None),
        })
    }

    /// The load-dependent limit model (shared with the loop).
    pub fn load_limits(&self) -> Option<Arc<LoadLimits>> {
        self.load.clone()
    }

    /// The kinematic chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Current joint limits at `q`, `[lo, hi]` rad: load-dependent, inside the fixed ±q_max.
    pub fn limits_rad(&self, q_rad: &[f64]) -> LimitVec {
        current_limits(self.load.as_deref(), &self.chain, &self.qmax_rad, q_rad)
    }

    /// IK without motion, seeded from `seed_rad`.
    pub fn ik(&self, target_m: [f64; 2], seed_rad: &[f64]) -> Result<IkSolution, IkFailure> {
        self.ik.solve(target_m, seed_rad)
    }

    /// Plans a move of the tool to `target_m` from the reference `q_ref_rad`.
    pub fn plan_goal(
        &self,
        target_m: [f64; 2],
        duration_s: Option<f64>,
        q_ref_rad: &[f64],
    ) -> Result<Plan, PlanError> {
        let sol = self.ik.solve(target_m, q_ref_rad)?;
        self.plan_joints(&sol.q_rad, duration_s, q_ref_rad)
    }

    /// Plans a joint move to `q_goal_rad` from `q_ref_rad`: checks length and limits, picks the
    /// duration (the requested one, stretched to what the speed limits allow).
    pub fn plan_joints(
        &self,
        q_goal_rad: &[f64],
        duration_s: Option<f64>,
        q_ref_rad: &[f64],
    ) -> Result<Plan, PlanError> {
        let n = self.chain.n();
        if q_goal_rad.len() != n {
            return Err(PlanError::Invalid(format!(
                "q_rad has {} values; the arm has {n} joints",
                q_goal_rad.len()
            )));
        }
        let limits = self.limits_rad(q_goal_rad);
        for (i, (q, [lo, hi])) in q_goal_rad.iter().zip(&limits).enumerate() {
            if !q.is_finite() || q < lo || q > hi {
                return Err(PlanError::Invalid(format!(
                    "q_rad[{i}] = {q} is outside the limits [{lo:.4}, {hi:.4}] rad"
                )));
            }
        }
        if let Some(d) = duration_s
            && !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S)
        {
            return Err(PlanError::Invalid(format!(
                "duration_s = {d} must be in (0, {MAX_DURATION_S}]"
            )));
        }
        let shortest = min_duration_s(q_ref_rad, q_goal_rad);
        Ok(Plan {
            q_goal_rad: q_goal_rad.iter().copied().collect(),
            duration_s: duration_s.map_or(shortest, |d| d.max(shortest)),
        })
    }

    /// Plans one teleop target, warm-started from the previous one for continuity.
    pub fn plan_teleop(
        &self,
        target_m: [f64; 2],
        q_ref_rad: &[f64],
    ) -> Result<JointVec, PlanError> {
        let mut seed_slot = self
            .teleop_seed
            .lock()
            .map_err(|_| PlanError::Failed("teleop seed poisoned".into()))?;
        let seed = seed_slot
            .clone()
            .unwrap_or_else(|| q_ref_rad.iter().copied().collect());
        let sol = self.ik.solve(target_m, &seed)?;
        *seed_slot = Some(sol.q_rad.clone());
        Ok(sol.q_rad)
    }

    /// Forgets the teleop warm start (after a stream ends).
    pub fn end_teleop(&self) {
        if let Ok(mut s) = self.teleop_seed.lock() {
            *s = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner() -> Planner {
        Planner::new(&ArmConfig::builtin().unwrap()).unwrap()
    }

    #[test]
    fn stand_in_ik_reaches_reachable_targets_within_limits() {
        let p = planner();
        let zeros = [0.0; 6];
        let stand_in = StandInIk::new(p.chain().clone(), &ArmConfig::builtin().unwrap().qmax_rad());
        assert!(stand_in.solve([0.1, 0.5], &zeros).is_ok());
        for target in [[0.1, 0.5], [-0.2, 0.45], [0.0, 0.55], [0.3, 0.35]] {
            let sol = p.ik(target, &zeros).unwrap();
            let x = p.chain().forward(&sol.q_rad);
            assert!(
                (x.x - target[0]).hypot(x.y - target[1]) < 1e-6,
                "{target:?}"
            );
            for (q, [lo, hi]) in sol.q_rad.iter().zip(p.limits_rad(&sol.q_rad)) {
                assert!((lo..=hi).contains(q));
            }
        }
    }

    #[test]
    fn unreachable_targets_report_a_reachable_closest_point() {
        let p = planner();
        match p.ik([1.0, 0.0], &[0.0; 6]) {
            Err(IkFailure::Unreachable { closest_m }) => {
                let r = closest_m[0].hypot(closest_m[1]);
                assert!(r <= 0.6 + 1e-9 && closest_m[0] > 0.2, "{closest_m:?}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn joint_goals_are_checked_and_durations_stretched() {
        let p = planner();
        let q0 = [0.0; 6];
        assert!(matches!(
            p.plan_joints(&[0.0; 5], None, &q0),
            Err(PlanError::Invalid(_))
        ));
        assert!(matches!(
            p.plan_joints(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.6], None, &q0),
            Err(PlanError::Invalid(_))
        ));
        assert!(matches!(
            p.plan_joints(&[0.0; 6], Some(-1.0), &q0),
            Err(PlanError::Invalid(_))
        ));
        let plan = p
            .plan_joints(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0], Some(0.01), &q0)
            .unwrap();
        assert!(plan.duration_s >= 1.875 * 0.5 - 1e-9);
    }
}
