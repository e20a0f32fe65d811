//! Segment masses, centres of mass and the gravity torques the muscles must hold (docs/design.md §2.2).
//!
//! About joint i gravity exerts Σ_{k≥i} m_k (c_k − p_i) × g (2-D cross product, the payload is a
//! point mass at the tool). The muscles must supply the negative of that:
//! τ_req,i(q) = −Σ_{k≥i} m_k (c_k − p_i) × g, the m g d_eq of eq. 12 with the distal chain lumped.
//! Positive torque drives +q.
//!
//! Both τ_req and its Jacobian come from the distal first moments M_i = Σ_{k≥i} m_k (c_k − p_i):
//! τ_req,i = −M_i × g and ∂τ_req,i/∂q_j = M_{max(i,j)} · g (a joint turns every distal mass about
//! itself; a proximal joint turns joint i together with its distal masses), so both cost O(n).

use arrayvec::ArrayVec;
use nalgebra::{Point2, Vector2};

use crate::config::{ArmConfig, ConfigError, per_joint};
use crate::kinematics::{Chain, JointMatrix};
use crate::{JointVec, MAX_JOINTS};

/// Masses of the arm: per segment, where their centres sit, and the payload at the tool.
#[derive(Debug, Clone, PartialEq)]
pub struct MassModel {
    segment_kg: JointVec,
    com_fraction: JointVec,
    inertia_kg_m2: JointVec,
    payload_kg: f64,
    gravity_m_s2: Vector2<f64>,
}

