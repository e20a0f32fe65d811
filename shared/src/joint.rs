//! The antagonistic joint (docs/design.md §2.4, eqs. 12-15): attachment geometry, muscle lengths
//! l(θ), lever arms d(θ) and the net torque τ = F_1 d(θ) − F_2 d(−θ).
//!
//! With P = (r_u, l_u) and u(θ) = R(θ)(−r_0, l_0), muscle 1 spans w = P + u, l(θ) = |w| (eq. 15).
//! Eq. 14's v = (l_u, −r_u) + R(θ)(l_0, r_0) is −w turned by 90°, so d(θ) = vᵀP/|v| (eq. 13) is
//! (P × u)/|w| = −dl/dθ: the lever arm is exactly the virtual-work one. Muscle 2 mirrors muscle 1:
//! l_2 = l(−θ), d_2 = d(−θ). Muscle 1 shortens as θ grows; positive torque drives +θ.
//!
//! The muscle's active length is l(θ) plus a fixed offset (end fittings, tendon) chosen so that both
//! muscles are pre-contracted by the configured amount at θ = 0.

use crate::config::joint::JointConfig;
use crate::config::{ArmConfig, ConfigError};
use crate::muscle::Muscle;

/// One antagonistic joint: geometry plus the muscle both sides use.
#[derive(Debug, Clone, PartialEq)]
pub struct JointModel {
    muscle: Muscle,
    r_u_m: f64,
    l_u_m: f64,
    r_0_m: f64,
    l_0_m: f64,
    /// Active muscle length minus the attachment distance l(θ), m.
    length_offset_m: f64,
    /// Largest |θ| at which both muscles stay in [−max stretch, κ_max(p_max)], rad.
    working_half_range_rad: f64,
}

impl JointModel {
    /// Builds the joint of the `[joint]` and `[muscle]` sections.
    pub fn from_config(cfg: &ArmConfig) -> Result<Self, ConfigError> {
        let muscle = Muscle::from_config(&cfg.muscle)?;
        Self::new(muscle, &cfg.joint)
    }

