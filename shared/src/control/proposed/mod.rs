//! The proposed controller (section V, Fig. 10), per joint:
//! - feed-forward: the minimal-pressure pair that holds the gravity load τ_req(q_ref) at θ_ref on
//!   the torque surface, so the feedback only corrects model errors and disturbances;
//! - gain schedule: the feedback works in angle units; its output v (an equilibrium shift, rad)
//!   becomes pressures through each muscle's slope ∂P/∂θ at the working point, half by each muscle
//!   (P_1 += ½ s_1 v, P_2 −= ½ s_2 v), so the loop gain is the same everywhere on the surface and
//!   the asymmetric muscles get their own slopes; what one saturated muscle cannot give the other
//!   takes over. The arm's feedback follows from the mass matrix, the joints' net stiffness and
//!   gravity coupling at the working point and the valves' delay ([`LoopDesign`]), from three
//!   dimensionless gains;
//! - delay compensation: a Smith predictor on the whole arm with the nominal linear model (valve
//!   lag, then M ẍ = K∘(w − x) − G_c (x − q_ref)), its impulse response windowed so that an
//!   unstable model stays bounded, and the measured dead times, one for the filling and one for
//!   the exhausting muscle, so the feedback acts on the predicted, undelayed angle and rate;
//! - hysteresis: the inverse of the muscles' nominal Prandtl-Ishlinskii operator
//!   (`muscle::hysteresis`), kept in step with the commands through the valves' lag;
//! - integral action on the deviation from the designed response (a reference model), only
//!   while the P term is inside its cap, so a large step does not wind it up.
//!
//! The feedback design is in `design.rs`, the predictor in `predictor.rs` and the designed
//! response the integrator follows in `reference_model.rs`; this file is the controller.

use super::{Controller, FadingOffset, RateFilter, Reference, clamp_reference};
use crate::config::ControlConfig;
use crate::config::gains::ProposedGains;
use crate::config::sim::ValveTiming;
use crate::kinematics::JointMatrix;
use crate::muscle::hysteresis::PlayStack;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::{JointVec, PressureVec};

mod design;
mod predictor;
mod reference_model;

pub use design::LoopDesign;
use predictor::Predictor;
use reference_model::RefModel;

/// The reference model's natural frequency as a share of the loop bandwidth.
const REF_MODEL_SHARE: f64 = 1.0;
/// While a joint holds still at its reference, its integral gain is this many times the
/// transient's: the integral zero moves from `integral` × ω (≈ 0.019 ω with the tuned gains) to
/// ≈ 0.28 ω, fast enough to take a static error of a few mrad out within a second or two, and
/// slow enough for the loop to stay damped.
const HOLD_INTEGRAL_GAIN: f64 = 15.0;
/// A joint whose measured rate is below this holds still, rad/s (≈ 3°/s: well above the rate
/// estimate's noise from the encoder's 0.01° steps, well below any planned move's speed).
const HOLD_STILL_RAD_S: f64 = 0.05;

/// Which parts of the proposed controller are on (for ablations; all on by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features {
    /// Feed-forward pressures from the torque surface (off: the baseline's bias p_max/2).
    pub feedforward: bool,
    /// Scheduled slopes and gains at the working point (off: those of the unloaded arm at q = 0).
    pub schedule: bool,
    /// Smith predictor for the transport delay (off: feedback on the measured angle and rate).
    pub delay: bool,
    /// Inverse of the muscles' pressure hysteresis (off: the pressures as computed).
    pub hysteresis: bool,
}

impl Default for Features {
    fn default() -> Self {
        Self {
            feedforward: true,
            schedule: true,
            delay: true,
            hysteresis: true,
        }
    }
}

/// The working point the feed-forward and the schedule were computed for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WorkingPoint {
    ff_pa: [f64; 2],
    /// Below these a muscle is slack: the least pressures the feedback gives, Pa.
    floor_pa: [f64; 2],
    slope_pa_per_rad: [f64; 2],
}

