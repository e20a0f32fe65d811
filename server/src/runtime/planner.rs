//! Planning off the loop thread, on `pneumarm`'s own solvers: IK for tool goals with the
//! load-dependent limits (`pneumarm::ik::adaptive`, the continuation of eq. 18: the solution lies
//! inside the limits at itself), limit checks for joint goals, and the move itself
//! (`pneumarm::control::trajectory::path_move`: one trapezoid within the speed and acceleration
//! limits, checked against the current limits along the way). A tool goal moves straight in
//! joint space, or along the tool's straight line where the joint line would leave the limits.
//! The loop receives finished plans ([`Plan`]) and only samples them.

use std::sync::{Arc, Mutex};

use arc_swap::ArcSwap;

use pneumarm::JointVec;
use pneumarm::config::MotionLimits;
use pneumarm::control::trajectory::{Trajectory, TrajectoryError, path_move, pulled_in_path};
use pneumarm::ik::IkError;
use pneumarm::ik::adaptive::{
    AdaptiveFailure, AdaptiveOptions, AdaptiveSolution, continue_from, solve_adaptive_attempt,
};
use pneumarm::kinematics::Chain;
use pneumarm::limits::LimitPairs;
use pneumarm::nominal::NominalModel;

/// Shortest move, s (a goal next to the reference still takes this long).
pub const MIN_DURATION_S: f64 = 0.2;
/// Longest move accepted, s.
pub const MAX_DURATION_S: f64 = 60.0;
/// How far apart the tool-line waypoints lie, m.
pub const TOOL_LINE_STEP_M: f64 = 0.01;
/// Most pieces a tool line is solved in (a longer line gets longer pieces).
pub const TOOL_LINE_STEPS: usize = 100;

/// An IK answer.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint angles, rad.
    pub q_rad: JointVec,
    /// Multipliers of the position constraint (the warm start of the next teleop target).
    pub lambda: [f64; 2],
    /// Newton steps used.
    pub iterations: u32,
}

/// A finished plan for the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Joint goal, rad.
    pub q_goal_rad: JointVec,
    /// Move duration, s.
    pub duration_s: f64,
    /// The reference from the planning-time reference to the goal, over `duration_s`.
    pub trajectory: Trajectory,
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
    /// A value out of range (joint outside its limits, wrong length, bad duration, a move that
    /// would leave the current limits on the way).
    #[error("{0}")]
    Invalid(String),
    /// IK failed otherwise.
    #[error("{0}")]
    Failed(String),
}

impl From<AdaptiveFailure> for PlanError {
    fn from(f: AdaptiveFailure) -> Self {
        match f.error {
            IkError::Unreachable { closest_m, .. } => PlanError::Unreachable { closest_m },
            e => PlanError::Failed(e.to_string()),
        }
    }
}

impl From<TrajectoryError> for PlanError {
    fn from(e: TrajectoryError) -> Self {
        PlanError::Invalid(format!("the move is refused: {e}"))
    }
}

/// Plans goals; shared by every API task (it is `Sync`), called on blocking threads.
pub struct Planner {
    /// Swapped whole when the payload changes.
    model: ArcSwap<NominalModel>,
    motion: MotionLimits,
    opts: AdaptiveOptions,
    teleop_warm: Mutex<Option<IkSolution>>,
}

impl Planner {
    /// A planner on the arm's nominal model (its current limits) with the motion limits of
    /// `[control.motion]`.
    pub fn new(model: NominalModel, motion: MotionLimits) -> Self {
        Self {
            model: ArcSwap::from_pointee(model),
            motion,
            opts: AdaptiveOptions::default(),
            teleop_warm: Mutex::new(None),
        }
    }

    /// The kinematic chain (the same for every payload).
    pub fn chain(&self) -> Chain {
        self.model.load().chain().clone()
    }

    /// The nominal model planned with now.
    pub fn model(&self) -> Arc<NominalModel> {
        self.model.load_full()
    }

    /// Plans on `model` from now on (another payload, after the loop took it).
    pub fn set_model(&self, model: Arc<NominalModel>) {
        self.model.store(model);
        self.end_teleop();
    }

    /// The current limits at `q` ([`NominalModel::limits_rad`]), `[lo, hi]` rad.
    pub fn limits_rad(&self, q_rad: &[f64]) -> LimitPairs {
        self.model.load().limits_rad(q_rad)
    }

