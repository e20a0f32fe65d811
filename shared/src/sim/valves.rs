//! Valve pressure dynamics: a transport delay then a first-order lag, each with its own value for
//! filling and for exhausting (docs/design.md §2.8). Time advances in fixed sub-steps `h`.

use crate::config::sim::ValveTiming;

/// One muscle's valve: a ring buffer of past set-points and the muscle's pressure.
#[derive(Debug, Clone)]
pub struct Valve {
    history_pa: Vec<f64>,
    head: usize,
    delay_in: usize,
    delay_out: usize,
    alpha_in: f64,
    alpha_out: f64,
    pressure_pa: f64,
    supply_pa: f64,
}

impl Valve {
    /// A valve stepped every `h_s`, with the muscle at `pressure_pa` and the same set-point held
    /// for as long as the delay reaches back.
    pub fn new(timing: &ValveTiming, h_s: f64, supply_pa: f64, pressure_pa: f64) -> Self {
        let delay_in = (timing.inflate_delay_s / h_s).round() as usize;
        let delay_out = (timing.deflate_delay_s / h_s).round() as usize;
        let len = delay_in.max(delay_out) + 1;
        Self {
            history_pa: vec![pressure_pa; len],
            head: 0,
            delay_in,
            delay_out,
            alpha_in: 1.0 - (-h_s / timing.inflate_lag_s).exp(),
            alpha_out: 1.0 - (-h_s / timing.deflate_lag_s).exp(),
            pressure_pa,
            supply_pa,
        }
    }

    /// Forgets the past: the muscle sits at `pressure_pa` and so did every set-point.
    pub fn reset(&mut self, pressure_pa: f64) {
        self.history_pa.fill(pressure_pa);
        self.pressure_pa = pressure_pa;
    }

    /// The muscle pressure now, Pa gauge.
    pub fn pressure_pa(&self) -> f64 {
        self.pressure_pa
    }

    fn past(&self, steps: usize) -> f64 {
        let len = self.history_pa.len();
        self.history_pa[(self.head + len - steps) % len]
    }

    /// One sub-step with the set-point `command_pa` issued now.
    pub fn step(&mut self, command_pa: f64) {
        let len = self.history_pa.len();
        self.head = (self.head + 1) % len;
        self.history_pa[self.head] = command_pa.clamp(0.0, self.supply_pa);
        // Filling follows the set-point issued one inflate delay ago, exhausting the one issued one
        // deflate delay ago; between the two the valve is closed and the pressure holds.
        let fill = self.past(self.delay_in);
        let vent = self.past(self.delay_out);
        if fill > self.pressure_pa {
            self.pressure_pa += self.alpha_in * (fill - self.pressure_pa);
        } else if vent < self.pressure_pa {
            self.pressure_pa += self.alpha_out * (vent - self.pressure_pa);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_crossing(v: &mut Valve, cmd: f64, level: f64, rising: bool, h: f64) -> f64 {
        for i in 1..10_000 {
            v.step(cmd);
            let p = v.pressure_pa();
            if (rising && p >= level) || (!rising && p <= level) {
                return i as f64 * h;
            }
        }
        f64::INFINITY
    }

    #[test]
    fn step_shows_dead_time_and_lag_each_way() {
        let t = ValveTiming {
            inflate_delay_s: 0.044,
            inflate_lag_s: 0.050,
            deflate_delay_s: 0.096,
            deflate_lag_s: 0.084,
        };
        let h = 5e-4;
        let mut v = Valve::new(&t, h, 700_000.0, 0.0);
        // Nothing moves before the dead time…
        let t_start = first_crossing(&mut v, 400_000.0, 1.0, true, h);
        assert!(
            (t_start - 0.044).abs() < 1.5 * h,
            "inflate dead time {t_start}"
        );
        // …then 63.2 % of the step one lag later.
        let mut v = Valve::new(&t, h, 700_000.0, 0.0);
        let t63 = first_crossing(
            &mut v,
            400_000.0,
            400_000.0 * (1.0 - (-1.0f64).exp()),
            true,
            h,
        );
        assert!((t63 - 0.094).abs() < 2.0 * h, "inflate 63 % at {t63}");
        // Deflating from a settled 400 kPa.
        let mut v = Valve::new(&t, h, 700_000.0, 400_000.0);
        let t_start = first_crossing(&mut v, 0.0, 399_999.0, false, h);
        assert!(
            (t_start - 0.096).abs() < 1.5 * h,
            "deflate dead time {t_start}"
        );
        let mut v = Valve::new(&t, h, 700_000.0, 400_000.0);
        let t63 = first_crossing(&mut v, 0.0, 400_000.0 * (-1.0f64).exp(), false, h);
        assert!((t63 - 0.180).abs() < 2.0 * h, "deflate 63 % at {t63}");
    }

    #[test]
    fn supply_caps_the_pressure() {
        let t = ValveTiming {
            inflate_delay_s: 0.0,
            inflate_lag_s: 0.001,
            deflate_delay_s: 0.0,
            deflate_lag_s: 0.001,
        };
        let mut v = Valve::new(&t, 5e-4, 600_000.0, 0.0);
        for _ in 0..1000 {
            v.step(1e9);
        }
        assert!(v.pressure_pa() <= 600_000.0 && v.pressure_pa() > 599_000.0);
    }
}
