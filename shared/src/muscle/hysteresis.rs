//! The muscles' pressure hysteresis (docs/design.md §2.3): one play (backlash) element, and the
//! Prandtl-Ishlinskii operator built from a stack of them. The nominal model's, so the proposed
//! controller inverts it and the simulator's `fit`/`play` plant applies it.
//!
//! The operator is the mean of [`PLAY_ELEMENTS`] play elements whose half-widths are
//! spread evenly over [0, 2·offset]: a long sweep sees the full offset of Hunt's model (the mean
//! half-width), a small reversal moves along a minor loop of finite slope instead of through a
//! dead band as wide as the whole offset.

/// Pressure hysteresis as a play (backlash) operator of half-width δ: while the pressure rises the
/// muscle acts as if at P − δ, while it falls as if at P + δ, and it switches over smoothly when
/// the direction reverses (the "±15.6 kPa by direction" model of Hunt et al. for the DMSP-10).
/// A [`PlayStack`] holds [`PLAY_ELEMENTS`] of them per muscle and updates them every step.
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

/// Play elements of a muscle's operator.
pub const PLAY_ELEMENTS: usize = 6;

/// One muscle's hysteresis: effective pressure from the actual one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayStack {
    plays: [PressureHysteresis; PLAY_ELEMENTS],
    half_widths_pa: [f64; PLAY_ELEMENTS],
}

impl PlayStack {
    /// A muscle at rest at `pressure_pa` (every element relaxed there), for a mean offset of
    /// `offset_pa` (0: no hysteresis).
    pub fn new(offset_pa: f64, pressure_pa: f64) -> Self {
        let step = 2.0 * offset_pa.max(0.0) / (PLAY_ELEMENTS - 1) as f64;
        let half_widths_pa = std::array::from_fn(|k| step * k as f64);
        Self {
            plays: std::array::from_fn(|k| PressureHysteresis::new(half_widths_pa[k], pressure_pa)),
            half_widths_pa,
        }
    }

    /// Follows the actual pressure; returns the effective pressure (≥ 0).
    pub fn update(&mut self, pressure_pa: f64) -> f64 {
        let sum: f64 = self.plays.iter_mut().map(|h| h.update(pressure_pa)).sum();
        (sum / PLAY_ELEMENTS as f64).max(0.0)
    }

    /// The effective pressure after the last update, Pa.
    pub fn effective_pa(&self) -> f64 {
        let sum: f64 = self.plays.iter().map(|h| h.effective_pressure_pa()).sum();
        sum / PLAY_ELEMENTS as f64
    }

    /// The inverse: the pressure that, applied now, would make the effective pressure
    /// `target_pa` (the state is not changed: [`PlayStack::update`] with what is applied). The
    /// operator's output is piecewise affine and increasing in the input (the zero-width element
    /// always follows), so the input is found exactly between the elements' break points.
    pub fn input_for(&self, target_pa: f64) -> f64 {
        let out_at = |x: f64| -> f64 {
            self.plays
                .iter()
                .zip(&self.half_widths_pa)
                .map(|(h, w)| h.effective_pressure_pa().clamp(x - w, x + w))
                .sum::<f64>()
                / PLAY_ELEMENTS as f64
        };
        // Break points: where an element starts to be dragged, x = y_k ± w_k.
        let mut breaks = [0.0; 2 * PLAY_ELEMENTS];
        for (k, (h, w)) in self.plays.iter().zip(&self.half_widths_pa).enumerate() {
            breaks[2 * k] = h.effective_pressure_pa() - w;
            breaks[2 * k + 1] = h.effective_pressure_pa() + w;
        }
        breaks.sort_by(f64::total_cmp);
        let (first, last) = (breaks[0], breaks[2 * PLAY_ELEMENTS - 1]);
        // Outside every break point all elements are dragged: slope 1.
        if target_pa <= out_at(first) {
            first - (out_at(first) - target_pa)
        } else if target_pa >= out_at(last) {
            last + (target_pa - out_at(last))
        } else {
            let mut x = last;
            for pair in breaks.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                let (ya, yb) = (out_at(a), out_at(b));
                if target_pa <= yb {
                    x = if yb > ya {
                        a + (target_pa - ya) * (b - a) / (yb - ya)
                    } else {
                        a
                    };
                    break;
                }
            }
            x
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_makes_the_operator_follow_any_target() {
        let mut plant = PlayStack::new(15_600.0, 250_000.0);
        let mut inverse = PlayStack::new(15_600.0, 250_000.0);
        // Large sweeps, small reversals and steps: the plant fed with the inverse's output ends
        // exactly at each target.
        let mut t = 250_000.0;
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let s = k as f64 * 0.01;
            t = 260_000.0 + 40_000.0 * s.sin() + 3_000.0 * (7.0 * s).sin() + (k % 17) as f64 * 50.0;
            let x = inverse.input_for(t);
            inverse.update(x);
            worst = worst.max((plant.update(x) - t).abs());
        }
        assert!(worst < 1e-6, "worst {worst} Pa at the end target {t}");
        // And it is not the identity: the hysteresis needed correcting.
        let mut bare = PlayStack::new(15_600.0, 250_000.0);
        bare.update(300_000.0);
        assert!((bare.update(290_000.0) - 290_000.0).abs() > 1_000.0);
    }

    #[test]
    fn a_long_sweep_sees_the_mean_offset() {
        let mut h = PlayStack::new(15_600.0, 0.0);
        let up = (0..100)
            .map(|k| h.update(k as f64 * 5_000.0))
            .last()
            .unwrap_or(0.0);
        assert!((495_000.0 - up - 15_600.0).abs() < 1.0, "{up}");
    }
}
