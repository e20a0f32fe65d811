//! The IK's seam to the joint limits: [`LimitFn`], q_max(q) as a function of the pose, with the
//! paper's load-dependent ξ(q) on a chain ([`ArmLimits`]) as one implementation (the current
//! limits that motion honours are the other: `crate::nominal::NominalModel`), and the projection
//! of a pose inside them that the continuation, the reach search and the workspace share.

use crate::JointVec;
use crate::kinematics::{Chain, JointMatrix};

/// Per-joint symmetric limits as a function of the pose: the seam to [`crate::limits`].
pub trait LimitFn {
    /// q_max,i(q) for every joint (rad, > 0), or `None` where they cannot be given (e.g. the
    /// muscles cannot hold the pose at all).
    fn qmax_rad(&self, q_rad: &[f64]) -> Option<JointVec>;

    /// q_max(q) and its Jacobian ∂q_max,i/∂q_j (top-left n × n block), for the naive solver that
    /// differentiates through the limits. Default: central finite differences.
    fn qmax_with_jacobian(&self, q_rad: &[f64]) -> Option<(JointVec, JointMatrix)> {
        let m = self.qmax_rad(q_rad)?;
        let mut jac = JointMatrix::zeros();
        let mut q: JointVec = q_rad.iter().copied().collect();
        let h = 1e-7;
        for j in 0..q_rad.len() {
            q[j] = q_rad[j] + h;
            let up = self.qmax_rad(&q)?;
            q[j] = q_rad[j] - h;
            let down = self.qmax_rad(&q)?;
            q[j] = q_rad[j];
            for i in 0..m.len() {
                jac[(i, j)] = (up[i] - down[i]) / (2.0 * h);
            }
        }
        Some((m, jac))
    }
}

impl<F: Fn(&[f64]) -> Option<JointVec>> LimitFn for F {
    fn qmax_rad(&self, q_rad: &[f64]) -> Option<JointVec> {
        self(q_rad)
    }
}

/// The arm's load-dependent limits ([`crate::limits::LoadLimits`]) on a chain, as a [`LimitFn`].
#[derive(Debug, Clone, Copy)]
pub struct ArmLimits<'a> {
    /// The fitted limits.
    pub limits: &'a crate::limits::LoadLimits,
    /// The chain the gravity torques are computed on.
    pub chain: &'a Chain,
}

impl LimitFn for ArmLimits<'_> {
    fn qmax_rad(&self, q_rad: &[f64]) -> Option<JointVec> {
        self.limits.qmax_rad(self.chain, q_rad).ok()
    }

    fn qmax_with_jacobian(&self, q_rad: &[f64]) -> Option<(JointVec, JointMatrix)> {
        self.limits.qmax_with_jacobian(self.chain, q_rad).ok()
    }
}

pub(crate) fn strictly_inside(q_rad: &[f64], qmax_rad: &[f64]) -> bool {
    q_rad
        .iter()
        .zip(qmax_rad)
        .all(|(q, m)| q.abs() < m * (1.0 - 1e-9))
}

/// Moves `q_rad` inside (1 − `margin`)·ξ(q) by clamping and re-evaluating ξ at the clamped pose
/// until it stays put; false where the limits cannot be given or do not settle.
pub(crate) fn project_inside(limit_fn: &dyn LimitFn, q_rad: &mut [f64], margin: f64) -> bool {
    project_inside_with_limits(limit_fn, q_rad, margin).is_some()
}

/// [`project_inside`], returning ξ at the pose it ends on (the last evaluation, taken at a pose
/// the clamp then moved by under 1e-12 rad), so a caller that goes on from there need not
/// evaluate the limits again; `None` where [`project_inside`] gives false.
pub(crate) fn project_inside_with_limits(
    limit_fn: &dyn LimitFn,
    q_rad: &mut [f64],
    margin: f64,
) -> Option<JointVec> {
    for _ in 0..16 {
        let m = limit_fn
            .qmax_rad(q_rad)
            .filter(|m| m.len() == q_rad.len())?;
        let mut moved: f64 = 0.0;
        for (q, m) in q_rad.iter_mut().zip(&m) {
            let b = m * (1.0 - margin);
            let c = q.clamp(-b, b);
            moved = moved.max((c - *q).abs());
            *q = c;
        }
        if moved < 1e-12 {
            return Some(m);
        }
    }
    // Still moving after 16 rounds: accept only if the last pose lies inside its own limits.
    limit_fn
        .qmax_rad(q_rad)
        .filter(|m| m.len() == q_rad.len() && strictly_inside(q_rad, m))
}
