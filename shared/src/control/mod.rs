//! Joint control (docs/design.md §2.7, paper section V): one interface, three controllers, and
//! trajectory generation.
//!
//! - [`baseline::BaselineController`]: the biased complementary PI the paper compares with,
//!   P_1 = P_bias + u, P_2 = P_bias − u, P_bias = p_max/2.
//! - [`paper::PaperController`]: the paper's own design of Fig. 10 as written (PI per joint,
//!   feed-forward, gain schedule, delay compensation).
//! - [`proposed::ProposedController`]: feed-forward pressures from the torque surface at the
//!   reference and its gravity load, a PI in angle units scaled by the scheduled ∂P/∂θ slopes of
//!   each muscle, and a Smith predictor for the valves' transport delay.
//!
//! All saturate to the working pressures, stop integrating while saturated (anti-windup), clamp
//! references inside the current joint limits with a margin, and take over bumplessly from
//! whatever command was last sent. A step allocates nothing.

// Index loops over joints and muscles read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod baseline;
pub mod metrics;
pub mod paper;
pub mod proposed;
pub mod trajectory;

use crate::JointVec;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::protocol::ControllerKind;

/// Joint references for one control step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reference {
    /// Reference angles, rad.
    pub q_rad: JointVec,
}

/// A joint-space controller: measurement and reference in, valve set-points out.
pub trait Controller {
    /// One control step of length `dt_s`.
    fn step(&mut self, dt_s: f64, meas: &Measurement, reference: &Reference) -> PressureCommand;
    /// Takes over from `last` (the command the valves hold now) without a jump: the next output
    /// continues `last`, and the difference to the controller's own output fades out (the
    /// baseline's integrator absorbs what it can of it first).
    fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand);
}

/// Time constant of the rate estimate used for rate feedback, s: short against the loops'
/// bandwidth (≈ 10-15 rad/s), long enough to smooth the encoder's 0.01° steps.
pub const RATE_FILTER_S: f64 = 0.01;

/// Each joint's rate, estimated from the measured angles by a filtered difference. The
/// controllers do not use a plant's own rate field: some plants (the CAN nodes) send it coarsely
/// quantised or not at all.
#[derive(Debug, Clone, Default)]
pub(crate) struct RateFilter {
    last_q_rad: crate::JointVec,
    rate_rad_s: crate::JointVec,
}

impl RateFilter {
    /// Advances by one step of `dt_s` with the measured angles `q_rad`; returns the rates.
    pub(crate) fn update(&mut self, dt_s: f64, q_rad: &[f64]) -> &[f64] {
        if self.last_q_rad.len() != q_rad.len() || dt_s <= 0.0 {
            self.last_q_rad.clear();
            self.last_q_rad.extend(q_rad.iter().copied());
            self.rate_rad_s.clear();
            self.rate_rad_s
                .extend(std::iter::repeat_n(0.0, q_rad.len()));
        } else {
            let a = 1.0 - (-dt_s / RATE_FILTER_S).exp();
            for ((f, last), q) in self
                .rate_rad_s
                .iter_mut()
                .zip(&mut self.last_q_rad)
                .zip(q_rad)
            {
                *f += a * ((q - *last) / dt_s - *f);
                *last = *q;
            }
        }
        &self.rate_rad_s
    }

    /// Starts again at the angles `q_rad` with the rates `qd_rad_s`.
    pub(crate) fn reset(&mut self, q_rad: &[f64], qd_rad_s: &[f64]) {
        self.last_q_rad.clear();
        self.last_q_rad.extend(q_rad.iter().copied());
        self.rate_rad_s.clear();
        self.rate_rad_s.extend(qd_rad_s.iter().copied());
    }
}

/// Time constant of the fading offset that makes a switch bumpless, s.
pub const BUMPLESS_FADE_S: f64 = 0.2;

/// Clamps each reference angle inside the current limits at the reference
/// ([`NominalModel::limits_rad`], which already keep the reference margin).
pub fn clamp_reference(model: &NominalModel, q_ref: &[f64]) -> JointVec {
    let limits = model.limits_rad(q_ref);
    q_ref
        .iter()
        .zip(&limits)
        .map(|(&q, &[lo, hi])| q.clamp(lo, hi))
        .collect()
}

