//! Continuation IK with load-dependent limits (paper section IV, eq. 18; docs/design.md §2.6).
//!
//! The limits depend on the pose: q_max,i(q) = ξ_i(q) (eq. 17). Solved is the fixed point "q is the
//! barrier optimum for the limits at q", by the homotopy
//! G(α; q, λ) = ∇Λ(q, λ) − (1 − α) ∇Λ(q₀, λ₀) = 0 from a known (q₀, λ₀) at α = 0 to α = 1, a few
//! Newton corrector steps per α, the limits refreshed after each step (treated as constants inside
//! a step, which is what keeps the KKT matrix well posed). Steps that would leave the refreshed
//! limits are undone and α's increment halved. The result is self-consistent: every
//! |q_i| < q_max,i(q) at the returned q.

use nalgebra::Point2;

use super::cost::Cost;
use super::limit_fn::{LimitFn, project_inside, strictly_inside};
use super::newton::{Newton, Offset, Problem, Progress};
use super::{IkError, InvalidInput, Options, Solution, UNREACHABLE_M, solve_attempt};
use crate::JointVec;
use crate::kinematics::Chain;

/// Settings of the continuation.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveOptions {
    /// The Newton settings (the final tolerances are these).
    pub newton: Options,
    /// First increment of α.
    pub first_alpha_step: f64,
    /// Smallest increment of α before giving up.
    pub min_alpha_step: f64,
    /// Corrector steps allowed per α before the increment is halved.
    pub correctors_per_alpha: usize,
    /// Intermediate α are accepted at these looser tolerances (m, scaled stationarity).
    pub loose_tol: (f64, f64),
    /// Total Newton steps allowed.
    pub max_steps: usize,
}

impl Default for AdaptiveOptions {
    fn default() -> Self {
        Self {
            newton: Options::default(),
            first_alpha_step: 0.5,
            min_alpha_step: 1e-4,
            correctors_per_alpha: 8,
            loose_tol: (1e-5, 1e-4),
            max_steps: 300,
        }
    }
}

/// A self-consistent solution.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveSolution {
    /// q, λ, residuals and cost, all with the limits at q.
    pub solution: Solution,
    /// q_max(q) at the returned q, rad.
    pub qmax_rad: JointVec,
    /// α increments accepted (0 if the start was already the fixed point).
    pub continuation_steps: usize,
    /// Newton steps, the fixed-limit start included.
    pub newton_steps: usize,
    /// Whether the homotopy had to start from the straight chain (target homotopy) because the
    /// fixed-limit solution lay outside its own limits.
    pub from_straight: bool,
}

/// ξ(q) at a new iterate, if it can be given there and q is strictly inside it.
fn refreshed_limits(limit_fn: &dyn LimitFn, q_rad: &[f64], n: usize) -> Option<JointVec> {
    limit_fn
        .qmax_rad(q_rad)
        .filter(|m| m.len() == n && strictly_inside(q_rad, m))
}

fn limits_at(limit_fn: &dyn LimitFn, q_rad: &[f64], n: usize) -> Result<JointVec, IkError> {
    match limit_fn.qmax_rad(q_rad) {
        Some(m) if m.len() == n && m.iter().all(|v| v.is_finite() && *v > 0.0) => Ok(m),
        _ => Err(IkError::LimitsUnavailable),
    }
}

/// Share of each limit the second restoration ([`super::reach::reach`]) keeps clear of: the
/// barrier continuation must start strictly inside.
const RESTORE_MARGIN: f64 = 1e-3;
/// Gauss-Newton steps of the second restoration.
const RESTORE_ITERATIONS: usize = 60;

/// Share of each load-dependent limit that [`closest_feasible`] keeps clear of: the point it
/// reports must solve as a goal of its own, and the barrier cannot reach its own boundary.
pub const CLOSEST_MARGIN: f64 = 0.02;

