//! One safeguarded KKT Newton iteration (eqs. 6-11, docs/design.md §2.6), exposed so that callers can
//! change the limits or the homotopy offset between iterations (the continuation of eq. 18).
//!
//! The residual solved is `G(q, λ) = ∇Λ(q, λ) − offset`, with ∇Λ = [∇f + Jᵀλ; g(q) − x]. An
//! offset is the KKT system of `min f(q) − o_qᵀq  s.t.  g(q) = x + o_x`, so the ℓ1 merit function
//! and its line search carry over unchanged.

// Dense kernels read clearest with explicit indices into several arrays at once.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Point2, Vector2};

use super::Options;
use super::cost::Cost;
use super::linalg::{Kkt, Mn, Vn, dot};
use crate::kinematics::Chain;
use crate::{JointVec, MAX_JOINTS};

/// A homotopy offset, eq. 18: `(1 − α) ∇Λ(q₀, λ₀)`, subtracted from the KKT residual.
#[derive(Debug, Clone, PartialEq)]
pub struct Offset {
    /// Stationarity part, one entry per joint.
    pub grad: JointVec,
    /// Constraint part, m.
    pub target_m: Vector2<f64>,
}

impl Offset {
    /// `weight · ∇Λ(q₀, λ₀)` of `problem` (whose own offset is ignored); weight = 1 − α.
    pub fn scaled_kkt(
        problem: &Problem<'_>,
        q0_rad: &[f64],
        lambda0: [f64; 2],
        weight: f64,
    ) -> Self {
        let plain = Problem {
            offset: None,
            ..*problem
        };
        let n = problem.chain.n();
        let (grad, c) = kkt_residual(&plain, &to_vn(q0_rad), n, Vector2::from(lambda0));
        Self {
            grad: grad[..n].iter().map(|g| g * weight).collect(),
            target_m: c * weight,
        }
    }
}

/// What one iteration solves: the chain, the goal, the cost (with its current limits) and an
/// optional homotopy offset.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// The kinematic chain.
    pub chain: &'a Chain,
    /// Tool position wanted, base frame, m.
    pub target_m: Point2<f64>,
    /// Cost and its limits.
    pub cost: Cost<'a>,
    /// Homotopy offset (eq. 18), if any.
    pub offset: Option<&'a Offset>,
}

/// How far an iterate is from a KKT point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residuals {
    /// |g(q) − x| (minus the offset's part), m.
    pub constraint_m: f64,
    /// |∇f + Jᵀλ (− offset)|∞ / max(1, |∇f|∞): scaled stationarity.
    pub stationarity: f64,
}

impl Residuals {
    /// Whether both are within the options' tolerances.
    pub fn converged(&self, opts: &Options) -> bool {
        self.constraint_m < opts.tol_m && self.stationarity < opts.tol_stationarity
    }
}

/// What an iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// The iterate already met the stopping rule; nothing was changed.
    Converged(Residuals),
    /// A step was taken.
    Stepped {
        /// Residuals before the step.
        before: Residuals,
        /// Step length taken (after the cap and the fraction-to-boundary rule).
        alpha: f64,
        /// Whether J was rank deficient and the minimum-norm least-squares step was used.
        min_norm: bool,
        /// Inertia correction δ added to the Hessian.
        delta: f64,
    },
}

/// Why an iteration could not step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StepError {
    /// The iterate is outside the barrier's domain (e.g. the limits shrank past it).
    #[error("iterate outside the barrier's domain")]
    OutsideDomain,
    /// No inertia correction made the KKT matrix solvable.
    #[error("KKT matrix could not be factorised")]
    Singular,
    /// The line search found no acceptable step.
    #[error("line search failed")]
    LineSearch,
}

/// The state of a KKT Newton iteration: q, λ, and what the safeguards remember between steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Newton {
    n: usize,
    q: Vn,
    lambda: Vector2<f64>,
    delta_last: f64,
    iterations: usize,
}

fn to_vn(v: &[f64]) -> Vn {
    let mut out = [0.0; MAX_JOINTS];
    out[..v.len()].copy_from_slice(v);
    out
}

/// Everything one iterate needs, computed from a single pass over the chain.
struct Eval {
    /// Jacobian rows (∂x/∂q and ∂y/∂q).
    j: [Vn; 2],
    /// Hessian of λᵀg: entry (j, k) is `w[max(j, k)]`.
    w: Vn,
    grad: Vn,
    hdiag: Vn,
    /// Stationarity residual ∇f + Jᵀλ − o_q.
    r1: Vn,
    /// Constraint residual g − x − o_x.
    c: Vector2<f64>,
}

fn offset_parts(problem: &Problem<'_>, n: usize) -> (Vn, Vector2<f64>) {
    match problem.offset {
        Some(o) => (to_vn(&o.grad[..n]), o.target_m),
        None => ([0.0; MAX_JOINTS], Vector2::zeros()),
    }
}

