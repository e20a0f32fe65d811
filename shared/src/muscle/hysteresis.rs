//! Pressure hysteresis of a muscle for the simulator (docs/design.md §2.3).

/// Pressure hysteresis as a play (backlash) operator of half-width δ: while the pressure rises the
/// muscle acts as if at P − δ, while it falls as if at P + δ, and it switches over smoothly when
/// the direction reverses (the "±15.6 kPa by direction" model of Hunt et al. for the DMSP-10).
/// The simulator keeps one per muscle and calls [`PressureHysteresis::update`] every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureHysteresis {
    half_width_pa: f64,
    effective_pa: f64,
}

impl PressureHysteresis {
    /// A muscle at rest at `pressure_pa`, on neither branch.
    pub fn new(half_width_pa: f64, pressure_pa: f64) -> Self {
        Self {
            half_width_pa: half_width_pa.max(0.0),
            effective_pa: pressure_pa,
        }
    }

    /// Follows the actual pressure; returns the effective pressure the force map sees.
    pub fn update(&mut self, pressure_pa: f64) -> f64 {
        let w = self.half_width_pa;
        self.effective_pa = self.effective_pa.clamp(pressure_pa - w, pressure_pa + w);
        self.effective_pa
    }

    /// The effective pressure after the last update, Pa.
    pub fn effective_pressure_pa(&self) -> f64 {
        self.effective_pa
    }
}
