//! Small dense linear algebra on the stack for the KKT step: Cholesky of the (regularised) joint
//! block and a Schur-complement solve for the one or two constraint rows.
//!
//! Hand-rolled on fixed arrays because the size n (2..=12) is only known at run time and the solve
//! must not allocate; nalgebra's decompositions need the size in the type.

// Dense kernels read clearest with explicit indices into several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::MAX_JOINTS;

/// A joint-space vector on the stack; entries past `n` are unused.
pub(crate) type Vn = [f64; MAX_JOINTS];
/// A joint-space matrix on the stack; only the top-left `n × n` block is used.
pub(crate) type Mn = [[f64; MAX_JOINTS]; MAX_JOINTS];

/// In-place Cholesky factorisation A = L Lᵀ of the top-left `n × n` block (lower triangle
/// written). Returns false when A is not (numerically) positive definite.
pub(crate) fn cholesky(a: &mut Mn, n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    true
}

/// Solves L Lᵀ x = b in place with the factor from [`cholesky`].
pub(crate) fn cholesky_solve(l: &Mn, n: usize, b: &mut Vn) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * b[k];
        }
        b[i] = s / l[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k][i] * b[k];
        }
        b[i] = s / l[i][i];
    }
}

/// Dot product of the first `n` entries.
#[inline]
pub(crate) fn dot(a: &Vn, b: &Vn, n: usize) -> f64 {
    a[..n].iter().zip(&b[..n]).map(|(x, y)| x * y).sum()
}

/// The equality-constrained quadratic step
/// `[[H, Aᵀ], [A, 0]] [p; μ] = −[r1; r2]` with `m` (1 or 2) constraint rows `A`.
pub(crate) struct Kkt<'a> {
    /// Joint block H (symmetric; the full `n × n` block is read).
    pub h: &'a Mn,
    /// Constraint rows.
    pub a: &'a [Vn; 2],
    /// Number of rows of `a` in use.
    pub m: usize,
    /// Stationarity residual.
    pub r1: &'a Vn,
    /// Constraint residual.
    pub r2: [f64; 2],
}

/// A solved step and the regularisation that gave the right inertia.
pub(crate) struct KktStep {
    /// Joint step.
    pub p: Vn,
    /// Multiplier step (entries past `m` are 0).
    pub mu: [f64; 2],
    /// δ added to H (0 when H needed no correction).
    pub delta: f64,
}

/// A Householder reflector I − β v vᵀ.
struct Reflector {
    v: Vn,
    beta: f64,
}

impl Reflector {
    /// The reflector that maps `x[k..n]` onto a multiple of e_k (entries before `k` untouched);
    /// returns it and the resulting diagonal value.
    fn annihilate(x: &Vn, k: usize, n: usize) -> (Self, f64) {
        let mut v = [0.0; MAX_JOINTS];
        let norm = x[k..n].iter().map(|a| a * a).sum::<f64>().sqrt();
        let alpha = if x[k] > 0.0 { -norm } else { norm };
        v[k..n].copy_from_slice(&x[k..n]);
        v[k] -= alpha;
        let vv = dot(&v, &v, n);
        let beta = if vv > 0.0 { 2.0 / vv } else { 0.0 };
        (Self { v, beta }, alpha)
    }

    fn apply(&self, x: &mut Vn, n: usize) {
        let s = self.beta * dot(&self.v, x, n);
        for i in 0..n {
            x[i] -= s * self.v[i];
        }
    }

    /// B ← (I − βvvᵀ) B (I − βvvᵀ) for symmetric B.
    fn apply_both_sides(&self, b: &mut Mn, n: usize) {
        let mut w = [0.0; MAX_JOINTS];
        for i in 0..n {
            w[i] = self.beta * dot(&b[i], &self.v, n);
        }
        let k = 0.5 * self.beta * dot(&self.v, &w, n);
        for i in 0..n {
            w[i] -= k * self.v[i];
        }
        for i in 0..n {
            for j in 0..n {
                b[i][j] -= self.v[i] * w[j] + w[i] * self.v[j];
            }
        }
    }
}