fn evaluate(problem: &Problem<'_>, q: &Vn, n: usize, lambda: Vector2<f64>) -> Eval {
    let pts = problem.chain.joint_positions(&q[..n]);
    let tool = pts[n];
    let (o_q, o_x) = offset_parts(problem, n);
    let mut e = Eval {
        j: [[0.0; MAX_JOINTS]; 2],
        w: [0.0; MAX_JOINTS],
        grad: [0.0; MAX_JOINTS],
        hdiag: [0.0; MAX_JOINTS],
        r1: [0.0; MAX_JOINTS],
        c: tool - problem.target_m - o_x,
    };
    for i in 0..n {
        let r = tool - pts[i];
        e.j[0][i] = -r.y;
        e.j[1][i] = r.x;
        e.w[i] = -lambda.dot(&r);
        let (g, h) = problem.cost.grad_hess(i, q[i]);
        e.grad[i] = g;
        e.hdiag[i] = h;
        e.r1[i] = g + e.j[0][i] * lambda.x + e.j[1][i] * lambda.y - o_q[i];
    }
    e
}

/// ∇Λ(q, λ) minus the problem's offset: (stationarity part, constraint part).
fn kkt_residual(
    problem: &Problem<'_>,
    q: &Vn,
    n: usize,
    lambda: Vector2<f64>,
) -> (Vn, Vector2<f64>) {
    let e = evaluate(problem, q, n, lambda);
    (e.r1, e.c)
}