    /// The adaptive IK solution for `target_m` (no motion): self-consistent with the limits,
    /// independent of where the arm is.
    pub fn ik(&self, target_m: [f64; 2]) -> Result<IkSolution, PlanError> {
        self.solve(target_m, None)
    }

    /// Continues from `warm` (the previous solution of a nearby target) when it can, else solves
    /// from scratch.
    fn solve(
        &self,
        target_m: [f64; 2],
        warm: Option<&IkSolution>,
    ) -> Result<IkSolution, PlanError> {
        let model = self.model.load_full();
        let (chain, lf) = (model.chain(), &*model);
        let warm = warm
            .and_then(|w| continue_from(chain, lf, target_m, &w.q_rad, w.lambda, &self.opts).ok());
        let result = match warm {
            Some(r) => Ok(r),
            None => solve_adaptive_attempt(chain, lf, target_m, &self.opts),
        };
        result.map(solution).map_err(PlanError::from)
    }

    /// Plans a move of the tool to `target_m` from the reference `q_ref_rad`: straight in joint
    /// space to the IK solution when that path stays inside the current limits, else on that line
    /// pulled inside them ([`pulled_in_path`]), else along the tool's straight line
    /// ([`Planner::tool_line`]); refused if none does.
    pub fn plan_goal(
        &self,
        target_m: [f64; 2],
        duration_s: Option<f64>,
        q_ref_rad: &[f64],
    ) -> Result<Plan, PlanError> {
        let sol = self.ik(target_m)?;
        let model = self.model.load_full();
        self.check_goal(&model, &sol.q_rad, duration_s)?;
        let straight = vec![q_ref_rad.iter().copied().collect(), sol.q_rad.clone()];
        let joint_path = match self.timed(&model, straight, duration_s) {
            Err(
                e @ (TrajectoryError::OutsideLimits { .. } | TrajectoryError::Unreachable { .. }),
            ) => e,
            r => return r.map_err(PlanError::from),
        };
        // The straight joint path leaves the load-dependent limits (they are not a box, so the
        // line between two poses inside them may leave them): first the same line with its
        // poses pulled inside, then the tool's straight line, every pose an IK solution inside
        // its own limits.
        let pulled = match pulled_in_path(&model, q_ref_rad, &sol.q_rad)
            .and_then(|waypoints| self.timed(&model, waypoints, duration_s))
        {
            Ok(plan) => return Ok(plan),
            Err(e) => e,
        };
        let line = self
            .tool_line(&model, target_m, q_ref_rad)
            .and_then(|waypoints| self.timed(&model, waypoints, duration_s));
        line.map_err(|e| {
            PlanError::Invalid(format!(
                "the move is refused: in joint space {joint_path}; pulled inside the limits \
                 {pulled}; along the tool's straight line {e}"
            ))
        })
    }

    /// Plans a joint move to `q_goal_rad` from `q_ref_rad`: checks length and limits, makes the
    /// trajectory and stretches it to the requested duration (never shorter than the limits
    /// allow).
    pub fn plan_joints(
        &self,
        q_goal_rad: &[f64],
        duration_s: Option<f64>,
        q_ref_rad: &[f64],
    ) -> Result<Plan, PlanError> {
        let model = self.model.load_full();
        self.check_goal(&model, q_goal_rad, duration_s)?;
        let straight = vec![
            q_ref_rad.iter().copied().collect(),
            q_goal_rad.iter().copied().collect(),
        ];
        Ok(self.timed(&model, straight, duration_s)?)
    }

    /// Whether `q_goal_rad` and `duration_s` can be a goal: the arm's length, inside the limits
    /// at itself, a duration in (0, [`MAX_DURATION_S`]].
    fn check_goal(
        &self,
        model: &NominalModel,
        q_goal_rad: &[f64],
        duration_s: Option<f64>,
    ) -> Result<(), PlanError> {
        let n = model.n();
        if q_goal_rad.len() != n {
            return Err(PlanError::Invalid(format!(
                "q_rad has {} values; the arm has {n} joints",
                q_goal_rad.len()
            )));
        }
        let limits = model.limits_rad(q_goal_rad);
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
        Ok(())
    }