/// The proposed controller.
#[derive(Debug, Clone)]
pub struct ProposedController {
    model: NominalModel,
    gains: ProposedGains,
    features: Features,
    /// The valves' measured timing with the loop's own latency.
    measured: ValveTiming,
    /// The valves' own mean dead time + mean lag, without the loop's latency: the time the
    /// bandwidth gain is in units of, so a loop whose latency the predictor knows (over CAN)
    /// runs at the bandwidth tuned in-process.
    bandwidth_base_s: f64,
    /// The timing the predictor and the hysteresis copy assume: `measured` with its lags at
    /// the gains' lag share.
    timing: ValveTiming,
    /// Slopes, net stiffness of the unloaded arm at q = 0, and its mass matrix (schedule off).
    fixed: arrayvec::ArrayVec<([f64; 2], f64), { crate::MAX_JOINTS }>,
    fixed_mass: JointMatrix,
    integral_nm: JointVec,
    /// The response the loop is designed for (critically damped at the loop bandwidth), per
    /// joint: angle and rate. The integrator sees the deviation from it, not the raw error.
    ref_model: RefModel,
    last_v_rad: JointVec,
    predictor: Predictor,
    cached_ref: JointVec,
    points: arrayvec::ArrayVec<WorkingPoint, { crate::MAX_JOINTS }>,
    design: LoopDesign,
    fade: FadingOffset,
    rate: RateFilter,
    /// Per muscle, the nominal hysteresis operator fed with the commands sent, and those
    /// set-points as the valves' lag smooths them, Pa (empty until the controller takes over or
    /// first runs).
    hyst_inv: arrayvec::ArrayVec<([PlayStack; 2], [f64; 2]), { crate::MAX_JOINTS }>,
}

impl ProposedController {
    /// A controller for `model` with the gains of `cfg` and the valves' measured timing; the
    /// loop's own latency ([`loop_latency_s`] of `cfg.io_latency_periods`) counts as dead time
    /// on top of the valves' in the predictor, while the bandwidth gain stays in units of the
    /// valves' own timing.
    pub fn new(model: NominalModel, cfg: &ControlConfig, valves: ValveTiming) -> Self {
        let bandwidth_base_s = valves.mean_delay_s() + valves.mean_lag_s();
        let valves = with_loop_latency(valves, cfg);
        let n = model.n();
        // The unloaded arm at q = 0: what a fixed-gain design would be tuned around.
        let zeros = vec![0.0; n];
        let gk0 = model.gravity_stiffness_nm_per_rad(&zeros);
        let fixed: arrayvec::ArrayVec<([f64; 2], f64), { crate::MAX_JOINTS }> = (0..n)
            .map(|i| {
                let ff0 = model
                    .pressures_for_torque(i, 0.0, 0.0)
                    .unwrap_or(model.bias_pair_pa());
                (
                    model.slopes_pa_per_rad(i, 0.0, ff0, gk0[i]),
                    model.net_stiffness_nm_per_rad(i, 0.0, ff0, gk0[i]),
                )
            })
            .collect();
        let fixed_mass = model.mass_matrix(&zeros);
        let k0: JointVec = fixed.iter().map(|f| f.1).collect();
        let timing = design_timing(valves, &cfg.proposed);
        Self {
            gains: cfg.proposed,
            features: Features::default(),
            measured: valves,
            bandwidth_base_s,
            timing,
            design: LoopDesign::new(&cfg.proposed, fixed_mass, &k0, &[], None, bandwidth_base_s),
            fixed,
            fixed_mass,
            integral_nm: std::iter::repeat_n(0.0, n).collect(),
            ref_model: RefModel::default(),
            last_v_rad: std::iter::repeat_n(0.0, n).collect(),
            predictor: Predictor::new(n),
            cached_ref: JointVec::new(),
            points: arrayvec::ArrayVec::new(),
            fade: FadingOffset::default(),
            rate: RateFilter::default(),
            hyst_inv: arrayvec::ArrayVec::new(),
            model,
        }
    }

