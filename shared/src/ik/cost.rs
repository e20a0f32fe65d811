//! The two costs of the redundancy resolution (docs/design.md §2.6): the log barrier of eq. 1 and the
//! unweighted qᵀq, with their gradients and (diagonal) Hessians and the barrier's domain.

/// Which cost the KKT Newton solver minimises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cost<'a> {
    /// Eq. 1: f(q) = Σ s_i² − ln(1 − s_i²), s_i = q_i / q_max,i; defined only for |s_i| < 1.
    Barrier {
        /// Symmetric limits q_max,i (rad), one per joint, all > 0.
        qmax_rad: &'a [f64],
    },
    /// f(q) = qᵀq: small angles, blind to the limits.
    Unweighted,
}

impl Cost<'_> {
    /// f(q), or `None` outside the barrier's domain.
    pub fn value(&self, q_rad: &[f64]) -> Option<f64> {
        match self {
            Cost::Barrier { qmax_rad } => {
                let mut f = 0.0;
                for (q, m) in q_rad.iter().zip(qmax_rad.iter()) {
                    let s = q / m;
                    let s2 = s * s;
                    if s2 >= 1.0 || s2.is_nan() {
                        return None;
                    }
                    f += s2 - (-s2).ln_1p();
                }
                Some(f)
            }
            Cost::Unweighted => Some(q_rad.iter().map(|q| q * q).sum()),
        }
    }

    /// ∂f/∂q_i and ∂²f/∂q_i² (the Hessian of either cost is diagonal). Caller keeps |s_i| < 1.
    #[inline]
    pub fn grad_hess(&self, i: usize, q_rad: f64) -> (f64, f64) {
        match self {
            Cost::Barrier { qmax_rad } => {
                let m = qmax_rad[i];
                let s = q_rad / m;
                let s2 = s * s;
                let d = 1.0 - s2;
                let g = 2.0 * s * (2.0 - s2) / (m * d);
                let h = (2.0 / (m * m)) * (1.0 + (1.0 + s2) / (d * d));
                (g, h)
            }
            Cost::Unweighted => (2.0 * q_rad, 2.0),
        }
    }

    /// The largest α ∈ (0, 1] such that q + α p keeps `1 − |s_i| ≥ (1 − τ)(1 − |s_i(q)|)` on every
    /// joint (fraction to the boundary); 1 for the unweighted cost.
    pub fn max_step(&self, q_rad: &[f64], p: &[f64], tau: f64) -> f64 {
        let Cost::Barrier { qmax_rad } = self else {
            return 1.0;
        };
        let mut alpha: f64 = 1.0;
        for ((q, dq), m) in q_rad.iter().zip(p).zip(qmax_rad.iter()) {
            let bound = m * (1.0 - (1.0 - tau) * (1.0 - (q / m).abs()));
            if *dq > 0.0 {
                alpha = alpha.min((bound - q) / dq);
            } else if *dq < 0.0 {
                alpha = alpha.min((-bound - q) / dq);
            }
        }
        alpha.max(0.0)
    }

    /// Keeps a point strictly inside the barrier's domain (a no-op for the unweighted cost).
    pub fn clamp_inside(&self, q_rad: &mut [f64], margin: f64) {
        if let Cost::Barrier { qmax_rad } = self {
            for (q, m) in q_rad.iter_mut().zip(qmax_rad.iter()) {
                let b = m * (1.0 - margin);
                *q = q.clamp(-b, b);
            }
        }
    }

    /// Whether every |q_i| < q_max,i (always true for the unweighted cost, which has no domain).
    pub fn inside(&self, q_rad: &[f64]) -> bool {
        match self {
            Cost::Barrier { qmax_rad } => {
                q_rad.iter().zip(qmax_rad.iter()).all(|(q, m)| q.abs() < *m)
            }
            Cost::Unweighted => true,
        }
    }
}

/// Largest ratio |q_i| / q_max,i: below 1 means inside the limits.
pub fn limit_ratio(q_rad: &[f64], qmax_rad: &[f64]) -> f64 {
    q_rad
        .iter()
        .zip(qmax_rad)
        .map(|(q, m)| (q / m).abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn barrier_derivatives_match_finite_differences(q in -0.5f64..0.5, m in 0.55f64..1.5) {
            let qm = [m];
            let c = Cost::Barrier { qmax_rad: &qm };
            let h = 1e-6;
            let f = |x: f64| c.value(&[x]).unwrap();
            let (g, hh) = c.grad_hess(0, q);
            let fd_g = (f(q + h) - f(q - h)) / (2.0 * h);
            let fd_h = (c.grad_hess(0, q + h).0 - c.grad_hess(0, q - h).0) / (2.0 * h);
            prop_assert!((g - fd_g).abs() < 1e-6 * (1.0 + g.abs()));
            prop_assert!((hh - fd_h).abs() < 1e-5 * (1.0 + hh.abs()));
        }

        #[test]
        fn fraction_to_boundary_keeps_inside(q in -0.5f64..0.5, p in -5.0f64..5.0) {
            let qm = [0.52];
            let c = Cost::Barrier { qmax_rad: &qm };
            let a = c.max_step(&[q], &[p], 0.99);
            prop_assert!(a > 0.0 && a <= 1.0);
            prop_assert!(c.value(&[q + a * p]).is_some());
        }
    }

    #[test]
    fn barrier_undefined_outside() {
        let qm = [0.5, 0.5];
        let c = Cost::Barrier { qmax_rad: &qm };
        assert!(c.value(&[0.5, 0.0]).is_none());
        assert!(c.value(&[0.1, f64::NAN]).is_none());
        assert_eq!(c.value(&[0.0, 0.0]), Some(0.0));
        assert!(!c.inside(&[0.0, -0.6]));
        assert_eq!(Cost::Unweighted.value(&[3.0, 4.0]), Some(25.0));
    }
}
