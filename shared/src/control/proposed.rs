//! The proposed controller (section V, Fig. 10), per joint:
//! - feed-forward: the minimal-pressure pair that holds the gravity load τ_req(q_ref) at θ_ref on
//!   the torque surface, so the feedback only corrects model errors and disturbances;
//! - gain schedule: the feedback works in angle units; its output v (an equilibrium shift, rad)
//!   becomes pressures through each muscle's slope ∂P/∂θ at the working point, half by each muscle
//!   (P_1 += ½ s_1 v, P_2 −= ½ s_2 v), so the loop gain is the same everywhere on the surface and
//!   the asymmetric muscles get their own slopes; what one saturated muscle cannot give the other
//!   takes over. The PID gains of each joint follow from its net stiffness K and inertia I at the
//!   working point and the valves' delay ([`JointDesign`]), from three dimensionless gains;
//! - delay compensation: a Smith predictor per joint with the nominal joint model (valve lag, then
//!   the mass-spring I ẍ = K (w − x)) and the measured dead times, one for the filling and one for
//!   the exhausting muscle, so the feedback acts on the predicted, undelayed angle and rate.

use super::gains::ProposedGains;
use super::{Controller, FadingOffset, RateFilter, Reference, clamp_reference};
use crate::config::ControlConfig;
use crate::kinematics::JointMatrix;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::sim::params::ValveTiming;
use crate::{JointVec, PressureVec};

/// Longest transport delay the predictor can hold, in control steps.
const DELAY_CAPACITY: usize = 512;
/// Share of a joint's torque headroom (at the reference, towards the error) the P term may ask
/// for: the rest stays for the rate term to brake with, so a large step does not run into the
/// target at full torque behind the valves' delay.
const P_HEADROOM_SHARE: f64 = 0.5;
/// Damping ratio the predictor's joint model assumes for the bare joint (braid friction and
/// air flow; the nominal model has no damping term, a light one keeps the model's free
/// oscillation from outliving the real joint's).
const MODEL_DAMPING: f64 = 0.2;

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

/// The arm's feedback design at a working point, from three dimensionless gains: every joint
/// gets the loop bandwidth ω = `bandwidth` / (dead time + lag) and damping ratio `damping`
/// through the nominal mass matrix, τ_fb = M (ω² e − 2ζω q̇) − κ∘e + ∫ k_i e, so the joints do
/// not shake each other (a torque at joint 1 alone mostly swings the light links above it, whose
/// high-frequency inertia 1/(M⁻¹)₁₁ is far below M₁₁). κ_i = min(K_i, M_ii ω²) is the part of
/// the loop stiffness the muscles' own net stiffness K_i already gives; the light distal joints,
/// whose bare ω exceeds the loop's, get no P term at all. The integral zero sits at
/// `integral` × ω. The torque becomes an equilibrium shift v_i = τ_i / K_i for the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopDesign {
    /// Loop bandwidth, rad/s.
    pub omega_rad_s: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Nominal mass matrix at the working point, kg·m².
    pub mass: JointMatrix,
    /// Its inverse (identity outside the n × n block), for the predictor.
    pub mass_inv: JointMatrix,
    /// Net stiffness of each joint at its working point, N·m/rad.
    pub stiffness_nm_per_rad: JointVec,
    /// The part of each joint's loop stiffness its muscles give, N·m/rad.
    pub kappa_nm_per_rad: JointVec,
    /// Integral gains, N·m per rad·s.
    pub ki_nm_per_rad_s: JointVec,
    /// Per joint, the error range the P term acts on, `[−below, above]`, rad: beyond it the P
    /// demand would exceed [`P_HEADROOM_SHARE`] of the torque headroom.
    pub error_cap_rad: arrayvec::ArrayVec<[f64; 2], { crate::MAX_JOINTS }>,
    /// A bound on the predictor model's fastest rate (Gershgorin on M⁻¹K and M⁻¹C), 1/s.
    pub model_rate_max_per_s: f64,
}

