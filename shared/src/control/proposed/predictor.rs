//! The proposed controller's Smith predictor: the nominal linear model of the whole arm behind the
//! valves' lag, run undelayed, and its history for the delayed copy.

use super::design::{LoopDesign, MODEL_DAMPING};
use crate::JointVec;

/// Longest transport delay the predictor can hold, in control steps.
const DELAY_CAPACITY: usize = 512;
/// One entry of the predictor's history: the model's angles and rates.
type ModelSample = (JointVec, JointVec);

/// The arm's Smith predictor: the nominal linear model from the equilibrium commands w (rad) to
/// the angles, M ẍ = K∘(w_lag − x) − C ẋ with the valves' lag on w, undelayed, and its history
/// for the delayed copy.
#[derive(Debug, Clone)]
pub(super) struct Predictor {
    lagged_rad: JointVec,
    x_rad: JointVec,
    xd_rad_s: JointVec,
    history: Vec<ModelSample>,
    head: usize,
}

impl Predictor {
    pub(super) fn new(n: usize) -> Self {
        let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
        Self {
            lagged_rad: zeros.clone(),
            x_rad: zeros.clone(),
            xd_rad_s: zeros.clone(),
            history: vec![(zeros.clone(), zeros); DELAY_CAPACITY],
            head: 0,
        }
    }

    /// At rest at `x_rad` under the lagged input `lagged_rad`.
    pub(super) fn fill(&mut self, x_rad: &[f64], lagged_rad: &[f64]) {
        self.lagged_rad.clone_from_slice(lagged_rad);
        self.x_rad.clone_from_slice(x_rad);
        self.xd_rad_s.iter_mut().for_each(|v| *v = 0.0);
        let zeros = self.xd_rad_s.clone();
        for h in self.history.iter_mut() {
            h.0.clone_from_slice(x_rad);
            h.1.clone_from_slice(&zeros);
        }
    }

    pub(super) fn past(&self, steps: usize) -> &ModelSample {
        let back = (self.head + DELAY_CAPACITY - steps.min(DELAY_CAPACITY - 1)) % DELAY_CAPACITY;
        &self.history[back]
    }

    /// Advances the model by `dt_s` with inputs `w_rad`; writes how far the undelayed model is
    /// ahead of the delayed one, in angle and rate. Half of a change reaches the joint after the
    /// filling muscle's dead time, half after the exhausting one's (a differential command fills
    /// one muscle and vents the other).
    pub(super) fn advance(
        &mut self,
        dt_s: f64,
        w_rad: &[f64],
        alpha: f64,
        design: &LoopDesign,
        delays: [usize; 2],
        ahead: &mut [[f64; 2]],
    ) {
        let n = w_rad.len();
        for i in 0..n {
            self.lagged_rad[i] += alpha * (w_rad[i] - self.lagged_rad[i]);
        }
        // Semi-implicit Euler in sub-steps short enough for the model's fastest rate (≤ ½ per
        // sub-step; the light distal links swing fast when the joints below them are free).
        let subs = ((dt_s * design.model_rate_max_per_s / 0.5).ceil() as usize).clamp(1, 64);
        let h = dt_s / subs as f64;
        for _ in 0..subs {
            let mut torque = [0.0; crate::MAX_JOINTS];
            for i in 0..n {
                let k = design.stiffness_nm_per_rad[i];
                let c = 2.0 * MODEL_DAMPING * (k * design.mass[(i, i)]).sqrt();
                torque[i] = k * (self.lagged_rad[i] - self.x_rad[i]) - c * self.xd_rad_s[i];
                // The gravity coupling the per-joint stiffnesses leave out, about the reference.
                for (j, r) in design.q_ref_rad.iter().enumerate().take(n) {
                    torque[i] -= design.gravity_coupling[(i, j)] * (self.x_rad[j] - r);
                }
            }
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += design.mass_inv[(i, j)] * torque[j];
                }
                self.xd_rad_s[i] += h * acc;
            }
            for i in 0..n {
                self.x_rad[i] += h * self.xd_rad_s[i];
            }
        }
        self.head = (self.head + 1) % DELAY_CAPACITY;
        let (x, xd) = (&self.x_rad, &self.xd_rad_s);
        let slot = &mut self.history[self.head];
        slot.0.clone_from(x);
        slot.1.clone_from(xd);
        let (a, b) = (self.past(delays[0]), self.past(delays[1]));
        for i in 0..n {
            ahead[i] = [
                self.x_rad[i] - 0.5 * (a.0[i] + b.0[i]),
                self.xd_rad_s[i] - 0.5 * (a.1[i] + b.1[i]),
            ];
        }
    }
}