    /// Builds a joint from a muscle and a geometry.
    pub fn new(muscle: Muscle, geo: &JointConfig) -> Result<Self, ConfigError> {
        for (field, v) in [
            ("joint.r_u_m", geo.r_u_m),
            ("joint.l_u_m", geo.l_u_m),
            ("joint.r_0_m", geo.r_0_m),
            ("joint.l_0_m", geo.l_0_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::invalid(
                    field,
                    v,
                    "must be a finite length > 0",
                ));
            }
        }
        let k0 = geo.precontraction_pct;
        let kmax = 100.0 * muscle.kappa_max_at_p_max();
        let kmin = 100.0 * muscle.min_contraction();
        if !(k0.is_finite() && k0 > kmin && k0 < kmax) {
            return Err(ConfigError::invalid(
                "joint.precontraction_pct",
                k0,
                format!(
                    "must lie inside the muscle's working area ({kmin:.1} % .. κ_max(p_max) = {kmax:.1} %)"
                ),
            ));
        }
        let mut joint = Self {
            r_u_m: geo.r_u_m,
            l_u_m: geo.l_u_m,
            r_0_m: geo.r_0_m,
            l_0_m: geo.l_0_m,
            length_offset_m: 0.0,
            working_half_range_rad: 0.0,
            muscle,
        };
        joint.length_offset_m =
            joint.muscle.nominal_length_m() * (1.0 - k0 / 100.0) - joint.attachment_distance_m(0.0);
        joint.working_half_range_rad = joint.find_working_half_range();
        if joint.working_half_range_rad <= 0.0 {
            return Err(ConfigError::invalid(
                "joint",
                format!("{geo:?}"),
                "the lever arm d(θ) is not positive at θ = 0",
            ));
        }
        Ok(joint)
    }

    /// The muscle both sides use.
    pub fn muscle(&self) -> &Muscle {
        &self.muscle
    }

    /// l(θ) of eq. 15: distance between the attachments of muscle 1, m.
    #[inline]
    fn attachment_distance_m(&self, theta_rad: f64) -> f64 {
        let (s, c) = theta_rad.sin_cos();
        let x = self.r_u_m - self.r_0_m * c - self.l_0_m * s;
        let y = self.l_u_m - self.r_0_m * s + self.l_0_m * c;
        x.hypot(y)
    }

    /// d(θ) of eqs. 13-14: lever arm of muscle 1 about the joint axis, m.
    #[inline]
    fn lever_m(&self, theta_rad: f64) -> f64 {
        let (s, c) = theta_rad.sin_cos();
        let vx = self.l_u_m + self.l_0_m * c - self.r_0_m * s;
        let vy = -self.r_u_m + self.l_0_m * s + self.r_0_m * c;
        (vx * self.r_u_m + vy * self.l_u_m) / vx.hypot(vy)
    }

    #[inline]
    fn contraction(&self, theta_rad: f64) -> f64 {
        let ln = self.muscle.nominal_length_m();
        (ln - self.attachment_distance_m(theta_rad) - self.length_offset_m) / ln
    }

    /// Active lengths `[l_1, l_2]` = [l(θ), l(−θ)] plus the fitting offset, m.
    pub fn muscle_lengths_m(&self, theta_rad: f64) -> [f64; 2] {
        [
            self.attachment_distance_m(theta_rad) + self.length_offset_m,
            self.attachment_distance_m(-theta_rad) + self.length_offset_m,
        ]
    }

    /// Contractions `[κ_1, κ_2]` (fractions; negative = stretch).
    #[inline]
    pub fn contractions(&self, theta_rad: f64) -> [f64; 2] {
        [self.contraction(theta_rad), self.contraction(-theta_rad)]
    }

    /// Lever arms `[d(θ), d(−θ)]`, m.
    #[inline]
    pub fn lever_arms_m(&self, theta_rad: f64) -> [f64; 2] {
        [self.lever_m(theta_rad), self.lever_m(-theta_rad)]
    }

    /// The torque magnitudes each muscle gives, `[Φ(θ, P_1), Φ(−θ, P_2)]`, N·m (both ≥ 0 inside
    /// the working area): τ = Φ_1 − Φ_2.
    #[inline]
    pub fn muscle_torques_nm(&self, theta_rad: f64, pressure_pa: [f64; 2]) -> [f64; 2] {
        let [k1, k2] = self.contractions(theta_rad);
        let [d1, d2] = self.lever_arms_m(theta_rad);
        [
            self.muscle.force_n(pressure_pa[0], k1) * d1,
            self.muscle.force_n(pressure_pa[1], k2) * d2,
        ]
    }

    /// Net torque τ = F_1 d(θ) − F_2 d(−θ) on the mean force curve, N·m. The simulator passes the
    /// effective pressures of its [`crate::muscle::hysteresis::PressureHysteresis`] states for the
    /// hysteretic torque.
    #[inline]
    pub fn torque_nm(&self, theta_rad: f64, pressure_pa: [f64; 2]) -> f64 {
        let [t1, t2] = self.muscle_torques_nm(theta_rad, pressure_pa);
        t1 - t2
    }

    /// Largest |θ| at which both muscles stay in [−max stretch, κ_max(p_max)]: beyond it one
    /// muscle is over-stretched or slack at any pressure. Symmetric by construction, rad.
    pub fn working_half_range_rad(&self) -> f64 {
        self.working_half_range_rad
    }

    fn find_working_half_range(&self) -> f64 {
        let kmax = self.muscle.kappa_max_at_p_max();
        let kmin = self.muscle.min_contraction();
        let inside = |t: f64| {
            let [k1, k2] = self.contractions(t);
            self.lever_m(t) > 0.0
                && self.lever_m(-t) > 0.0
                && (kmin..=kmax).contains(&k1)
                && (kmin..=kmax).contains(&k2)
        };
        if !inside(0.0) {
            return 0.0;
        }
        // Walk out in 0.5° steps (the contractions are monotone while d > 0), then bisect.
        let step = 0.5_f64.to_radians();
        let mut lo = 0.0;
        while lo < std::f64::consts::FRAC_PI_2 && inside(lo + step) {
            lo += step;
        }
        let mut hi = lo + step;
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if inside(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn joint() -> JointModel {
        JointModel::from_config(&ArmConfig::builtin().unwrap()).unwrap()
    }

    #[test]
    fn symmetric_and_pre_contracted_at_zero() {
        let j = joint();
        let [k1, k2] = j.contractions(0.0);
        let cfg = ArmConfig::builtin().unwrap();
        assert!((k1 - cfg.joint.precontraction_pct / 100.0).abs() < 1e-12);
        assert!((k1 - k2).abs() < 1e-15);
        let [d1, d2] = j.lever_arms_m(0.0);
        assert!((d1 - cfg.joint.r_u_m).abs() < 1e-12 && (d1 - d2).abs() < 1e-15);
        assert!(j.torque_nm(0.0, [3e5, 3e5]).abs() < 1e-12);
        let [l1, l2] = j.muscle_lengths_m(0.0);
        assert!((l1 - 0.15 * (1.0 - k1)).abs() < 1e-12 && l1 == l2);
    }

    /// The baseline controller biases both muscles at p_max/2: both must stay taut at θ = 0.
    #[test]
    fn both_muscles_carry_20_n_at_bias() {
        let j = joint();
        let bias = 0.5 * j.muscle().p_max_pa();
        let [k1, k2] = j.contractions(0.0);
        for k in [k1, k2] {
            let f = j.muscle().force_n(bias, k);
            assert!(f >= 20.0, "{f} N at κ = {k}");
        }
    }

    #[test]
    fn muscle_1_shortens_as_theta_grows() {
        let j = joint();
        let [k1a, k2a] = j.contractions(0.1);
        let [k1b, k2b] = j.contractions(0.2);
        assert!(k1b > k1a && k2b < k2a);
        // More pressure in muscle 1 drives +θ.
        assert!(j.torque_nm(0.1, [4e5, 2e5]) > 0.0);
    }

    #[test]
    fn working_range_is_about_thirty_degrees() {
        let deg = joint().working_half_range_rad().to_degrees();
        assert!((25.0..=35.0).contains(&deg), "{deg}°");
    }

    #[test]
    fn bad_geometry_is_refused() {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.joint.r_0_m = -0.01;
        let e = JointModel::from_config(&cfg).unwrap_err();
        assert!(e.to_string().contains("joint.r_0_m"), "{e}");
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.joint.precontraction_pct = 20.0;
        let e = JointModel::from_config(&cfg).unwrap_err();
        assert!(e.to_string().contains("joint.precontraction_pct"), "{e}");
    }

    proptest! {
        /// Virtual work: d(θ) = −dl/dθ, for the default and for arbitrary geometries.
        #[test]
        fn lever_is_minus_length_derivative(
            theta in -0.7f64..0.7,
            r_u in 0.01f64..0.04, r_0 in 0.01f64..0.04,
            l_u in 0.02f64..0.12, l_0 in 0.02f64..0.12,
        ) {
            let muscle = joint().muscle().clone();
            let geo = JointConfig { r_u_m: r_u, l_u_m: l_u, r_0_m: r_0, l_0_m: l_0, precontraction_pct: 4.0 };
            for j in [joint(), JointModel::new(muscle, &geo).unwrap()] {
                let h = 1e-6;
                let [lp1, lp2] = j.muscle_lengths_m(theta + h);
                let [lm1, lm2] = j.muscle_lengths_m(theta - h);
                let [d1, d2] = j.lever_arms_m(theta);
                prop_assert!((-(lp1 - lm1) / (2.0 * h) - d1).abs() < 1e-9);
                // Muscle 2 mirrors muscle 1: l_2(θ) = l(−θ), so dl_2/dθ = +d(−θ).
                prop_assert!(((lp2 - lm2) / (2.0 * h) - d2).abs() < 1e-9);
                // Net torque is minus the virtual work of the two forces.
                let p = [4e5, 2.5e5];
                let [k1, k2] = j.contractions(theta);
                let tau = -(j.muscle().force_n(p[0], k1) * -d1 + j.muscle().force_n(p[1], k2) * d2);
                prop_assert!((j.torque_nm(theta, p) - tau).abs() < 1e-12);
            }
        }
    }
}
