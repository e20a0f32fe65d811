//! The proposed controller's Smith predictor on the whole arm: how far the arm's state will have
//! moved once the commands still on their way have reached it, from the nominal linear model.
//!
//! The prediction is the model's response to the difference between the commands sent and the
//! ones reaching the arm now (what an undelayed copy of the model minus its delayed copy gives),
//! with the model's impulse response windowed by e^{−λt}. Without the window a model that is
//! open-loop unstable (the upright arm under a heavy payload, whose gravity coupling outweighs
//! the muscles' stiffness) carries a response that grows for ever, and a lightly damped one
//! feeds its own ringing back into the arm. λ stays above the model's fastest-growing mode
//! ([`LoopDesign::model_growth_per_s`]), so the window also bounds the prediction there.

use super::design::{LoopDesign, MODEL_DAMPING};
use crate::JointVec;

/// Longest transport delay the predictor can hold, in control steps.
const DELAY_CAPACITY: usize = 512;
/// The window's rate λ as a multiple of the model's fastest-growing mode.
const WINDOW_GROWTH_MARGIN: f64 = 2.0;
/// The least window rate λ, 1/s: above the whole-arm sway's (period ≈ 1.2 s, 5.2 rad/s at the
/// leaning poses), so the model's copy of that sway dies out within about a period instead of
/// being fed back into the arm for seconds. On the training steps (`assets/tuning_steps.json`)
/// the figures are flat from 1.5 to 6 /s (IAE 0.304-0.309 rad·s, mean settling 0.31-0.36 s;
/// 0.327 rad·s and 0.36 s without a floor); in the lockstep hold test the largest sway at the
/// leaning goals falls from 2.8 mm (no floor) to 1.9 mm (6 /s).
const WINDOW_FLOOR_PER_S: f64 = 6.0;

/// The arm's Smith predictor: the nominal linear model from the equilibrium commands w (rad) to
/// the angles, M ẍ = K∘(w_lag − x) − C ẋ − G_c x with the valves' lag on w, driven by the
/// commands sent minus the ones arriving, and the commands sent, for the ones on their way.
#[derive(Debug, Clone)]
pub(super) struct Predictor {
    /// The commands sent, newest at `head`.
    sent: Vec<JointVec>,
    head: usize,
    /// The model's state: the lagged input, the angles and rates (the arm ahead of now, rad and
    /// rad/s).
    lagged_rad: JointVec,
    x_rad: JointVec,
    xd_rad_s: JointVec,
}

impl Predictor {
    pub(super) fn new(n: usize) -> Self {
        let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
        Self {
            sent: vec![zeros.clone(); DELAY_CAPACITY],
            head: 0,
            lagged_rad: zeros.clone(),
            x_rad: zeros.clone(),
            xd_rad_s: zeros,
        }
    }

    /// At rest under the command `w_rad`, sent for longer than any delay: nothing is on its way.
    pub(super) fn fill(&mut self, w_rad: &[f64]) {
        for s in self.sent.iter_mut() {
            s.clone_from_slice(w_rad);
        }
        for v in [&mut self.lagged_rad, &mut self.x_rad, &mut self.xd_rad_s] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
    }

    /// The command sent `steps` steps before the newest.
    fn past(&self, steps: usize) -> &JointVec {
        let back = steps.min(DELAY_CAPACITY - 1);
        &self.sent[(self.head + DELAY_CAPACITY - back) % DELAY_CAPACITY]
    }

    /// Records `w_rad`, the command sent last step, and advances the model by `dt_s`; writes how
    /// far the arm will move once the commands on their way have reached it, in angle and rate.
    /// Half of a change reaches the joint after the filling muscle's dead time, half after the
    /// exhausting one's (a differential command fills one muscle and vents the other).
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
        self.head = (self.head + 1) % DELAY_CAPACITY;
        self.sent[self.head].clone_from_slice(w_rad);
        let window = (WINDOW_GROWTH_MARGIN * design.model_growth_per_s).max(WINDOW_FLOOR_PER_S);
        for i in 0..n {
            let arriving = 0.5 * (self.past(delays[0])[i] + self.past(delays[1])[i]);
            self.lagged_rad[i] += alpha * (w_rad[i] - arriving - self.lagged_rad[i]);
        }
        // Semi-implicit Euler in sub-steps short enough for the model's fastest rate (≤ ½ per
        // sub-step; the light distal links swing fast when the joints below them are free).
        let subs =
            ((dt_s * (design.model_rate_max_per_s + window) / 0.5).ceil() as usize).clamp(1, 64);
        let h = dt_s / subs as f64;
        for _ in 0..subs {
            let mut torque = [0.0; crate::MAX_JOINTS];
            for i in 0..n {
                let k = design.stiffness_nm_per_rad[i];
                let c = 2.0 * MODEL_DAMPING * (k * design.mass[(i, i)]).sqrt();
                torque[i] = k * (self.lagged_rad[i] - self.x_rad[i]) - c * self.xd_rad_s[i];
                // The gravity coupling the per-joint stiffnesses leave out.
                for j in 0..n {
                    torque[i] -= design.gravity_coupling[(i, j)] * self.x_rad[j];
                }
            }
            // The window: every state decays at λ on top of the model's own motion.
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += design.mass_inv[(i, j)] * torque[j];
                }
                self.xd_rad_s[i] += h * (acc - window * self.xd_rad_s[i]);
            }
            for i in 0..n {
                self.x_rad[i] += h * (self.xd_rad_s[i] - window * self.x_rad[i]);
            }
        }
        let decay = (-window * dt_s).exp();
        for i in 0..n {
            self.lagged_rad[i] *= decay;
            ahead[i] = [self.x_rad[i], self.xd_rad_s[i]];
        }
    }
}
