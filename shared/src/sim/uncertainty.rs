//! `[sim.uncertainty]`: how far a drawn plant may differ from the configured one, and the draw.
//! Every factor is uniform in its range and independent per joint; plant i of a batch uses seed
//! S + i (`pneumarm step-test --plants N --plant-seed S`).

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::JointVec;
use crate::config::sim::UncertaintyConfig;

impl UncertaintyConfig {
    /// Plant `seed`'s factors for `n` joints.
    pub fn draw(&self, n: usize, seed: u64) -> PlantDraw {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut pct = |w: f64| -> JointVec {
            (0..n)
                .map(|_| 1.0 + w / 100.0 * (2.0 * rng.random::<f64>() - 1.0))
                .collect()
        };
        let mass = pct(self.mass_pct);
        let force = pct(self.force_pct);
        let delay = pct(self.delay_pct);
        let mut range = |[lo, hi]: [f64; 2]| -> JointVec {
            (0..n)
                .map(|_| lo + (hi - lo) * rng.random::<f64>())
                .collect()
        };
        let hysteresis = range(self.hysteresis_scale);
        let friction = range(self.friction_scale);
        let w = self.angle_offset_deg.to_radians();
        let offset = (0..n)
            .map(|_| w * (2.0 * rng.random::<f64>() - 1.0))
            .collect();
        PlantDraw {
            mass_scale: mass,
            force_scale: force,
            delay_scale: delay,
            hysteresis_scale: hysteresis,
            friction_scale: friction,
            angle_offset_rad: offset,
        }
    }
}

/// One drawn plant: per-joint factors on top of the configured truth plant.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantDraw {
    /// Segment mass and inertia factor.
    pub mass_scale: JointVec,
    /// Muscle force factor.
    pub force_scale: JointVec,
    /// Valve dead-time factor.
    pub delay_scale: JointVec,
    /// Hysteresis factor.
    pub hysteresis_scale: JointVec,
    /// Joint friction factor.
    pub friction_scale: JointVec,
    /// Encoder zero offset: the sensor reads the true angle plus this, rad.
    pub angle_offset_rad: JointVec,
}

impl PlantDraw {
    /// The configured plant itself (every factor 1, no offset).
    pub fn nominal(n: usize) -> Self {
        let ones: JointVec = std::iter::repeat_n(1.0, n).collect();
        Self {
            mass_scale: ones.clone(),
            force_scale: ones.clone(),
            delay_scale: ones.clone(),
            hysteresis_scale: ones.clone(),
            friction_scale: ones,
            angle_offset_rad: std::iter::repeat_n(0.0, n).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_their_ranges_and_follow_the_seed() {
        let u = UncertaintyConfig::default();
        let a = u.draw(6, 7);
        assert_eq!(a, u.draw(6, 7));
        assert_ne!(a, u.draw(6, 8));
        for k in 0..6 {
            assert!((0.85..=1.15).contains(&a.mass_scale[k]));
            assert!((0.9..=1.1).contains(&a.force_scale[k]));
            assert!((0.7..=1.3).contains(&a.delay_scale[k]));
            assert!((0.5..=2.0).contains(&a.hysteresis_scale[k]));
            assert!((0.5..=2.0).contains(&a.friction_scale[k]));
            assert!(a.angle_offset_rad[k].abs() <= 0.2f64.to_radians());
        }
        // Independent per joint.
        assert_ne!(a.mass_scale[0], a.mass_scale[1]);
    }

    #[test]
    fn bad_ranges_name_the_key_and_value() {
        let u = UncertaintyConfig {
            hysteresis_scale: [2.0, 0.5],
            ..UncertaintyConfig::default()
        };
        let e = u.validate().unwrap_err().to_string();
        assert!(
            e.contains("sim.uncertainty.hysteresis_scale") && e.contains("[2, 0.5]"),
            "{e}"
        );
        let u = UncertaintyConfig {
            mass_pct: -1.0,
            ..UncertaintyConfig::default()
        };
        let e = u.validate().unwrap_err().to_string();
        assert!(
            e.contains("sim.uncertainty.mass_pct") && e.contains("-1"),
            "{e}"
        );
    }
}
