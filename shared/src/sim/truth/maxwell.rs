//! Maxwell-slip force hysteresis: [`ELEMENTS`] elasto-slide elements in parallel, driven by the
//! muscle's length. Each element's spring follows a length change until its force reaches its
//! slip force, then slides; its slip force grows with the muscle pressure (the braid's friction is
//! driven by the pressure on it). Stretching a muscle raises its tension, shortening lowers it:
//! a force band against length, where the nominal model has a pressure offset.

use crate::config::sim::MaxwellParams;

/// Elements of one muscle's Maxwell-slip model.
pub const ELEMENTS: usize = 4;

/// One muscle's Maxwell-slip state: each element's spring deflection as a fraction of its
/// breakaway deflection, in [−1, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaxwellSlip {
    params: MaxwellParams,
    deflection: [f64; ELEMENTS],
    last_length_m: f64,
}

impl MaxwellSlip {
    /// Relaxed at the muscle length `length_m`.
    pub fn new(params: MaxwellParams, length_m: f64) -> Self {
        Self {
            params,
            deflection: [0.0; ELEMENTS],
            last_length_m: length_m,
        }
    }

    /// Follows the muscle's length; returns the hysteretic force at `pressure_pa`, N (positive:
    /// more tension). `scale` multiplies the slip forces (a drawn plant's hysteresis scale).
    #[inline]
    pub fn update(&mut self, length_m: f64, pressure_pa: f64, scale: f64) -> f64 {
        let dl = length_m - self.last_length_m;
        self.last_length_m = length_m;
        for (j, z) in self.deflection.iter_mut().enumerate() {
            let breakaway = self.params.breakaway_m * (j + 1) as f64 / ELEMENTS as f64;
            *z = (*z + dl / breakaway).clamp(-1.0, 1.0);
        }
        self.force_n(pressure_pa, scale)
    }

    /// The hysteretic force now, N.
    #[inline]
    pub fn force_n(&self, pressure_pa: f64, scale: f64) -> f64 {
        let p = &self.params;
        let total = p.slip_force_floor_n
            + (p.slip_force_n - p.slip_force_floor_n) * pressure_pa.max(0.0)
                / p.reference_pressure_pa;
        scale * total / ELEMENTS as f64 * self.deflection.iter().sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::sim::TruthConfig;

    /// A length cycle traces a loop: stretching ends at +slip force, shortening at −slip force,
    /// and a reversal smaller than the breakaway moves along a minor loop.
    #[test]
    fn a_length_cycle_traces_the_slip_band() {
        let params = TruthConfig::default().maxwell;
        let mut h = MaxwellSlip::new(params, 0.14);
        let p = params.reference_pressure_pa;
        let mut up = 0.0;
        for k in 0..100 {
            up = h.update(0.14 + k as f64 * 2e-5, p, 1.0);
        }
        assert!((up - params.slip_force_n).abs() < 1e-9, "{up}");
        let mut down = 0.0;
        for k in 0..200 {
            down = h.update(0.142 - k as f64 * 2e-5, p, 1.0);
        }
        assert!((down + params.slip_force_n).abs() < 1e-9, "{down}");
        // A small reversal: the force moves by less than the whole band.
        let small = h.update(0.138 + 1e-4, p, 1.0);
        assert!(small > down && small < 0.0, "{small}");
        // Less pressure, less friction.
        assert!(h.force_n(0.0, 1.0).abs() < small.abs());
    }
}
