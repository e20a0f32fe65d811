//! The two ways of handling load-dependent limits that the paper rejects (section IV), kept to
//! measure them against the continuation of [`super::adaptive`]:
//! - [`naive_composite`]: put ξ(q) straight into the barrier, f(q) = Σ φ(q_i / ξ_i(q)), and run
//!   Newton with the Jacobians recomputed through ξ (gradient by the chain rule, Hessian by
//!   differences of it);
//! - [`naive_refresh`]: put ξ(q_k) into the barrier at every iterate but keep the fixed-limit
//!   iteration matrices (no dξ/dq), from q = 0, with no homotopy and no undoing of steps.

// Dense kernels read clearest with explicit indices into several arrays at once.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Point2, Vector2};

use super::Options;
use super::cost::Cost;
use super::limit_fn::LimitFn;
use super::linalg::{Kkt, Mn, Vn};
use super::newton::{Newton, Problem, Progress};
use crate::kinematics::Chain;
use crate::{JointVec, MAX_JOINTS};

/// How a naive attempt ended.
#[derive(Debug, Clone, PartialEq)]
pub struct NaiveOutcome {
    /// The stopping rule was met.
    pub converged: bool,
    /// The final q reaches the target (≤ 1e-9 m) strictly inside q_max(q).
    pub self_consistent: bool,
    /// Newton iterations taken.
    pub iterations: usize,
    /// The final joint angles.
    pub q_rad: JointVec,
}

fn outcome(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target: Point2<f64>,
    q: &[f64],
    converged: bool,
    iterations: usize,
) -> NaiveOutcome {
    let inside = limit_fn
        .qmax_rad(q)
        .is_some_and(|m| q.iter().zip(&m).all(|(a, b)| a.abs() < *b));
    NaiveOutcome {
        converged,
        self_consistent: converged && inside && (chain.forward(q) - target).norm() <= 1e-9,
        iterations,
        q_rad: q.iter().copied().collect(),
    }
}

/// ξ(q_k) refreshed into the barrier at every iterate, fixed-limit iteration matrices, from q = 0.
pub fn naive_refresh(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    opts: &Options,
) -> NaiveOutcome {
    let n = chain.n();
    let target = Point2::from(target_m);
    let zeros = [0.0; MAX_JOINTS];
    let mut newton = Newton::new(&zeros[..n], [0.0; 2]);
    let Some(mut qmax) = limit_fn.qmax_rad(&zeros[..n]) else {
        return outcome(chain, limit_fn, target, &zeros[..n], false, 0);
    };
    let p = Problem {
        chain,
        target_m: target,
        cost: Cost::Barrier { qmax_rad: &qmax },
        offset: None,
    };
    newton.bend_if_straight(&p, opts.bend_rad);
    for _ in 0..opts.max_iterations {
        let p = Problem {
            chain,
            target_m: target,
            cost: Cost::Barrier { qmax_rad: &qmax },
            offset: None,
        };
        match newton.step(&p, opts) {
            Ok(Progress::Converged(_)) => {
                return outcome(
                    chain,
                    limit_fn,
                    target,
                    newton.q(),
                    true,
                    newton.iterations(),
                );
            }
            Ok(Progress::Stepped { .. }) => match limit_fn.qmax_rad(newton.q()) {
                Some(m) => qmax = m,
                None => break,
            },
            Err(_) => break,
        }
    }
    outcome(
        chain,
        limit_fn,
        target,
        newton.q(),
        false,
        newton.iterations(),
    )
}

/// ∇ of f(q) = Σ φ(q_i / ξ_i(q)), φ(s) = s² − ln(1 − s²), by the chain rule; `None` outside the
/// domain or where ξ is undefined.
fn composite_gradient(limit_fn: &dyn LimitFn, q: &[f64]) -> Option<(f64, Vn)> {
    let n = q.len();
    let (xi, dxi) = limit_fn.qmax_with_jacobian(q)?;
    let mut f = 0.0;
    let mut g = [0.0; MAX_JOINTS];
    for i in 0..n {
        let s = q[i] / xi[i];
        let s2 = s * s;
        if s2 >= 1.0 {
            return None;
        }
        f += s2 - (-s2).ln_1p();
        let dphi = 2.0 * s * (2.0 - s2) / (1.0 - s2);
        // ∂s_i/∂q_j = δ_ij / ξ_i − q_i / ξ_i² ∂ξ_i/∂q_j.
        g[i] += dphi / xi[i];
        for j in 0..n {
            g[j] -= dphi * q[i] / (xi[i] * xi[i]) * dxi[(i, j)];
        }
    }
    Some((f, g))
}