impl LoopDesign {
    /// The design for mass matrix `mass` (n × n block used), net stiffnesses `k` and torque
    /// headroom `[below, above]` (N·m, ≥ 0) at the working point, behind valves of dead time
    /// plus lag `t_s`.
    pub fn new(
        gains: &ProposedGains,
        mass: JointMatrix,
        k: &[f64],
        headroom_nm: &[[f64; 2]],
        t_s: f64,
    ) -> Self {
        let n = k.len();
        let omega = gains.bandwidth / t_s.max(1e-4);
        let mut padded = mass;
        for i in n..crate::MAX_JOINTS {
            padded[(i, i)] = 1.0;
        }
        let mass_inv = padded
            .try_inverse()
            .unwrap_or_else(|| JointMatrix::from_diagonal_element(0.0));
        let stiffness: JointVec = k.iter().map(|k| k.max(1e-6)).collect();
        let mut kappa = JointVec::new();
        let mut ki = JointVec::new();
        for i in 0..n {
            let inertial = mass[(i, i)] * omega * omega;
            kappa.push(stiffness[i].min(inertial));
            ki.push(gains.integral * omega * stiffness[i].max(inertial));
        }
        let (mut stiff, mut damp): (f64, f64) = (0.0, 0.0);
        for i in 0..n {
            let (mut ks, mut cs) = (0.0, 0.0);
            for j in 0..n {
                let c = 2.0 * MODEL_DAMPING * (stiffness[j] * mass[(j, j)]).sqrt();
                ks += (mass_inv[(i, j)] * stiffness[j]).abs();
                cs += (mass_inv[(i, j)] * c).abs();
            }
            stiff = stiff.max(ks);
            damp = damp.max(cs);
        }
        let error_cap_rad = (0..n)
            .map(|i| {
                let p = (mass[(i, i)] * omega * omega).max(1e-9);
                let [below, above] = headroom_nm.get(i).copied().unwrap_or([0.0, 0.0]);
                [
                    P_HEADROOM_SHARE * below.max(0.0) / p,
                    P_HEADROOM_SHARE * above.max(0.0) / p,
                ]
            })
            .collect();
        Self {
            error_cap_rad,
            model_rate_max_per_s: stiff.sqrt().max(damp),
            omega_rad_s: omega,
            zeta: gains.damping,
            mass,
            mass_inv,
            stiffness_nm_per_rad: stiffness,
            kappa_nm_per_rad: kappa,
            ki_nm_per_rad_s: ki,
        }
    }
}

/// One entry of the predictor's history: the model's angles and rates.
type ModelSample = (JointVec, JointVec);

/// The arm's Smith predictor: the nominal linear model from the equilibrium commands w (rad) to
/// the angles, M ẍ = K∘(w_lag − x) − C ẋ with the valves' lag on w, undelayed, and its history
/// for the delayed copy.
#[derive(Debug, Clone)]
struct Predictor {
    lagged_rad: JointVec,
    x_rad: JointVec,
    xd_rad_s: JointVec,
    history: Vec<ModelSample>,
    head: usize,
}

impl Predictor {
    fn new(n: usize) -> Self {
        let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
        Self {
            lagged_rad: zeros.clone(),
            x_rad: zeros.clone(),
            xd_rad_s: zeros.clone(),
            history: vec![(zeros.clone(), zeros); DELAY_CAPACITY],
            head: 0,
        }
    }

    fn fill(&mut self, x_rad: &[f64]) {
        self.lagged_rad.clone_from_slice(x_rad);
        self.x_rad.clone_from_slice(x_rad);
        self.xd_rad_s.iter_mut().for_each(|v| *v = 0.0);
        let zeros = self.xd_rad_s.clone();
        for h in self.history.iter_mut() {
            h.0.clone_from_slice(x_rad);
            h.1.clone_from_slice(&zeros);
        }
    }

    fn past(&self, steps: usize) -> &ModelSample {
        let back = (self.head + DELAY_CAPACITY - steps.min(DELAY_CAPACITY - 1)) % DELAY_CAPACITY;
        &self.history[back]
    }