    /// The inverse hysteresis: per muscle, the pressure that makes the nominal hysteresis
    /// operator (a copy kept in step with the commands sent, [`Self::applied`]) give the
    /// pressure computed.
    fn compensate(&mut self, i: usize, pair: [f64; 2]) -> [f64; 2] {
        if !self.features.hysteresis {
            return pair;
        }
        if self.hyst_inv.len() <= i {
            // Not taken over yet: the muscle is assumed at rest at the first command.
            let offset = self.hysteresis_offset_pa();
            self.hyst_inv.push((
                [
                    PlayStack::new(offset, pair[0]),
                    PlayStack::new(offset, pair[1]),
                ],
                pair,
            ));
        }
        let [a, b] = &self.hyst_inv[i].0;
        [a.input_for(pair[0]), b.input_for(pair[1])]
    }

    /// Keeps the nominal hysteresis copy of joint `i` in step with the command sent, through
    /// the valves' lag: the muscles see the set-point smoothed (a command that jitters from step
    /// to step barely moves them), and the copy must not drift from them. The dead time needs no
    /// model: the operator is rate-independent, so a delay only shifts when a state is reached.
    fn applied(&mut self, i: usize, dt_s: f64, sent: [f64; 2]) {
        let t = self.timing;
        if let Some((stacks, lagged)) = self.hyst_inv.get_mut(i) {
            for m in 0..2 {
                let lag = if sent[m] > lagged[m] {
                    t.inflate_lag_s
                } else {
                    t.deflate_lag_s
                };
                lagged[m] += (1.0 - (-dt_s / lag.max(1e-4)).exp()) * (sent[m] - lagged[m]);
                stacks[m].update(lagged[m]);
            }
        }
    }

    /// The half-width of the hysteresis band the inverse compensates: the nominal muscle's,
    /// times the gains' share, Pa.
    fn hysteresis_offset_pa(&self) -> f64 {
        self.model.joint().muscle().hysteresis_pa() * self.gains.hysteresis_share
    }

    /// The gains in use.
    pub fn gains(&self) -> ProposedGains {
        self.gains
    }