/// ξ(q) straight into the barrier, Newton with the Jacobians recomputed through ξ.
///
/// One piece: the rejected method kept whole for comparison, as it would be written without the
/// continuation.
pub fn naive_composite(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    target_m: [f64; 2],
    opts: &Options,
) -> NaiveOutcome {
    let n = chain.n();
    let target = Point2::from(target_m);
    let mut q = [opts.bend_rad; MAX_JOINTS];
    let mut lambda = Vector2::zeros();
    let mut delta_hint = 0.0;
    let fail = |q: &Vn, it| outcome(chain, limit_fn, target, &q[..n], false, it);
    for it in 0..opts.max_iterations {
        let Some((_, grad)) = composite_gradient(limit_fn, &q[..n]) else {
            return fail(&q, it);
        };
        let jac = chain.jacobian(&q[..n]);
        let c = chain.forward(&q[..n]) - target;
        let mut r1 = [0.0; MAX_JOINTS];
        let mut rows = [[0.0; MAX_JOINTS]; 2];
        for i in 0..n {
            r1[i] = grad[i] + jac[i].dot(&lambda);
            rows[0][i] = jac[i].x;
            rows[1][i] = jac[i].y;
        }
        let g_inf = grad[..n].iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let r_inf = r1[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if c.norm() < opts.tol_m && r_inf / g_inf < opts.tol_stationarity {
            return outcome(chain, limit_fn, target, &q[..n], true, it);
        }
        // Hessian of the composite cost by central differences of its gradient.
        let mut h: Mn = [[0.0; MAX_JOINTS]; MAX_JOINTS];
        let step = 1e-6;
        for j in 0..n {
            let mut qp = q;
            let mut qm = q;
            qp[j] += step;
            qm[j] -= step;
            let (Some((_, gp)), Some((_, gm))) = (
                composite_gradient(limit_fn, &qp[..n]),
                composite_gradient(limit_fn, &qm[..n]),
            ) else {
                return fail(&q, it);
            };
            for i in 0..n {
                h[i][j] = (gp[i] - gm[i]) / (2.0 * step);
            }
        }
        let ch = chain.constraint_hessian(&q[..n], lambda);
        for i in 0..n {
            for j in 0..n {
                h[i][j] = 0.5 * (h[i][j] + h[j][i]);
            }
        }
        for i in 0..n {
            for j in 0..n {
                h[i][j] += ch[(i, j)];
            }
        }
        let kkt = Kkt {
            h: &h,
            a: &rows,
            m: 2,
            r1: &r1,
            r2: [c.x, c.y],
        };
        let Some(s) = kkt.solve(n, delta_hint) else {
            return fail(&q, it);
        };
        delta_hint = s.delta;
        let mut p = s.p;
        let mut dl = Vector2::new(s.mu[0], s.mu[1]);
        let p_inf = p[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if p_inf > opts.step_cap_rad {
            let k = opts.step_cap_rad / p_inf;
            p[..n].iter_mut().for_each(|v| *v *= k);
            dl *= k;
        }
        // Stay in the composite barrier's domain by halving; no merit function.
        let mut alpha = 1.0;
        loop {
            let mut trial = q;
            for i in 0..n {
                trial[i] += alpha * p[i];
            }
            if composite_gradient(limit_fn, &trial[..n]).is_some() {
                q = trial;
                break;
            }
            alpha *= 0.5;
            if alpha < 1e-10 {
                return fail(&q, it);
            }
        }
        lambda += dl * alpha;
    }
    fail(&q, opts.max_iterations)
}
