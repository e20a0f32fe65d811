//! Fig. 7: at joint 1's angle θ, the torque each muscle gives against its pressure: the
//! characteristic surface cut at θ for muscle 1 (τ_θ(P)) and at −θ for its antagonist (τ_−θ(P)).
//! Every pair with τ_θ(P_1) − τ_−θ(P_2) = τ_req holds the joint; the marked one needs the least
//! pressure (the antagonist at its floor), and its torques, projected onto the torque axis, are
//! what the limits are judged by. A second pair (antagonist 1 bar higher) shows the cost of more.

use std::path::Path;

use plotters::style::RGBColor;
use pneumarm::config::ArmConfig;
use pneumarm::limits::figure_data::pressure_segments;

use super::fig8::joint1_at_pose;
use super::{ALERT, LegendAt, LinePlot, PALETTE, Series};

/// How much higher the antagonist of the second pair is, Pa.
const OTHER_PAIR_EXTRA_PA: f64 = 1e5;

/// The grey of the second pair.
const OTHER_GREY: RGBColor = RGBColor(120, 120, 120);

/// The plot for joint 1 at Fig. 8's pose.
pub fn plot(cfg: &ArmConfig) -> anyhow::Result<LinePlot> {
    let (limits, q, tau) = joint1_at_pose(cfg)?;
    let surface = limits.surface(0);
    let fig = pressure_segments(surface, q[0], tau, 241)?;
    let bar = |p: f64| p / 1e5;
    let line = |l: &[[f64; 2]]| l.iter().map(|p| (bar(p[0]), p[1])).collect::<Vec<_>>();
    let theta_deg = q[0].to_degrees();
    let mut series = vec![
        Series::solid(
            format!("muscle 1: τ_θ(P) = Φ({theta_deg:.0}°, P)"),
            line(&fig.muscle1),
            PALETTE[1],
        ),
        Series::solid(
            format!("muscle 2: τ_−θ(P) = Φ(−{theta_deg:.0}°, P)"),
            line(&fig.muscle2),
            PALETTE[3],
        ),
    ];
    let marked: Vec<(f64, f64)> = (0..2)
        .map(|i| (bar(fig.pair_pa[i]), fig.pair_nm[i]))
        .collect();
    series.push(Series::dots(
        format!(
            "least pressure: P_1 = {:.2}, P_2 = {:.2} bar; τ_θ − τ_−θ = τ_req = {tau:.2} N·m",
            bar(fig.pair_pa[0]),
            bar(fig.pair_pa[1]),
        ),
        marked.clone(),
        ALERT,
    ));
    // The marked torques projected onto the torque axis.
    for (k, (p, t)) in marked.iter().enumerate() {
        let label = if k == 0 { "their torques" } else { "" };
        let mut s = Series::dashed(label, vec![(0.0, *t), (*p, *t)], ALERT);
        s.width = 1;
        series.push(s);
    }
    if let Some(other) =
        fig.pair_with_antagonist_at(surface, fig.pair_pa[fig.antagonist] + OTHER_PAIR_EXTRA_PA)
    {
        let torques = surface.joint().muscle_torques_nm(fig.theta_rad, other);
        series.push(Series::dots(
            format!(
                "another pair: P_1 = {:.2}, P_2 = {:.2} bar (same τ_req)",
                bar(other[0]),
                bar(other[1]),
            ),
            (0..2).map(|i| (bar(other[i]), torques[i])).collect(),
            OTHER_GREY,
        ));
    }
    let p_max_bar = bar(surface.joint().muscle().p_max_pa());
    Ok(LinePlot {
        title: format!(
            "Fig. 7: torques over pressure at θ = {theta_deg:.0}° (joint 1), the least-pressure pair"
        ),
        x_label: "pressure P (bar)".into(),
        y_label: "torque (N·m)".into(),
        series,
        x_range: Some((0.0, p_max_bar)),
        y_range: None,
        legend_at: LegendAt::UpperLeft,
    })
}

/// Computes and draws Fig. 7 to `out`.
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg)?.render_svg(out, (900, 560))
}
