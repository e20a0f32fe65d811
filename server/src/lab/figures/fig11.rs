//! Fig. 11: joint 1's step responses for several reference steps, the three controllers
//! (proposed: thick; the paper's Fig. 10: thin; the biased complementary PI: dashed), on the
//! default simulated arm (the truth plant).

use std::path::Path;

use pneumarm::config::ArmConfig;
use pneumarm::config::sim::ValvePreset;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::ControllerKind;

use super::{LinePlot, PALETTE, Series};
use crate::lab::experiments::{RunOptions, StepOutcome, StepSpec, run_step};

/// The steps drawn: joint 1 from rest to these angles, deg.
pub const TARGETS_DEG: [f64; 3] = [5.0, 10.0, 20.0];
/// How long each response is drawn, s.
pub const HOLD_S: f64 = 2.0;

/// The plot for a valve preset.
pub fn plot(cfg: &ArmConfig, valves: ValvePreset) -> anyhow::Result<LinePlot> {
    let model = NominalModel::from_config(cfg)?;
    let opts = RunOptions {
        valves,
        features: Default::default(),
        seed: 11,
        record: true,
        plant: None,
    };
    let mut series = Vec::new();
    for (k, &to) in TARGETS_DEG.iter().enumerate() {
        let step = StepSpec {
            joint: 1,
            from_deg: 0.0,
            to_deg: to,
            pose_deg: vec![0.0; cfg.n()],
            hold_s: HOLD_S,
        };
        for kind in ControllerKind::ALL {
            let outcome = run_step(cfg, &model, kind, None, &step, opts.seed, &opts)?;
            let StepOutcome::Ran { trace, .. } = outcome else {
                continue;
            };
            let pts: Vec<(f64, f64)> = trace
                .iter()
                .filter(|s| s.t_s >= -0.2)
                .map(|s| (s.t_s, s.q_rad.to_degrees()))
                .collect();
            series.push(match kind {
                ControllerKind::Proposed => {
                    Series::solid(format!("proposed, {to:.0}°"), pts, PALETTE[k])
                }
                ControllerKind::Paper => {
                    let mut s = Series::solid(format!("paper, {to:.0}°"), pts, PALETTE[k]);
                    s.width = 1;
                    s
                }
                ControllerKind::Baseline => {
                    Series::dashed(format!("biased PI, {to:.0}°"), pts, PALETTE[k])
                }
            });
        }
        let mut r = Series::solid(
            "",
            vec![(-0.2, 0.0), (0.0, 0.0), (0.0, to), (HOLD_S, to)],
            PALETTE[7],
        );
        r.width = 1;
        series.push(r);
    }
    Ok(LinePlot {
        title: format!(
            "Fig. 11: joint 1 step responses ({} valves, default truth plant)",
            match valves {
                ValvePreset::Fast => "fast",
                ValvePreset::Slow => "slow",
            }
        ),
        x_label: "time since the step (s)".into(),
        y_label: "joint 1 angle (deg)".into(),
        series,
        x_range: Some((-0.2, HOLD_S)),
        y_range: None,
        legend_at: super::LegendAt::LowerRight,
    })
}

/// Computes and draws Fig. 11 to `out`.
pub fn render(cfg: &ArmConfig, valves: ValvePreset, out: &Path) -> anyhow::Result<()> {
    plot(cfg, valves)?.render_svg(out, (900, 560))
}
