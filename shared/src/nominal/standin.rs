//! TEMPORARY stand-in for `masses`, `muscle`, `joint` and `limits` until they land on main: the
//! numbers of DESIGN.md §2.2-2.5 in their simplest form. Deleted as each real module arrives.

use nalgebra::Vector2;

use super::{LimitPairs, ModelError};
use crate::JointVec;
use crate::config::ArmConfig;
use crate::kinematics::Chain;

const P_MAX_PA: f64 = 600_000.0;
const FLOOR_PA: f64 = 50_000.0;
const L_N_M: f64 = 0.150;
const R_M: f64 = 0.020;
const LU_M: f64 = 0.120;
const L0_M: f64 = 0.020;
const OFFSET_M: f64 = 0.004;

#[derive(Debug, Clone)]
pub(super) struct Model {
    n: usize,
    gravity: Vector2<f64>,
    qmax: JointVec,
}

fn force_n(p_pa: f64, kappa: f64) -> f64 {
    let p = p_pa / 1e5;
    let f250 =
        |k: f64| (-3.051 * p + 168.235) * (-0.425 * k).exp() - 2.902 * p * k + 91.404 * p - 201.027;
    let k = kappa * 100.0;
    let f = if k >= 0.0 {
        0.9 * f250(1.34 * k)
    } else {
        0.9 * f250(0.0) + (60.0 + 15.0 * p) * (-k)
    };
    f.max(0.0)
}

fn length_m(theta: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    let x = R_M - R_M * c - L0_M * s;
    let y = LU_M - R_M * s + L0_M * c;
    (x * x + y * y).sqrt() + OFFSET_M
}

fn lever_m(theta: f64) -> f64 {
    let h = 1e-6;
    -(length_m(theta + h) - length_m(theta - h)) / (2.0 * h)
}

impl Model {
    pub(super) fn from_config(cfg: &ArmConfig, chain: &Chain) -> Result<Self, ModelError> {
        Ok(Self {
            n: chain.n(),
            gravity: Vector2::from(cfg.chain.mounting.gravity_in_base_m_s2()),
            qmax: cfg.qmax_rad(),
        })
    }

    pub(super) fn p_max_pa(&self) -> f64 {
        P_MAX_PA
    }

    pub(super) fn segment_mass_kg(&self) -> JointVec {
        std::iter::repeat_n(0.15, self.n).collect()
    }

    pub(super) fn com_fraction(&self) -> JointVec {
        std::iter::repeat_n(0.5, self.n).collect()
    }

    pub(super) fn payload_kg(&self) -> f64 {
        0.05
    }

    pub(super) fn gravity_m_s2(&self) -> Vector2<f64> {
        self.gravity
    }

    pub(super) fn gravity_torque_nm(&self, chain: &Chain, q: &[f64]) -> JointVec {
        let b = crate::sim::dynamics::Bodies {
            mass_kg: self.segment_mass_kg(),
            com_fraction: self.com_fraction(),
            inertia_kg_m2: std::iter::repeat_n(0.0, self.n).collect(),
            payload_kg: self.payload_kg(),
            gravity_m_s2: self.gravity,
        };
        let zero: JointVec = std::iter::repeat_n(0.0, self.n).collect();
        crate::sim::dynamics::terms(chain, &b, q, &zero)
            .gravity_nm
            .iter()
            .map(|g| -g)
            .collect()
    }

    pub(super) fn torque_nm(&self, _joint: usize, theta: f64, p: [f64; 2]) -> f64 {
        let k1 = (L_N_M - length_m(theta)) / L_N_M;
        let k2 = (L_N_M - length_m(-theta)) / L_N_M;
        force_n(p[0], k1) * lever_m(theta) - force_n(p[1], k2) * lever_m(-theta)
    }

    pub(super) fn lever_arms_m(&self, _joint: usize, theta: f64) -> [f64; 2] {
        [lever_m(theta), lever_m(-theta)]
    }

    pub(super) fn pressures_for_torque(&self, j: usize, theta: f64, tau: f64) -> Option<[f64; 2]> {
        let base = self.torque_nm(j, theta, [FLOOR_PA, FLOOR_PA]);
        let idx = usize::from(tau < base);
        let f = |p: f64| {
            if idx == 0 {
                self.torque_nm(j, theta, [p, FLOOR_PA]) - tau
            } else {
                tau - self.torque_nm(j, theta, [FLOOR_PA, p])
            }
        };
        let (mut lo, mut hi) = (FLOOR_PA, P_MAX_PA);
        if f(hi) < 0.0 {
            return None;
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if f(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut out = [FLOOR_PA; 2];
        out[idx] = hi;
        Some(out)
    }

    pub(super) fn limits_rad(&self, _chain: &Chain, _q: &[f64]) -> LimitPairs {
        self.qmax.iter().map(|&m| [-m, m]).collect()
    }
}