/// The offset that fades out after a switch: added to the raw output, decays with
/// [`BUMPLESS_FADE_S`].
#[derive(Debug, Clone, Default)]
pub(crate) struct FadingOffset {
    offset_pa: crate::PressureVec,
}

impl FadingOffset {
    pub(crate) fn set(&mut self, offset_pa: crate::PressureVec) {
        self.offset_pa = offset_pa;
    }

    pub(crate) fn clear(&mut self) {
        self.offset_pa.clear();
    }

    /// The offset of joint `i` now, then decayed by `dt_s`.
    pub(crate) fn take(&mut self, i: usize, dt_s: f64) -> [f64; 2] {
        match self.offset_pa.get_mut(i) {
            Some(o) => {
                let now = *o;
                let k = (-dt_s / BUMPLESS_FADE_S).exp();
                *o = [o[0] * k, o[1] * k];
                now
            }
            None => [0.0, 0.0],
        }
    }
}

/// The three controllers and which one drives: switching hands over bumplessly.
#[derive(Debug, Clone)]
pub struct ControllerSet {
    /// The biased complementary PI.
    pub baseline: baseline::BaselineController,
    /// The paper's controller.
    pub paper: paper::PaperController,
    /// The proposed controller.
    pub proposed: proposed::ProposedController,
    active: ControllerKind,
    last: PressureCommand,
}

impl ControllerSet {
    /// The controllers of `cfg`, the proposed one active (builds the nominal model).
    pub fn from_config(cfg: &crate::config::ArmConfig) -> Result<Self, crate::nominal::ModelError> {
        Ok(Self::new(NominalModel::from_config(cfg)?, cfg))
    }

    /// The controllers on the nominal model `model` with the gains and timing of `cfg`, the
    /// proposed one active.
    pub fn new(model: NominalModel, cfg: &crate::config::ArmConfig) -> Self {
        // The gains tuned for the valves the arm has.
        let gains = cfg.control.gains(cfg.sim.valves);
        let mut baseline = baseline::BaselineController::new(model.clone(), &cfg.control);
        baseline.set_gains(gains.baseline);
        let timing = cfg.sim.timing(cfg.sim.valves);
        let mut paper = paper::PaperController::new(model.clone(), &cfg.control, timing);
        paper.set_gains(gains.paper);
        let mut proposed =
            proposed::ProposedController::new(model, &cfg.control, cfg.sim.timing(cfg.sim.valves));
        proposed.set_gains(gains.proposed);
        Self {
            baseline,
            paper,
            proposed,
            active: ControllerKind::Proposed,
            last: PressureCommand::default(),
        }
    }

    /// The controller driving now.
    pub fn active(&self) -> ControllerKind {
        self.active
    }

    /// Hands over to `kind` from the last command sent, without a jump.
    pub fn switch_to(&mut self, kind: ControllerKind, meas: &Measurement, reference: &Reference) {
        if kind == self.active && !self.last.pressure_pa.is_empty() {
            return;
        }
        self.active = kind;
        let last = std::mem::take(&mut self.last);
        if !last.pressure_pa.is_empty() {
            self.controller().take_over(meas, reference, &last);
        }
        self.last = last;
    }

    /// Starts from a command the valves hold (e.g. after a reset of the plant).
    pub fn take_over(&mut self, meas: &Measurement, reference: &Reference, last: &PressureCommand) {
        self.controller().take_over(meas, reference, last);
        self.last = last.clone();
    }

    fn controller(&mut self) -> &mut dyn Controller {
        match self.active {
            ControllerKind::Baseline => &mut self.baseline,
            ControllerKind::Proposed => &mut self.proposed,
            ControllerKind::Paper => &mut self.paper,
        }
    }

    /// One step of the active controller.
    pub fn step(
        &mut self,
        dt_s: f64,
        meas: &Measurement,
        reference: &Reference,
    ) -> PressureCommand {
        let cmd = self.controller().step(dt_s, meas, reference);
        self.last.clone_from(&cmd);
        cmd
    }
}

#[cfg(test)]
mod tests;
