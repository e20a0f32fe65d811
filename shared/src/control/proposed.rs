//! The proposed controller (section V, Fig. 10), per joint:
//! - feed-forward: the minimal-pressure pair that holds the gravity load τ_req(q_ref) at θ_ref on
//!   the torque surface, so the PI only corrects model errors and disturbances;
//! - gain schedule: the PI works in angle units; its output v (an equilibrium shift, rad) becomes
//!   pressures through each muscle's slope ∂P/∂θ at the working point, half by each muscle
//!   (P_1 += ½ s_1 v, P_2 −= ½ s_2 v), so the loop gain is the same everywhere on the surface and
//!   the asymmetric muscles get their own slopes; what one saturated muscle cannot give the other
//!   takes over;
//! - delay compensation: a Smith predictor with a first-order joint model (lag `model_lag_s`) and
//!   the measured transport delay of the valves, so the PI acts on the predicted, undelayed angle.

use super::gains::ProposedGains;
use super::{Controller, FadingOffset, RateFilter, Reference, clamp_reference};
use crate::config::ControlConfig;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::sim::params::ValveTiming;
use crate::{JointVec, PressureVec};

/// Longest transport delay the predictor can hold, in control steps.
const DELAY_CAPACITY: usize = 512;

/// Which parts of the proposed controller are on (for ablations; all on by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features {
    /// Feed-forward pressures from the torque surface (off: the baseline's bias p_max/2).
    pub feedforward: bool,
    /// Scheduled slopes (off: the fixed slopes of the unloaded arm at θ = 0).
    pub schedule: bool,
    /// Smith predictor for the transport delay (off: plain PI on the measured angle).
    pub delay: bool,
}

impl Default for Features {
    fn default() -> Self {
        Self {
            feedforward: true,
            schedule: true,
            delay: true,
        }
    }
}

/// Per-joint Smith predictor: the model output x (undelayed) and its history.
#[derive(Debug, Clone)]
struct Predictor {
    x_rad: f64,
    history: Vec<f64>,
    head: usize,
}

impl Predictor {
    fn new() -> Self {
        Self {
            x_rad: 0.0,
            history: vec![0.0; DELAY_CAPACITY],
            head: 0,
        }
    }

    fn fill(&mut self, x_rad: f64) {
        self.x_rad = x_rad;
        self.history.fill(x_rad);
    }

    /// Advances the model by one step with input `w_rad`; returns x(t) − x(t − delay).
    fn advance(&mut self, w_rad: f64, alpha: f64, delay_steps: usize) -> f64 {
        self.x_rad += alpha * (w_rad - self.x_rad);
        self.head = (self.head + 1) % DELAY_CAPACITY;
        self.history[self.head] = self.x_rad;
        let back =
            (self.head + DELAY_CAPACITY - delay_steps.min(DELAY_CAPACITY - 1)) % DELAY_CAPACITY;
        self.x_rad - self.history[back]
    }
}

/// The working point the feed-forward and the schedule were computed for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WorkingPoint {
    ff_pa: [f64; 2],
    slope_pa_per_rad: [f64; 2],
    /// The joint's inertia relative to joint 1's at rest: a light distal joint resonates far
    /// above what the valves' delay lets the loop reach, so its share of the gain shrinks.
    inertia_ratio: f64,
}

/// The proposed controller.
#[derive(Debug, Clone)]
pub struct ProposedController {
    model: NominalModel,
    gains: ProposedGains,
    features: Features,
    margin_rad: f64,
    delay_s: f64,
    fixed_slopes: [f64; 2],
    rest_inertia_kg_m2: JointVec,
    integral_rad: JointVec,
    last_v_rad: JointVec,
    predictors: Vec<Predictor>,
    cached_ref: JointVec,
    points: arrayvec::ArrayVec<WorkingPoint, { crate::MAX_JOINTS }>,
    fade: FadingOffset,
    rate: RateFilter,
}

