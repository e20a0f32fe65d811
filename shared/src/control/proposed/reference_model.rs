//! The response the proposed controller is designed for, per joint: its integrator learns the
//! deviation from it, not the raw error.

use crate::JointVec;

/// The reference model has come to rest when it is this close to the reference, rad (0.29°:
/// within the last few percent of any step the suites make), and this slow, rad/s (the measured
/// joint's own stillness threshold, so the designed response and the joint are judged alike).
/// From then on what is left of the error is static, and the integral may act on it at the
/// holding rate; the choice between these and the stricter 0.1 mrad / 1 mrad/s was made on the
/// training steps (`assets/tuning_steps.json`: mean settling 0.29 s against 0.34 s).
const REF_AT_REST_RAD: f64 = 5e-3;
const REF_AT_REST_RAD_S: f64 = super::HOLD_STILL_RAD_S;

/// A critically damped second-order response to the reference, per joint: what the loop would
/// do with an exact model. Starts at the first reference it sees.
#[derive(Debug, Clone, Default)]
pub(super) struct RefModel {
    q_rad: JointVec,
    qd_rad_s: JointVec,
}

impl RefModel {
    pub(super) fn reset(&mut self, q_rad: &[f64]) {
        self.q_rad.clear();
        self.q_rad.extend(q_rad.iter().copied());
        self.qd_rad_s.clear();
        self.qd_rad_s.extend(std::iter::repeat_n(0.0, q_rad.len()));
    }

    /// Whether joint `i`'s response has come to rest at `q_ref[i]`.
    pub(super) fn at_rest(&self, i: usize, q_ref: &[f64]) -> bool {
        match (self.q_rad.get(i), self.qd_rad_s.get(i), q_ref.get(i)) {
            (Some(q), Some(qd), Some(r)) => {
                (q - r).abs() < REF_AT_REST_RAD && qd.abs() < REF_AT_REST_RAD_S
            }
            _ => false,
        }
    }

    /// Advances by `dt_s` towards `q_ref` at natural frequency `omega`; returns the angles.
    pub(super) fn advance(&mut self, dt_s: f64, q_ref: &[f64], omega: f64) -> &[f64] {
        if self.q_rad.len() != q_ref.len() {
            self.reset(q_ref);
        }
        for i in 0..q_ref.len() {
            let acc = omega * omega * (q_ref[i] - self.q_rad[i]) - 2.0 * omega * self.qd_rad_s[i];
            self.qd_rad_s[i] += dt_s * acc;
            self.q_rad[i] += dt_s * self.qd_rad_s[i];
        }
        &self.q_rad
    }
}
