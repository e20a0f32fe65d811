//! Rigid-body dynamics of the planar chain: M(q) q̈ + c(q, q̇) = Q_g(q) + τ.
//!
//! Written in closed form for a planar chain of revolute joints (the composite-rigid-body
//! structure: entry (j, l) of M sums over the bodies beyond both joints). Each segment is a body of
//! mass m_k, centre of mass c_k at a fraction of its pitch, and inertia I_k about c_k; an optional
//! point payload sits at the tool.

// Index loops over joints and bodies read like the sums they implement.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Point2, Vector2};

use crate::JointVec;
use crate::kinematics::{Chain, JointMatrix};

/// The inertial data of the chain's bodies.
#[derive(Debug, Clone, PartialEq)]
pub struct Bodies {
    /// Segment masses, kg.
    pub mass_kg: JointVec,
    /// Centre of mass of each segment as a fraction of its pitch from its joint.
    pub com_fraction: JointVec,
    /// Inertia of each segment about its centre of mass, kg·m².
    pub inertia_kg_m2: JointVec,
    /// Point payload at the tool, kg.
    pub payload_kg: f64,
    /// Gravity in the base frame, m/s².
    pub gravity_m_s2: Vector2<f64>,
}

impl Bodies {
    /// Inertia of a slender uniform rod of mass `m` and length `l` about its centre: what the
    /// simulator assumes for a segment (its mass model gives masses, not inertias).
    pub fn rod_inertia_kg_m2(mass_kg: f64, length_m: f64) -> f64 {
        mass_kg * length_m * length_m / 12.0
    }
}

/// Joint positions, centres of mass, tool, and absolute angles for one q: computed once per
/// evaluation and shared by M, c and Q_g.
#[derive(Debug, Clone)]
struct Geometry {
    joints: [Point2<f64>; crate::MAX_JOINTS + 1],
    coms: [Point2<f64>; crate::MAX_JOINTS],
    unit: [Vector2<f64>; crate::MAX_JOINTS],
}

fn geometry(chain: &Chain, bodies: &Bodies, q: &[f64]) -> Geometry {
    let mut g = Geometry {
        joints: [Point2::origin(); crate::MAX_JOINTS + 1],
        coms: [Point2::origin(); crate::MAX_JOINTS],
        unit: [Vector2::zeros(); crate::MAX_JOINTS],
    };
    let mut phi = chain.base_rad();
    for (k, (&l, &qk)) in chain.link_m().iter().zip(q).enumerate() {
        phi += qk;
        let u = Vector2::new(phi.cos(), phi.sin());
        g.unit[k] = u;
        g.coms[k] = g.joints[k] + u * (bodies.com_fraction[k] * l);
        g.joints[k + 1] = g.joints[k] + u * l;
    }
    g
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

fn perp(a: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-a.y, a.x)
}

/// Everything the integrator needs at one state.
#[derive(Debug, Clone)]
pub struct DynamicsTerms {
    /// Mass matrix; the top-left n × n block is meaningful.
    pub mass: JointMatrix,
    /// Coriolis and centrifugal generalised forces c(q, q̇), N·m (left-hand side).
    pub bias_nm: JointVec,
    /// Generalised gravity forces Q_g(q), N·m (right-hand side; −τ_req of docs/design.md §2.2).
    pub gravity_nm: JointVec,
}

/// M(q), c(q, q̇) and Q_g(q) of the chain.
pub fn terms(chain: &Chain, bodies: &Bodies, q: &[f64], qd: &[f64]) -> DynamicsTerms {
    let n = chain.n();
    let g = geometry(chain, bodies, q);
    let tool = g.joints[n];
    let links = chain.link_m();

    // Absolute angular rates and the q̈ = 0 accelerations of every centre of mass and the tool.
    let mut acc_com = [Vector2::zeros(); crate::MAX_JOINTS];
    let mut acc_joint = Vector2::zeros();
    let mut phid = 0.0;
    for k in 0..n {
        phid += qd[k];
        let centripetal = -g.unit[k] * (phid * phid);
        acc_com[k] = acc_joint + centripetal * (bodies.com_fraction[k] * links[k]);
        acc_joint += centripetal * links[k];
    }
    let acc_tool = acc_joint;

    let mut mass = JointMatrix::zeros();
    let mut bias = JointVec::new();
    let mut grav = JointVec::new();
    let gvec = bodies.gravity_m_s2;
    for j in 0..n {
        let pj = g.joints[j];
        let mut b = 0.0;
        let mut qg = 0.0;
        for k in j..n {
            let r = g.coms[k] - pj;
            b += bodies.mass_kg[k] * perp(r).dot(&acc_com[k]);
            qg += bodies.mass_kg[k] * cross(r, gvec);
        }
        let rt = tool - pj;
        b += bodies.payload_kg * perp(rt).dot(&acc_tool);
        qg += bodies.payload_kg * cross(rt, gvec);
        bias.push(b);
        grav.push(qg);
        for l in j..n {
            let pl = g.joints[l];
            let mut m = 0.0;
            for k in l..n {
                m += bodies.mass_kg[k] * (g.coms[k] - pj).dot(&(g.coms[k] - pl))
                    + bodies.inertia_kg_m2[k];
            }
            m += bodies.payload_kg * (tool - pj).dot(&(tool - pl));
            mass[(j, l)] = m;
            mass[(l, j)] = m;
        }
    }
    DynamicsTerms {
        mass,
        bias_nm: bias,
        gravity_nm: grav,
    }
}