    /// Replaces the gains.
    pub fn set_gains(&mut self, gains: ProposedGains) {
        if gains.hysteresis_share != self.gains.hysteresis_share {
            // The copy of the muscles' hysteresis starts again at the next command, at the new
            // band.
            self.hyst_inv.clear();
        }
        self.gains = gains;
        self.timing = design_timing(self.measured, &gains);
        self.cached_ref.clear();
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

    /// The integrator states, N·m.
    pub fn integral_nm(&self) -> &[f64] {
        &self.integral_nm
    }

    /// The feedback design at the last reference.
    pub fn design(&self) -> &LoopDesign {
        &self.design
    }

    /// Feed-forward pair, slopes and design for every joint at the (clamped) reference;
    /// recomputed only when the reference moves.
    fn refresh(&mut self, q_ref: &[f64]) {
        if self.cached_ref.as_slice() == q_ref {
            return;
        }
        self.points.clear();
        let mut k = JointVec::new();
        let mut headroom = arrayvec::ArrayVec::<[f64; 2], { crate::MAX_JOINTS }>::new();
        for (i, hp) in self.model.holding_points(q_ref).iter().enumerate() {
            let (tau, gravity_k) = (hp.torque_nm, hp.gravity_stiffness_nm_per_rad);
            let (lo, hi) = self.model.torque_span_nm(i, q_ref[i]);
            headroom.push([tau - lo, hi - tau]);
            let ff_pa = if self.features.feedforward {
                hp.ff_pa
            } else {
                self.model.bias_pair_pa()
            };
            let (slope_pa_per_rad, k_i) = if self.features.schedule {
                (
                    self.model.slopes_pa_per_rad(i, q_ref[i], ff_pa, gravity_k),
                    self.model
                        .net_stiffness_nm_per_rad(i, q_ref[i], ff_pa, gravity_k),
                )
            } else {
                self.fixed[i]
            };
            k.push(k_i);
            let floor = self
                .model
                .floor_pressures_pa(i, q_ref[i])
                .unwrap_or([0.0, 0.0]);
            self.points.push(WorkingPoint {
                ff_pa,
                // Never above the feed-forward itself (the bias pair without feed-forward).
                floor_pa: [floor[0].min(ff_pa[0]), floor[1].min(ff_pa[1])],
                slope_pa_per_rad,
            });
        }
        let mass = if self.features.schedule {
            self.model.mass_matrix(q_ref)
        } else {
            self.fixed_mass
        };
        // The bandwidth gain is in units of the valves' measured delay and lag, whatever share
        // of the lag the predictor assumes and whatever latency the loop adds.
        let t = self.bandwidth_base_s;
        let jac = if self.features.schedule {
            self.model.gravity_jacobian(q_ref)
        } else {
            let zeros: JointVec = std::iter::repeat_n(0.0, q_ref.len()).collect();
            self.model.gravity_jacobian(&zeros)
        };
        self.design = LoopDesign::new(&self.gains, mass, &k, &headroom, Some(&jac), t);
        self.design.q_ref_rad = q_ref.iter().copied().collect();
        self.cached_ref.clear();
        self.cached_ref.extend(q_ref.iter().copied());
    }

    /// Pressures for an equilibrium shift `v_rad` about a working point, with what a muscle
    /// cannot give (at p_max, or at the floor below which it goes slack) handed to the other.
    /// Also says whether the output is saturated in the direction of `v_rad`.
    fn pressures(&self, wp: &WorkingPoint, v_rad: f64) -> ([f64; 2], bool) {
        let p_max = self.model.p_max_pa();
        let [s1, s2] = wp.slope_pa_per_rad;
        let [f1, f2] = wp.floor_pa;
        let mut p1 = wp.ff_pa[0] + 0.5 * s1 * v_rad;
        let mut p2 = wp.ff_pa[1] - 0.5 * s2 * v_rad;
        if p2 < f2 {
            p1 += s1 * (f2 - p2) / s2;
            p2 = f2;
        } else if p2 > p_max {
            p1 -= s1 * (p2 - p_max) / s2;
            p2 = p_max;
        }
        let mut saturated = false;
        if p1 > p_max {
            p2 = (p2 - s2 * (p1 - p_max) / s1).clamp(f2, p_max);
            p1 = p_max;
            saturated = v_rad > 0.0 && p2 <= f2;
        } else if p1 < f1 {
            p2 = (p2 + s2 * (f1 - p1) / s1).clamp(f2, p_max);
            p1 = f1;
            saturated = v_rad < 0.0 && p2 >= p_max;
        }
        ([p1, p2], saturated)
    }

    /// The predictor's dead times in control steps: [filling, exhausting].
    fn delay_steps(&self, dt_s: f64) -> [usize; 2] {
        let steps = |d: f64| {
            if dt_s > 0.0 {
                (d / dt_s).round() as usize
            } else {
                0
            }
        };
        [
            steps(self.timing.inflate_delay_s),
            steps(self.timing.deflate_delay_s),
        ]
    }

    /// The equilibrium the feed-forward alone sets for joint `i`: the reference, or 0 without
    /// feed-forward (the bias pair holds the unloaded joint at 0).
    fn ff_equilibrium(&self, q_ref: &[f64], i: usize) -> f64 {
        if self.features.feedforward {
            q_ref[i]
        } else {
            0.0
        }
    }

    /// The feedback torque of every joint without the integral, N·m.
    fn feedback_nm(&self, e: &[f64], rate: &[f64]) -> JointVec {
        let d = &self.design;
        let (w2, c) = (d.omega_rad_s * d.omega_rad_s, 2.0 * d.zeta * d.omega_rad_s);
        let n = e.len();
        // The P term sees the error within the caps (a large step asks for part of the torque).
        let capped: JointVec = (0..n)
            .map(|j| {
                let [below, above] = d.error_cap_rad.get(j).copied().unwrap_or([0.0, 0.0]);
                e[j].clamp(-below, above)
            })
            .collect();
        (0..n)
            .map(|i| {
                let mut t = 0.0;
                for j in 0..n {
                    t += d.mass[(i, j)] * (w2 * capped[j] - c * rate[j])
                        - d.gravity_coupling[(i, j)] * capped[j];
                }
                t
            })
            .collect()
    }
}

impl Controller for ProposedController {
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        self.refresh(&q_ref);
        let n = self.model.n();
        let alpha = 1.0 - (-dt_s / self.timing.mean_lag_s().max(1e-4)).exp();
        let steps = self.delay_steps(dt_s);
        let mut ahead = [[0.0; 2]; crate::MAX_JOINTS];
        if self.features.delay {
            // The last step's command joins the ones on their way (this step's is not known
            // yet).
            let w: JointVec = (0..n)
                .map(|i| self.ff_equilibrium(&q_ref, i) + self.last_v_rad[i])
                .collect();
            self.predictor
                .advance(dt_s, &w, alpha, &self.design, steps, &mut ahead[..n]);
        }
        let measured_rate: JointVec = self
            .rate
            .update(dt_s, &meas.q_rad)
            .iter()
            .copied()
            .collect();
        let rate: JointVec = (0..n).map(|i| measured_rate[i] + ahead[i][1]).collect();
        let e: JointVec = (0..n)
            .map(|i| q_ref[i] - (meas.q_rad[i] + ahead[i][0]))
            .collect();
        let fb = self.feedback_nm(&e, &rate);
        let p_max = self.model.p_max_pa();
        let model_q: JointVec = self
            .ref_model
            .advance(dt_s, &q_ref, self.design.omega_rad_s * REF_MODEL_SHARE)
            .iter()
            .copied()
            .collect();
        let mut out = PressureVec::new();
        for i in 0..n {
            let wp = self.points[i];
            let v = (fb[i] + self.integral_nm[i]) / self.design.stiffness_nm_per_rad[i];
            self.last_v_rad[i] = v;
            let (pair, saturated) = self.pressures(&wp, v);
            // The integrator learns the model error only: how far the (predicted) angle lags
            // the designed response, not the transient the P and rate terms are already handling
            // (integrating the raw error during a large step winds up several N·m that then take
            // seconds to unwind through the muscles' hysteresis).
            // And only while the P term is inside its cap (a step larger than the cap is a
            // torque-limited move the designed response cannot follow), unless it unwinds.
            let e_i = model_q[i] - (meas.q_rad[i] + ahead[i][0]);
            let [below, above] = self
                .design
                .error_cap_rad
                .get(i)
                .copied()
                .unwrap_or([0.0, 0.0]);
            let in_linear = e[i] > -below && e[i] < above;
            // Unwinding is always allowed: after a bumpless take-over with a large error the
            // integrator holds the P part of the last command, and must give it up.
            let unwinds = e_i * self.integral_nm[i] < 0.0;
            // Holding still (the designed response at rest at the reference and the joint
            // barely moving), what is left is a static model error: the braid's friction band
            // and the muscle force's error at this pose, which the transient's slow integral
            // would take many seconds to remove. It is removed at the holding rate.
            let holding =
                self.ref_model.at_rest(i, &q_ref) && measured_rate[i].abs() < HOLD_STILL_RAD_S;
            // A static error above the P cap (a pose near the limits, where the truth muscle
            // needs more than the nominal headroom) is one too: the integrator takes it out
            // while the arm holds still, up to the saturation of the output.
            let boost = if holding { HOLD_INTEGRAL_GAIN } else { 1.0 };
            let ki = self.design.ki_nm_per_rad_s[i] * boost;
            if (in_linear || unwinds || holding) && !(saturated && v.signum() == e_i.signum()) {
                self.integral_nm[i] += ki * e_i * dt_s;
            }
            let pair = self.compensate(i, pair);
            let [o1, o2] = self.fade.take(i, dt_s);
            let sent = [
                (pair[0] + o1).clamp(0.0, p_max),
                (pair[1] + o2).clamp(0.0, p_max),
            ];
            self.applied(i, dt_s, sent);
            out.push(sent);
        }
        PressureCommand { pressure_pa: out }
    }

    fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand) {
        let q_ref = clamp_reference(&self.model, &reference.q_rad);
        self.cached_ref.clear();
        self.refresh(&q_ref);
        let n = self.model.n();
        let mut offsets = PressureVec::new();
        self.rate.reset(&meas.q_rad, &meas.qd_rad_s);
        let e: JointVec = (0..n).map(|i| q_ref[i] - meas.q_rad[i]).collect();
        let fb = self.feedback_nm(&e, &meas.qd_rad_s);
        let mut w = JointVec::new();
        // The muscles have been held at `last`: the copy of their hysteresis starts at rest
        // there (as the plant's is), and the fading offset carries the difference between `last`
        // and what the inverse asks for now.
        let offset = self.hysteresis_offset_pa();
        self.hyst_inv = last
            .pressure_pa
            .iter()
            .map(|&[p1, p2]| {
                (
                    [PlayStack::new(offset, p1), PlayStack::new(offset, p2)],
                    [p1, p2],
                )
            })
            .collect();
        for i in 0..n {
            let wp = self.points[i];
            let [p1, p2] = last.pressure_pa[i];
            // The integrator starts empty and the whole difference between `last` and this
            // controller's own output fades out: what `last` holds beyond the feed-forward is
            // the other controller's bias or another pose's feed-forward, not a model error this
            // integrator has learnt (held in it, it took ≈ 10 s to unwind at the tuned gain).
            self.integral_nm[i] = 0.0;
            let v = fb[i] / self.design.stiffness_nm_per_rad[i];
            self.last_v_rad[i] = v;
            w.push(self.ff_equilibrium(&q_ref, i) + v);
            let (pair, _) = self.pressures(&wp, v);
            let sent = self.compensate(i, pair);
            offsets.push([p1 - sent[0], p2 - sent[1]]);
        }
        self.predictor.fill(&w);
        self.ref_model.reset(&q_ref);
        self.fade.set(offsets);
    }
}

