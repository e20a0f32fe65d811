//! [`SimPlant`]: the simulated arm (`pneumarm::sim`) behind the [`Plant`] trait, stepped by the
//! control loop on its own clock (`advance(dt)`), so the loop cannot tell it from hardware.

use pneumarm::config::{ArmConfig, SafeState};
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::sim::Simulator;

use super::{Plant, PlantError};

/// The simulated arm.
pub struct SimPlant {
    sim: Simulator,
    cmd: PressureCommand,
}

impl SimPlant {
    /// The arm of `cfg` at rest at q = 0 with its holding pressures, noise seeded with `seed`.
    pub fn new(cfg: &ArmConfig, seed: u64) -> Result<Self, PlantError> {
        let mut sim =
            Simulator::new(cfg, seed).map_err(|e| PlantError::Link(format!("simulator: {e}")))?;
        let zeros = vec![0.0; cfg.n()];
        let cmd = sim
            .reset_to(&zeros)
            .map_err(|e| PlantError::Link(format!("simulator: {e}")))?;
        Ok(Self { sim, cmd })
    }

    /// The simulator (for tests).
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl Plant for SimPlant {
    fn joints(&self) -> usize {
        self.sim.joints()
    }

    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        self.sim
            .step(dt_s, &self.cmd)
            .map_err(|e| PlantError::Link(format!("simulator: {e}")))
    }

    fn read(&mut self) -> Result<Measurement, PlantError> {
        Ok(self.sim.measurement())
    }

    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        super::check_command(cmd, self.joints())?;
        self.cmd.clone_from(cmd);
        Ok(())
    }

    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        super::apply_safe_state(&mut self.cmd, state);
        Ok(())
    }

    fn health(&self) -> PlantHealth {
        PlantHealth::default()
    }

    fn set_payload_kg(&mut self, payload_kg: f64) {
        self.sim.set_payload_kg(payload_kg);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simulated_arm_rests_on_its_holding_pressures_and_vents_limp() {
        let cfg = ArmConfig::builtin().unwrap();
        let mut p = SimPlant::new(&cfg, 1).unwrap();
        assert_eq!(p.joints(), 6);
        for _ in 0..100 {
            p.advance(0.002).unwrap();
        }
        let m = p.read().unwrap();
        assert!(m.q_rad.iter().all(|q| q.abs() < 0.01), "{:?}", m.q_rad);
        assert!(p.write(&PressureCommand::default()).is_err());
        p.safe_state(SafeState::Vent).unwrap();
        for _ in 0..200 {
            p.advance(0.002).unwrap();
        }
        let m = p.read().unwrap();
        assert!(
            m.pressure_pa.iter().flatten().all(|x| *x < 50_000.0),
            "{:?}",
            m.pressure_pa
        );
    }
}
