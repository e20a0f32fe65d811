//! `pneumarm step-test`: runs a suite of joint steps on the simulated arm with one or all of the
//! controllers and reports rise time, overshoot, settling time, IAE and steady-state error.

use std::io::Write;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use pneumarm::config::sim::ValvePreset;
use pneumarm::control::proposed::Features;
use pneumarm::protocol::ControllerKind;
use serde_json::json;

use crate::cli::error::CliError;
use crate::lab::bench::machine::{machine_load, process_cpu_s};
use crate::lab::experiments::plants::{Batch, Distribution, run_plants};
use crate::lab::experiments::{
    DEFAULT_SUITE_JSON, RunOptions, StepOutcome, Suite, Summary, run_suite, summarise,
};

/// Which controllers to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// The proposed controller.
    Proposed,
    /// The paper's controller (Fig. 10).
    Paper,
    /// The biased complementary PI with per-joint gains.
    Baseline,
    /// All three: proposed, paper, baseline.
    All,
}

/// Valve preset of the simulated plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Valves {
    /// Fast valves (≈ 10 ms lag, 15-18 ms dead time).
    Fast,
    /// The measured slow rig (44/96 ms dead time, 50/84 ms lag).
    Slow,
}

impl From<Valves> for ValvePreset {
    fn from(v: Valves) -> Self {
        match v {
            Valves::Fast => ValvePreset::Fast,
            Valves::Slow => ValvePreset::Slow,
        }
    }
}

/// A part of the proposed controller that can be switched off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Part {
    /// Feed-forward pressures (off: bias p_max/2).
    Feedforward,
    /// Gain schedule (off: fixed slopes of the unloaded arm).
    Schedule,
    /// Delay compensation (off: no Smith predictor).
    Delay,
    /// Hysteresis compensation (off: no inverse of the muscles' pressure hysteresis).
    Hysteresis,
}

/// Arguments of `pneumarm step-test`.
#[derive(Debug, Args)]
pub struct StepTestArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Controller(s) to run.
    #[arg(long, value_enum, default_value = "all")]
    pub controller: Which,
    /// Suite of steps (JSON: {"steps":[{"joint":1,"from_deg":0,"to_deg":10,"pose_deg":[..],"hold_s":3}]});
    /// default: assets/step_suite.json.
    #[arg(long, value_name = "FILE.json")]
    pub suite: Option<PathBuf>,
    /// Valve preset of the simulated plant.
    #[arg(long, value_enum, default_value = "fast")]
    pub valves: Valves,
    /// Parts of the proposed controller to switch off, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub disable: Vec<Part>,
    /// Base seed of the sensor noise (step k uses seed + k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write the time series as CSV (t_s,step,controller,joint,q_ref_rad,q_rad,p1_pa,p2_pa).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Also run every controller on N plants drawn from `[sim.uncertainty]` (at least 1).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub plants: Option<u32>,
    /// Seed of the first drawn plant: plant i uses seed S + i.
    #[arg(long, value_name = "S", default_value_t = 1000)]
    pub plant_seed: u64,
}

/// Turns `--disable` into the feature switches.
pub fn features(disable: &[Part]) -> Features {
    Features {
        feedforward: !disable.contains(&Part::Feedforward),
        schedule: !disable.contains(&Part::Schedule),
        delay: !disable.contains(&Part::Delay),
        hysteresis: !disable.contains(&Part::Hysteresis),
    }
}

/// Reads `--suite` (or the default suite) for an arm of `n` joints.
pub fn load_suite(path: Option<&std::path::Path>, n: usize) -> Result<Suite, CliError> {
    match path {
        None => Suite::from_json(DEFAULT_SUITE_JSON, n)
            .map_err(|e| CliError::Failed(anyhow::anyhow!("built-in suite: {e}"))),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?;
            Suite::from_json(&text, n).map_err(|e| CliError::usage(format!("{}: {e}", p.display())))
        }
    }
}

pub(super) fn kinds(which: Which) -> Vec<ControllerKind> {
    match which {
        Which::Proposed => vec![ControllerKind::Proposed],
        Which::Paper => vec![ControllerKind::Paper],
        Which::Baseline => vec![ControllerKind::Baseline],
        Which::All => ControllerKind::ALL.to_vec(),
    }
}

/// The name a controller has in reports.
pub fn name(kind: ControllerKind) -> &'static str {
    kind.name()
}

