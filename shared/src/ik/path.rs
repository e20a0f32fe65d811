//! Solving a path point by point, each warm-started from the previous solution (q and λ), with
//! branch jumps reported instead of hidden (docs/design.md §2.6).

use super::{Attempt, Options, solve_attempt};
use crate::JointVec;
use crate::kinematics::Chain;

/// One solved path point.
#[derive(Debug, Clone, PartialEq)]
pub struct PathPoint {
    /// The solve (its last iterate if it failed).
    pub attempt: Attempt,
    /// Whether the warm start failed and the point was solved again from the path's seed.
    pub restarted: bool,
    /// Largest |Δq_i| from the previous point's solution, rad (0 for the first point).
    pub jump_rad: f64,
    /// Whether `jump_rad` exceeds [`Options::branch_jump_rad`]: the solution switched branch.
    pub branch_jump: bool,
}

/// Walks a path, warm-starting each point from the last converged one.
#[derive(Debug, Clone)]
pub struct PathSolver<'a> {
    chain: &'a Chain,
    qmax_rad: &'a [f64],
    opts: &'a Options,
    seed: JointVec,
    prev: Option<(JointVec, [f64; 2])>,
}

impl<'a> PathSolver<'a> {
    /// A path on `chain` whose first point starts from `seed_rad`.
    pub fn new(chain: &'a Chain, qmax_rad: &'a [f64], seed_rad: &[f64], opts: &'a Options) -> Self {
        Self {
            chain,
            qmax_rad,
            opts,
            seed: seed_rad.iter().copied().collect(),
            prev: None,
        }
    }

    /// Solves the next point.
    pub fn next_point(&mut self, target_m: [f64; 2]) -> PathPoint {
        let (q0, l0) = match &self.prev {
            Some((q, l)) => (q.clone(), *l),
            None => (self.seed.clone(), [0.0; 2]),
        };
        let mut attempt = solve_attempt(self.chain, self.qmax_rad, target_m, &q0, l0, self.opts);
        let mut restarted = false;
        if attempt.error.is_some() && self.prev.is_some() {
            let cold = solve_attempt(
                self.chain,
                self.qmax_rad,
                target_m,
                &self.seed,
                [0.0; 2],
                self.opts,
            );
            if cold.error.is_none() {
                attempt = cold;
                restarted = true;
            }
        }
        let jump_rad = match &self.prev {
            Some((q, _)) => q
                .iter()
                .zip(&attempt.solution.q_rad)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max),
            None => 0.0,
        };
        if attempt.error.is_none() {
            self.prev = Some((attempt.solution.q_rad.clone(), attempt.solution.lambda));
        }
        PathPoint {
            branch_jump: jump_rad > self.opts.branch_jump_rad,
            attempt,
            restarted,
            jump_rad,
        }
    }
}
