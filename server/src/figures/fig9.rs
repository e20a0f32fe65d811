//! Fig. 9: joint 1's angle and its load-dependent limit along a motion in which the arm leans
//! further: q(s) = s·(1, ½, ½, ½, ½, ½)·25°. As the centre of mass moves away from the rest
//! position, joint 1 must hold more torque and its limit q_max,1(q) shrinks; where the angle
//! crosses the limit the lean is no longer holdable with the torque reserve.

use std::path::Path;

use plotters::style::BLACK;
use pneumarm::config::ArmConfig;
use pneumarm::limits::LoadLimits;
use pneumarm::limits::figure_data::{joint1_along, lean_motion};

use super::{ALERT, LinePlot, PALETTE, Series};

/// Joint 1's final angle, deg.
pub const LEAN_DEG: f64 = 25.0;

/// The plot along the lean.
pub fn plot(cfg: &ArmConfig) -> anyhow::Result<LinePlot> {
    let limits = LoadLimits::from_config(cfg)?;
    let chain = cfg.chain()?;
    let shape: Vec<f64> = (0..cfg.n())
        .map(|i| if i == 0 { 1.0 } else { 0.5 })
        .collect();
    let path = lean_motion(&shape, LEAN_DEG.to_radians(), 101);
    let samples = joint1_along(&limits, &chain, &path)?;
    let pts = |f: &dyn Fn(&pneumarm::limits::figure_data::MotionSample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.progress, f(s))).collect()
    };
    let mut series = vec![
        Series::solid("q1", pts(&|s| s.q1_rad.to_degrees()), PALETTE[0]),
        Series::dashed("±q_max,1(q)", pts(&|s| s.qmax1_rad.to_degrees()), BLACK),
        Series::dashed("", pts(&|s| -s.qmax1_rad.to_degrees()), BLACK),
    ];
    let over: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.q1_rad.abs() >= s.qmax1_rad)
        .map(|s| (s.progress, s.q1_rad.to_degrees()))
        .collect();
    if !over.is_empty() {
        series.push(Series::solid("q1 beyond its limit", over, ALERT));
    }
    let fixed = cfg.qmax_rad()[0].to_degrees();
    let mut s = Series::dashed(
        format!("fixed design limit {fixed:.0}°"),
        vec![(0.0, fixed), (1.0, fixed)],
        PALETTE[7],
    );
    s.width = 1;
    series.push(s);
    Ok(LinePlot {
        title: "Fig. 9: joint 1 and its load-dependent limit as the arm leans".into(),
        x_label: format!("progress of the lean q = s·(1, ½, …)·{LEAN_DEG}°"),
        y_label: "angle (deg)".into(),
        series,
        x_range: Some((0.0, 1.0)),
        y_range: Some((-1.15 * fixed, 1.15 * fixed)),
        legend_at: super::LegendAt::LowerRight,
    })
}

/// Computes and draws Fig. 9 to `out`.
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg)?.render_svg(out, (900, 560))
}
