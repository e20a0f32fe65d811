//! The paper's own controller (section V, Fig. 10), as written: per joint, a PI on the angle
//! error; the feed-forward pressure pair from the characteristic surface at the reference; the
//! PI's output scaled by the surface's slope ∂P/∂θ at the working point, one slope per muscle
//! (gain scheduling, which also accounts for the muscles' asymmetry); and the measured
//! transport delay compensated. The paper models the joint as free of dynamics ("no pure
//! integrators", valves of negligible time constant), so the delay compensation is a Smith
//! predictor per joint on that model: the equilibrium shift the PI commands reaches the angle
//! through the valves' lag and after their dead time. Nothing else: no rate feedback, no
//! coupling between joints, no hysteresis compensation.

use super::{Controller, FadingOffset, Reference, clamp_reference};
use crate::config::ControlConfig;
use crate::config::gains::PaperGains;
use crate::config::sim::ValveTiming;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::{JointVec, PressureVec};

/// Longest transport delay the predictor can hold, in control steps.
const DELAY_CAPACITY: usize = 512;

/// Feed-forward pair and scheduled slopes of one joint at its reference.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WorkingPoint {
    ff_pa: [f64; 2],
    slope_pa_per_rad: [f64; 2],
}

/// One joint's Smith predictor: the commanded equilibrium shift through the valves' lag, now
/// and one dead time ago.
#[derive(Debug, Clone)]
struct DelayModel {
    lagged_rad: f64,
    history: [f64; DELAY_CAPACITY],
    head: usize,
}

impl DelayModel {
    fn new() -> Self {
        Self {
            lagged_rad: 0.0,
            history: [0.0; DELAY_CAPACITY],
            head: 0,
        }
    }

    fn fill(&mut self, v_rad: f64) {
        self.lagged_rad = v_rad;
        self.history = [v_rad; DELAY_CAPACITY];
    }

    /// Advances with input `v_rad` (lag factor `alpha`); returns how far the undelayed model
    /// is ahead of the delayed one, rad.
    fn advance(&mut self, v_rad: f64, alpha: f64, delay_steps: usize) -> f64 {
        self.lagged_rad += alpha * (v_rad - self.lagged_rad);
        self.head = (self.head + 1) % DELAY_CAPACITY;
        self.history[self.head] = self.lagged_rad;
        let back =
            (self.head + DELAY_CAPACITY - delay_steps.min(DELAY_CAPACITY - 1)) % DELAY_CAPACITY;
        self.lagged_rad - self.history[back]
    }
}

/// The paper's controller.
#[derive(Debug, Clone)]
pub struct PaperController {
    model: NominalModel,
    gains: PaperGains,
    timing: ValveTiming,
    integral_rad: JointVec,
    last_v_rad: JointVec,
    predictors: Vec<DelayModel>,
    cached_ref: JointVec,
    points: arrayvec::ArrayVec<WorkingPoint, { crate::MAX_JOINTS }>,
    fade: FadingOffset,
}