/// The reachable tool point nearest `target_m` under the load-dependent limits, and a pose that
/// reaches it strictly inside its own limits (by [`CLOSEST_MARGIN`]): projected
/// Levenberg-Marquardt on ½|g(q) − x|² from `start_rad` (e.g. where a failed solve stopped), from
/// the straight arm and from the straight arm turned towards the target; the best one wins.
/// `None` if no start gives a pose the muscles can hold.
pub fn closest_feasible(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    start_rad: &[f64],
) -> Option<(Point2<f64>, JointVec)> {
    let n = chain.n();
    let x = Point2::from(target_m);
    let zeros = [0.0; crate::MAX_JOINTS];
    let aimed = super::aimed_at(chain, x);
    let mut best: Option<(Point2<f64>, f64, JointVec)> = None;
    for s in [start_rad, &zeros[..n], &aimed[..n]] {
        if s.len() != n {
            continue;
        }
        let (p, d, q) =
            super::least_squares(chain, x, s, |q| project_inside(limit_fn, q, CLOSEST_MARGIN));
        if d.is_finite() && best.as_ref().is_none_or(|b| d < b.1) {
            best = Some((p, d, q[..n].iter().copied().collect()));
        }
    }
    best.map(|(p, _, q)| (p, q))
}

/// Solves for `target_m` with the limits `limit_fn` gives at the solution.
///
/// Start: the fixed-limit barrier optimum for the limits at q = 0; if that lies inside its own
/// limits, the homotopy only deforms the cost (the target is met throughout); otherwise it starts
/// from the straight chain and slides the target too.
pub fn solve_adaptive(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    opts: &AdaptiveOptions,
) -> Result<AdaptiveSolution, IkError> {
    solve_adaptive_attempt(chain, limit_fn, target_m, opts).map_err(|f| f.error)
}

/// A failed continuation: why, and the last iterate (for callers that report it).
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveFailure {
    /// Why.
    pub error: IkError,
    /// The last joint angles reached, rad.
    pub last_q_rad: JointVec,
}

impl From<IkError> for AdaptiveFailure {
    fn from(error: IkError) -> Self {
        Self {
            error,
            last_q_rad: JointVec::new(),
        }
    }
}

/// Like [`solve_adaptive`], keeping the last iterate of a failure.
// The last iterate travels on the stack: boxing it would allocate on every failed solve.
#[allow(clippy::result_large_err)]
pub fn solve_adaptive_attempt(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    opts: &AdaptiveOptions,
) -> Result<AdaptiveSolution, AdaptiveFailure> {
    if !(target_m[0].is_finite() && target_m[1].is_finite()) {
        return Err(IkError::from(InvalidInput::Target(target_m[0], target_m[1])).into());
    }
    let failed = match solve_from_start(chain, limit_fn, target_m, opts) {
        Ok(r) => return Ok(r),
        Err(f) if matches!(f.error, IkError::InvalidInput(_)) => return Err(f),
        Err(f) => f,
    };
    // Where the continuation stopped need not be a pose the muscles hold, nor the point nearest
    // the target (its straight path can leave the workspace of a curled arm). Search inside the
    // load-dependent limits: a pose that reaches the target restarts the continuation from
    // there (feasibility restoration); otherwise its point is the closest reachable one.
    let start: &[f64] = if failed.last_q_rad.len() == chain.n() {
        &failed.last_q_rad
    } else {
        &[]
    };
    let Some((p, q)) = closest_feasible(chain, limit_fn, target_m, start) else {
        return Err(stalled(chain, target_m, failed));
    };
    let distance_m = (p - Point2::from(target_m)).norm();
    if distance_m <= UNREACHABLE_M.max(opts.newton.tol_m) {
        let mut r = continue_from(chain, limit_fn, target_m, &q, [0.0; 2], opts)
            .map_err(|_| stalled(chain, target_m, failed))?;
        r.from_straight = false;
        return Ok(r);
    }
    // That search keeps CLOSEST_MARGIN clear of the limits; the target may lie in the thin band
    // nearer them. Reach it from there, just inside the limits, and continue from that pose (the
    // homotopy absorbs the last micrometre).
    if let Some(qr) = super::reach::reach(
        chain,
        limit_fn,
        &q,
        Point2::from(target_m),
        RESTORE_ITERATIONS,
        RESTORE_MARGIN,
    ) && let Ok(mut r) = continue_from(chain, limit_fn, target_m, &qr, [0.0; 2], opts)
    {
        r.from_straight = false;
        return Ok(r);
    }
    Err(AdaptiveFailure {
        error: IkError::Unreachable {
            closest_m: [p.x, p.y],
            distance_m,
        },
        last_q_rad: q,
    })
}