    /// The move through `waypoints` (the first is the reference), checked against the current
    /// limits and stretched to `duration_s` when that is longer than the motion limits need.
    fn timed(
        &self,
        model: &NominalModel,
        waypoints: Vec<JointVec>,
        duration_s: Option<f64>,
    ) -> Result<Plan, TrajectoryError> {
        let q_goal_rad = waypoints.last().cloned().unwrap_or_default();
        // The controllers keep their own margin inside the limits; the path only has to stay in.
        let fastest = path_move(model, waypoints.clone(), self.motion, 0.0)?;
        let shortest_s = fastest.duration_s();
        let want_s = duration_s
            .map_or(shortest_s, |d| d.max(shortest_s))
            .max(MIN_DURATION_S);
        let trajectory = if shortest_s > 0.0 && want_s > shortest_s {
            // Slower by k: speed / k and acceleration / k² stretch the trapezoid by exactly k.
            let k = want_s / shortest_s;
            let slower = MotionLimits {
                max_velocity_rad_s: self.motion.max_velocity_rad_s / k,
                max_acceleration_rad_s2: self.motion.max_acceleration_rad_s2 / (k * k),
            };
            path_move(model, waypoints, slower, 0.0)?
        } else {
            fastest
        };
        Ok(Plan {
            q_goal_rad,
            duration_s: want_s,
            trajectory,
        })
    }

    /// Joint waypoints from `q_ref_rad` along the tool's straight line to `target_m`: the line
    /// solved every [`TOOL_LINE_STEP_M`] (at most [`TOOL_LINE_STEPS`] pieces), each solution
    /// continued (eq. 18) from the one before, so each lies inside its own limits and next to
    /// its neighbours. The last is the goal.
    fn tool_line(
        &self,
        model: &NominalModel,
        target_m: [f64; 2],
        q_ref_rad: &[f64],
    ) -> Result<Vec<JointVec>, TrajectoryError> {
        let chain = model.chain();
        let start = chain.forward(q_ref_rad);
        let (dx, dy) = (target_m[0] - start.x, target_m[1] - start.y);
        let pieces = ((dx.hypot(dy) / TOOL_LINE_STEP_M).ceil() as usize).clamp(1, TOOL_LINE_STEPS);
        let mut waypoints: Vec<JointVec> = vec![q_ref_rad.iter().copied().collect()];
        // The reference's multipliers are not known; the continuation starts from zero ones.
        let mut lambda = [0.0; 2];
        for k in 1..=pieces {
            let f = k as f64 / pieces as f64;
            let x = [start.x + f * dx, start.y + f * dy];
            let from = waypoints.last().cloned().unwrap_or_default();
            let r = continue_from(chain, model, x, &from, lambda, &self.opts).map_err(|e| {
                TrajectoryError::Unreachable {
                    at: 100.0 * f,
                    reason: e.error.to_string(),
                }
            })?;
            lambda = r.solution.lambda;
            waypoints.push(r.solution.q_rad);
        }
        Ok(waypoints)
    }

    /// Plans one teleop target, continued from the previous one (the solutions of a stream of
    /// nearby targets follow each other).
    pub fn plan_teleop(&self, target_m: [f64; 2]) -> Result<JointVec, PlanError> {
        let mut warm = self
            .teleop_warm
            .lock()
            .map_err(|_| PlanError::Failed("teleop warm start poisoned".into()))?;
        let sol = self.solve(target_m, warm.as_ref())?;
        let q = sol.q_rad.clone();
        *warm = Some(sol);
        Ok(q)
    }

    /// Forgets the teleop warm start (after a stream ends).
    pub fn end_teleop(&self) {
        if let Ok(mut s) = self.teleop_warm.lock() {
            *s = None;
        }
    }
}

