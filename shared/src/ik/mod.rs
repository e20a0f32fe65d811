//! Redundancy resolution (section II, docs/design.md §2.6): the tool position is fixed, the spare
//! degrees of freedom minimise a cost, solved as a KKT system by a safeguarded Newton method.
//!
//! [`solve`] is the entry point for one target; [`path::PathSolver`] warm-starts along a path;
//! [`newton::Newton`] is the single iteration that continuation methods drive with limits and a
//! homotopy offset that change between steps. Nothing here allocates on the heap.

pub mod adaptive;
pub mod cost;
pub mod limit_fn;
mod linalg;
pub mod naive;
pub mod newton;
pub mod path;
pub mod reach;

use nalgebra::{Point2, Vector2};
use thiserror::Error;

use crate::JointVec;
use crate::kinematics::Chain;
use cost::Cost;
use linalg::{Mn, Vn, cholesky, cholesky_solve};
use newton::{Newton, Problem, Progress, Residuals};

/// A target whose closest reachable point is farther than this is unreachable, m; nearer, a
/// failure is "not converged".
pub const UNREACHABLE_M: f64 = 1e-7;

/// Which cost resolves the redundancy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The log barrier of eq. 1: small angles, strictly inside ±q_max.
    #[default]
    Barrier,
    /// qᵀq: small angles, limits ignored (what Fig. 4's solid lines show).
    Unweighted,
}

/// Solver settings; the defaults are the reference's (docs/design.md §2.6).
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// The cost.
    pub method: Method,
    /// Newton iterations allowed.
    pub max_iterations: usize,
    /// Stop when |g(q) − x| is below this, m … (1e-12, not the reference's 1e-10: with |λ| ≈ 50
    /// near the workspace edge, a 1e-10 m residual alone moves the cost by ~1e-8 relative.)
    pub tol_m: f64,
    /// … and the scaled stationarity residual is below this.
    pub tol_stationarity: f64,
    /// Cap on |Δq|∞ per step, rad.
    pub step_cap_rad: f64,
    /// Fraction-to-boundary τ: a step keeps at least (1 − τ) of the distance to a limit.
    pub fraction_to_boundary: f64,
    /// Bend per joint when the goal lies on a straight chain's line, rad.
    pub bend_rad: f64,
    /// Along a path, a joint moving more than this between neighbours is a branch jump, rad.
    pub branch_jump_rad: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            method: Method::Barrier,
            max_iterations: 100,
            tol_m: 1e-12,
            tol_stationarity: 1e-9,
            step_cap_rad: 0.3,
            fraction_to_boundary: 0.99,
            bend_rad: 1e-3,
            branch_jump_rad: 0.2,
        }
    }
}

/// A solved (or, inside [`Attempt`], the last) iterate.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Joint angles, rad.
    pub q_rad: JointVec,
    /// Lagrange multipliers λ of the position constraint.
    pub lambda: [f64; 2],
    /// Newton iterations taken.
    pub iterations: usize,
    /// |g(q) − x|, m.
    pub residual_m: f64,
    /// Scaled stationarity residual |∇f + Jᵀλ|∞ / max(1, |∇f|∞).
    pub stationarity: f64,
    /// Cost f(q) of the method used (∞ if q left the barrier's domain).
    pub cost: f64,
}

impl Solution {
    /// The Newton iterate as a solution, with its residuals and its cost under `cost`.
    pub(crate) fn from_iterate(newton: &Newton, res: &Residuals, cost: Cost<'_>) -> Self {
        Self {
            q_rad: newton.q().iter().copied().collect(),
            lambda: newton.lambda(),
            iterations: newton.iterations(),
            residual_m: res.constraint_m,
            stationarity: res.stationarity,
            cost: cost.value(newton.q()).unwrap_or(f64::INFINITY),
        }
    }
}

