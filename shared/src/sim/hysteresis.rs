//! Muscle hysteresis as a pressure offset (Hunt's DMSP-10 model, DESIGN.md §2.3): while a muscle
//! fills it acts as if its pressure were `offset` lower, while it empties as if `offset` higher.
//! The switch between the two branches is a play operator of width 2·offset, so small pressure
//! wiggles stay inside the band instead of flipping the branch.

/// Hysteresis state of one muscle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureHysteresis {
    offset_pa: f64,
    /// Branch position in [−1, 1]: +1 on the filling branch, −1 on the emptying one.
    branch: f64,
    last_pa: f64,
}

impl PressureHysteresis {
    /// A muscle at `pressure_pa`, centred between its branches.
    pub fn new(offset_pa: f64, pressure_pa: f64) -> Self {
        Self {
            offset_pa,
            branch: 0.0,
            last_pa: pressure_pa,
        }
    }

    /// Re-centres the state at `pressure_pa`.
    pub fn reset(&mut self, pressure_pa: f64) {
        self.branch = 0.0;
        self.last_pa = pressure_pa;
    }

    /// Moves to the new pressure and returns the effective pressure the force map sees, Pa.
    pub fn update(&mut self, pressure_pa: f64) -> f64 {
        if self.offset_pa > 0.0 {
            let dp = pressure_pa - self.last_pa;
            self.branch = (self.branch + dp / (2.0 * self.offset_pa)).clamp(-1.0, 1.0);
        }
        self.last_pa = pressure_pa;
        (pressure_pa - self.offset_pa * self.branch).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filling_and_emptying_differ_by_twice_the_offset() {
        let mut h = PressureHysteresis::new(15_600.0, 0.0);
        let mut up = 0.0;
        for i in 0..=300 {
            up = h.update(f64::from(i) * 1_000.0);
        }
        assert!((up - (300_000.0 - 15_600.0)).abs() < 1e-6);
        for i in (200..=300).rev() {
            up = h.update(f64::from(i) * 1_000.0);
        }
        assert!((up - (200_000.0 + 15_600.0)).abs() < 1e-6);
        // A wiggle smaller than the band does not reach the other branch.
        let before = h.update(200_000.0);
        let after = h.update(205_000.0);
        assert!(after - before < 5_000.0);
    }
}
