//! Planar serial chain (docs/design.md §2.1): forward kinematics, joint positions, the Jacobian of the
//! tool position and the Hessian of λᵀg needed by the KKT Newton step (eq. 9).
//!
//! Joint i sits at p_i; its absolute angle is φ_i = φ_base + Σ_{k≤i} q_k, and segment i runs from
//! p_i to p_{i+1} with pitch L_i. The last segment ends at the tool point.

use arrayvec::ArrayVec;
use nalgebra::{Point2, SMatrix, Vector2};
use thiserror::Error;

use crate::{JointVec, MAX_JOINTS, MIN_JOINTS};

/// Joint positions base-first, tool last: `n + 1` points.
pub type JointPoints = ArrayVec<Point2<f64>, { MAX_JOINTS + 1 }>;
/// Columns ∂x/∂q_j of the tool Jacobian, one per joint.
pub type JacobianCols = ArrayVec<Vector2<f64>, MAX_JOINTS>;
/// A square joint-space matrix; only the top-left `n × n` block is meaningful.
pub type JointMatrix = SMatrix<f64, MAX_JOINTS, MAX_JOINTS>;

/// Why a chain could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ChainError {
    /// Segment count outside 2..=12.
    #[error("segment count {0} is outside {MIN_JOINTS}..={MAX_JOINTS}")]
    SegmentCount(usize),
    /// A pitch that is not a finite positive length.
    #[error("segment {index} pitch {value_m} m is not a finite length > 0")]
    Pitch {
        /// 1-based segment index.
        index: usize,
        /// The rejected value.
        value_m: f64,
    },
    /// A base angle that is not finite.
    #[error("base angle {0} rad is not finite")]
    Base(f64),
}

/// A validated planar chain of revolute joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    link_m: JointVec,
    base_rad: f64,
}

impl Chain {
    /// Builds a chain from per-segment pitches (m) and the base angle φ_base (rad, from +x).
    pub fn new(link_m: &[f64], base_rad: f64) -> Result<Self, ChainError> {
        if !(MIN_JOINTS..=MAX_JOINTS).contains(&link_m.len()) {
            return Err(ChainError::SegmentCount(link_m.len()));
        }
        for (i, &l) in link_m.iter().enumerate() {
            if !(l.is_finite() && l > 0.0) {
                return Err(ChainError::Pitch {
                    index: i + 1,
                    value_m: l,
                });
            }
        }
        if !base_rad.is_finite() {
            return Err(ChainError::Base(base_rad));
        }
        Ok(Self {
            link_m: link_m.iter().copied().collect(),
            base_rad,
        })
    }

    /// Number of joints (= segments).
    pub fn n(&self) -> usize {
        self.link_m.len()
    }

    /// Segment pitches in m.
    pub fn link_m(&self) -> &[f64] {
        &self.link_m
    }

    /// Base angle φ_base in rad.
    pub fn base_rad(&self) -> f64 {
        self.base_rad
    }

    /// Total length: the radius of the workspace disc.
    pub fn reach_m(&self) -> f64 {
        self.link_m.iter().sum()
    }

    /// Tool position g(q) in the base frame.
    pub fn forward(&self, q_rad: &[f64]) -> Point2<f64> {
        let mut phi = self.base_rad;
        let mut p = Point2::origin();
        for (l, q) in self.link_m.iter().zip(q_rad) {
            phi += q;
            p += Vector2::new(phi.cos(), phi.sin()) * *l;
        }
        p
    }

    /// Every joint position, base first, tool last (`n + 1` points).
    pub fn joint_positions(&self, q_rad: &[f64]) -> JointPoints {
        let mut out = JointPoints::new();
        let mut phi = self.base_rad;
        let mut p = Point2::origin();
        out.push(p);
        for (l, q) in self.link_m.iter().zip(q_rad) {
            phi += q;
            p += Vector2::new(phi.cos(), phi.sin()) * *l;
            out.push(p);
        }
        out
    }

    /// Jacobian columns ∂x/∂q_j = Σ_{i≥j} L_i (−sin φ_i, cos φ_i): the tool's offset from joint j
    /// turned by +90°.
    pub fn jacobian(&self, q_rad: &[f64]) -> JacobianCols {
        let pts = self.joint_positions(q_rad);
        let tool = pts[self.n()];
        pts[..self.n()]
            .iter()
            .map(|p| {
                let r = tool - p;
                Vector2::new(-r.y, r.x)
            })
            .collect()
    }