impl Kkt<'_> {
    /// Solves by the null-space method with inertia correction. With Aᵀ = Q [R; 0] (Householder
    /// QR), the KKT matrix has n positive and m negative eigenvalues exactly when the reduced
    /// Hessian ZᵀHZ is positive definite, which its Cholesky factorisation tests; otherwise δI
    /// is added to H, growing from `delta_hint` (the last δ that worked). None if A is rank
    /// deficient or no δ works.
    ///
    /// One piece: the QR of Aᵀ, the reduced Hessian, the inertia-correction retries and the
    /// back-substitution share their factorisations on the stack; it reads as the textbook method,
    /// step by step, and allocates nothing.
    pub(crate) fn solve(&self, n: usize, delta_hint: f64) -> Option<KktStep> {
        let m = self.m;
        if m > n {
            return None;
        }
        // QR of Aᵀ: reflectors, R (upper triangular, m × m).
        let mut cols = *self.a;
        let mut refl: [Option<Reflector>; 2] = [None, None];
        let mut r = [[0.0; 2]; 2];
        for k in 0..m {
            let (h, diag) = Reflector::annihilate(&cols[k], k, n);
            for c in cols.iter_mut().take(m).skip(k + 1) {
                h.apply(c, n);
            }
            r[k][k] = diag;
            for j in k + 1..m {
                r[k][j] = cols[j][k];
            }
            refl[k] = Some(h);
        }
        let r_scale = r[0][0].abs();
        if (0..m).any(|k| r[k][k].is_nan() || r[k][k].abs() <= 1e-12 * r_scale.max(1e-300)) {
            return None;
        }
        // B = QᵀHQ and r̂1 = Qᵀr1.
        let mut b = *self.h;
        let mut r1 = *self.r1;
        for h in refl.iter().take(m).flatten() {
            h.apply_both_sides(&mut b, n);
            h.apply(&mut r1, n);
        }
        // p_y from the constraints: Rᵀ p_y = −r2 (forward substitution).
        let mut py = [0.0; 2];
        for k in 0..m {
            let mut s = -self.r2[k];
            for j in 0..k {
                s -= r[j][k] * py[j];
            }
            py[k] = s / r[k][k];
        }
        let nz = n - m;
        let mut diag_max: f64 = 0.0;
        for i in 0..n {
            diag_max = diag_max.max(b[i][i].abs());
        }
        let scale = diag_max.max(1e-12);
        let mut delta = 0.0;
        for attempt in 0..60 {
            if attempt == 1 {
                delta = if delta_hint > 0.0 {
                    (delta_hint / 3.0).max(1e-12 * scale)
                } else {
                    1e-4 * scale
                };
            } else if attempt > 1 {
                delta *= 8.0;
            }
            // Reduced Hessian Z^T (H + δI) Z = B_zz + δI.
            let mut l: Mn = [[0.0; MAX_JOINTS]; MAX_JOINTS];
            for i in 0..nz {
                for j in 0..=i {
                    l[i][j] = b[m + i][m + j];
                }
                l[i][i] += delta;
            }
            if !cholesky(&mut l, nz) {
                continue;
            }
            // p_z: (B_zz + δI) p_z = −r̂1_z − B_zy p_y.
            let mut pz = [0.0; MAX_JOINTS];
            for i in 0..nz {
                let mut s = -r1[m + i];
                for k in 0..m {
                    s -= b[m + i][k] * py[k];
                }
                pz[i] = s;
            }
            cholesky_solve(&l, nz, &mut pz);
            let mut ph = [0.0; MAX_JOINTS];
            ph[..m].copy_from_slice(&py[..m]);
            ph[m..n].copy_from_slice(&pz[..nz]);
            // μ: R μ = −r̂1_y − (B_y· + δ) p̂ (back substitution).
            let mut rhs = [0.0; 2];
            for k in 0..m {
                rhs[k] = -r1[k] - dot(&b[k], &ph, n) - delta * ph[k];
            }
            let mut mu = [0.0; 2];
            for k in (0..m).rev() {
                let mut s = rhs[k];
                for j in k + 1..m {
                    s -= r[k][j] * mu[j];
                }
                mu[k] = s / r[k][k];
            }
            // p = Q p̂ = H1 H2 p̂.
            for h in refl.iter().take(m).rev().flatten() {
                h.apply(&mut ph, n);
            }
            if !ph[..n].iter().chain(&mu).all(|v| v.is_finite()) {
                return None;
            }
            return Some(KktStep { p: ph, mu, delta });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(n: usize, f: impl Fn(usize, usize) -> f64) -> Mn {
        let mut a = [[0.0; MAX_JOINTS]; MAX_JOINTS];
        for (i, row) in a.iter_mut().enumerate().take(n) {
            for (j, v) in row.iter_mut().enumerate().take(n) {
                *v = f(i, j);
            }
        }
        a
    }

    #[test]
    fn cholesky_solves_spd_and_rejects_indefinite() {
        let n = 5;
        let a = mat(n, |i, j| {
            if i == j {
                4.0 + i as f64
            } else {
                0.5 / (1.0 + (i + j) as f64)
            }
        });
        let mut l = a;
        assert!(cholesky(&mut l, n));
        let mut b = [0.0; MAX_JOINTS];
        for (i, v) in b.iter_mut().enumerate().take(n) {
            *v = 1.0 + i as f64;
        }
        let rhs = b;
        cholesky_solve(&l, n, &mut b);
        for i in 0..n {
            let r: f64 = (0..n).map(|j| a[i][j] * b[j]).sum();
            assert!((r - rhs[i]).abs() < 1e-12);
        }
        let mut bad = mat(2, |i, j| if i == j { [1.0, -1.0][i] } else { 0.0 });
        assert!(!cholesky(&mut bad, 2));
    }

    #[test]
    fn kkt_step_satisfies_both_blocks_with_indefinite_h() {
        // H indefinite, but positive on the null space of A: no δ needed.
        let n = 3;
        let h = mat(n, |i, j| if i == j { [1.0, 1.0, -0.5][i] } else { 0.0 });
        let mut a = [[0.0; MAX_JOINTS]; 2];
        a[0][2] = 1.0;
        a[1][0] = 1.0;
        a[1][1] = 0.5;
        let mut r1 = [0.0; MAX_JOINTS];
        r1[0] = 0.3;
        r1[1] = -0.2;
        r1[2] = 0.1;
        let kkt = Kkt {
            h: &h,
            a: &a,
            m: 2,
            r1: &r1,
            r2: [0.4, -0.1],
        };
        let s = kkt.solve(n, 0.0).unwrap();
        assert_eq!(s.delta, 0.0);
        for i in 0..n {
            let v: f64 = (0..n).map(|j| h[i][j] * s.p[j]).sum::<f64>()
                + a[0][i] * s.mu[0]
                + a[1][i] * s.mu[1];
            assert!((v + r1[i]).abs() < 1e-12, "row {i}");
        }
        assert!((dot(&a[0], &s.p, n) + 0.4).abs() < 1e-12);
        assert!((dot(&a[1], &s.p, n) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn kkt_corrects_negative_reduced_hessian() {
        let n = 2;
        let h = mat(n, |i, j| if i == j { [1.0, -1.0][i] } else { 0.0 });
        let mut a = [[0.0; MAX_JOINTS]; 2];
        a[0][0] = 1.0;
        let r1 = [0.0; MAX_JOINTS];
        let kkt = Kkt {
            h: &h,
            a: &a,
            m: 1,
            r1: &r1,
            r2: [0.1, 0.0],
        };
        let s = kkt.solve(n, 0.0).unwrap();
        assert!(s.delta > 1.0);
    }
}