impl PaperController {
    /// A controller for `model` with the gains of `cfg` and the valves' measured timing (plus
    /// the loop's own latency, as for the proposed controller).
    pub fn new(model: NominalModel, cfg: &ControlConfig, valves: ValveTiming) -> Self {
        let n = model.n();
        Self {
            gains: cfg.paper,
            timing: super::proposed::with_loop_latency(valves, cfg),
            integral_rad: std::iter::repeat_n(0.0, n).collect(),
            last_v_rad: std::iter::repeat_n(0.0, n).collect(),
            predictors: (0..n).map(|_| DelayModel::new()).collect(),
            cached_ref: JointVec::new(),
            points: arrayvec::ArrayVec::new(),
            fade: FadingOffset::default(),
            model,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> PaperGains {
        self.gains
    }

    /// Replaces the gains (the integrators keep their state).
    pub fn set_gains(&mut self, gains: PaperGains) {
        self.gains = gains;
    }

    /// The integrator states (equilibrium shifts), rad.
    pub fn integral_rad(&self) -> &[f64] {
        &self.integral_rad
    }

    /// Clears the integrators, the predictors and any fading offset.
    pub fn reset(&mut self) {
        self.integral_rad.iter_mut().for_each(|x| *x = 0.0);
        self.last_v_rad.iter_mut().for_each(|x| *x = 0.0);
        self.predictors.iter_mut().for_each(|p| p.fill(0.0));
        self.cached_ref.clear();
        self.fade.clear();
    }

    /// Feed-forward and slopes at the (clamped) reference; recomputed when it moves.
    fn refresh(&mut self, q_ref: &[f64]) {
        if self.cached_ref.as_slice() == q_ref {
            return;
        }
        self.points.clear();
        for (i, hp) in self.model.holding_points(q_ref).iter().enumerate() {
            let slope_pa_per_rad = self.model.slopes_pa_per_rad(
                i,
                q_ref[i],
                hp.ff_pa,
                hp.gravity_stiffness_nm_per_rad,
            );
            self.points.push(WorkingPoint {
                ff_pa: hp.ff_pa,
                slope_pa_per_rad,
            });
        }
        self.cached_ref.clear();
        self.cached_ref.extend(q_ref.iter().copied());
    }

    fn delay_steps(&self, dt_s: f64) -> usize {
        if dt_s > 0.0 {
            (self.timing.mean_delay_s() / dt_s).round() as usize
        } else {
            0
        }
    }

    /// The pressure pair for the equilibrium shift `v_rad`, saturated to [0, p_max]; and
    /// whether a muscle is saturated in the direction of `v_rad`.
    fn pressures(&self, wp: &WorkingPoint, v_rad: f64) -> ([f64; 2], bool) {
        let p_max = self.model.p_max_pa();
        let [s1, s2] = wp.slope_pa_per_rad;
        let p1 = wp.ff_pa[0] + 0.5 * s1 * v_rad;
        let p2 = wp.ff_pa[1] - 0.5 * s2 * v_rad;
        let saturated = if v_rad > 0.0 {
            p1 >= p_max || p2 <= 0.0
        } else {
            p1 <= 0.0 || p2 >= p_max
        };
        ([p1.clamp(0.0, p_max), p2.clamp(0.0, p_max)], saturated)
    }
}

impl Controller for PaperController {
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        self.refresh(&q_ref);
        let alpha = 1.0 - (-dt_s / self.timing.mean_lag_s().max(1e-4)).exp();
        let steps = self.delay_steps(dt_s);
        let p_max = self.model.p_max_pa();
        let mut out = PressureVec::new();
        for i in 0..self.model.n() {
            let ahead = self.predictors[i].advance(self.last_v_rad[i], alpha, steps);
            let e = q_ref[i] - (meas.q_rad[i] + ahead);
            let wp = self.points[i];
            let trial = self.integral_rad[i] + self.gains.ki_per_s * e * dt_s;
            let (_, saturated) = self.pressures(&wp, self.gains.kp * e + trial);
            if !(saturated && e.signum() * (self.gains.kp * e + trial) > 0.0) {
                self.integral_rad[i] = trial;
            }
            let v = self.gains.kp * e + self.integral_rad[i];
            self.last_v_rad[i] = v;
            let (pair, _) = self.pressures(&wp, v);
            let [o1, o2] = self.fade.take(i, dt_s);
            out.push([
                (pair[0] + o1).clamp(0.0, p_max),
                (pair[1] + o2).clamp(0.0, p_max),
            ]);
        }
        PressureCommand { pressure_pa: out }
    }

    fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand) {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        self.cached_ref.clear();
        self.refresh(&q_ref);
        let mut offsets = PressureVec::new();
        for i in 0..self.model.n() {
            // The integrator starts empty, the predictor at rest; the difference to `last`
            // fades out (as for the proposed controller).
            self.integral_rad[i] = 0.0;
            let e = q_ref[i] - meas.q_rad[i];
            let v = self.gains.kp * e;
            self.last_v_rad[i] = v;
            self.predictors[i].fill(v);
            let (pair, _) = self.pressures(&self.points[i], v);
            let [p1, p2] = last.pressure_pa[i];
            offsets.push([p1 - pair[0], p2 - pair[1]]);
        }
        self.fade.set(offsets);
    }
}