/// Kinetic energy ½ q̇ᵀ M q̇, J.
pub fn kinetic_energy_j(chain: &Chain, bodies: &Bodies, q: &[f64], qd: &[f64]) -> f64 {
    let t = terms(chain, bodies, q, qd);
    let n = chain.n();
    let mut e = 0.0;
    for j in 0..n {
        for l in 0..n {
            e += qd[j] * t.mass[(j, l)] * qd[l];
        }
    }
    0.5 * e
}

/// Potential energy in gravity, J (zero at the base).
pub fn potential_energy_j(chain: &Chain, bodies: &Bodies, q: &[f64]) -> f64 {
    let g = geometry(chain, bodies, q);
    let n = chain.n();
    let mut e = -bodies.payload_kg * bodies.gravity_m_s2.dot(&g.joints[n].coords);
    for k in 0..n {
        e -= bodies.mass_kg[k] * bodies.gravity_m_s2.dot(&g.coms[k].coords);
    }
    e
}

/// Solves M x = rhs in place on the n × n block by Cholesky (M is symmetric positive definite for
/// any chain with positive inertias). Returns false if M is not positive definite.
pub fn solve_spd(mass: &mut JointMatrix, rhs: &mut JointVec) -> bool {
    let n = rhs.len();
    for j in 0..n {
        let mut d = mass[(j, j)];
        for k in 0..j {
            d -= mass[(j, k)] * mass[(j, k)];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        mass[(j, j)] = d;
        for i in j + 1..n {
            let mut s = mass[(i, j)];
            for k in 0..j {
                s -= mass[(i, k)] * mass[(j, k)];
            }
            mass[(i, j)] = s / d;
        }
    }
    for i in 0..n {
        let mut s = rhs[i];
        for k in 0..i {
            s -= mass[(i, k)] * rhs[k];
        }
        rhs[i] = s / mass[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = rhs[i];
        for k in i + 1..n {
            s -= mass[(k, i)] * rhs[k];
        }
        rhs[i] = s / mass[(i, i)];
    }
    true
}

/// q̈ for joint torques τ (N·m, positive drives +q). `None` if M is singular.
pub fn forward_dynamics(
    chain: &Chain,
    bodies: &Bodies,
    q: &[f64],
    qd: &[f64],
    tau_nm: &[f64],
) -> Option<JointVec> {
    let mut t = terms(chain, bodies, q, qd);
    let mut rhs: JointVec = (0..chain.n())
        .map(|j| tau_nm[j] + t.gravity_nm[j] - t.bias_nm[j])
        .collect();
    solve_spd(&mut t.mass, &mut rhs).then_some(rhs)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn bodies(n: usize) -> Bodies {
        Bodies {
            mass_kg: (0..n).map(|k| 0.2 + 0.01 * k as f64).collect(),
            com_fraction: std::iter::repeat_n(0.5, n).collect(),
            inertia_kg_m2: std::iter::repeat_n(Bodies::rod_inertia_kg_m2(0.2, 0.1), n).collect(),
            payload_kg: 0.1,
            gravity_m_s2: Vector2::new(0.0, -9.80665),
        }
    }

    fn rk4(chain: &Chain, b: &Bodies, q: &mut JointVec, qd: &mut JointVec, h: f64) {
        let n = chain.n();
        let zero: JointVec = std::iter::repeat_n(0.0, n).collect();
        let f = |q: &JointVec, qd: &JointVec| forward_dynamics(chain, b, q, qd, &zero).unwrap();
        let add = |a: &JointVec, b: &JointVec, s: f64| -> JointVec {
            a.iter().zip(b).map(|(x, y)| x + s * y).collect()
        };
        let k1v = qd.clone();
        let k1a = f(q, qd);
        let k2v = add(qd, &k1a, h / 2.0);
        let k2a = f(&add(q, &k1v, h / 2.0), &k2v);
        let k3v = add(qd, &k2a, h / 2.0);
        let k3a = f(&add(q, &k2v, h / 2.0), &k3v);
        let k4v = add(qd, &k3a, h);
        let k4a = f(&add(q, &k3v, h), &k4v);
        for i in 0..n {
            q[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
            qd[i] += h / 6.0 * (k1a[i] + 2.0 * k2a[i] + 2.0 * k3a[i] + k4a[i]);
        }
    }

    #[test]
    fn energy_is_conserved_without_actuation_and_friction() {
        let chain = Chain::new(&[0.1; 6], std::f64::consts::FRAC_PI_2).unwrap();
        let b = bodies(6);
        let mut q: JointVec = [0.3, -0.2, 0.4, 0.1, -0.5, 0.2].into_iter().collect();
        let mut qd: JointVec = [0.5, 0.0, -1.0, 0.0, 2.0, 0.0].into_iter().collect();
        let e0 = kinetic_energy_j(&chain, &b, &q, &qd) + potential_energy_j(&chain, &b, &q);
        let mut max_dev: f64 = 0.0;
        let mut moved: f64 = 0.0;
        for _ in 0..4000 {
            rk4(&chain, &b, &mut q, &mut qd, 2.5e-4);
            let e = kinetic_energy_j(&chain, &b, &q, &qd) + potential_energy_j(&chain, &b, &q);
            max_dev = max_dev.max((e - e0).abs());
            moved = moved.max(kinetic_energy_j(&chain, &b, &q, &qd));
        }
        // The chain falls and swings (kinetic energy of order 1 J) while the total holds to 1e-6.
        assert!(moved > 0.1, "the chain should swing, max KE {moved}");
        assert!(max_dev < 1e-6 * moved.max(1.0), "energy drift {max_dev} J");
    }

    #[test]
    fn dynamics_match_lagrange_by_finite_differences() {
        // c(q, q̇) must equal Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q; check it numerically.
        let chain = Chain::new(&[0.1, 0.12, 0.08, 0.1], 0.7).unwrap();
        let b = bodies(4);
        let q = [0.2, -0.4, 0.3, 0.5];
        let qd = [0.7, -1.1, 0.4, 1.5];
        let h = 1e-6;
        let t = terms(&chain, &b, &q, &qd);
        let step = |s: f64| -> [f64; 4] { std::array::from_fn(|i| q[i] + s * qd[i]) };
        let mp = terms(&chain, &b, &step(h), &qd).mass;
        let mm = terms(&chain, &b, &step(-h), &qd).mass;
        for j in 0..4 {
            let mut mdot_qd = 0.0;
            for l in 0..4 {
                mdot_qd += (mp[(j, l)] - mm[(j, l)]) / (2.0 * h) * qd[l];
            }
            let mut qp = q;
            let mut qm = q;
            qp[j] += h;
            qm[j] -= h;
            let dk = (kinetic_energy_j(&chain, &b, &qp, &qd)
                - kinetic_energy_j(&chain, &b, &qm, &qd))
                / (2.0 * h);
            let expect = mdot_qd - dk;
            assert!(
                (t.bias_nm[j] - expect).abs() < 1e-6,
                "joint {j}: {} vs {expect}",
                t.bias_nm[j]
            );
            let dv = (potential_energy_j(&chain, &b, &qp) - potential_energy_j(&chain, &b, &qm))
                / (2.0 * h);
            assert!((t.gravity_nm[j] + dv).abs() < 1e-6, "gravity {j}");
        }
    }

    #[test]
    fn cholesky_solves() {
        let chain = Chain::new(&[0.1; 6], 0.0).unwrap();
        let b = bodies(6);
        let t = terms(&chain, &b, &[0.1; 6], &[0.0; 6]);
        let rhs: JointVec = [1.0, -2.0, 0.5, 0.0, 3.0, -1.0].into_iter().collect();
        let mut x = rhs.clone();
        let mut m = t.mass;
        assert!(solve_spd(&mut m, &mut x));
        for j in 0..6 {
            let r: f64 = (0..6).map(|l| t.mass[(j, l)] * x[l]).sum();
            assert!((r - rhs[j]).abs() < 1e-9);
        }
    }
}
