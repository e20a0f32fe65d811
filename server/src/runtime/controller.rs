//! The loop's joint controllers. [`Controllers`] holds every kind, built before the loop starts,
//! so switching allocates nothing. For a plant with muscles (the simulator, CAN) they are
//! `pneumarm::control`'s controllers on the nominal model ([`Controllers::for_arm`]); for the
//! ideal stand-in plant, which has no muscles, every kind runs [`StandInPi`], a plain PI tuned to
//! it that needs no model ([`Controllers::stand_in`]).

use pneumarm::config::ArmConfig;
use pneumarm::control::{ControllerSet, Reference};
use pneumarm::plant::{Measurement, PressureCommand};
use pneumarm::protocol::ControllerKind;
use pneumarm::{JointVec, PressureVec};

/// Pressure range of the stand-in's outputs: the DMSP-10's p_max (docs/design.md §2.3), Pa.
pub const P_MAX_PA: f64 = 600_000.0;

/// The ideal plant's controller: P1 = P_bias + u, P2 = P_bias − u, u = PI(q_ref − q), saturated
/// to [0, p_max] with conditional integration (no wind-up while saturated). The same law as the
/// paper's biased complementary PI (`pneumarm::control::baseline`), without a muscle model,
/// reference clamping or bumpless hand-over, for a plant that turns pressure straight into motion.
#[derive(Debug, Clone)]
pub struct StandInPi {
    /// Proportional gain, Pa/rad.
    pub kp_pa_per_rad: f64,
    /// Integral gain, Pa/(rad·s).
    pub ki_pa_per_rad_s: f64,
    /// Bias pressure, Pa.
    pub p_bias_pa: f64,
    /// Upper pressure limit, Pa.
    pub p_max_pa: f64,
    integral: JointVec,
}

impl StandInPi {
    /// A controller for `n` joints with gains tuned for the ideal stand-in plant.
    pub fn new(n: usize) -> Self {
        Self {
            kp_pa_per_rad: 1.5e6,
            ki_pa_per_rad_s: 1.5e7,
            p_bias_pa: P_MAX_PA / 2.0,
            p_max_pa: P_MAX_PA,
            integral: std::iter::repeat_n(0.0, n).collect(),
        }
    }

    /// One step of `dt_s`; writes one pressure pair per joint into `out` (no allocation).
    pub fn step(
        &mut self,
        dt_s: f64,
        meas: &Measurement,
        q_ref_rad: &[f64],
        out: &mut PressureCommand,
    ) {
        let n = self.integral.len();
        let u_max = self.p_max_pa - self.p_bias_pa;
        out.pressure_pa.clear();
        for i in 0..n {
            let e = q_ref_rad.get(i).copied().unwrap_or(0.0)
                - meas.q_rad.get(i).copied().unwrap_or(0.0);
            let trial = self.integral[i] + self.ki_pa_per_rad_s * e * dt_s;
            let u_unsat = self.kp_pa_per_rad * e + trial;
            if u_unsat.abs() <= u_max || u_unsat.signum() != e.signum() {
                self.integral[i] = trial;
            }
            let u = (self.kp_pa_per_rad * e + self.integral[i]).clamp(-u_max, u_max);
            out.pressure_pa.push([
                (self.p_bias_pa + u).clamp(0.0, self.p_max_pa),
                (self.p_bias_pa - u).clamp(0.0, self.p_max_pa),
            ]);
        }
    }

    /// Clears the integrators.
    pub fn reset(&mut self) {
        self.integral.iter_mut().for_each(|v| *v = 0.0);
    }
}

/// The controllers of every kind.
// Built once before the loop starts; the stand-ins are three small PIs.
#[allow(clippy::large_enum_variant)]
pub enum Controllers {
    /// `pneumarm::control` on the arm's nominal model.
    Model {
        /// Both controllers with bumpless hand-over.
        set: Box<ControllerSet>,
        /// The reference handed to them (kept to avoid building one per cycle).
        reference: Reference,
    },
    /// The PI stand-ins for the ideal plant.
    StandIn {
        /// Runs for `proposed`.
        proposed: StandInPi,
        /// Runs for `baseline`.
        baseline: StandInPi,
        /// Runs for `paper`.
        paper: StandInPi,
    },
}

