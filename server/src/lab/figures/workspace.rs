//! The reachable workspace (docs/limits.md, "The reachable workspace"): the region the tool
//! reaches with every joint inside its load-dependent limits, for payloads 0, half the largest
//! and the largest, with the disc of the arm's full reach for scale.

use std::path::Path;

use pneumarm::config::ArmConfig;
use pneumarm::limits::max_payload_kg;
use pneumarm::workspace::{WorkspaceOptions, for_arm};

use super::{LegendAt, LinePlot, PALETTE, Series};

/// The plot of the three regions.
pub fn plot(cfg: &ArmConfig) -> anyhow::Result<LinePlot> {
    let max_kg = max_payload_kg(cfg, 50.0);
    let reach_m = cfg.chain()?.reach_m();
    let mut series = Vec::new();
    let circle: Vec<(f64, f64)> = (0..=180)
        .map(|k| {
            let a = f64::from(k).to_radians();
            (reach_m * a.cos(), reach_m * a.sin())
        })
        .collect();
    series.push(Series::dashed(
        format!("full reach {reach_m:.2} m"),
        circle,
        PALETTE[7],
    ));
    for (k, kg) in [0.0, 0.5 * max_kg, max_kg].into_iter().enumerate() {
        let region = for_arm(cfg, kg, &WorkspaceOptions::default())?;
        for (j, ring) in region.polygons.iter().enumerate() {
            let label = if j == 0 {
                format!("payload {:.0} g: {:.4} m²", kg * 1e3, region.area_m2)
            } else {
                String::new()
            };
            let mut points: Vec<(f64, f64)> = ring.iter().map(|p| (p[0], p[1])).collect();
            points.extend(ring.first().map(|p| (p[0], p[1])));
            series.push(Series::solid(label, points, PALETTE[k]));
        }
    }
    Ok(LinePlot {
        title: "Reachable workspace inside the load-dependent limits".into(),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        series,
        x_range: Some((-reach_m * 1.05, reach_m * 1.05)),
        y_range: Some((0.0, reach_m * 1.05)),
        legend_at: LegendAt::LowerLeft,
    })
}

/// Computes and draws the figure to `out` (sized so a metre is as long on both axes).
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg)?.render_svg(out, (1000, 560))
}