/// Why the input was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InvalidInput {
    /// Target not finite.
    #[error("target ({0}, {1}) is not finite")]
    Target(f64, f64),
    /// Wrong number of limits.
    #[error("{got} limits for {n} joints")]
    LimitCount {
        /// Values given.
        got: usize,
        /// Joints in the chain.
        n: usize,
    },
    /// A limit that is not finite and > 0.
    #[error("limit of joint {joint} = {value_rad} rad is not finite and > 0")]
    Limit {
        /// 1-based joint.
        joint: usize,
        /// The value.
        value_rad: f64,
    },
    /// Wrong number of seed angles.
    #[error("{got} seed angles for {n} joints")]
    SeedCount {
        /// Values given.
        got: usize,
        /// Joints in the chain.
        n: usize,
    },
    /// A seed angle that is not finite or (barrier) not strictly inside its limit.
    #[error("seed angle of joint {joint} = {value_rad} rad is not finite and inside the limit")]
    Seed {
        /// 1-based joint.
        joint: usize,
        /// The value.
        value_rad: f64,
    },
}

/// Why no solution was returned.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IkError {
    /// The target cannot be reached (within the limits, for the barrier).
    #[error("target unreachable: closest reachable point ({:.6}, {:.6}) m is {distance_m:.3e} m away", closest_m[0], closest_m[1])]
    Unreachable {
        /// The closest reachable tool position found, m.
        closest_m: [f64; 2],
        /// Its distance from the target, m.
        distance_m: f64,
    },
    /// Reachable, but the iteration did not meet the stopping rule.
    #[error(
        "not converged after {iterations} iterations: residual {residual_m:.3e} m, stationarity {stationarity:.3e}"
    )]
    NotConverged {
        /// Final |g(q) − x|, m.
        residual_m: f64,
        /// Final scaled stationarity residual.
        stationarity: f64,
        /// Iterations taken.
        iterations: usize,
    },
    /// The load-dependent limits could not be given at some pose on the way (the muscles cannot
    /// hold it).
    #[error("the load-dependent limits are undefined at a pose on the way")]
    LimitsUnavailable,
    /// Bad arguments.
    #[error("invalid input: {0}")]
    InvalidInput(#[from] InvalidInput),
}

/// The outcome of a solve together with its last iterate, which callers that report failures
/// (the CLI writes it to its row) need.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    /// The converged solution, or the last iterate when `error` is set.
    pub solution: Solution,
    /// Why it failed, if it did.
    pub error: Option<IkError>,
}

impl Attempt {
    /// As a `Result`.
    pub fn into_result(self) -> Result<Solution, IkError> {
        match self.error {
            None => Ok(self.solution),
            Some(e) => Err(e),
        }
    }
}

/// Solves for `target_m` (base frame, m) from `seed_rad` with λ = 0.
pub fn solve(
    chain: &Chain,
    qmax_rad: &[f64],
    target_m: [f64; 2],
    seed_rad: &[f64],
    opts: &Options,
) -> Result<Solution, IkError> {
    solve_attempt(chain, qmax_rad, target_m, seed_rad, [0.0; 2], opts).into_result()
}

/// The cost of `opts.method` with these limits.
pub fn cost_of<'a>(method: Method, qmax_rad: &'a [f64]) -> Cost<'a> {
    match method {
        Method::Barrier => Cost::Barrier { qmax_rad },
        Method::Unweighted => Cost::Unweighted,
    }
}