impl Controllers {
    /// The PI stand-ins (cheap to build).
    pub fn stand_in(cfg: &ArmConfig) -> Self {
        Self::StandIn {
            proposed: StandInPi::new(cfg.n()),
            baseline: StandInPi::new(cfg.n()),
            paper: StandInPi::new(cfg.n()),
        }
    }

    /// The model-based controllers of `pneumarm::control` on the nominal model `model`.
    pub fn for_arm(cfg: &ArmConfig, model: pneumarm::nominal::NominalModel) -> Self {
        Self::Model {
            set: Box::new(ControllerSet::new(model, cfg)),
            reference: Reference::default(),
        }
    }

    /// One step of `kind`'s controller into `out`.
    pub fn step(
        &mut self,
        kind: ControllerKind,
        dt_s: f64,
        meas: &Measurement,
        q_ref_rad: &[f64],
        out: &mut PressureCommand,
    ) {
        match self {
            Self::Model { set, reference } => {
                reference.q_rad.clear();
                reference.q_rad.extend(q_ref_rad.iter().copied());
                if set.active() != kind {
                    set.switch_to(kind, meas, reference);
                }
                *out = set.step(dt_s, meas, reference);
            }
            Self::StandIn {
                proposed,
                baseline,
                paper,
            } => match kind {
                ControllerKind::Proposed => proposed.step(dt_s, meas, q_ref_rad, out),
                ControllerKind::Baseline => baseline.step(dt_s, meas, q_ref_rad, out),
                ControllerKind::Paper => paper.step(dt_s, meas, q_ref_rad, out),
            },
        }
    }

    /// Hands over to `kind` without a jump.
    pub fn switch_to(&mut self, kind: ControllerKind, meas: &Measurement, q_ref_rad: &[f64]) {
        match self {
            Self::Model { set, reference } => {
                reference.q_rad.clear();
                reference.q_rad.extend(q_ref_rad.iter().copied());
                set.switch_to(kind, meas, reference);
            }
            Self::StandIn {
                proposed,
                baseline,
                paper,
            } => match kind {
                ControllerKind::Proposed => proposed.reset(),
                ControllerKind::Baseline => baseline.reset(),
                ControllerKind::Paper => paper.reset(),
            },
        }
    }

    /// Restarts after a latch from what the valves hold now (`last`), at the reference.
    pub fn restart(
        &mut self,
        kind: ControllerKind,
        meas: &Measurement,
        q_ref_rad: &[f64],
        last: &PressureCommand,
    ) {
        match self {
            Self::Model { set, reference } => {
                reference.q_rad.clear();
                reference.q_rad.extend(q_ref_rad.iter().copied());
                set.take_over(meas, reference, last);
            }
            Self::StandIn { .. } => self.switch_to(kind, meas, q_ref_rad),
        }
    }
}

/// Zero pressures for `n` joints.
pub fn zero_pressures(n: usize) -> PressureVec {
    std::iter::repeat_n([0.0, 0.0], n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{IdealPlant, Plant};

    #[test]
    fn pi_drives_the_ideal_plant_to_its_reference() {
        let mut plant = IdealPlant::new(2);
        let mut pi = StandInPi::new(2);
        let mut cmd = PressureCommand::default();
        let q_ref = [0.3, -0.2];
        for _ in 0..2000 {
            plant.advance(0.002).unwrap();
            let m = plant.read().unwrap();
            pi.step(0.002, &m, &q_ref, &mut cmd);
            plant.write(&cmd).unwrap();
        }
        let m = plant.read().unwrap();
        assert!((m.q_rad[0] - 0.3).abs() < 1e-5, "{:?}", m.q_rad);
        assert!((m.q_rad[1] + 0.2).abs() < 1e-5, "{:?}", m.q_rad);
        assert!(
            cmd.pressure_pa
                .iter()
                .flatten()
                .all(|p| (0.0..=P_MAX_PA).contains(p))
        );
    }
}
