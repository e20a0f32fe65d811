//! [`Observed`]: a plant with a hook after every `advance`, for benches and tests that sample
//! what the loop cannot see (a simulator's true angles, a bus master's counters) or run what
//! happens between the loop's calls (a test's bus nodes), while the loop drives the plant as it
//! would without them.

use std::time::{Duration, Instant};

use pneumarm::config::SafeState;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};

use super::{Plant, PlantError};

/// `plant` with `after_advance(&mut plant, took)` called after each `advance` (whatever it
/// returned), `took` the wall time the step took; every other call goes to `plant` unchanged.
pub struct Observed<P, F> {
    plant: P,
    after_advance: F,
}

impl<P: Plant, F: FnMut(&mut P, Duration) + Send> Observed<P, F> {
    /// `plant`, watched by `after_advance`.
    pub fn new(plant: P, after_advance: F) -> Self {
        Self {
            plant,
            after_advance,
        }
    }

    /// The plant inside.
    pub fn plant(&self) -> &P {
        &self.plant
    }
}

impl<P: Plant, F: FnMut(&mut P, Duration) + Send> Plant for Observed<P, F> {
    fn joints(&self) -> usize {
        self.plant.joints()
    }
    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        let t0 = Instant::now();
        let r = self.plant.advance(dt_s);
        (self.after_advance)(&mut self.plant, t0.elapsed());
        r
    }
    fn read(&mut self) -> Result<Measurement, PlantError> {
        self.plant.read()
    }
    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        self.plant.write(cmd)
    }
    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        self.plant.safe_state(state)
    }
    fn health(&self) -> PlantHealth {
        self.plant.health()
    }
    fn start_up(&mut self) -> Result<(), PlantError> {
        self.plant.start_up()
    }
    fn reset(&mut self) -> Result<(), PlantError> {
        self.plant.reset()
    }
    fn set_payload_kg(&mut self, payload_kg: f64) {
        self.plant.set_payload_kg(payload_kg);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::plant::IdealPlant;

    #[test]
    fn the_hook_sees_every_step_after_it_and_the_plant_is_driven_unchanged() {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = seen.clone();
        let mut watched = Observed::new(IdealPlant::new(1), move |p: &mut IdealPlant, _| {
            log.lock().unwrap().push(p.read().unwrap().q_rad[0]);
        });
        let mut bare = IdealPlant::new(1);
        let cmd = PressureCommand {
            pressure_pa: [[300_000.0, 0.0]].into_iter().collect(),
        };
        watched.write(&cmd).unwrap();
        bare.write(&cmd).unwrap();
        let mut expected = Vec::new();
        for _ in 0..5 {
            watched.advance(0.01).unwrap();
            bare.advance(0.01).unwrap();
            expected.push(bare.read().unwrap().q_rad[0]);
        }
        assert_eq!(*seen.lock().unwrap(), expected);
        assert_eq!(watched.read().unwrap(), bare.read().unwrap());
        assert!(watched.write(&PressureCommand::default()).is_err());
        assert_eq!(watched.joints(), 1);
        assert_eq!(watched.plant().tau_s, bare.tau_s);
    }
}
