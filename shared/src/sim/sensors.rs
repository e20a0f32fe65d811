//! Sensor models: quantisation and Gaussian noise from a seeded generator (no global RNG, no
//! entropy source: the same seed gives the same run, also in wasm32).

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A seeded source of standard normal samples.
#[derive(Debug)]
pub struct Noise {
    rng: StdRng,
    spare: Option<f64>,
}

impl Noise {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: StdRng::seed_from_u64(seed),
            spare: None,
        }
    }

    fn uniform_open(&mut self) -> f64 {
        // 53 random bits in (0, 1): never 0, so the logarithm below is finite.
        ((self.rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// One N(0, 1) sample (Box-Muller, the second value kept for the next call).
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let r = (-2.0 * self.uniform_open().ln()).sqrt();
        let a = std::f64::consts::TAU * self.uniform_open();
        self.spare = Some(r * a.sin());
        r * a.cos()
    }
}

/// Rounds to the sensor's resolution (0 = exact).
pub fn quantise(value: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (value / resolution).round() * resolution
    } else {
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_seeded_and_standard() {
        let mut a = Noise::new(7);
        let mut b = Noise::new(7);
        let xs: Vec<f64> = (0..20_000).map(|_| a.standard_normal()).collect();
        assert!(xs.iter().all(|&x| x == b.standard_normal()));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert_ne!(
            Noise::new(8).standard_normal(),
            Noise::new(7).standard_normal()
        );
    }

    #[test]
    fn quantises() {
        assert_eq!(quantise(0.123_4, 0.01), 0.12);
        assert_eq!(quantise(0.123_4, 0.0), 0.123_4);
    }
}