fn residuals_of(e: &Eval, n: usize) -> Residuals {
    let r_inf = e.r1[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let g_inf = e.grad[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    Residuals {
        constraint_m: e.c.norm(),
        stationarity: r_inf / g_inf.max(1.0),
    }
}

/// ℓ1 merit φ(q) = f(q) − o_qᵀq + ν |g(q) − x − o_x|₁, or `None` outside the barrier's domain.
fn merit(problem: &Problem<'_>, q: &Vn, n: usize, nu: f64) -> Option<f64> {
    let f = problem.cost.value(&q[..n])?;
    let (o_q, o_x) = offset_parts(problem, n);
    let c = problem.chain.forward(&q[..n]) - problem.target_m - o_x;
    Some(f - dot(&o_q, q, n) + nu * c.lp_norm(1))
}

/// The rank of J counts as 1 when σ₂/σ₁ is below this.
const RANK_TOL: f64 = 1e-7;

/// Unit direction of J's range when J is (numerically) of rank 1, else `None`.
fn rank_one_direction(j: &[Vn; 2], n: usize) -> Option<Vector2<f64>> {
    let a = dot(&j[0], &j[0], n);
    let b = dot(&j[0], &j[1], n);
    let d = dot(&j[1], &j[1], n);
    let half_tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let big = half_tr + disc;
    let small = (half_tr - disc).max(0.0);
    if big <= 0.0 || small > RANK_TOL * RANK_TOL * big {
        return None;
    }
    // Eigenvector of [[a, b], [b, d]] for `big`.
    let v = if (big - a).abs() > (big - d).abs() {
        Vector2::new(b, big - a)
    } else {
        Vector2::new(big - d, b)
    };
    let norm = v.norm();
    Some(if norm > 0.0 {
        v / norm
    } else {
        Vector2::new(1.0, 0.0)
    })
}

impl Newton {
    /// Starts at `q_rad` with multipliers `lambda`.
    pub fn new(q_rad: &[f64], lambda: [f64; 2]) -> Self {
        Self {
            n: q_rad.len().min(MAX_JOINTS),
            q: to_vn(q_rad),
            lambda: Vector2::from(lambda),
            delta_last: 0.0,
            iterations: 0,
        }
    }

    /// Current joint angles.
    pub fn q(&self) -> &[f64] {
        &self.q[..self.n]
    }

    /// Current multipliers λ.
    pub fn lambda(&self) -> [f64; 2] {
        [self.lambda.x, self.lambda.y]
    }

    /// Steps taken so far.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Residuals of the current iterate for `problem`.
    pub fn residuals(&self, problem: &Problem<'_>) -> Residuals {
        residuals_of(&evaluate(problem, &self.q, self.n, self.lambda), self.n)
    }

    /// ∇Λ(q, λ) minus the offset at the current iterate: per-joint part and constraint part.
    pub fn kkt_residual(&self, problem: &Problem<'_>) -> (JointVec, Vector2<f64>) {
        let (g, c) = kkt_residual(problem, &self.q, self.n, self.lambda);
        (g[..self.n].iter().copied().collect(), c)
    }

    /// If the chain is straight (J of rank 1) and the goal lies on its line, the Newton step is
    /// zero: bend every joint by `bend_rad` (a C shape) so that the chain can fold. Returns whether
    /// it bent.
    pub fn bend_if_straight(&mut self, problem: &Problem<'_>, bend_rad: f64) -> bool {
        // Cheap test first: a chain with a bent joint is not collinear.
        if self.q[1..self.n].iter().any(|q| q.sin().abs() > 1e-9) {
            return false;
        }
        let e = evaluate(problem, &self.q, self.n, self.lambda);
        let Some(a) = rank_one_direction(&e.j, self.n) else {
            return false;
        };
        let c_norm = e.c.norm();
        if c_norm == 0.0 || a.dot(&e.c).abs() > 1e-9 * c_norm {
            return false;
        }
        for q in &mut self.q[..self.n] {
            *q += bend_rad;
        }
        problem.cost.clamp_inside(&mut self.q[..self.n], 1e-3);
        true
    }

    /// One safeguarded Newton iteration on `problem`; checks the stopping rule first.
    pub fn step(&mut self, problem: &Problem<'_>, opts: &Options) -> Result<Progress, StepError> {
        let n = self.n;
        if !problem.cost.inside(&self.q[..n]) {
            return Err(StepError::OutsideDomain);
        }
        let e = evaluate(problem, &self.q, n, self.lambda);
        let before = residuals_of(&e, n);
        if before.converged(opts) {
            return Ok(Progress::Converged(before));
        }
        let mut h: Mn = [[0.0; MAX_JOINTS]; MAX_JOINTS];
        for (jj, row) in h.iter_mut().enumerate().take(n) {
            for (k, v) in row.iter_mut().enumerate().take(n) {
                *v = e.w[jj.max(k)];
            }
            row[jj] += e.hdiag[jj];
        }
        let rank_one = rank_one_direction(&e.j, n);
        let (rows, m, r2) = match rank_one {
            // Minimum-norm least-squares step: only the constraint along J's range can be met to
            // first order; the multiplier moves along that direction only.
            Some(a) => {
                let mut row = [0.0; MAX_JOINTS];
                for (i, v) in row.iter_mut().enumerate().take(n) {
                    *v = a.x * e.j[0][i] + a.y * e.j[1][i];
                }
                ([row, [0.0; MAX_JOINTS]], 1, [a.dot(&e.c), 0.0])
            }
            None => (e.j, 2, [e.c.x, e.c.y]),
        };
        let kkt = Kkt {
            h: &h,
            a: &rows,
            m,
            r1: &e.r1,
            r2,
        };
        let step = kkt.solve(n, self.delta_last).ok_or(StepError::Singular)?;
        self.delta_last = step.delta;
        let mut p = step.p;
        let mut dl = match rank_one {
            Some(a) => a * step.mu[0],
            None => Vector2::new(step.mu[0], step.mu[1]),
        };
        let p_inf = p[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if p_inf > opts.step_cap_rad {
            let s = opts.step_cap_rad / p_inf;
            p[..n].iter_mut().for_each(|v| *v *= s);
            dl *= s;
        }
        let alpha_max = problem
            .cost
            .max_step(&self.q[..n], &p[..n], opts.fraction_to_boundary);
        let alpha = if rank_one.is_some() {
            // The first step off the singular straight chain is taken whole: the ℓ1 merit's
            // directional derivative is not negative for a least-squares step.
            alpha_max
        } else {
            self.line_search(problem, &e, &h, &p, dl, step.delta, alpha_max)?
        };
        for i in 0..n {
            self.q[i] += alpha * p[i];
        }
        self.lambda += dl * alpha;
        self.iterations += 1;
        Ok(Progress::Stepped {
            before,
            alpha,
            min_norm: rank_one.is_some(),
            delta: step.delta,
        })
    }

    /// Backtracking Armijo search on the ℓ1 merit. The penalty ν is chosen afresh every
    /// iteration (it may fall again): a penalty that only grows stalls after the large
    /// multipliers of the near-singular first steps.
    #[allow(clippy::too_many_arguments)]
    fn line_search(
        &self,
        problem: &Problem<'_>,
        e: &Eval,
        h: &Mn,
        p: &Vn,
        dl: Vector2<f64>,
        delta: f64,
        alpha_max: f64,
    ) -> Result<f64, StepError> {
        let n = self.n;
        let (o_q, _) = offset_parts(problem, n);
        let mut gp = 0.0;
        let mut php = 0.0;
        for i in 0..n {
            gp += (e.grad[i] - o_q[i]) * p[i];
            let mut hp = delta * p[i];
            for k in 0..n {
                hp += h[i][k] * p[k];
            }
            php += p[i] * hp;
        }
        let c1 = e.c.lp_norm(1);
        let lambda_plus = self.lambda + dl;
        let mut nu = lambda_plus.amax() * 1.1 + 1e-6;
        if c1 > 0.0 {
            let need = (gp + 0.5 * php.max(0.0)) / (0.5 * c1);
            nu = nu.max(need);
        }
        let dphi = gp - nu * c1;
        let phi0 = merit(problem, &self.q, n, nu).ok_or(StepError::OutsideDomain)?;
        let slack = 1e-14 * (1.0 + phi0.abs());
        let mut alpha = alpha_max;
        let mut trial = [0.0; MAX_JOINTS];
        for _ in 0..50 {
            for i in 0..n {
                trial[i] = self.q[i] + alpha * p[i];
            }
            if let Some(phi) = merit(problem, &trial, n, nu)
                && phi <= phi0 + 1e-4 * alpha * dphi.min(0.0) + slack
            {
                return Ok(alpha);
            }
            alpha *= 0.5;
            if alpha < 1e-12 {
                break;
            }
        }
        Err(StepError::LineSearch)
    }
}