impl MassModel {
    /// Builds the model from the `[masses]` and `[chain]` sections.
    pub fn from_config(cfg: &ArmConfig) -> Result<Self, ConfigError> {
        let n = cfg.n();
        let m = &cfg.masses;
        let segment_kg = per_joint("masses.segment_kg", &m.segment_kg, n, |v| {
            if v > 0.0 {
                Ok(())
            } else {
                Err("must be > 0".into())
            }
        })?;
        let com_fraction = per_joint("masses.com_fraction", &m.com_fraction, n, |v| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err("must be in [0, 1] (a fraction of the segment pitch)".into())
            }
        })?;
        let pitch = cfg.chain()?;
        let inertia_kg_m2 = match &m.inertia_kg_m2 {
            Some(values) => per_joint("masses.inertia_kg_m2", values, n, |v| {
                if v >= 0.0 {
                    Ok(())
                } else {
                    Err("must be ≥ 0".into())
                }
            })?,
            // A slender rod about its centre: the link dominates, the muscles lie along it.
            None => segment_kg
                .iter()
                .zip(pitch.link_m())
                .map(|(m, l)| m * l * l / 12.0)
                .collect(),
        };
        if !(m.payload_kg.is_finite() && m.payload_kg >= 0.0) {
            return Err(ConfigError::invalid(
                "masses.payload_kg",
                m.payload_kg,
                "must be ≥ 0",
            ));
        }
        let [gx, gy] = cfg.chain.mounting.gravity_in_base_m_s2();
        Ok(Self {
            segment_kg,
            com_fraction,
            inertia_kg_m2,
            payload_kg: m.payload_kg,
            gravity_m_s2: Vector2::new(gx, gy),
        })
    }

    /// Number of segments.
    pub fn n(&self) -> usize {
        self.segment_kg.len()
    }

    /// Mass of each segment (link, muscles, valves), kg.
    pub fn segment_mass_kg(&self) -> &[f64] {
        &self.segment_kg
    }

    /// Where each segment's centre of mass sits, as a fraction of its pitch from its joint.
    pub fn com_fraction(&self) -> &[f64] {
        &self.com_fraction
    }

    /// Rotational inertia of each segment about its own centre of mass, kg·m².
    pub fn inertia_about_com_kg_m2(&self) -> &[f64] {
        &self.inertia_kg_m2
    }

    /// Point mass at the tool, kg.
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    /// Gravity in the base frame, m/s² (zero for the horizontal mounting).
    pub fn gravity_m_s2(&self) -> Vector2<f64> {
        self.gravity_m_s2
    }

    /// Centre of mass of every segment in the base frame.
    pub fn centres_of_mass(
        &self,
        chain: &Chain,
        q_rad: &[f64],
    ) -> ArrayVec<Point2<f64>, MAX_JOINTS> {
        let pts = chain.joint_positions(q_rad);
        self.com_fraction
            .iter()
            .enumerate()
            .map(|(k, f)| pts[k] + (pts[k + 1] - pts[k]) * *f)
            .collect()
    }

    /// Distal first moments M_i = Σ_{k≥i} m_k (c_k − p_i) (payload included), kg·m.
    fn first_moments(&self, chain: &Chain, q_rad: &[f64]) -> ArrayVec<Vector2<f64>, MAX_JOINTS> {
        debug_assert_eq!(chain.n(), self.n());
        let pts = chain.joint_positions(q_rad);
        let n = self.n();
        let mut sum_mc = pts[n].coords * self.payload_kg;
        let mut sum_m = self.payload_kg;
        let mut out: ArrayVec<Vector2<f64>, MAX_JOINTS> =
            std::iter::repeat_n(Vector2::zeros(), n).collect();
        for k in (0..n).rev() {
            let c = pts[k] + (pts[k + 1] - pts[k]) * self.com_fraction[k];
            sum_mc += c.coords * self.segment_kg[k];
            sum_m += self.segment_kg[k];
            out[k] = sum_mc - pts[k].coords * sum_m;
        }
        out
    }

    /// τ_req,i(q): the torque the muscles of joint i must supply to hold the arm still at q, N·m
    /// (positive drives +q).
    pub fn gravity_torque_nm(&self, chain: &Chain, q_rad: &[f64]) -> JointVec {
        let g = self.gravity_m_s2;
        self.first_moments(chain, q_rad)
            .iter()
            .map(|m| -(m.x * g.y - m.y * g.x))
            .collect()
    }

    /// ∂τ_req,i/∂q_j = M_{max(i,j)} · g; symmetric. Top-left `n × n` block.
    pub fn gravity_torque_jacobian(&self, chain: &Chain, q_rad: &[f64]) -> JointMatrix {
        let g = self.gravity_m_s2;
        let dots: JointVec = self
            .first_moments(chain, q_rad)
            .iter()
            .map(|m| m.dot(&g))
            .collect();
        let n = self.n();
        let mut jac = JointMatrix::zeros();
        for i in 0..n {
            for j in 0..n {
                jac[(i, j)] = dots[i.max(j)];
            }
        }
        jac
    }

    /// Per joint the least and the largest τ_req,i over the box |q_j| ≤ qmax_j, N·m.
    ///
    /// τ_req,i = Σ_{j≥i} w_ij |g| sin(φ_j − γ) with w_ij = L_j (f_j m_j + distal mass): each
    /// segment direction pulls on its own, and the best direction is reachable for every segment
    /// at once (segment j turns by up to Q_j = Σ_{l≤j} qmax_l from the base, and clamping one
    /// target angle into growing intervals never steps by more than qmax_j). Exact, O(n²).
    pub fn torque_bounds_nm(
        &self,
        chain: &Chain,
        qmax_rad: &[f64],
    ) -> ArrayVec<(f64, f64), MAX_JOINTS> {
        let n = self.n();
        let g = self.gravity_m_s2;
        let g_abs = g.norm();
        if g_abs == 0.0 {
            return std::iter::repeat_n((0.0, 0.0), n).collect();
        }
        let gamma = g.y.atan2(g.x);
        let base = chain.base_rad();
        let wrap = |a: f64| {
            (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        };
        let delta_max = wrap(gamma + std::f64::consts::FRAC_PI_2 - base);
        let delta_min = wrap(gamma - std::f64::consts::FRAC_PI_2 - base);
        // Mass beyond the start of segment j's centre: its own share plus everything distal.
        let mut distal = self.payload_kg;
        let mut weight = JointVec::new();
        for j in (0..n).rev() {
            weight.push(chain.link_m()[j] * (self.com_fraction[j] * self.segment_kg[j] + distal));
            distal += self.segment_kg[j];
        }
        weight.reverse();
        let mut reach = 0.0;
        let (mut hi, mut lo) = (JointVec::new(), JointVec::new());
        for j in 0..n {
            reach += qmax_rad[j].abs();
            hi.push(g_abs * weight[j] * (base + delta_max.clamp(-reach, reach) - gamma).sin());
            lo.push(g_abs * weight[j] * (base + delta_min.clamp(-reach, reach) - gamma).sin());
        }
        (0..n)
            .map(|i| (lo[i..].iter().sum(), hi[i..].iter().sum()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Mounting, STANDARD_GRAVITY_M_S2};
    use proptest::prelude::*;

    fn model(mounting: Mounting) -> (MassModel, Chain) {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.chain.mounting = mounting;
        (MassModel::from_config(&cfg).unwrap(), cfg.chain().unwrap())
    }

    #[test]
    fn upright_straight_arm_needs_no_torque() {
        let (m, c) = model(Mounting::Upright);
        let tau = m.gravity_torque_nm(&c, &[0.0; 6]);
        assert_eq!(tau.len(), 6);
        assert!(tau.iter().all(|t| t.abs() < 1e-12), "{tau:?}");
        // Leaning by +q tips the arm towards −x; gravity drives it further, so the muscles must
        // hold with a negative torque, largest at the base.
        let tau = m.gravity_torque_nm(&c, &[0.2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(tau[0] < tau[1] && tau[1] < 0.0, "{tau:?}");
    }

    #[test]
    fn horizontal_mounting_needs_no_torque() {
        let (m, c) = model(Mounting::Horizontal);
        let q = [0.5, -0.3, 0.2, 0.4, -0.1, 0.3];
        assert!(m.gravity_torque_nm(&c, &q).iter().all(|t| *t == 0.0));
        let jac = m.gravity_torque_jacobian(&c, &q);
        assert!(jac.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn hanging_is_upright_mirrored() {
        let (up, c) = model(Mounting::Upright);
        let (hang, _) = model(Mounting::Hanging);
        let q = [0.3, -0.2, 0.1, 0.25, -0.3, 0.2];
        for (a, b) in up
            .gravity_torque_nm(&c, &q)
            .iter()
            .zip(&hang.gravity_torque_nm(&c, &q))
        {
            assert!((a + b).abs() < 1e-12);
        }
    }

    /// Two links, hand-computed: base up, q = (+90°, 0): the arm lies along −x.
    #[test]
    fn two_link_by_hand() {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.chain.segments = 2;
        cfg.chain.pitch_m = vec![0.3, 0.2];
        cfg.chain.base_deg = 90.0;
        cfg.chain.mounting = Mounting::Upright;
        cfg.masses.segment_kg = vec![1.0, 0.5];
        cfg.masses.com_fraction = vec![0.5, 0.25];
        cfg.masses.payload_kg = 0.2;
        let m = MassModel::from_config(&cfg).unwrap();
        let c = cfg.chain().unwrap();
        let g = STANDARD_GRAVITY_M_S2;
        let q = [std::f64::consts::FRAC_PI_2, 0.0];
        // Turning +q from the −x direction moves the tip towards −y: gravity drives +q, so the
        // muscles must hold with a negative torque.
        // Joint 1: 1.0 kg at 0.15 m, 0.5 kg at 0.35 m, 0.2 kg at 0.5 m.
        let t1 = -(1.0 * 0.15 + 0.5 * 0.35 + 0.2 * 0.5) * g;
        // Joint 2: 0.5 kg at 0.05 m, 0.2 kg at 0.2 m.
        let t2 = -(0.5 * 0.05 + 0.2 * 0.2) * g;
        let tau = m.gravity_torque_nm(&c, &q);
        assert!((tau[0] - t1).abs() < 1e-12, "{} vs {t1}", tau[0]);
        assert!((tau[1] - t2).abs() < 1e-12, "{} vs {t2}", tau[1]);
        let com = m.centres_of_mass(&c, &q);
        assert!((com[1] - Point2::new(-0.35, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn bad_masses_are_refused() {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.masses.com_fraction = vec![1.5];
        let e = MassModel::from_config(&cfg).unwrap_err();
        assert!(e.to_string().contains("masses.com_fraction[1]"), "{e}");
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.masses.payload_kg = -1.0;
        assert!(MassModel::from_config(&cfg).is_err());
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.masses.segment_kg = vec![0.2, 0.2];
        assert!(MassModel::from_config(&cfg).is_err());
    }

    /// Upright: joint 1's torque is largest leaning by −30° per joint until horizontal.
    #[test]
    fn torque_bounds_are_attained_and_hold() {
        let (m, c) = model(Mounting::Upright);
        let qmax = [30f64.to_radians(); 6];
        let bounds = m.torque_bounds_nm(&c, &qmax);
        let q = [
            -30f64.to_radians(),
            -30f64.to_radians(),
            -30f64.to_radians(),
            0.0,
            0.0,
            0.0,
        ];
        let tau = m.gravity_torque_nm(&c, &q);
        assert!(
            (bounds[0].1 - tau[0]).abs() < 1e-12,
            "{bounds:?} vs {tau:?}"
        );
        assert!((bounds[0].0 + tau[0]).abs() < 1e-12, "symmetric");
        // Joint 4 needs only its own and the distal joints' lean to reach horizontal... but
        // the proximal lean counts too: the same pose maximises it.
        assert!((bounds[3].1 - tau[3]).abs() < 1e-12);
        let mut seed = 12345u64;
        for _ in 0..2000 {
            let q: Vec<f64> = (0..6)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    qmax[0] * (2.0 * (seed >> 11) as f64 / (1u64 << 53) as f64 - 1.0)
                })
                .collect();
            for (t, (lo, hi)) in m.gravity_torque_nm(&c, &q).iter().zip(&bounds) {
                assert!(*lo - 1e-12 <= *t && *t <= *hi + 1e-12);
            }
        }
        let (h, c) = model(Mounting::Horizontal);
        assert!(
            h.torque_bounds_nm(&c, &qmax)
                .iter()
                .all(|b| *b == (0.0, 0.0))
        );
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences(q in proptest::collection::vec(-0.6f64..0.6, 6)) {
            let (m, c) = model(Mounting::Upright);
            let jac = m.gravity_torque_jacobian(&c, &q);
            let h = 1e-6;
            for j in 0..6 {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                let tp = m.gravity_torque_nm(&c, &qp);
                let tm = m.gravity_torque_nm(&c, &qm);
                for i in 0..6 {
                    let fd = (tp[i] - tm[i]) / (2.0 * h);
                    prop_assert!((fd - jac[(i, j)]).abs() < 1e-7, "({i},{j}): fd {fd} vs {}", jac[(i, j)]);
                }
            }
        }

        /// The torque about joint i equals the whole distal mass at its combined centre.
        #[test]
        fn torque_is_lumped_distal_mass(q in proptest::collection::vec(-0.6f64..0.6, 6)) {
            let (m, c) = model(Mounting::Upright);
            let tau = m.gravity_torque_nm(&c, &q);
            let com = m.centres_of_mass(&c, &q);
            let pts = c.joint_positions(&q);
            for i in 0..6 {
                let mut mass = m.payload_kg();
                let mut moment_x = m.payload_kg() * pts[6].x;
                for k in i..6 {
                    mass += m.segment_mass_kg()[k];
                    moment_x += m.segment_mass_kg()[k] * com[k].x;
                }
                let d_eq = moment_x / mass - pts[i].x;
                // Upright: g = (0, −g), so τ_req = −(d_eq · (−g)) m = m g d_eq.
                prop_assert!((tau[i] - mass * STANDARD_GRAVITY_M_S2 * d_eq).abs() < 1e-12);
            }
        }
    }
}