fn solution(r: AdaptiveSolution) -> IkSolution {
    IkSolution {
        q_rad: r.solution.q_rad,
        lambda: r.solution.lambda,
        iterations: u32::try_from(r.newton_steps).unwrap_or(u32::MAX),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use pneumarm::config::ArmConfig;
    use pneumarm::control::trajectory::joint_move;

    fn planner_for(cfg: &ArmConfig) -> Planner {
        Planner::new(NominalModel::from_config(cfg).unwrap(), cfg.control.motion)
    }

    fn planner() -> Planner {
        planner_for(&ArmConfig::builtin().unwrap())
    }

    fn inside(p: &Planner, q: &[f64]) -> bool {
        q.iter()
            .zip(p.limits_rad(q))
            .all(|(q, [lo, hi])| (lo..=hi).contains(q))
    }

    #[test]
    fn goals_are_solved_inside_the_limits_at_the_solution() {
        let p = planner();
        for target in [[0.1, 0.5], [-0.2, 0.45], [0.0, 0.55], [0.3, 0.35]] {
            let sol = p.ik(target).unwrap();
            let x = p.chain().forward(&sol.q_rad);
            assert!(
                (x.x - target[0]).hypot(x.y - target[1]) < 1e-6,
                "{target:?}"
            );
            assert!(inside(&p, &sol.q_rad), "{target:?}: {:?}", sol.q_rad);
            // The same answer wherever the arm is: the IK does not depend on a seed.
            assert_eq!(p.ik(target).unwrap().q_rad, sol.q_rad);
        }
    }

    #[test]
    fn teleop_targets_follow_each_other() {
        let p = planner();
        let mut prev: Option<JointVec> = None;
        for k in 0..20 {
            let q = p.plan_teleop([0.002 * f64::from(k), 0.55]).unwrap();
            assert!(inside(&p, &q));
            if let Some(prev) = prev {
                let step = q
                    .iter()
                    .zip(&prev)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(step < 0.05, "a 2 mm step moved a joint {step} rad");
            }
            prev = Some(q);
        }
        // A fresh stream gives the fresh solution.
        p.end_teleop();
        let q = p.plan_teleop([0.0, 0.55]).unwrap();
        let fresh = p.ik([0.0, 0.55]).unwrap().q_rad;
        assert!(q.iter().zip(&fresh).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn unreachable_targets_report_a_reachable_closest_point() {
        let p = planner();
        // Beyond reach, too close to the base for the limits, and curled past them on each side.
        for target in [[1.0, 0.0], [0.2, 0.3], [0.3, -0.2], [-0.6, 0.1], [0.5, 0.3]] {
            let closest_m = match p.ik(target) {
                Err(PlanError::Unreachable { closest_m }) => closest_m,
                other => panic!("{target:?}: {other:?}"),
            };
            let d = (closest_m[0] - target[0]).hypot(closest_m[1] - target[1]);
            // The point offered instead is a goal the arm takes, and no farther than need be:
            // 15 mm on towards the target (beyond the CLOSEST_MARGIN of the limits, ≤ 6 mm at
            // the tool) is unreachable again, with about the same closest point.
            let at = p.ik(closest_m);
            assert!(
                at.is_ok(),
                "{target:?}: closest {closest_m:?} refused: {at:?}"
            );
            let k = (15e-3 / d).min(1.0);
            let nearer = [
                closest_m[0] + k * (target[0] - closest_m[0]),
                closest_m[1] + k * (target[1] - closest_m[1]),
            ];
            match p.ik(nearer) {
                Err(PlanError::Unreachable { closest_m: c2 }) => {
                    let d2 = (c2[0] - target[0]).hypot(c2[1] - target[1]);
                    assert!(d2 > d - 8e-3, "{target:?}: {closest_m:?} then {c2:?}");
                }
                other => panic!("{target:?}: 15 mm nearer than {closest_m:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn moves_follow_the_configured_motion_limits() {
        let slow = planner();
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.control.motion.max_velocity_rad_s *= 2.0;
        cfg.control.motion.max_acceleration_rad_s2 *= 4.0;
        let fast = planner_for(&cfg);
        let (q0, q1) = ([0.0; 6], [0.2, -0.1, 0.1, 0.0, 0.05, -0.1]);
        let d_slow = slow.plan_joints(&q1, None, &q0).unwrap().duration_s;
        let d_fast = fast.plan_joints(&q1, None, &q0).unwrap().duration_s;
        // Twice the speed and four times the acceleration: the same trapezoid in half the time.
        assert!((d_fast - 0.5 * d_slow).abs() < 1e-9, "{d_fast} vs {d_slow}");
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
        let goal = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let v = p.motion.max_velocity_rad_s;
        // Asked for less than the limits allow: as fast as they allow, never faster.
        let fast = p.plan_joints(&goal, Some(0.01), &q0).unwrap();
        assert!(fast.duration_s >= 0.3 / v, "{}", fast.duration_s);
        assert_eq!(fast.duration_s, fast.trajectory.duration_s());
        // Asked for more: exactly that long, ending at the goal.
        let slow = p.plan_joints(&goal, Some(4.0), &q0).unwrap();
        assert!((slow.duration_s - 4.0).abs() < 1e-9);
        assert!((slow.trajectory.duration_s() - 4.0).abs() < 1e-9);
        let end = slow.trajectory.sample(4.0);
        assert!(end.iter().zip(&goal).all(|(a, b)| (a - b).abs() < 1e-12));
        assert!(slow.trajectory.sample(2.0)[0] < 0.3);
        // No move at all still takes the shortest duration.
        let still = p.plan_joints(&q0, None, &q0).unwrap();
        assert_eq!(still.duration_s, MIN_DURATION_S);
    }

    /// A pseudo-random sequence in [0, 1) (a fixed seed: the same cases every run).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The plan sampled every 5 ms stays inside the limits at each sample and ends on the target.
    fn stays_inside_and_arrives(p: &Planner, plan: &Plan, target: [f64; 2]) -> Result<(), String> {
        let steps = (plan.trajectory.duration_s() / 5e-3).ceil() as usize;
        for k in 0..=steps {
            let q = plan.trajectory.sample(k as f64 * 5e-3);
            if !inside(p, &q) {
                return Err(format!(
                    "at {k} × 5 ms: {q:?} outside {:?}",
                    p.limits_rad(&q)
                ));
            }
        }
        let end = p
            .chain()
            .forward(&plan.trajectory.sample(plan.trajectory.duration_s()));
        let miss = (end.x - target[0]).hypot(end.y - target[1]);
        if miss > 1e-6 {
            return Err(format!("ends {miss} m from the target"));
        }
        Ok(())
    }

    #[test]
    fn goals_whose_straight_joint_path_leaves_the_limits_are_planned_inside_them() {
        let p = planner();
        let model = p.model();
        let mut rnd = uniform(12345);
        let mut goals = vec![];
        while goals.len() < 30 {
            let t = [-0.4 + 0.8 * rnd(), 0.1 + 0.5 * rnd()];
            if let Ok(s) = p.ik(t) {
                goals.push((t, s.q_rad));
            }
        }
        // From poses near each goal's solution (inside the limits) to every other goal.
        let (mut tried, mut refused) = (0, 0);
        for (a, qa) in &goals {
            for _ in 0..10 {
                let q: JointVec = qa.iter().map(|x| x + 0.2 * (rnd() - 0.5)).collect();
                if !q
                    .iter()
                    .zip(p.limits_rad(&q))
                    .all(|(x, [lo, hi])| *x > lo && *x < hi)
                {
                    continue;
                }
                for (b, qb) in &goals {
                    if a == b {
                        continue;
                    }
                    tried += 1;
                    if joint_move(&model, &q, qb, p.motion, 0.0).is_ok() {
                        continue;
                    }
                    refused += 1;
                    let plan = p.plan_goal(*b, None, &q).unwrap_or_else(|e| {
                        panic!("{a:?} → {b:?} from {q:?}: {e}");
                    });
                    stays_inside_and_arrives(&p, &plan, *b)
                        .unwrap_or_else(|e| panic!("{a:?} → {b:?}: {e}"));
                }
            }
        }
        // The case is covered: some straight paths among these leave the limits.
        assert!(refused >= 2, "{refused} of {tried} straight paths refused");
        eprintln!(
            "figure: {refused} of {tried} straight paths refused, each planned inside the limits"
        );
    }

    #[test]
    fn the_tool_line_is_solved_inside_the_limits_in_small_steps() {
        let p = planner();
        let model = p.model();
        let (from, to) = ([0.02, 0.53], [0.16, 0.46]);
        let q0 = p.ik(from).unwrap().q_rad;
        let w = p.tool_line(&model, to, &q0).unwrap();
        let pieces = w.len() - 1;
        let length = (to[0] - from[0]).hypot(to[1] - from[1]);
        assert_eq!(pieces, (length / TOOL_LINE_STEP_M).ceil() as usize);
        for (k, q) in w.iter().enumerate() {
            assert!(inside(&p, q), "waypoint {k}: {q:?}");
            // On the line, where it should be.
            let f = k as f64 / pieces as f64;
            let x = p.chain().forward(q);
            let want = [
                from[0] + f * (to[0] - from[0]),
                from[1] + f * (to[1] - from[1]),
            ];
            assert!((x.x - want[0]).hypot(x.y - want[1]) < 1e-6, "waypoint {k}");
        }
        let step = w
            .windows(2)
            .map(|s| {
                s[0].iter()
                    .zip(&s[1])
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(step < 0.1, "a 1 cm step moved a joint {step} rad");
        let plan = p.timed(&model, w, None).unwrap();
        stays_inside_and_arrives(&p, &plan, to).unwrap();
        // A line through the region the arm cannot reach is refused, and says where.
        let q0 = p.ik([0.0, 0.55]).unwrap().q_rad;
        assert!(matches!(
            p.tool_line(&model, [0.0, 0.15], &q0),
            Err(TrajectoryError::Unreachable { .. })
        ));
    }
}
