//! The biased complementary PI (section V): P_1 = P_bias + u, P_2 = P_bias − u with
//! P_bias = p_max/2 and u = PI(θ_ref − θ) per joint, each joint with its own gains.

use super::{Controller, FadingOffset, RateFilter, Reference, clamp_reference};
use crate::config::ControlConfig;
use crate::config::gains::BaselineGains;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::{JointVec, PressureVec};

/// The baseline controller.
#[derive(Debug, Clone)]
pub struct BaselineController {
    model: NominalModel,
    gains: BaselineGains,
    bias_pa: f64,
    integral_pa: JointVec,
    fade: FadingOffset,
    rate: RateFilter,
}

impl BaselineController {
    /// A controller for `model` with the gains of `cfg`.
    pub fn new(model: NominalModel, cfg: &ControlConfig) -> Self {
        let n = model.n();
        Self {
            bias_pa: 0.5 * model.p_max_pa(),
            gains: cfg.baseline,
            integral_pa: std::iter::repeat_n(0.0, n).collect(),
            fade: FadingOffset::default(),
            rate: RateFilter::default(),
            model,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> BaselineGains {
        self.gains
    }

    /// Replaces the gains (the integrators keep their state).
    pub fn set_gains(&mut self, gains: BaselineGains) {
        self.gains = gains;
    }

    /// The integrator states, Pa.
    pub fn integral_pa(&self) -> &[f64] {
        &self.integral_pa
    }
}

impl Controller for BaselineController {
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        let p_max = self.model.p_max_pa();
        let mut out = PressureVec::new();
        let rate: crate::JointVec = self
            .rate
            .update(dt_s, &meas.q_rad)
            .iter()
            .copied()
            .collect();
        for i in 0..self.model.n() {
            let [kp, ki, kd] = self.gains.joint(i);
            let e = q_ref[i] - meas.q_rad[i];
            let u = kp * e + self.integral_pa[i] - kd * rate[i];
            // Both muscles saturate together at |u| = P_bias: integrate only while the output can
            // still move in the direction the error asks for.
            let saturated = u.abs() >= self.bias_pa && u.signum() == e.signum();
            if !saturated {
                self.integral_pa[i] += ki * e * dt_s;
                self.integral_pa[i] = self.integral_pa[i].clamp(-p_max, p_max);
            }
            let [o1, o2] = self.fade.take(i, dt_s);
            out.push([
                (self.bias_pa + u + o1).clamp(0.0, p_max),
                (self.bias_pa - u + o2).clamp(0.0, p_max),
            ]);
        }
        PressureCommand { pressure_pa: out }
    }

    fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand) {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        let mut offsets = PressureVec::new();
        self.rate.reset(&meas.q_rad, &meas.qd_rad_s);
        let rate = &meas.qd_rad_s;
        for i in 0..self.model.n() {
            let [p1, p2] = last.pressure_pa[i];
            // The differential part goes into the integrator, the common mode fades out.
            let u = 0.5 * (p1 - p2);
            let e = q_ref[i] - meas.q_rad[i];
            let [kp, _, kd] = self.gains.joint(i);
            self.integral_pa[i] = u - kp * e + kd * rate[i];
            offsets.push([p1 - (self.bias_pa + u), p2 - (self.bias_pa - u)]);
        }
        self.fade.set(offsets);
    }
}

impl BaselineController {
    /// Clears the integrators and any fading offset.
    pub fn reset(&mut self) {
        self.integral_pa.iter_mut().for_each(|x| *x = 0.0);
        self.fade.clear();
    }
}