/// Runs `pneumarm step-test`.
///
/// One piece: the command's body in the order it prints: every step of the suite per controller
/// (rows, CSV, summary), then the batch over drawn plants, then the JSON.
pub fn run(args: &StepTestArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    let suite = load_suite(args.suite.as_deref(), cfg.n())?;
    let mut csv = match &args.out {
        Some(p) => {
            let f = std::fs::File::create(p)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "t_s,step,controller,joint,q_ref_rad,q_rad,p1_pa,p2_pa")
                .map_err(anyhow::Error::from)?;
            Some(w)
        }
        None => None,
    };
    let opts = RunOptions {
        valves: args.valves.into(),
        features: features(&args.disable),
        seed: args.seed,
        record: csv.is_some(),
        plant: None,
    };
    let mut reports = Vec::new();
    let mut summaries: Vec<(ControllerKind, Summary)> = Vec::new();
    for kind in kinds(args.controller) {
        let outcomes = run_suite(&cfg, kind, None, &suite, &opts).map_err(anyhow::Error::from)?;
        let summary = summarise(&suite, &outcomes);
        if let Some(w) = csv.as_mut() {
            for (k, (spec, o)) in suite.steps.iter().zip(&outcomes).enumerate() {
                if let StepOutcome::Ran { trace, .. } = o {
                    for s in trace {
                        writeln!(
                            w,
                            "{:.4},{},{},{},{:.6},{:.6},{:.0},{:.0}",
                            s.t_s,
                            k + 1,
                            name(kind),
                            spec.joint,
                            s.q_ref_rad,
                            s.q_rad,
                            s.pressure_pa[0],
                            s.pressure_pa[1]
                        )
                        .map_err(anyhow::Error::from)?;
                    }
                }
            }
        }
        let steps: Vec<_> = suite
            .steps
            .iter()
            .zip(&outcomes)
            .map(|(spec, o)| match o {
                StepOutcome::Ran { metrics: m, .. } => json!({
                    "joint": spec.joint, "from_deg": spec.from_deg, "to_deg": spec.to_deg,
                    "rise_time_s": m.rise_time_s, "overshoot_pct": m.overshoot_pct,
                    "settling_time_s": m.settling_time_s, "iae_rad_s": m.iae_rad_s,
                    "steady_state_error_rad": m.steady_state_error_rad,
                }),
                StepOutcome::Refused { reason } => json!({
                    "joint": spec.joint, "from_deg": spec.from_deg, "to_deg": spec.to_deg,
                    "refused": reason,
                }),
            })
            .collect();
        reports.push(json!({
            "name": name(kind),
            "steps": steps,
            "summary": {
                "iae_rad_s": summary.iae_rad_s,
                "settling_time_s": summary.settling_time_s,
                "overshoot_pct": summary.overshoot_pct,
                "failures": summary.failures,
                "unsettled": summary.failures,
                "falls": summary.falls,
                "refused": summary.refused,
            },
        }));
        summaries.push((kind, summary));
        if !args.json {
            print_table(kind, &suite, &outcomes, &summary);
        }
    }
    if let Some(mut w) = csv {
        w.flush().map_err(anyhow::Error::from)?;
    }
    let kinds = kinds(args.controller);
    let batch = match args.plants {
        Some(n) => Some(run_batch(
            &cfg,
            &kinds,
            &suite,
            &opts,
            n as usize,
            args.plant_seed,
        )?),
        None => None,
    };
    if let Some(dists) = &batch {
        for (report, d) in reports.iter_mut().zip(dists) {
            report["median_iae_rad_s"] = json!(d.median_iae_rad_s);
            report["plants"] = json!(
                d.plants
                    .iter()
                    .map(|p| json!({ "seed": p.seed, "summary": p }))
                    .collect::<Vec<_>>()
            );
            report["summary_worst"] = json!(d.worst);
            report["unsettled_total"] = json!(d.unsettled_total);
            report["falls_total"] = json!(d.falls_total);
        }
        if !args.json {
            print_distributions(&kinds, dists);
        }
    }
    if args.json {
        let doc = json!({ "controllers": reports });
        println!(
            "{}",
            serde_json::to_string_pretty(&doc).map_err(anyhow::Error::from)?
        );
    } else if let [(_, p), (_, b)] = summaries.as_slice() {
        println!(
            "proposed / baseline: IAE × {:.3}, settling {:.3} s vs {:.3} s, overshoot {:.2} % vs {:.2} %, failures {} vs {}",
            p.iae_rad_s / b.iae_rad_s,
            p.settling_time_s,
            b.settling_time_s,
            p.overshoot_pct,
            b.overshoot_pct,
            p.failures,
            b.failures
        );
    }
    Ok(())
}

