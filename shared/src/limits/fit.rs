//! Adaptive piecewise Chebyshev approximation of a scalar function on an interval: the closed form
//! ξ of eq. 17. Built once at start-up from an exact (slow) function, evaluated in tens of ns.
//!
//! Each piece interpolates at `DEGREE + 1` Chebyshev points; a piece whose error, checked between
//! the nodes against the exact function, exceeds the tolerance is halved. Kinks (where a limit
//! meets a fixed stop) end up inside tiny pieces.

use arrayvec::ArrayVec;

/// Polynomial degree of every piece.
const DEGREE: usize = 10;
/// Pieces are never split below this fraction of the whole interval.
const MIN_WIDTH_FRACTION: f64 = 1e-7;
/// Points per piece at which the error is checked (between and beyond the nodes).
const CHECKS_PER_PIECE: usize = 3 * DEGREE;

#[derive(Debug, Clone, PartialEq)]
struct Piece {
    lo: f64,
    hi: f64,
    coef: ArrayVec<f64, { DEGREE + 1 }>,
    /// Coefficients of the derivative (in x, not in the piece's t).
    dcoef: ArrayVec<f64, { DEGREE + 1 }>,
}

impl Piece {
    fn interpolate(lo: f64, hi: f64, f: &mut impl FnMut(f64) -> f64) -> Self {
        let n = DEGREE + 1;
        let values: ArrayVec<f64, { DEGREE + 1 }> = (0..n)
            .map(|k| {
                let t = (std::f64::consts::PI * (k as f64 + 0.5) / n as f64).cos();
                f(0.5 * (lo + hi) + 0.5 * (hi - lo) * t)
            })
            .collect();
        let coef: ArrayVec<f64, { DEGREE + 1 }> = (0..n)
            .map(|j| {
                let s: f64 = values
                    .iter()
                    .enumerate()
                    .map(|(k, v)| {
                        v * (std::f64::consts::PI * j as f64 * (k as f64 + 0.5) / n as f64).cos()
                    })
                    .sum();
                if j == 0 {
                    s / n as f64
                } else {
                    2.0 * s / n as f64
                }
            })
            .collect();
        // d/dt of Σ c_k T_k: c'_{k−1} = c'_{k+1} + 2k·c_k (then halve c'_0), times dt/dx.
        let mut dcoef: ArrayVec<f64, { DEGREE + 1 }> = std::iter::repeat_n(0.0, n).collect();
        for k in (1..n).rev() {
            let next = if k + 1 < n { dcoef[k + 1] } else { 0.0 };
            dcoef[k - 1] = next + 2.0 * k as f64 * coef[k];
        }
        dcoef[0] *= 0.5;
        let scale = 2.0 / (hi - lo);
        for c in dcoef.iter_mut() {
            *c *= scale;
        }
        Self {
            lo,
            hi,
            coef,
            dcoef,
        }
    }

    /// Clenshaw's recurrence.
    #[inline]
    fn clenshaw(&self, coef: &[f64], x: f64) -> f64 {
        let t = (2.0 * x - self.lo - self.hi) / (self.hi - self.lo);
        let (mut b1, mut b2) = (0.0, 0.0);
        for c in coef.iter().skip(1).rev() {
            let b0 = 2.0 * t * b1 - b2 + c;
            b2 = b1;
            b1 = b0;
        }
        t * b1 - b2 + coef[0]
    }

    #[inline]
    fn eval(&self, x: f64) -> f64 {
        self.clenshaw(&self.coef, x)
    }
}

/// A fitted function on `[lo, hi]`, with the largest error found against the exact one.
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseChebyshev {
    pieces: Vec<Piece>,
    max_error: f64,
}

impl PiecewiseChebyshev {
    /// Fits `f` on `[lo, hi]` to within `tolerance` (absolute), then measures the error on
    /// `verify_points` evenly spaced points that the fit never saw.
    pub fn fit(
        lo: f64,
        hi: f64,
        tolerance: f64,
        verify_points: usize,
        mut f: impl FnMut(f64) -> f64,
    ) -> Self {
        let min_width = (hi - lo) * MIN_WIDTH_FRACTION;
        let mut pieces = Vec::new();
        let mut todo = vec![(lo, hi)];
        while let Some((a, b)) = todo.pop() {
            let piece = Piece::interpolate(a, b, &mut f);
            let err = (0..CHECKS_PER_PIECE)
                .map(|k| {
                    let x = a + (b - a) * (k as f64 + 0.5) / CHECKS_PER_PIECE as f64;
                    (piece.eval(x) - f(x)).abs()
                })
                .fold(0.0, f64::max);
            if err > tolerance && b - a > 2.0 * min_width {
                let mid = 0.5 * (a + b);
                // Right half first on the stack's bottom, so pieces come out in order.
                todo.push((mid, b));
                todo.push((a, mid));
            } else {
                pieces.push(piece);
            }
        }
        let mut fit = Self {
            pieces,
            max_error: 0.0,
        };
        let n = verify_points.max(2);
        fit.max_error = (0..n)
            .map(|k| {
                let x = lo + (hi - lo) * k as f64 / (n - 1) as f64;
                (fit.eval(x) - f(x)).abs()
            })
            .fold(0.0, f64::max);
        fit
    }

    /// The fitted value; `x` is clamped into the fitted interval.
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        let k = self.pieces.partition_point(|p| p.hi < x);
        let piece = &self.pieces[k.min(self.pieces.len() - 1)];
        piece.eval(x.clamp(piece.lo, piece.hi))
    }

    /// The fitted value and its derivative; `x` is clamped into the fitted interval.
    #[inline]
    pub fn eval_with_derivative(&self, x: f64) -> (f64, f64) {
        let k = self.pieces.partition_point(|p| p.hi < x);
        let piece = &self.pieces[k.min(self.pieces.len() - 1)];
        let x = x.clamp(piece.lo, piece.hi);
        (piece.eval(x), piece.clenshaw(&piece.dcoef, x))
    }

    /// The fitted interval.
    pub fn domain(&self) -> (f64, f64) {
        (
            self.pieces.first().map_or(0.0, |p| p.lo),
            self.pieces.last().map_or(0.0, |p| p.hi),
        )
    }

    /// Largest error found on the verification points.
    pub fn max_error(&self) -> f64 {
        self.max_error
    }

    /// Number of pieces.
    pub fn pieces(&self) -> usize {
        self.pieces.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_function_is_one_piece() {
        let fit = PiecewiseChebyshev::fit(-1.0, 2.0, 1e-10, 1001, |x| (0.7 * x).sin() + x * x);
        assert_eq!(fit.pieces(), 1);
        assert!(fit.max_error() < 1e-10);
        assert!((fit.eval(0.3) - ((0.21f64).sin() + 0.09)).abs() < 1e-10);
        let (v, d) = fit.eval_with_derivative(0.3);
        assert!((v - fit.eval(0.3)).abs() < 1e-15);
        assert!((d - (0.7 * (0.21f64).cos() + 0.6)).abs() < 1e-8, "{d}");
    }

    #[test]
    fn kink_is_isolated() {
        let f = |x: f64| (x - 0.3).abs().min(0.5);
        let fit = PiecewiseChebyshev::fit(-1.0, 1.0, 1e-6, 4001, f);
        assert!(fit.max_error() < 1e-5, "{}", fit.max_error());
        assert!(fit.pieces() > 2 && fit.pieces() < 200, "{}", fit.pieces());
        assert_eq!(fit.domain(), (-1.0, 1.0));
        // Clamped outside the domain.
        assert!((fit.eval(5.0) - f(1.0)).abs() < 1e-6);
    }
}
