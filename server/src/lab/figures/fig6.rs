//! Fig. 6: the characteristic surface Φ(θ, P) = F(P, κ(θ))·d(θ) of one muscle as a torque actuator,
//! drawn as isobars (torque against joint angle, one line per pressure) and restricted to the
//! muscle's working area: an isobar ends where the muscle goes slack (κ > κ_max(P)) or would be
//! over-stretched.

use std::path::Path;

use pneumarm::config::ArmConfig;
use pneumarm::limits::LoadLimits;
use pneumarm::limits::figure_data::surface_isobars;

use super::{LinePlot, PALETTE, Series};

/// Pressures of the isobars, bar.
const PRESSURES_BAR: [f64; 7] = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];

/// The plot of muscle 1 of joint 1 (all joints share the muscle and geometry).
pub fn plot(cfg: &ArmConfig) -> anyhow::Result<LinePlot> {
    let limits = LoadLimits::from_config(cfg)?;
    let surface = limits.surface(0);
    let p_max = surface.joint().muscle().p_max_pa();
    let pressures: Vec<f64> = PRESSURES_BAR
        .iter()
        .map(|b| b * 1e5)
        .filter(|p| *p <= p_max)
        .collect();
    let mut series = Vec::new();
    for (k, bar) in surface_isobars(surface, &pressures, 241).iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        for (j, piece) in bar.pieces.iter().enumerate() {
            let label = if j == 0 {
                format!("{:.1} bar", bar.pressure_pa / 1e5)
            } else {
                String::new()
            };
            let points = piece.iter().map(|p| (p[0].to_degrees(), p[1])).collect();
            series.push(Series::solid(label, points, color));
        }
    }
    let half = surface.half_range_rad().to_degrees();
    Ok(LinePlot {
        title: "Fig. 6: torque surface Φ(θ, P) of one muscle, isobars in its working area".into(),
        x_label: "joint angle θ (deg; muscle 1 contracts as θ grows)".into(),
        y_label: "torque Φ (N·m)".into(),
        series,
        x_range: Some((-half, half)),
        legend_at: super::LegendAt::UpperRight,
        ..LinePlot::default()
    })
}

/// Computes and draws Fig. 6 to `out`.
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg)?.render_svg(out, (900, 560))
}