    /// Hessian of λᵀg(q): ∂²/∂q_j∂q_k = −λᵀ Σ_{i≥max(j,k)} L_i (cos φ_i, sin φ_i), i.e. minus λ
    /// dotted with the tool's offset from joint max(j, k). Top-left `n × n` block.
    pub fn constraint_hessian(&self, q_rad: &[f64], lambda: Vector2<f64>) -> JointMatrix {
        let pts = self.joint_positions(q_rad);
        let n = self.n();
        let tool = pts[n];
        let mut h = JointMatrix::zeros();
        for j in 0..n {
            for k in 0..n {
                h[(j, k)] = -lambda.dot(&(tool - pts[j.max(k)]));
            }
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn chain(n: usize) -> Chain {
        let l: Vec<f64> = (0..n).map(|i| 0.05 + 0.01 * i as f64).collect();
        Chain::new(&l, 0.3).unwrap()
    }

    #[test]
    fn straight_chain_along_base() {
        let c = Chain::new(&[0.1; 6], 0.0).unwrap();
        let p = c.forward(&[0.0; 6]);
        assert!((p.x - 0.6).abs() < 1e-15 && p.y.abs() < 1e-15);
        let c = Chain::new(&[0.1; 6], std::f64::consts::FRAC_PI_2).unwrap();
        let p = c.forward(&[0.0; 6]);
        assert!(p.x.abs() < 1e-15 && (p.y - 0.6).abs() < 1e-15);
    }

    #[test]
    fn rejects_bad_chains() {
        assert_eq!(Chain::new(&[0.1], 0.0), Err(ChainError::SegmentCount(1)));
        assert_eq!(
            Chain::new(&[0.1; 13], 0.0),
            Err(ChainError::SegmentCount(13))
        );
        assert!(matches!(
            Chain::new(&[0.1, -0.2], 0.0),
            Err(ChainError::Pitch { index: 2, .. })
        ));
        assert!(matches!(
            Chain::new(&[0.1, f64::NAN], 0.0),
            Err(ChainError::Pitch { index: 2, .. })
        ));
        assert!(Chain::new(&[0.1, 0.1], f64::INFINITY).is_err());
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences(n in 2usize..=12, seed in proptest::collection::vec(-1.0f64..1.0, 12)) {
            let c = chain(n);
            let q: Vec<f64> = seed[..n].to_vec();
            let jac = c.jacobian(&q);
            let h = 1e-6;
            for j in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                let fd = (c.forward(&qp) - c.forward(&qm)) / (2.0 * h);
                prop_assert!((fd - jac[j]).norm() < 1e-8, "col {j}: fd {fd:?} vs {:?}", jac[j]);
            }
        }

        #[test]
        fn hessian_matches_finite_differences(n in 2usize..=12, seed in proptest::collection::vec(-1.0f64..1.0, 12), lx in -3.0f64..3.0, ly in -3.0f64..3.0) {
            let c = chain(n);
            let q: Vec<f64> = seed[..n].to_vec();
            let lambda = Vector2::new(lx, ly);
            let hess = c.constraint_hessian(&q, lambda);
            let h = 1e-6;
            for k in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[k] += h;
                qm[k] -= h;
                let jp = c.jacobian(&qp);
                let jm = c.jacobian(&qm);
                for j in 0..n {
                    let fd = lambda.dot(&(jp[j] - jm[j])) / (2.0 * h);
                    prop_assert!((fd - hess[(j, k)]).abs() < 1e-7, "({j},{k}): fd {fd} vs {}", hess[(j, k)]);
                }
            }
        }

        #[test]
        fn tool_is_last_joint_point(n in 2usize..=12, seed in proptest::collection::vec(-1.0f64..1.0, 12)) {
            let c = chain(n);
            let q = &seed[..n];
            let pts = c.joint_positions(q);
            prop_assert_eq!(pts.len(), n + 1);
            prop_assert!((pts[n] - c.forward(q)).norm() < 1e-14);
            for (i, l) in c.link_m().iter().enumerate() {
                prop_assert!(((pts[i + 1] - pts[i]).norm() - l).abs() < 1e-14);
            }
        }
    }
}