/// Runs the drawn plants on every core, with progress on stderr and the batch's wall time, CPU
/// time and load average after it.
fn run_batch(
    cfg: &pneumarm::config::ArmConfig,
    kinds: &[ControllerKind],
    suite: &Suite,
    opts: &RunOptions,
    plants: usize,
    seed0: u64,
) -> Result<Vec<Distribution>, CliError> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let load_before = machine_load();
    let cpu0 = process_cpu_s();
    let t0 = std::time::Instant::now();
    let progress = |done: usize, total: usize| {
        eprintln!(
            "plants: {done}/{total} done ({:.1} s)",
            t0.elapsed().as_secs_f64()
        );
    };
    let batch = Batch {
        plants,
        seed0,
        workers,
    };
    let dists =
        run_plants(cfg, kinds, suite, opts, batch, &progress).map_err(anyhow::Error::from)?;
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) => format!(
            "CPU {:.1} s (wall/CPU {:.2})",
            b - a,
            wall_s / (b - a).max(1e-9)
        ),
        _ => "CPU time unknown (no /proc/self/stat)".into(),
    };
    eprintln!(
        "batch: {plants} plants (seeds {seed0}..{}), {} controller(s), {} steps, {workers} workers: wall {wall_s:.1} s, {cpu}; before: {load_before}, after: {}",
        seed0 + plants as u64 - 1,
        kinds.len(),
        suite.steps.len(),
        machine_load()
    );
    Ok(dists)
}

fn print_distributions(kinds: &[ControllerKind], dists: &[Distribution]) {
    println!("== drawn plants ([sim.uncertainty])");
    println!(
        "{:>10} {:>7} {:>12} {:>12} {:>11} {:>12} {:>10} {:>10}",
        "controller",
        "plants",
        "median IAE",
        "worst IAE",
        "(seed)",
        "worst settle",
        "unsettled",
        "falls"
    );
    for (kind, d) in kinds.iter().zip(dists) {
        println!(
            "{:>10} {:>7} {:>12.4} {:>12.4} {:>11} {:>12.3} {:>10} {:>10}",
            name(*kind),
            d.plants.len(),
            d.median_iae_rad_s,
            d.worst.iae_rad_s,
            d.worst_iae_seed,
            d.worst.settling_time_s,
            d.unsettled_total,
            d.falls_total
        );
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "never".into(), |x| format!("{x:.3}"))
}

fn print_table(kind: ControllerKind, suite: &Suite, outcomes: &[StepOutcome], s: &Summary) {
    println!("== {}", name(kind));
    println!(
        "{:>4} {:>5} {:>8} {:>8} {:>9} {:>10} {:>10} {:>10} {:>10}",
        "step", "joint", "from°", "to°", "rise s", "overshoot%", "settle s", "IAE rad·s", "ess rad"
    );
    for (k, (spec, o)) in suite.steps.iter().zip(outcomes).enumerate() {
        match o {
            StepOutcome::Ran { metrics: m, .. } => println!(
                "{:>4} {:>5} {:>8.2} {:>8.2} {:>9} {:>10.2} {:>10} {:>10.5} {:>10.2e}",
                k + 1,
                spec.joint,
                spec.from_deg,
                spec.to_deg,
                opt(m.rise_time_s),
                m.overshoot_pct,
                opt(m.settling_time_s),
                m.iae_rad_s,
                m.steady_state_error_rad
            ),
            StepOutcome::Refused { reason } => println!(
                "{:>4} {:>5} {:>8.2} {:>8.2} refused: {reason}",
                k + 1,
                spec.joint,
                spec.from_deg,
                spec.to_deg
            ),
        }
    }
    println!(
        "summary: IAE {:.5} rad·s, mean settling {:.3} s, mean overshoot {:.2} %, {} not settled, {} falls, {} refused",
        s.iae_rad_s, s.settling_time_s, s.overshoot_pct, s.failures, s.falls, s.refused
    );
}
