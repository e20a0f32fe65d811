//! Fig. 4: joint angles along `tests/data/path.csv`, unweighted qᵀq (solid) against the barrier
//! of eq. 1 (dashed), with the ±q_max lines. Joints that leave the limits under qᵀq are red.

use std::path::Path;

use anyhow::Context;
use plotters::style::{BLACK, RGBColor};
use pneumarm::ik::path::PathSolver;
use pneumarm::ik::{Method, Options};
use pneumarm::kinematics::Chain;

use super::{ALERTS, LinePlot, PALETTE, Series};

/// The figure's data: path polar angle (deg) and q (deg) per point, for each method.
pub struct Fig4Data {
    /// Polar angle of each target about the base, degrees.
    pub polar_deg: Vec<f64>,
    /// Unweighted solution per point, degrees.
    pub unweighted_deg: Vec<Vec<f64>>,
    /// Barrier solution per point, degrees.
    pub barrier_deg: Vec<Vec<f64>>,
    /// The limit, degrees.
    pub qmax_deg: f64,
}

/// Solves the path of `data_dir/path.csv` (the chain of `tests/data`) with both costs.
pub fn compute(data_dir: &Path) -> anyhow::Result<Fig4Data> {
    let file = data_dir.join("path.csv");
    let targets = crate::cli::ik::read_targets(&file)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("reading {}", file.display()))?;
    let chain = Chain::new(&[0.1; 6], 0.0)?;
    let qmax_deg = 30.0f64;
    let qmax = [qmax_deg.to_radians(); 6];
    let solve = |method| -> anyhow::Result<Vec<Vec<f64>>> {
        let opts = Options {
            method,
            ..Options::default()
        };
        let mut path = PathSolver::new(&chain, &qmax, &[0.0; 6], &opts);
        targets
            .iter()
            .map(|t| {
                let p = path.next_point(*t);
                match p.attempt.error {
                    None => Ok(p
                        .attempt
                        .solution
                        .q_rad
                        .iter()
                        .map(|q| q.to_degrees())
                        .collect()),
                    Some(e) => Err(anyhow::anyhow!("path point ({}, {}): {e}", t[0], t[1])),
                }
            })
            .collect()
    };
    Ok(Fig4Data {
        polar_deg: targets
            .iter()
            .map(|t| t[1].atan2(t[0]).to_degrees())
            .collect(),
        unweighted_deg: solve(Method::Unweighted)?,
        barrier_deg: solve(Method::Barrier)?,
        qmax_deg,
    })
}

/// The plot of [`Fig4Data`].
pub fn plot(d: &Fig4Data) -> LinePlot {
    let n = d.barrier_deg.first().map_or(0, Vec::len);
    let joint = |rows: &[Vec<f64>], i: usize| -> Vec<(f64, f64)> {
        d.polar_deg
            .iter()
            .zip(rows)
            .map(|(x, q)| (*x, q[i]))
            .collect()
    };
    let mut series = Vec::new();
    let (mut next_color, mut next_alert) = (0, 0);
    for i in 0..n {
        let exceeds = d.unweighted_deg.iter().any(|q| q[i].abs() > d.qmax_deg);
        let color: RGBColor = if exceeds {
            next_alert += 1;
            ALERTS[(next_alert - 1) % ALERTS.len()]
        } else {
            next_color += 1;
            PALETTE[(next_color - 1) % PALETTE.len()]
        };
        series.push(Series::solid(
            format!("q{}", i + 1),
            joint(&d.unweighted_deg, i),
            color,
        ));
        series.push(Series::dashed("", joint(&d.barrier_deg, i), color));
    }
    let (x0, x1) = (
        d.polar_deg.iter().copied().fold(f64::INFINITY, f64::min),
        d.polar_deg
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    );
    for sign in [1.0, -1.0] {
        let label = if sign > 0.0 { "±q_max" } else { "" };
        let mut s = Series::dashed(
            label,
            vec![(x0, sign * d.qmax_deg), (x1, sign * d.qmax_deg)],
            BLACK,
        );
        s.width = 1;
        series.push(s);
    }
    series.push(Series::solid("qᵀq (solid)", Vec::new(), BLACK));
    series.push(Series::dashed("barrier, eq. 1 (dashed)", Vec::new(), BLACK));
    LinePlot {
        title: "Fig. 4: joint angles along the path, unweighted vs barrier".into(),
        x_label: "polar angle of the target about the base (deg)".into(),
        y_label: "joint angle (deg)".into(),
        series,
        x_range: Some((x0, x1)),
        y_range: Some((-1.35 * d.qmax_deg, 1.35 * d.qmax_deg)),
        ..LinePlot::default()
    }
}

/// Computes and draws Fig. 4 to `out`.
pub fn render(data_dir: &Path, out: &Path) -> anyhow::Result<()> {
    plot(&compute(data_dir)?).render_svg(out, (900, 560))
}