impl ProposedController {
    /// Clears the integrators, the predictor and any fading offset.
    pub fn reset(&mut self) {
        self.integral_nm.iter_mut().for_each(|x| *x = 0.0);
        self.last_v_rad.iter_mut().for_each(|x| *x = 0.0);
        let zeros = self.last_v_rad.clone();
        self.predictor.fill(&zeros);
        self.ref_model = RefModel::default();
        self.hyst_inv.clear();
        self.cached_ref.clear();
        self.fade.clear();
    }
}

/// The loop's own dead time: `periods` loop periods at `rate_hz` (see
/// [`ControlConfig::io_latency_periods`]): 1 ms in-process at 500 Hz, 7.5 ms over CAN at 200 Hz.
pub fn loop_latency_s(rate_hz: f64, periods: f64) -> f64 {
    if rate_hz > 0.0 && periods > 0.0 {
        periods / rate_hz
    } else {
        0.0
    }
}

/// The valve timing the predictor assumes: `measured` with its lags at `gains.lag_share`.
fn design_timing(measured: ValveTiming, gains: &ProposedGains) -> ValveTiming {
    ValveTiming {
        inflate_lag_s: measured.inflate_lag_s * gains.lag_share,
        deflate_lag_s: measured.deflate_lag_s * gains.lag_share,
        ..measured
    }
}

pub(crate) fn with_loop_latency(mut valves: ValveTiming, cfg: &ControlConfig) -> ValveTiming {
    let extra = loop_latency_s(cfg.rate_hz, cfg.io_latency_periods);
    valves.inflate_delay_s += extra;
    valves.deflate_delay_s += extra;
    valves
}