/// Checks the arguments of a solve.
pub fn validate(
    chain: &Chain,
    qmax_rad: &[f64],
    target_m: [f64; 2],
    seed_rad: &[f64],
    method: Method,
) -> Result<(), InvalidInput> {
    let n = chain.n();
    if !(target_m[0].is_finite() && target_m[1].is_finite()) {
        return Err(InvalidInput::Target(target_m[0], target_m[1]));
    }
    if qmax_rad.len() != n {
        return Err(InvalidInput::LimitCount {
            got: qmax_rad.len(),
            n,
        });
    }
    if let Some((i, &v)) = qmax_rad
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        return Err(InvalidInput::Limit {
            joint: i + 1,
            value_rad: v,
        });
    }
    if seed_rad.len() != n {
        return Err(InvalidInput::SeedCount {
            got: seed_rad.len(),
            n,
        });
    }
    for (i, (&q, &m)) in seed_rad.iter().zip(qmax_rad).enumerate() {
        if !q.is_finite() || (method == Method::Barrier && q.abs() >= m) {
            return Err(InvalidInput::Seed {
                joint: i + 1,
                value_rad: q,
            });
        }
    }
    Ok(())
}

/// Like [`solve`], from a given λ too, always returning the last iterate.
///
/// One piece: the Newton iteration (KKT step, barrier line search, stopping tests) is one loop over
/// one iterate; the steps themselves are `newton` and `linalg`.
pub fn solve_attempt(
    chain: &Chain,
    qmax_rad: &[f64],
    target_m: [f64; 2],
    seed_rad: &[f64],
    seed_lambda: [f64; 2],
    opts: &Options,
) -> Attempt {
    let cost = cost_of(opts.method, qmax_rad);
    let snapshot = |newton: &Newton, res: Option<Residuals>| {
        let problem = Problem {
            chain,
            target_m: Point2::from(target_m),
            cost,
            offset: None,
        };
        let res = res.unwrap_or_else(|| newton.residuals(&problem));
        Solution::from_iterate(newton, &res, cost)
    };
    if let Err(e) = validate(chain, qmax_rad, target_m, seed_rad, opts.method) {
        let n = chain.n();
        let q: JointVec = std::iter::repeat_n(0.0, n).collect();
        let newton = Newton::new(&q, [0.0; 2]);
        return Attempt {
            solution: Solution {
                q_rad: q,
                lambda: [0.0; 2],
                iterations: 0,
                residual_m: f64::NAN,
                stationarity: f64::NAN,
                cost: cost.value(newton.q()).unwrap_or(f64::INFINITY),
            },
            error: Some(e.into()),
        };
    }
    let problem = Problem {
        chain,
        target_m: Point2::from(target_m),
        cost,
        offset: None,
    };
    let mut newton = Newton::new(seed_rad, seed_lambda);
    let beyond_reach = Point2::from(target_m).coords.norm() > chain.reach_m() * (1.0 + 1e-12);
    if !beyond_reach {
        newton.bend_if_straight(&problem, opts.bend_rad);
        for _ in 0..=opts.max_iterations {
            match newton.step(&problem, opts) {
                Ok(Progress::Converged(res)) => {
                    return Attempt {
                        solution: snapshot(&newton, Some(res)),
                        error: None,
                    };
                }
                Ok(Progress::Stepped { .. }) => {}
                Err(_) => break,
            }
        }
    }
    let (closest, distance_m, feasible_q) = closest_reachable(chain, cost, target_m, newton.q());
    if !beyond_reach && distance_m <= UNREACHABLE_M.max(opts.tol_m) {
        // Feasibility restoration: the Newton iteration stalled (its line search found no
        // descent), but a feasible point exists. Re-solve once from it; the KKT system is
        // regular there, away from the stalled iterate's basin.
        let mut retry = Newton::new(&feasible_q[..chain.n()], [0.0; 2]);
        for _ in 0..=opts.max_iterations {
            match retry.step(&problem, opts) {
                Ok(Progress::Converged(res)) => {
                    return Attempt {
                        solution: snapshot(&retry, Some(res)),
                        error: None,
                    };
                }
                Ok(Progress::Stepped { .. }) => {}
                Err(_) => break,
            }
        }
    }
    let solution = snapshot(&newton, None);
    let error = if distance_m > UNREACHABLE_M.max(opts.tol_m) {
        IkError::Unreachable {
            closest_m: [closest.x, closest.y],
            distance_m,
        }
    } else {
        IkError::NotConverged {
            residual_m: solution.residual_m,
            stationarity: solution.stationarity,
            iterations: solution.iterations,
        }
    };
    Attempt {
        solution,
        error: Some(error),
    }
}

