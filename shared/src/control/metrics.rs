//! Step-response metrics (docs/design.md §2.7): rise time (10-90 %), overshoot, 2 % settling time,
//! IAE and steady-state error, from a sampled response that starts at the step.

use serde::Serialize;

/// Band around the target that counts as settled, as a fraction of the step size.
pub const SETTLING_BAND: f64 = 0.02;
/// The steady-state error is the mean error over this last part of the hold, s.
pub const STEADY_WINDOW_S: f64 = 0.25;

/// Metrics of one step response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Time from 10 % to 90 % of the step, s (`None` if 90 % is never reached).
    pub rise_time_s: Option<f64>,
    /// Largest excursion beyond the target, % of the step size (≥ 0).
    pub overshoot_pct: f64,
    /// Time after which the angle stays within 2 % of the step of the target, s (`None`: never).
    pub settling_time_s: Option<f64>,
    /// ∫|θ_target − θ| dt over the hold, rad·s.
    pub iae_rad_s: f64,
    /// |mean error| over the last [`STEADY_WINDOW_S`], rad.
    pub steady_state_error_rad: f64,
}

/// Metrics of the response `q_rad` sampled every `dt_s` from the step on, for a step from
/// `from_rad` to `to_rad`. Needs at least two samples and a step of non-zero size.
pub fn step_metrics(dt_s: f64, from_rad: f64, to_rad: f64, q_rad: &[f64]) -> Option<StepMetrics> {
    let size = to_rad - from_rad;
    if q_rad.len() < 2 || size == 0.0 || dt_s.is_nan() || dt_s <= 0.0 {
        return None;
    }
    let dir = size.signum();
    let frac = |q: f64| (q - from_rad) / size;
    let t10 = q_rad.iter().position(|&q| frac(q) >= 0.1);
    let t90 = q_rad.iter().position(|&q| frac(q) >= 0.9);
    let rise_time_s = match (t10, t90) {
        (Some(a), Some(b)) => Some((b.saturating_sub(a)) as f64 * dt_s),
        _ => None,
    };
    let peak = q_rad
        .iter()
        .map(|&q| (q - to_rad) * dir)
        .fold(0.0f64, f64::max);
    let overshoot_pct = 100.0 * peak / size.abs();
    let band = SETTLING_BAND * size.abs();
    let last_out = q_rad.iter().rposition(|&q| (q - to_rad).abs() > band);
    let settling_time_s = match last_out {
        None => Some(0.0),
        Some(k) if k + 1 < q_rad.len() => Some((k + 1) as f64 * dt_s),
        Some(_) => None,
    };
    let iae_rad_s = q_rad.iter().map(|&q| (to_rad - q).abs()).sum::<f64>() * dt_s;
    let window = ((STEADY_WINDOW_S / dt_s).round() as usize).clamp(1, q_rad.len());
    let tail = &q_rad[q_rad.len() - window..];
    let steady_state_error_rad =
        (tail.iter().map(|&q| to_rad - q).sum::<f64>() / window as f64).abs();
    Some(StepMetrics {
        rise_time_s,
        overshoot_pct,
        settling_time_s,
        iae_rad_s,
        steady_state_error_rad,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_response() {
        // θ(t) = 1 − e^{−t/τ}: rise 10-90 % = τ ln 9, 2 % settling = τ ln 50, IAE = τ, no overshoot.
        let (dt, tau) = (1e-4, 0.1);
        let q: Vec<f64> = (0..20_000)
            .map(|k| 1.0 - (-(k as f64) * dt / tau).exp())
            .collect();
        let m = step_metrics(dt, 0.0, 1.0, &q).unwrap();
        assert!((m.rise_time_s.unwrap() - tau * 9f64.ln()).abs() < 2e-4);
        assert!((m.settling_time_s.unwrap() - tau * 50f64.ln()).abs() < 2e-4);
        assert!((m.iae_rad_s - tau).abs() < 1e-3);
        assert_eq!(m.overshoot_pct, 0.0);
        assert!(m.steady_state_error_rad < 1e-6);
    }

    #[test]
    fn downward_step_with_overshoot_and_no_settling() {
        let q = [0.0, -0.5, -1.2, -1.1, -1.0, -1.0, -0.9];
        let m = step_metrics(1.0, 0.0, -1.0, &q).unwrap();
        assert!((m.overshoot_pct - 20.0).abs() < 1e-9);
        assert_eq!(m.settling_time_s, None);
        assert_eq!(m.rise_time_s, Some(1.0));
        assert!(step_metrics(1.0, 0.0, 0.0, &q).is_none());
    }
}