impl ProposedController {
    /// A controller for `model` with the gains of `cfg` and the valves' measured timing.
    pub fn new(model: NominalModel, cfg: &ControlConfig, valves: ValveTiming) -> Self {
        let n = model.n();
        let bias = 0.5 * model.p_max_pa();
        // The unloaded arm at θ = 0: what a fixed-gain design would be tuned around.
        let ff0 = model
            .pressures_for_torque(0, 0.0, 0.0)
            .unwrap_or([bias, bias]);
        let fixed_slopes = model.slopes_pa_per_rad(0, 0.0, ff0, 0.0);
        Self {
            gains: cfg.proposed,
            features: Features::default(),
            margin_rad: cfg.reference_margin_deg.to_radians(),
            delay_s: valves.mean_delay_s(),
            fixed_slopes,
            rest_inertia_kg_m2: model.joint_inertia_kg_m2(&vec![0.0; n]),
            integral_rad: std::iter::repeat_n(0.0, n).collect(),
            last_v_rad: std::iter::repeat_n(0.0, n).collect(),
            predictors: vec![Predictor::new(); n],
            cached_ref: JointVec::new(),
            points: arrayvec::ArrayVec::new(),
            fade: FadingOffset::default(),
            rate: RateFilter::default(),
            model,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> ProposedGains {
        self.gains
    }

    /// Replaces the gains.
    pub fn set_gains(&mut self, gains: ProposedGains) {
        self.gains = gains;
    }

    /// Switches parts on or off (ablations).
    pub fn set_features(&mut self, features: Features) {
        self.features = features;
        self.cached_ref.clear();
    }

    /// The parts switched on.
    pub fn features(&self) -> Features {
        self.features
    }

    /// The transport delay the predictor assumes, s.
    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }

    /// The integrator states, rad.
    pub fn integral_rad(&self) -> &[f64] {
        &self.integral_rad
    }

    /// Feed-forward pair and slopes for every joint at the (clamped) reference; recomputed only
    /// when the reference moves.
    fn refresh(&mut self, q_ref: &[f64]) {
        if self.cached_ref.as_slice() == q_ref {
            return;
        }
        let bias = 0.5 * self.model.p_max_pa();
        let tau = self.model.gravity_torque_nm(q_ref);
        let gravity_k = self.model.gravity_stiffness_nm_per_rad(q_ref);
        let inertia = if self.features.schedule {
            self.model.joint_inertia_kg_m2(q_ref)
        } else {
            self.rest_inertia_kg_m2.clone()
        };
        let reference_inertia = self.rest_inertia_kg_m2[0].max(1e-9);
        self.points.clear();
        for i in 0..self.model.n() {
            let ff_pa = if self.features.feedforward {
                self.model
                    .pressures_for_torque(i, q_ref[i], tau[i])
                    .unwrap_or([bias, bias])
            } else {
                [bias, bias]
            };
            let slope_pa_per_rad = if self.features.schedule {
                self.model
                    .slopes_pa_per_rad(i, q_ref[i], ff_pa, gravity_k[i])
            } else {
                self.fixed_slopes
            };
            self.points.push(WorkingPoint {
                ff_pa,
                slope_pa_per_rad,
                inertia_ratio: inertia[i] / reference_inertia,
            });
        }
        self.cached_ref.clear();
        self.cached_ref.extend(q_ref.iter().copied());
    }

    /// Pressures for an equilibrium shift `v_rad` about a working point, with what a saturated
    /// muscle cannot give handed to the other. Also says whether the output is saturated in the
    /// direction of `v_rad`.
    fn pressures(&self, wp: &WorkingPoint, v_rad: f64) -> ([f64; 2], bool) {
        let p_max = self.model.p_max_pa();
        let [s1, s2] = wp.slope_pa_per_rad;
        let mut p1 = wp.ff_pa[0] + 0.5 * s1 * v_rad;
        let mut p2 = wp.ff_pa[1] - 0.5 * s2 * v_rad;
        if p2 < 0.0 {
            p1 += s1 * (-p2) / s2;
            p2 = 0.0;
        } else if p2 > p_max {
            p1 -= s1 * (p2 - p_max) / s2;
            p2 = p_max;
        }
        let mut saturated = false;
        if p1 > p_max {
            p2 = (p2 - s2 * (p1 - p_max) / s1).clamp(0.0, p_max);
            p1 = p_max;
            saturated = v_rad > 0.0 && p2 <= 0.0;
        } else if p1 < 0.0 {
            p2 = (p2 + s2 * (-p1) / s1).clamp(0.0, p_max);
            p1 = 0.0;
            saturated = v_rad < 0.0 && p2 >= p_max;
        }
        ([p1, p2], saturated)
    }

    fn delay_steps(&self, dt_s: f64) -> usize {
        if dt_s > 0.0 {
            (self.delay_s / dt_s).round() as usize
        } else {
            0
        }
    }
}

impl Controller for ProposedController {
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand {
        let q_ref = clamp_reference(&self.model, self.margin_rad, &reference.q_rad);
        self.refresh(&q_ref);
        let alpha = 1.0 - (-dt_s / self.gains.model_lag_s).exp();
        let steps = self.delay_steps(dt_s);
        let mut out = PressureVec::new();
        let rate: crate::JointVec = self
            .rate
            .update(dt_s, &meas.qd_rad_s)
            .iter()
            .copied()
            .collect();
        for i in 0..self.model.n() {
            let wp = self.points[i];
            // Prediction from the last step's model input (the output is not known yet).
            let ff_ref = if self.features.feedforward {
                q_ref[i]
            } else {
                0.0
            };
            let v_prev = self.last_v_rad[i];
            let correction = if self.features.delay {
                self.predictors[i].advance(ff_ref + v_prev, alpha, steps)
            } else {
                0.0
            };
            let e = q_ref[i] - (meas.q_rad[i] + correction);
            // P and rate terms scale with the joint's inertia; the integral, which only corrects
            // the static balance, does not.
            let v = wp.inertia_ratio * (self.gains.kp * e - self.gains.kd_s * rate[i])
                + self.integral_rad[i];
            self.last_v_rad[i] = v;
            let (pair, saturated) = self.pressures(&wp, v);
            if !(saturated && v.signum() == e.signum()) {
                self.integral_rad[i] += self.gains.ki_per_s * e * dt_s;
            }
            let [o1, o2] = self.fade.take(i, dt_s);
            let p_max = self.model.p_max_pa();
            out.push([
                (pair[0] + o1).clamp(0.0, p_max),
                (pair[1] + o2).clamp(0.0, p_max),
            ]);
        }
        PressureCommand { pressure_pa: out }
    }

    fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand) {
        let q_ref = clamp_reference(&self.model, self.margin_rad, &reference.q_rad);
        self.cached_ref.clear();
        self.refresh(&q_ref);
        let mut offsets = PressureVec::new();
        self.rate.reset(&meas.qd_rad_s);
        let rate = &meas.qd_rad_s;
        for i in 0..self.model.n() {
            let wp = self.points[i];
            let [p1, p2] = last.pressure_pa[i];
            let [s1, s2] = wp.slope_pa_per_rad;
            // The shift v that best explains the held pair (least squares over both muscles).
            let (a1, a2) = (0.5 * s1, -0.5 * s2);
            let v = (a1 * (p1 - wp.ff_pa[0]) + a2 * (p2 - wp.ff_pa[1])) / (a1 * a1 + a2 * a2);
            let e = q_ref[i] - meas.q_rad[i];
            self.integral_rad[i] =
                v - wp.inertia_ratio * (self.gains.kp * e - self.gains.kd_s * rate[i]);
            self.last_v_rad[i] = v;
            let ff_ref = if self.features.feedforward {
                q_ref[i]
            } else {
                0.0
            };
            self.predictors[i].fill(ff_ref + v);
            let (pair, _) = self.pressures(&wp, v);
            offsets.push([p1 - pair[0], p2 - pair[1]]);
        }
        self.fade.set(offsets);
    }
}

impl ProposedController {
    /// Clears the integrators, the predictor and any fading offset.
    pub fn reset(&mut self) {
        self.integral_rad.iter_mut().for_each(|x| *x = 0.0);
        self.last_v_rad.iter_mut().for_each(|x| *x = 0.0);
        self.predictors.iter_mut().for_each(|p| p.fill(0.0));
        self.cached_ref.clear();
        self.fade.clear();
    }

    /// Uses another valve timing for the predictor (e.g. the slow rig).
    pub fn set_valve_timing(&mut self, valves: ValveTiming) {
        self.delay_s = valves.mean_delay_s();
    }
}