/// A continuation that stopped short of the target at a pose of the arm: the target lies inside
/// the fixed limits but no pose reaches it inside the limits at itself, so it is unreachable for
/// this load and the last iterate's point is the nearest one found. Other failures stay as they
/// are.
fn stalled(chain: &Chain, target_m: [f64; 2], f: AdaptiveFailure) -> AdaptiveFailure {
    /// Farther than this from the target, a stall point counts as "unreachable", m.
    const STALLED_M: f64 = 1e-6;
    match f.error {
        IkError::NotConverged { .. } | IkError::LimitsUnavailable
            if f.last_q_rad.len() == chain.n() =>
        {
            let p = chain.forward(&f.last_q_rad);
            let distance_m = (p - Point2::from(target_m)).norm();
            if distance_m > STALLED_M {
                AdaptiveFailure {
                    error: IkError::Unreachable {
                        closest_m: [p.x, p.y],
                        distance_m,
                    },
                    last_q_rad: f.last_q_rad,
                }
            } else {
                f
            }
        }
        _ => f,
    }
}

/// [`solve_adaptive_attempt`] without the restoration: from the fixed-limit optimum, else from
/// the straight arm.
#[allow(clippy::result_large_err)]
fn solve_from_start(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    opts: &AdaptiveOptions,
) -> Result<AdaptiveSolution, AdaptiveFailure> {
    let n = chain.n();
    let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
    let qmax0 = limits_at(limit_fn, &zeros, n)?;
    let start = solve_attempt(chain, &qmax0, target_m, &zeros, [0.0; 2], &opts.newton);
    let steps = start.solution.iterations;
    if let Some(IkError::Unreachable { .. }) = start.error {
        // Unreachable even inside the limits of the unloaded straight arm, which are the widest
        // for an upright arm; report it as such.
        return Err(AdaptiveFailure {
            error: start.error.unwrap_or(IkError::LimitsUnavailable),
            last_q_rad: start.solution.q_rad,
        });
    }
    if start.error.is_none() {
        let q0 = &start.solution.q_rad;
        let qmax_q0 = limits_at(limit_fn, q0, n)?;
        if strictly_inside(q0, &qmax_q0)
            && let Ok(mut r) =
                continue_from(chain, limit_fn, target_m, q0, start.solution.lambda, opts)
        {
            r.newton_steps += steps;
            return Ok(r);
        }
    }
    let mut r = continue_from(chain, limit_fn, target_m, &zeros, [0.0; 2], opts)?;
    r.newton_steps += steps;
    r.from_straight = true;
    Ok(r)
}