/// The closest tool position to `target_m` that the cost's domain allows, by a projected
/// Levenberg-Marquardt descent on ½|g(q) − x|² from `start` and from the chain stretched towards
/// the target. Only used to tell "unreachable" from "not converged", so it is allowed to be slow.
fn closest_reachable(
    chain: &Chain,
    cost: Cost<'_>,
    target_m: [f64; 2],
    start: &[f64],
) -> (Point2<f64>, f64, Vn) {
    let n = chain.n();
    let x = Point2::from(target_m);
    let aimed = aimed_at(chain, x);
    let mut seed: Vn = [0.0; crate::MAX_JOINTS];
    seed[..n].copy_from_slice(&start[..n]);
    let mut best = (chain.forward(start), f64::INFINITY, seed);
    for s in [&start[..n], &aimed[..n]] {
        let found = least_squares(chain, x, s, |q| {
            cost.clamp_inside(q, 1e-9);
            true
        });
        if found.1 < best.1 {
            best = found;
        }
    }
    best
}

/// The straight chain with its first joint turned towards `x` (a seed for reaching far).
pub(crate) fn aimed_at(chain: &Chain, x: Point2<f64>) -> Vn {
    let mut aimed = [0.0; crate::MAX_JOINTS];
    aimed[0] = (x.y.atan2(x.x) - chain.base_rad() + std::f64::consts::PI)
        .rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    aimed
}

/// Projected Levenberg-Marquardt on ½|g(q) − x|² from `start`: every trial is first moved into
/// the domain by `project` (false: no admissible point there, the trial is rejected). Returns the
/// tool point reached, its distance from `x` and the joint angles.
#[allow(clippy::needless_range_loop)]
pub(crate) fn least_squares(
    chain: &Chain,
    x: Point2<f64>,
    start: &[f64],
    mut project: impl FnMut(&mut [f64]) -> bool,
) -> (Point2<f64>, f64, Vn) {
    let n = chain.n();
    let mut q: Vn = [0.0; crate::MAX_JOINTS];
    q[..n].copy_from_slice(start);
    if !project(&mut q[..n]) {
        return (chain.forward(&q[..n]), f64::INFINITY, q);
    }
    let mut c: Vector2<f64> = chain.forward(&q[..n]) - x;
    let mut mu = 1e-3;
    for _ in 0..200 {
        let jac = chain.jacobian(&q[..n]);
        let mut a: Mn = [[0.0; crate::MAX_JOINTS]; crate::MAX_JOINTS];
        let mut b: Vn = [0.0; crate::MAX_JOINTS];
        for i in 0..n {
            for k in 0..n {
                a[i][k] = jac[i].dot(&jac[k]);
            }
            a[i][i] += mu;
            b[i] = -jac[i].dot(&c);
        }
        if !cholesky(&mut a, n) {
            mu *= 10.0;
            continue;
        }
        cholesky_solve(&a, n, &mut b);
        let mut trial = q;
        for i in 0..n {
            trial[i] += b[i];
        }
        let ok = project(&mut trial[..n]);
        let ct = chain.forward(&trial[..n]) - x;
        if ok && ct.norm() < c.norm() {
            let gain = c.norm() - ct.norm();
            q = trial;
            c = ct;
            mu = (mu / 3.0).max(1e-12);
            if gain < 1e-15 {
                break;
            }
        } else {
            mu *= 4.0;
            if mu > 1e8 {
                break;
            }
        }
    }
    (x + c, c.norm(), q)
}

#[cfg(test)]
mod adaptive_tests;
#[cfg(test)]
mod tests;
