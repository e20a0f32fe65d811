//! The truth plant's muscle force: Tondu-Lopez with an end-effect correction ε, a small bladder
//! term and Festo's passive stretch, F ≥ 0 (a muscle cannot push).

use crate::config::sim::TonduParams;

/// A Tondu-Lopez muscle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TonduMuscle {
    p: TonduParams,
}

impl TonduMuscle {
    /// The muscle of `params` (validated by [`super::TruthConfig::validate`]).
    pub fn new(params: TonduParams) -> Self {
        Self { p: params }
    }

    /// Pulling force at gauge pressure `pressure_pa` and contraction `kappa` (fraction), N ≥ 0.
    #[inline]
    pub fn force_n(&self, pressure_pa: f64, kappa: f64) -> f64 {
        let p = &self.p;
        let g = (1.0 - p.epsilon * kappa).powi(2) - p.beta;
        // Past the vertex of the parabola (1 − εκ)² the form would rise again: the muscle is slack.
        let braid = if p.epsilon * kappa < 1.0 {
            p.area_m2 * pressure_pa.max(0.0) * g
        } else {
            0.0
        };
        let f = if kappa >= 0.0 {
            braid - p.rubber_n * kappa
        } else {
            let s = -100.0 * kappa;
            braid + p.stretch_n_per_pct * s + p.stretch_n_per_pct2 * s * s
        };
        f.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::sim::TruthConfig;

    /// The fitted parameters reproduce the data they were fitted to (the residuals of
    /// `scripts/fit_truth_muscle.py`, docs/control.md) and are not the nominal fit.
    #[test]
    fn tondu_fit_reproduces_its_data_points() {
        let m = TonduMuscle::new(TruthConfig::default().tondu);
        let k = 14.9 / 20.8;
        for (p_pa, kappa_pct, data_n, tol_n) in [
            (6.2e5, 0.0, 516.0, 43.0),
            (6.2e5, 6.4 * k, 261.0, 52.0),
            (6.2e5, 12.4 * k, 143.0, 24.0),
            (6.2e5, 18.4 * k, 35.0, 11.0),
            // Clamped at 0 where the unclamped fit gives −29 N.
            (6.2e5, 20.8 * k, 0.0, 0.0),
            (6e5, -1.0, 539.0, 6.0),
            (6e5, -2.0, 629.0, 5.0),
            (0.0, -1.0, 54.0, 2.0),
            (0.0, -2.0, 128.0, 3.0),
            (0.0, -3.0, 232.0, 3.0),
            (3e5, 0.6 * 14.9, 0.0, 15.0),
        ] {
            let f = m.force_n(p_pa, kappa_pct / 100.0);
            assert!(
                (f - data_n).abs() <= tol_n,
                "{p_pa} Pa, κ {kappa_pct} %: {f} N vs {data_n} N"
            );
        }
        // Slack past κ_max, never negative, zero unpressurised in contraction.
        assert_eq!(m.force_n(6e5, 0.2), 0.0);
        assert_eq!(m.force_n(0.0, 0.05), 0.0);
        assert_eq!(m.force_n(6e5, 0.9), 0.0);
    }
}