    /// Advances the model by `dt_s` with inputs `w_rad`; writes how far the undelayed model is
    /// ahead of the delayed one, in angle and rate. Half of a change reaches the joint after the
    /// filling muscle's dead time, half after the exhausting one's (a differential command fills
    /// one muscle and vents the other).
    fn advance(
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
    margin_rad: f64,
    timing: ValveTiming,
    /// Slopes, net stiffness of the unloaded arm at q = 0, and its mass matrix (schedule off).
    fixed: arrayvec::ArrayVec<([f64; 2], f64), { crate::MAX_JOINTS }>,
    fixed_mass: JointMatrix,
    integral_nm: JointVec,
    last_v_rad: JointVec,
    predictor: Predictor,
    cached_ref: JointVec,
    points: arrayvec::ArrayVec<WorkingPoint, { crate::MAX_JOINTS }>,
    design: LoopDesign,
    fade: FadingOffset,
    rate: RateFilter,
    /// Per muscle: the last pressure asked for and the direction it last moved (±1).
    hyst_state: arrayvec::ArrayVec<[(f64, f64); 2], { crate::MAX_JOINTS }>,
}

/// Fraction of the muscles' hysteresis offset the inverse adds in the direction of motion: a
/// small reversal only moves along a minor loop, so the full offset would overshoot it.
const HYSTERESIS_COMPENSATION: f64 = 0.5;
/// Pressure change below which the direction of a muscle's command is kept, Pa.
const HYSTERESIS_DEADBAND_PA: f64 = 200.0;

impl ProposedController {
    /// A controller for `model` with the gains of `cfg` and the valves' measured timing; the
    /// loop's own latency ([`loop_latency_s`] of `cfg.io_latency_periods`) counts as dead time
    /// on top of the valves'.
    pub fn new(model: NominalModel, cfg: &ControlConfig, valves: ValveTiming) -> Self {
        let valves = with_loop_latency(valves, cfg);
        let n = model.n();
        let bias = 0.5 * model.p_max_pa();
        // The unloaded arm at q = 0: what a fixed-gain design would be tuned around.
        let zeros = vec![0.0; n];
        let gk0 = model.gravity_stiffness_nm_per_rad(&zeros);
        let fixed: arrayvec::ArrayVec<([f64; 2], f64), { crate::MAX_JOINTS }> = (0..n)
            .map(|i| {
                let ff0 = model
                    .pressures_for_torque(i, 0.0, 0.0)
                    .unwrap_or([bias, bias]);
                (
                    model.slopes_pa_per_rad(i, 0.0, ff0, gk0[i]),
                    model.net_stiffness_nm_per_rad(i, 0.0, ff0, gk0[i]),
                )
            })
            .collect();
        let fixed_mass = model.mass_matrix(&zeros);
        let k0: JointVec = fixed.iter().map(|f| f.1).collect();
        let t = valves.mean_delay_s() + valves.mean_lag_s();
        Self {
            gains: cfg.proposed,
            features: Features::default(),
            margin_rad: cfg.reference_margin_deg.to_radians(),
            timing: valves,
            design: LoopDesign::new(&cfg.proposed, fixed_mass, &k0, &[], t),
            fixed,
            fixed_mass,
            integral_nm: std::iter::repeat_n(0.0, n).collect(),
            last_v_rad: std::iter::repeat_n(0.0, n).collect(),
            predictor: Predictor::new(n),
            cached_ref: JointVec::new(),
            points: arrayvec::ArrayVec::new(),
            fade: FadingOffset::default(),
            rate: RateFilter::default(),
            hyst_state: std::iter::repeat_n([(0.0, 0.0); 2], n).collect(),
            model,
        }
    }

    /// The inverse hysteresis: each muscle's pressure plus a share of the hysteresis offset in
    /// the direction its command last moved, so the effective pressure follows the one computed.
    fn compensate(&mut self, i: usize, pair: [f64; 2]) -> [f64; 2] {
        if !self.features.hysteresis {
            return pair;
        }
        let h = HYSTERESIS_COMPENSATION * self.model.joint().muscle().hysteresis_pa();
        let mut out = pair;
        for m in 0..2 {
            let (last, dir) = &mut self.hyst_state[i][m];
            let change = pair[m] - *last;
            if change.abs() > HYSTERESIS_DEADBAND_PA {
                *dir = change.signum();
                *last = pair[m];
            }
            out[m] = pair[m] + h * *dir;
        }
        out
    }

    /// The gains in use.
    pub fn gains(&self) -> ProposedGains {
        self.gains
    }

