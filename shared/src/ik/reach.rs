//! Reaching a tool point from a nearby pose without leaving the load-dependent limits: projected
//! Gauss-Newton with an active set. The reachable workspace is flooded with it, and the adaptive
//! IK restores feasibility with it where its own restoration keeps clear of the limits.

use nalgebra::{Point2, Vector2};

use super::limit_fn::{LimitFn, project_inside_with_limits};
use crate::kinematics::{Chain, JointMatrix};
use crate::{JointVec, MAX_JOINTS};

/// [`reach`] counts a point as reached when it ends this close to it, m.
pub const REACHED_M: f64 = 1e-6;

/// A joint this close to its limit (share of it) is held on it by a step that pushes it out.
const NEAR_LIMIT: f64 = 1e-3;

/// Relative error decrease below which an accepted full step counts as a stall.
const STALL_GAIN: f64 = 0.01;

/// Largest joint step of one Gauss-Newton iteration, rad.
const STEP_CAP_RAD: f64 = 0.2;

/// Projected Gauss-Newton with an active set on |g(q) − x|, from a pose inside its own limits.
///
/// A joint at its limit that the step would push past it is held on the limit: since the limit
/// moves with the pose, it follows it to first order, dq_k = s_k ∇q_max,k · dq (s_k the side),
/// and the step is solved over the free joints with the Jacobian that includes that
/// (Levenberg-Marquardt damping on the 2 × 2 system keeps it monotone). Without this the clamped
/// joints drag the tool off every step and convergence is linear and slow. Every trial is moved
/// back inside its own limits. `None` when it stops short of [`REACHED_M`], or as soon as two
/// full steps running gain under 1 % each (converging on a point short of the target). No heap.
pub fn reach(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    from_rad: &[f64],
    x: Point2<f64>,
    iterations: usize,
    margin: f64,
) -> Option<JointVec> {
    let n = chain.n();
    if from_rad.len() != n {
        return None;
    }
    let mut q = [0.0; MAX_JOINTS];
    q[..n].copy_from_slice(from_rad);
    let mut err = chain.forward(&q[..n]) - x;
    let mut mu = 1e-9;
    let mut stalls = 0;
    // ξ(q) at the current pose: evaluated once here, then taken from the projection of each
    // accepted trial (the limits are most of what a step costs).
    let mut xi = limit_fn.qmax_rad(&q[..n])?;
    for _ in 0..iterations {
        if err.norm() <= REACHED_M {
            return Some(q[..n].iter().copied().collect());
        }
        let mut qmax = xi.clone();
        qmax.iter_mut().for_each(|m| *m *= 1.0 - margin);
        let at_limit: [bool; MAX_JOINTS] =
            std::array::from_fn(|k| k < n && q[k].abs() >= qmax[k] * (1.0 - NEAR_LIMIT));
        let grad = if at_limit.iter().any(|a| *a) {
            Some(limit_fn.qmax_with_jacobian(&q[..n])?.1 * (1.0 - margin))
        } else {
            None
        };
        let step = constrained_step(chain, &q[..n], err, mu, &at_limit, grad.as_ref())?;
        let big = step[..n].iter().fold(0.0f64, |m, s| m.max(s.abs()));
        let scale = if big > STEP_CAP_RAD {
            STEP_CAP_RAD / big
        } else {
            1.0
        };
        let mut trial = q;
        for k in 0..n {
            trial[k] += scale * step[k];
        }
        let trial_xi = project_inside_with_limits(limit_fn, &mut trial[..n], margin);
        let trial_err = chain.forward(&trial[..n]) - x;
        if let Some(trial_xi) = trial_xi.filter(|_| trial_err.norm() < err.norm()) {
            // A full step that gains under 1 % twice running is converging on a point short of
            // the target (it lies beyond the limits from here): give up instead of running out
            // the iterations, which is most of what mapping the workspace costs.
            let gain = 1.0 - trial_err.norm() / err.norm();
            stalls = if scale == 1.0 && gain < STALL_GAIN {
                stalls + 1
            } else {
                0
            };
            q = trial;
            err = trial_err;
            xi = trial_xi;
            mu = (mu / 10.0).max(1e-12);
            if stalls >= 2 && err.norm() > REACHED_M {
                return None;
            }
        } else {
            mu = if mu < 1e-6 { 1e-6 } else { mu * 10.0 };
            if mu > 1.0 {
                return None;
            }
        }
    }
    (err.norm() <= REACHED_M).then(|| q[..n].iter().copied().collect())
}

/// One damped Gauss-Newton step for the tool error `err`, with the joints that the step would
/// push past their limits held on them (see [`reach`]); `grad` = ∂q_max/∂q, needed when
/// any joint is at its limit.
fn constrained_step(
    chain: &Chain,
    q: &[f64],
    err: Vector2<f64>,
    mu: f64,
    at_limit: &[bool; MAX_JOINTS],
    grad: Option<&JointMatrix>,
) -> Option<[f64; MAX_JOINTS]> {
    let n = q.len();
    let jac = chain.jacobian(q);
    let side = |k: usize| q[k].signum();
    let mut held = [false; MAX_JOINTS];
    let mut step = [0.0; MAX_JOINTS];
    for _ in 0..=n {
        // How each free joint drags the held ones along: t = S (G_AF e_j + G_AA t), by fixed
        // point (the coupling of a limit to the other joints is well below 1).
        let follow = |j: usize, out: &mut [f64; MAX_JOINTS]| {
            *out = [0.0; MAX_JOINTS];
            let Some(g) = grad else { return };
            for _ in 0..12 {
                let prev = *out;
                for k in (0..n).filter(|&k| held[k]) {
                    let mut v = g[(k, j)];
                    for l in (0..n).filter(|&l| held[l]) {
                        v += g[(k, l)] * prev[l];
                    }
                    out[k] = side(k) * v;
                }
            }
        };
        let mut cols = [Vector2::zeros(); MAX_JOINTS];
        let mut drag = [[0.0; MAX_JOINTS]; MAX_JOINTS];
        for j in (0..n).filter(|&j| !held[j]) {
            follow(j, &mut drag[j]);
            cols[j] = jac[j];
            for k in (0..n).filter(|&k| held[k]) {
                cols[j] += jac[k] * drag[j][k];
            }
        }
        let (mut a, mut b, mut d) = (mu, 0.0, mu);
        for c in cols.iter().take(n) {
            a += c.x * c.x;
            b += c.x * c.y;
            d += c.y * c.y;
        }
        let det = a * d - b * b;
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let w = [(d * err.x - b * err.y) / det, (a * err.y - b * err.x) / det];
        step = [0.0; MAX_JOINTS];
        for j in (0..n).filter(|&j| !held[j]) {
            let dj = -(cols[j].x * w[0] + cols[j].y * w[1]);
            step[j] += dj;
            for k in (0..n).filter(|&k| held[k]) {
                step[k] += drag[j][k] * dj;
            }
        }
        // The first free joint at its limit whose slack q_max − s·q the step would use up.
        let pushed = (0..n).find(|&k| {
            if held[k] || !at_limit[k] {
                return false;
            }
            let dm = grad.map_or(0.0, |g| (0..n).map(|l| g[(k, l)] * step[l]).sum::<f64>());
            dm - side(k) * step[k] < 0.0
        });
        match pushed {
            Some(k) => held[k] = true,
            None => return Some(step),
        }
    }
    Some(step)
}