/// The homotopy of eq. 18 from (q₀, λ₀), which must lie strictly inside q_max(q₀).
///
/// One piece: α, its increment, the corrector's iterate, the last accepted point to undo to and the
/// refreshed limits are the loop's shared state; split, they would travel between functions as a
/// struct of a dozen fields.
#[allow(clippy::result_large_err)]
pub fn continue_from(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    q0_rad: &[f64],
    lambda0: [f64; 2],
    opts: &AdaptiveOptions,
) -> Result<AdaptiveSolution, AdaptiveFailure> {
    let n = chain.n();
    let target = Point2::from(target_m);
    let qmax_q0 = limits_at(limit_fn, q0_rad, n)?;
    if let Some(j) = q0_rad
        .iter()
        .zip(&qmax_q0)
        .position(|(q, m)| q.abs() >= m * (1.0 - 1e-9))
    {
        return Err(IkError::from(InvalidInput::Seed {
            joint: j + 1,
            value_rad: q0_rad[j],
        })
        .into());
    }
    let base = Problem {
        chain,
        target_m: target,
        cost: Cost::Barrier { qmax_rad: &qmax_q0 },
        offset: None,
    };
    let grad0 = Offset::scaled_kkt(&base, q0_rad, lambda0, 1.0);
    let mut newton = Newton::new(q0_rad, lambda0);
    let mut qmax = qmax_q0.clone();
    let loose = Options {
        tol_m: opts.loose_tol.0,
        tol_stationarity: opts.loose_tol.1,
        ..opts.newton.clone()
    };
    let (mut alpha, mut d_alpha) = (0.0f64, opts.first_alpha_step);
    let mut continuation_steps = 0;
    let mut total = 0;
    let mut bent = false;
    while alpha < 1.0 {
        let a_try = (alpha + d_alpha).min(1.0);
        let offset = Offset {
            grad: grad0.grad.iter().map(|g| g * (1.0 - a_try)).collect(),
            target_m: grad0.target_m * (1.0 - a_try),
        };
        let saved = (newton.clone(), qmax.clone());
        if !bent {
            // From the straight chain the first target offset may lie on its line.
            let problem = Problem {
                cost: Cost::Barrier { qmax_rad: &qmax },
                offset: Some(&offset),
                ..base
            };
            bent = newton.bend_if_straight(&problem, opts.newton.bend_rad);
            if bent {
                qmax = limits_at(limit_fn, newton.q(), n)?;
            }
            bent = true;
        }
        // Every α, 1 included, only needs the loose tolerance: the polish below finishes.
        let tol = &loose;
        let mut ok = false;
        for _ in 0..opts.correctors_per_alpha {
            let problem = Problem {
                cost: Cost::Barrier { qmax_rad: &qmax },
                offset: Some(&offset),
                ..base
            };
            match newton.step(&problem, tol) {
                Ok(Progress::Converged(_)) => {
                    ok = true;
                    break;
                }
                Ok(Progress::Stepped { .. }) => {
                    total += 1;
                    match refreshed_limits(limit_fn, newton.q(), n) {
                        Some(m) => qmax = m,
                        None => break,
                    }
                }
                Err(_) => break,
            }
        }
        if total > opts.max_steps {
            break;
        }
        if ok {
            alpha = a_try;
            continuation_steps += 1;
            d_alpha = (2.0 * d_alpha).min(1.0);
        } else {
            (newton, qmax) = saved;
            d_alpha *= 0.5;
            if d_alpha < opts.min_alpha_step {
                break;
            }
        }
    }
    // Polish at α = 1 with the limits refreshed after every step, until the stopping rule holds
    // with the limits of the final q.
    if alpha >= 1.0 {
        for _ in 0..opts.newton.max_iterations {
            let problem = Problem {
                cost: Cost::Barrier { qmax_rad: &qmax },
                ..base
            };
            match newton.step(&problem, &opts.newton) {
                Ok(Progress::Converged(res)) => {
                    let cost = Cost::Barrier { qmax_rad: &qmax };
                    return Ok(AdaptiveSolution {
                        solution: Solution::from_iterate(&newton, &res, cost),
                        qmax_rad: qmax,
                        continuation_steps,
                        newton_steps: total,
                        from_straight: false,
                    });
                }
                Ok(Progress::Stepped { .. }) => {
                    total += 1;
                    match refreshed_limits(limit_fn, newton.q(), n) {
                        Some(m) => qmax = m,
                        None => break,
                    }
                }
                Err(_) => break,
            }
        }
    }
    let problem = Problem {
        cost: Cost::Barrier { qmax_rad: &qmax },
        ..base
    };
    let res = newton.residuals(&problem);
    let last_q_rad: JointVec = newton.q().iter().copied().collect();
    let error = if res.constraint_m > UNREACHABLE_M && alpha < 1.0 {
        // The target homotopy never got there: report where it stayed.
        let p = chain.forward(newton.q());
        IkError::Unreachable {
            closest_m: [p.x, p.y],
            distance_m: (p - target).norm(),
        }
    } else {
        IkError::NotConverged {
            residual_m: res.constraint_m,
            stationarity: res.stationarity,
            iterations: total,
        }
    };
    Err(AdaptiveFailure { error, last_q_rad })
}

/// splitmix64: a seeded stream of uniform numbers in [0, 1), for reproducible test sets.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next number in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `count` tool positions of random poses (uniform in ±`range_rad` per joint, seeded) that lie
/// strictly inside their own limits: reachable, self-consistent targets.
pub fn consistent_targets(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    count: usize,
    range_rad: f64,
    seed: u64,
) -> Vec<[f64; 2]> {
    let mut rng = SplitMix(seed);
    let mut out = Vec::with_capacity(count);
    // Bounded: a limit function that accepts nothing gives fewer targets, not a hang.
    for _ in 0..count.saturating_mul(10_000) {
        if out.len() == count {
            break;
        }
        let q: JointVec = (0..chain.n())
            .map(|_| (2.0 * rng.uniform() - 1.0) * range_rad)
            .collect();
        if let Some(m) = limit_fn.qmax_rad(&q)
            && strictly_inside(&q, &m)
        {
            let p = chain.forward(&q);
            out.push([p.x, p.y]);
        }
    }
    out
}