    /// Replaces the gains.
    pub fn set_gains(&mut self, gains: ProposedGains) {
        self.gains = gains;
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

    /// The valve timing the predictor and the design assume.
    pub fn valve_timing(&self) -> ValveTiming {
        self.timing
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
        let bias = 0.5 * self.model.p_max_pa();
        let tau = self.model.gravity_torque_nm(q_ref);
        let gravity_k = self.model.gravity_stiffness_nm_per_rad(q_ref);
        self.points.clear();
        let mut k = JointVec::new();
        let mut headroom = arrayvec::ArrayVec::<[f64; 2], { crate::MAX_JOINTS }>::new();
        for i in 0..self.model.n() {
            let (lo, hi) = self.model.torque_span_nm(i, q_ref[i]);
            headroom.push([tau[i] - lo, hi - tau[i]]);
            let ff_pa = if self.features.feedforward {
                self.model
                    .pressures_for_torque(i, q_ref[i], tau[i])
                    .unwrap_or([bias, bias])
            } else {
                [bias, bias]
            };
            let (slope_pa_per_rad, k_i) = if self.features.schedule {
                (
                    self.model
                        .slopes_pa_per_rad(i, q_ref[i], ff_pa, gravity_k[i]),
                    self.model
                        .net_stiffness_nm_per_rad(i, q_ref[i], ff_pa, gravity_k[i]),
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
        let t = self.timing.mean_delay_s() + self.timing.mean_lag_s();
        self.design = LoopDesign::new(&self.gains, mass, &k, &headroom, t);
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
                    t += d.mass[(i, j)] * (w2 * capped[j] - c * rate[j]);
                }
                t - d.kappa_nm_per_rad[i] * capped[i]
            })
            .collect()
    }
}

impl Controller for ProposedController {
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand {
        let q_ref = clamp_reference(&self.model, self.margin_rad, &reference.q_rad);
        self.refresh(&q_ref);
        let n = self.model.n();
        let alpha = 1.0 - (-dt_s / self.timing.mean_lag_s().max(1e-4)).exp();
        let steps = self.delay_steps(dt_s);
        let mut ahead = [[0.0; 2]; crate::MAX_JOINTS];
        if self.features.delay {
            // Prediction from the last step's model input (the output is not known yet).
            let w: JointVec = (0..n)
                .map(|i| self.ff_equilibrium(&q_ref, i) + self.last_v_rad[i])
                .collect();
            self.predictor
                .advance(dt_s, &w, alpha, &self.design, steps, &mut ahead[..n]);
        }
        let filtered = self.rate.update(dt_s, &meas.q_rad);
        let rate: JointVec = (0..n).map(|i| filtered[i] + ahead[i][1]).collect();
        let e: JointVec = (0..n)
            .map(|i| q_ref[i] - (meas.q_rad[i] + ahead[i][0]))
            .collect();
        let fb = self.feedback_nm(&e, &rate);
        let p_max = self.model.p_max_pa();
        let mut out = PressureVec::new();
        for i in 0..n {
            let wp = self.points[i];
            let v = (fb[i] + self.integral_nm[i]) / self.design.stiffness_nm_per_rad[i];
            self.last_v_rad[i] = v;
            let (pair, saturated) = self.pressures(&wp, v);
            if !(saturated && v.signum() == e[i].signum()) {
                self.integral_nm[i] += self.design.ki_nm_per_rad_s[i] * e[i] * dt_s;
            }
            let pair = self.compensate(i, pair);
            let [o1, o2] = self.fade.take(i, dt_s);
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
        let n = self.model.n();
        let mut offsets = PressureVec::new();
        self.rate.reset(&meas.q_rad, &meas.qd_rad_s);
        let e: JointVec = (0..n).map(|i| q_ref[i] - meas.q_rad[i]).collect();
        let fb = self.feedback_nm(&e, &meas.qd_rad_s);
        let mut w = JointVec::new();
        for i in 0..n {
            let wp = self.points[i];
            let [p1, p2] = last.pressure_pa[i];
            let [s1, s2] = wp.slope_pa_per_rad;
            // The shift v that best explains the held pair (least squares over both muscles).
            let (a1, a2) = (0.5 * s1, -0.5 * s2);
            let v = (a1 * (p1 - wp.ff_pa[0]) + a2 * (p2 - wp.ff_pa[1])) / (a1 * a1 + a2 * a2);
            self.integral_nm[i] = v * self.design.stiffness_nm_per_rad[i] - fb[i];
            self.last_v_rad[i] = v;
            w.push(self.ff_equilibrium(&q_ref, i) + v);
            let (pair, _) = self.pressures(&wp, v);
            self.hyst_state[i] = [(pair[0], 0.0), (pair[1], 0.0)];
            offsets.push([p1 - pair[0], p2 - pair[1]]);
        }
        self.predictor.fill(&w);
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
        self.cached_ref.clear();
        self.fade.clear();
    }

    /// Uses another valve timing for the predictor and the design (e.g. the slow rig), plus the
    /// loop latency of `cfg`.
    pub fn set_valve_timing(&mut self, valves: ValveTiming, cfg: &ControlConfig) {
        self.timing = with_loop_latency(valves, cfg);
        self.cached_ref.clear();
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

fn with_loop_latency(mut valves: ValveTiming, cfg: &ControlConfig) -> ValveTiming {
    let extra = loop_latency_s(cfg.rate_hz, cfg.io_latency_periods);
    valves.inflate_delay_s += extra;
    valves.deflate_delay_s += extra;
    valves
}
