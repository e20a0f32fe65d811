//! The hardware boundary: [`Plant`] reads sensors, writes valve set-points and reports health.
//! Backends: [`IdealPlant`] (a stand-in for tests), the simulator and CAN; [`Observed`] wraps any
//! of them with a hook after each step (benches and tests watching what the loop cannot see).

pub mod can;
pub mod observed;
pub mod sim;
pub mod spec;

pub use observed::Observed;

use pneumarm::config::SafeState;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};

/// Why a plant call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The command does not fit the arm (wrong joint count, non-finite value).
    #[error("bad command: {0}")]
    BadCommand(String),
    /// The link to the hardware failed.
    #[error("link: {0}")]
    Link(String),
    /// The plant cannot run as configured (e.g. a CAN rate that would overload the bus).
    #[error("{0}")]
    Refused(String),
}

/// Checks a set-point before any backend applies it: one pressure pair per joint (`n`), every
/// value finite. Allocates only to describe a bad command.
pub fn check_command(cmd: &PressureCommand, n: usize) -> Result<(), PlantError> {
    if cmd.pressure_pa.len() != n {
        return Err(PlantError::BadCommand(format!(
            "{} pressure pairs for {n} joints",
            cmd.pressure_pa.len()
        )));
    }
    if let Some(i) = cmd
        .pressure_pa
        .iter()
        .position(|pair| pair.iter().any(|p| !p.is_finite()))
    {
        return Err(PlantError::BadCommand(format!(
            "non-finite pressure at joint {}: {:?}",
            i + 1,
            cmd.pressure_pa[i]
        )));
    }
    Ok(())
}

/// The set-points the safe state leaves: `Vent` exhausts both muscles of every joint; `Hold`
/// closes the valves on the enclosed air, i.e. the last set-points stay.
pub fn apply_safe_state(cmd: &mut PressureCommand, state: SafeState) {
    if state == SafeState::Vent {
        cmd.pressure_pa.iter_mut().for_each(|p| *p = [0.0, 0.0]);
    }
}

/// An arm, real or simulated, as the control loop sees it. Called only from the loop thread, once
/// per cycle in the order `advance → read → write`; implementations must not block for long.
pub trait Plant: Send {
    /// Number of joints.
    fn joints(&self) -> usize;
    /// Moves the plant on by `dt_s`: a simulator integrates, hardware polls its bus.
    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError>;
    /// The latest sensor sample.
    fn read(&mut self) -> Result<Measurement, PlantError>;
    /// New valve set-points (Pa gauge, `[muscle 1, muscle 2]` per joint).
    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError>;
    /// Puts every valve into the safe state at once.
    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError>;
    /// Current health.
    fn health(&self) -> PlantHealth;
    /// Brings the link to the arm up (a CAN plant: the NMT start-up, until every node reports).
    /// The control thread calls it once, right before its first cycle, so a bus that needs its
    /// cycles from the moment it starts never waits between start-up and the loop. Plants
    /// without a link do nothing.
    fn start_up(&mut self) -> Result<(), PlantError> {
        Ok(())
    }
    /// Clears the plant's own latched faults after the supervisor's reset (a CAN plant restarts
    /// its nodes); never starts motion. Plants without latches do nothing.
    fn reset(&mut self) -> Result<(), PlantError> {
        Ok(())
    }

    /// The payload at the tool changed (`PUT /api/payload`), kg: a simulated arm carries it from
    /// now on; real hardware and the ideal stand-in carry what they carry.
    fn set_payload_kg(&mut self, _payload_kg: f64) {}
}

/// A stand-in plant: each joint's angle is a first-order lag towards a fixed linear map of the
/// pressure difference, `q_ss = gain · (P1 − P2)`. No gravity, no delay. For tests of the runtime
/// before (and besides) the simulator.
#[derive(Debug, Clone)]
pub struct IdealPlant {
    /// Angle per pressure difference, rad/Pa.
    pub gain_rad_per_pa: f64,
    /// Lag time constant, s.
    pub tau_s: f64,
    meas: Measurement,
    cmd: PressureCommand,
}

impl IdealPlant {
    /// A plant of `n` joints at rest, both muscles at 0 Pa.
    pub fn new(n: usize) -> Self {
        let zeros = std::iter::repeat_n(0.0, n).collect::<pneumarm::JointVec>();
        let pairs = std::iter::repeat_n([0.0, 0.0], n).collect::<pneumarm::PressureVec>();
        Self {
            gain_rad_per_pa: 0.5 / 300_000.0,
            tau_s: 0.05,
            meas: Measurement {
                q_rad: zeros.clone(),
                qd_rad_s: zeros,
                pressure_pa: pairs.clone(),
            },
            cmd: PressureCommand { pressure_pa: pairs },
        }
    }
}

impl Plant for IdealPlant {
    fn joints(&self) -> usize {
        self.meas.q_rad.len()
    }

    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        let a = (dt_s / self.tau_s).clamp(0.0, 1.0);
        for i in 0..self.joints() {
            let [p1, p2] = self.cmd.pressure_pa[i];
            self.meas.pressure_pa[i] = [p1, p2];
            let target = self.gain_rad_per_pa * (p1 - p2);
            let dq = a * (target - self.meas.q_rad[i]);
            self.meas.q_rad[i] += dq;
            self.meas.qd_rad_s[i] = if dt_s > 0.0 { dq / dt_s } else { 0.0 };
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Measurement, PlantError> {
        Ok(self.meas.clone())
    }

    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        check_command(cmd, self.joints())?;
        self.cmd = cmd.clone();
        Ok(())
    }

    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        apply_safe_state(&mut self.cmd, state);
        Ok(())
    }

    fn health(&self) -> PlantHealth {
        PlantHealth::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_plant_settles_on_its_map() {
        let mut p = IdealPlant::new(3);
        let cmd = PressureCommand {
            pressure_pa: [[300_000.0, 0.0], [0.0, 0.0], [0.0, 150_000.0]]
                .into_iter()
                .collect(),
        };
        p.write(&cmd).unwrap();
        for _ in 0..2000 {
            p.advance(0.002).unwrap();
        }
        let m = p.read().unwrap();
        assert!((m.q_rad[0] - 0.5).abs() < 1e-6, "{:?}", m.q_rad);
        assert!(m.q_rad[1].abs() < 1e-12);
        assert!((m.q_rad[2] + 0.25).abs() < 1e-6);
        assert!(p.write(&PressureCommand::default()).is_err());
    }

    #[test]
    fn commands_are_checked_for_length_and_finite_values() {
        let pairs = |v: &[[f64; 2]]| PressureCommand {
            pressure_pa: v.iter().copied().collect(),
        };
        assert_eq!(check_command(&pairs(&[[1e5, 2e5], [0.0, 0.0]]), 2), Ok(()));
        let e = check_command(&pairs(&[[1e5, 2e5]]), 2).unwrap_err();
        assert!(
            e.to_string().contains("1 pressure pairs for 2 joints"),
            "{e}"
        );
        let e = check_command(&pairs(&[[1e5, 2e5], [0.0, f64::NAN]]), 2).unwrap_err();
        assert!(e.to_string().contains("joint 2"), "{e}");
        assert!(check_command(&pairs(&[[f64::INFINITY, 0.0]]), 1).is_err());
    }
}
