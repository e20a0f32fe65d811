//! `pneumarm bench sim`: how much faster than real time the plant simulation runs (target
//! ≥ 100×, docs/design.md §7), alone and in closed loop with each controller, and the cost of one
//! controller step (it runs in the 500 Hz loop: µs, no allocation).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use pneumarm::control::baseline::BaselineController;
use pneumarm::control::proposed::ProposedController;
use pneumarm::control::{Controller, Reference};
use pneumarm::nominal::NominalModel;
use pneumarm::sim::{SimOptions, Simulator};

use crate::cli::error::CliError;

/// Arguments of `pneumarm bench sim`.
#[derive(Debug, Args)]
pub struct SimBenchArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
}

/// Runs `pneumarm bench sim`.
pub fn run(args: &SimBenchArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    if !(args.seconds.is_finite() && (1.0..=3600.0).contains(&args.seconds)) {
        return Err(CliError::usage(format!(
            "--seconds {}: must be in [1, 3600]",
            args.seconds
        )));
    }
    let model = NominalModel::from_config(&cfg).map_err(anyhow::Error::from)?;
    let dt = 1.0 / cfg.control.rate_hz;
    let steps = (args.seconds / dt).round() as usize;
    let n = cfg.n();
    let q_ref: Vec<f64> = (0..n).map(|i| if i == 0 { 0.1 } else { 0.05 }).collect();
    let reference = Reference {
        q_rad: q_ref.iter().copied().collect(),
    };
    println!(
        "bench sim: {} joints, sub-step {} ms, control at {} Hz, {} s simulated per run",
        n,
        1e3 * cfg.sim.substep_s,
        cfg.control.rate_hz,
        args.seconds
    );
    // The plant alone, with the set-points held.
    let mut sim = Simulator::with_model(&cfg, model.clone(), 1, SimOptions::from_config(&cfg.sim))
        .map_err(anyhow::Error::from)?;
    let cmd = sim.reset_to(&q_ref).map_err(anyhow::Error::from)?;
    let t0 = Instant::now();
    for _ in 0..steps {
        sim.step(dt, &cmd).map_err(anyhow::Error::from)?;
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "plant alone:           {:>8.1} × real time ({:.2} µs per {} ms step)",
        args.seconds / wall,
        1e6 * wall / steps as f64,
        1e3 * dt
    );
    let controllers: Vec<(&str, Box<dyn Controller>)> = vec![
        (
            "proposed",
            Box::new(ProposedController::new(
                model.clone(),
                &cfg.control,
                cfg.sim.timing(cfg.sim.valves),
            )),
        ),
        (
            "baseline",
            Box::new(BaselineController::new(model.clone(), &cfg.control)),
        ),
    ];
    for (name, mut ctrl) in controllers {
        let mut sim =
            Simulator::with_model(&cfg, model.clone(), 2, SimOptions::from_config(&cfg.sim))
                .map_err(anyhow::Error::from)?;
        let cmd0 = sim.reset_to(&vec![0.0; n]).map_err(anyhow::Error::from)?;
        ctrl.take_over(&sim.measurement(), &reference, &cmd0);
        let mut in_ctrl = 0.0;
        let t0 = Instant::now();
        for _ in 0..steps {
            let m = sim.measurement();
            let tc = Instant::now();
            let cmd = ctrl.step(dt, &m, &reference);
            in_ctrl += tc.elapsed().as_secs_f64();
            sim.step(dt, &cmd).map_err(anyhow::Error::from)?;
        }
        let wall = t0.elapsed().as_secs_f64();
        println!(
            "closed loop, {name}: {:>8.1} × real time; controller step {:.2} µs mean",
            args.seconds / wall,
            1e6 * in_ctrl / steps as f64
        );
    }
    Ok(())
}
