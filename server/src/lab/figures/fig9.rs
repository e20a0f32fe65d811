//! Fig. 9: the complete algorithm for joint 1 — continuation IK with the load-dependent limits
//! (eq. 18) on targets at 0.55 m from the base that lean further and further from the vertical.
//! As the arm's centre of mass moves away from its rest position joint 1 must hold more torque,
//! its angle grows and its limit q_max,1(q) shrinks; every returned q is self-consistent.

use std::path::Path;

use plotters::style::BLACK;
use pneumarm::config::ArmConfig;
use pneumarm::ik::adaptive::{AdaptiveOptions, solve_adaptive};
use pneumarm::ik::limit_fn::ArmLimits;
use pneumarm::limits::LoadLimits;
use pneumarm::limits::figure_data::joint1_along;

use super::{ALERT, LinePlot, PALETTE, Series};

/// Distance of the targets from the base, m.
pub const TARGET_RADIUS_M: f64 = 0.55;
/// Lean of the targets from the vertical, deg: first, last, step.
pub const LEAN_DEG: (f64, f64, f64) = (10.0, 62.0, 1.0);

/// The figure's data: target lean (deg), joint 1's angle and limit (deg) at each solved target.
pub struct Fig9Data {
    /// (lean, q1, q_max,1) per solved target, deg.
    pub rows: Vec<[f64; 3]>,
    /// Leans (deg) at which no self-consistent solution exists.
    pub failed_deg: Vec<f64>,
}

/// Solves every target with the adaptive IK on the config's arm.
pub fn compute(cfg: &ArmConfig) -> anyhow::Result<Fig9Data> {
    let limits = LoadLimits::from_config(cfg)?;
    let chain = cfg.chain()?;
    let limit_fn = ArmLimits {
        limits: &limits,
        chain: &chain,
    };
    let (first, last, step) = LEAN_DEG;
    let mut leans = Vec::new();
    let mut path = Vec::new();
    let mut failed_deg = Vec::new();
    let count = ((last - first) / step).round() as usize;
    for k in 0..=count {
        let lean = first + step * k as f64;
        let polar = chain.base_rad() - lean.to_radians();
        let target = [TARGET_RADIUS_M * polar.cos(), TARGET_RADIUS_M * polar.sin()];
        match solve_adaptive(&chain, &limit_fn, target, &AdaptiveOptions::default()) {
            Ok(s) => {
                leans.push(lean);
                path.push(s.solution.q_rad.to_vec());
            }
            Err(_) => failed_deg.push(lean),
        }
    }
    let samples = joint1_along(&limits, &chain, &path)?;
    let rows = leans
        .iter()
        .zip(&samples)
        .map(|(l, s)| [*l, s.q1_rad.to_degrees(), s.qmax1_rad.to_degrees()])
        .collect();
    Ok(Fig9Data { rows, failed_deg })
}

/// The plot of [`Fig9Data`].
pub fn plot(cfg: &ArmConfig, d: &Fig9Data) -> LinePlot {
    let col = |k: usize, sign: f64| -> Vec<(f64, f64)> {
        d.rows.iter().map(|r| (r[0], sign * r[k])).collect()
    };
    let mut series = vec![
        Series::solid("q1 (adaptive IK)", col(1, 1.0), PALETTE[0]),
        Series::dashed("±q_max,1(q) at the solution", col(2, 1.0), BLACK),
        Series::dashed("", col(2, -1.0), BLACK),
    ];
    let fixed = cfg.qmax_rad()[0].to_degrees();
    let (x0, x1) = (LEAN_DEG.0, LEAN_DEG.1);
    for sign in [-1.0, 1.0] {
        let label = if sign < 0.0 {
            format!("fixed design limit ±{fixed:.0}°")
        } else {
            String::new()
        };
        let mut s = Series::dashed(
            label,
            vec![(x0, sign * fixed), (x1, sign * fixed)],
            PALETTE[7],
        );
        s.width = 1;
        series.push(s);
    }
    if !d.failed_deg.is_empty() {
        series.push(Series::solid(
            format!(
                "no self-consistent solution ({} targets)",
                d.failed_deg.len()
            ),
            d.failed_deg.iter().map(|l| (*l, 0.0)).collect(),
            ALERT,
        ));
    }
    LinePlot {
        title: format!(
            "Fig. 9: joint 1 and its limit, continuation IK, targets {TARGET_RADIUS_M} m out"
        ),
        x_label: "lean of the target from the vertical (deg)".into(),
        y_label: "angle (deg)".into(),
        series,
        x_range: Some((x0, x1)),
        y_range: Some((-1.15 * fixed, 1.15 * fixed)),
        legend_at: super::LegendAt::UpperRight,
    }
}

/// Computes and draws Fig. 9 to `out`.
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg, &compute(cfg)?).render_svg(out, (900, 560))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The "done when", on the complete algorithm: along the leaning targets joint 1's
    /// angle grows while its limit shrinks, and every solution stays inside its own limit.
    #[test]
    fn limit_shrinks_while_joint_1_leans() {
        let cfg = ArmConfig::builtin().unwrap();
        let d = compute(&cfg).unwrap();
        assert!(d.rows.len() > 40, "{} solved", d.rows.len());
        // From where joint 1 starts to lean the same way as the target (q1 < 0) on.
        let leaning: Vec<&[f64; 3]> = d.rows.iter().filter(|r| r[1] < 0.0).collect();
        assert!(leaning.len() > 10);
        for w in leaning.windows(2) {
            assert!(w[1][1] < w[0][1], "q1 grows in magnitude: {:?}", w);
            assert!(w[1][2] < w[0][2], "the limit shrinks: {:?}", w);
        }
        assert!(d.rows.iter().all(|r| r[1].abs() < r[2]));
    }
}
