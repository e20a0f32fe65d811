//! Fig. 8: the working area of an actuated joint in the torque-angle plane and the limit it gives.
//! For every angle the pair can hold any net torque between τ_min(θ) (muscle 2 at p_max, muscle 1
//! at its floor) and τ_max(θ); a required torque τ_req (± the reserve) is holdable where its line
//! runs inside that band, which gives θ_lo and θ_hi (dot-dash) and the symmetric q_max (blue).

use std::path::Path;

use plotters::style::{BLACK, RGBColor};
use pneumarm::config::ArmConfig;
use pneumarm::limits::LoadLimits;
use pneumarm::limits::figure_data::working_area;

use super::{ALERT, LinePlot, PALETTE, Series};

/// The pose whose joint-1 torque the limits are drawn for: leaning 20° at the base, 10° above.
pub const POSE_DEG: [f64; 6] = [20.0, 10.0, 10.0, 10.0, 10.0, 10.0];

/// The blue of the paper's limit line.
const LIMIT_BLUE: RGBColor = RGBColor(31, 70, 200);

/// The arm's limits, [`POSE_DEG`] (the first `n` entries, zeros beyond; rad) and the torque
/// joint 1 must hold there, N·m.
pub fn joint1_at_pose(cfg: &ArmConfig) -> anyhow::Result<(LoadLimits, Vec<f64>, f64)> {
    let limits = LoadLimits::from_config(cfg)?;
    let chain = cfg.chain()?;
    let q: Vec<f64> = (0..cfg.n())
        .map(|i| POSE_DEG.get(i).copied().unwrap_or(0.0).to_radians())
        .collect();
    let tau = limits.torques_nm(&chain, &q)?[0];
    Ok((limits, q, tau))
}

/// The plot for joint 1 at [`POSE_DEG`].
///
/// One piece: the figure's data, series by series, as the paper's Fig. 8 draws them.
pub fn plot(cfg: &ArmConfig) -> anyhow::Result<LinePlot> {
    let (limits, _, tau) = joint1_at_pose(cfg)?;
    let fig = working_area(&limits, 0, tau, 241);
    let deg: Vec<f64> = fig.theta_rad.iter().map(|t| t.to_degrees()).collect();
    let line = |values: &[[f64; 2]], k: usize, sign: f64| -> Vec<(f64, f64)> {
        deg.iter()
            .zip(values)
            .filter(|(_, v)| v[k].is_finite())
            .map(|(x, v)| (*x, sign * v[k]))
            .collect()
    };
    let mut series = vec![
        Series::solid(
            "τ_max(θ): muscle 1 at p_max",
            line(&fig.net_nm, 1, 1.0),
            BLACK,
        ),
        Series::solid(
            "τ_min(θ): muscle 2 at p_max",
            line(&fig.net_nm, 0, 1.0),
            BLACK,
        ),
        Series::dashed(
            "muscle 1 alone, floor .. p_max",
            line(&fig.muscle1_nm, 1, 1.0),
            PALETTE[1],
        ),
        Series::dashed("", line(&fig.muscle1_nm, 0, 1.0), PALETTE[1]),
        Series::dashed(
            "muscle 2 alone (−Φ), floor .. p_max",
            line(&fig.muscle2_nm, 1, -1.0),
            PALETTE[3],
        ),
        Series::dashed("", line(&fig.muscle2_nm, 0, -1.0), PALETTE[3]),
    ];
    let (x0, x1) = (deg[0], deg[deg.len() - 1]);
    series.push(Series::solid(
        format!(
            "τ_req = {tau:.2} N·m (joint 1 at {}°, {}°, ...)",
            POSE_DEG[0], POSE_DEG[1]
        ),
        vec![(x0, tau), (x1, tau)],
        ALERT,
    ));
    for r in [fig.reserve_nm, -fig.reserve_nm] {
        let mut s = Series::dashed("", vec![(x0, tau + r), (x1, tau + r)], ALERT);
        s.width = 1;
        series.push(s);
    }
    let (y0, y1) = (
        -1.15 * fig.net_nm.iter().map(|v| v[1]).fold(0.0, f64::max),
        1.15 * fig.net_nm.iter().map(|v| v[1]).fold(0.0, f64::max),
    );
    if let Ok((lo, hi)) = fig.limit_rad {
        for (k, t) in [lo, hi].into_iter().enumerate() {
            let label = if k == 0 { "θ_lo, θ_hi" } else { "" };
            let mut s = Series::dashed(
                label,
                vec![(t.to_degrees(), y0), (t.to_degrees(), y1)],
                BLACK,
            );
            s.width = 1;
            series.push(s);
        }
        let qmax = (-lo).min(hi).to_degrees();
        for (k, t) in [-qmax, qmax].into_iter().enumerate() {
            let label = if k == 0 {
                format!("±q_max = {qmax:.1}°")
            } else {
                String::new()
            };
            series.push(Series::solid(label, vec![(t, y0), (t, y1)], LIMIT_BLUE));
        }
    }
    Ok(LinePlot {
        title: "Fig. 8: working area of joint 1 in the torque-angle plane, derived limit".into(),
        x_label: "joint angle θ (deg)".into(),
        y_label: "torque (N·m)".into(),
        series,
        x_range: Some((x0, x1)),
        y_range: Some((y0, y1)),
        legend_at: super::LegendAt::LowerLeft,
    })
}

/// Computes and draws Fig. 8 to `out`.
pub fn render(cfg: &ArmConfig, out: &Path) -> anyhow::Result<()> {
    plot(cfg)?.render_svg(out, (900, 600))
}
