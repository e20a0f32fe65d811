//! `pneumarm tune`: tunes the three controllers by the same procedure (experiments::tune) on the
//! training steps and prints the `[control.baseline]` / `[control.paper]` / `[control.proposed]`
//! sections to keep in assets/arm.toml.

use std::path::PathBuf;

use super::step_test::{Valves, Which, kinds, name};
use crate::cli::error::CliError;
use crate::lab::experiments::tune::{DEFAULT_BUDGET, TrainingPlant, tune};
use crate::lab::experiments::{Gains, RunOptions, Suite, TUNING_SUITE_JSON};
use clap::{Args, ValueEnum};
use pneumarm::config::ArmConfig;

/// The plant structure(s) the training cost is summed over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Structure {
    /// The config's truth plant (`[sim.truth]`).
    Truth,
    /// The nominal model's own structure: force fit, play operators, dead time plus lag, no
    /// Stribeck friction (`[sim.truth]`'s parameters otherwise).
    Nominal,
    /// Both, the cost summed (one gain set for an arm of either kind).
    Both,
}

impl Structure {
    /// The arm configs of this choice for `cfg` (one per structure).
    fn plants(self, cfg: &ArmConfig) -> Vec<ArmConfig> {
        let nominal = || {
            let mut c = cfg.clone();
            c.sim.truth = c.sim.truth.nominal_structure();
            c
        };
        match self {
            Structure::Truth => vec![cfg.clone()],
            Structure::Nominal => vec![nominal()],
            Structure::Both => vec![cfg.clone(), nominal()],
        }
    }
}

/// Arguments of `pneumarm tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml. Its gains are the start.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Training steps; default: assets/tuning_steps.json (not the test suite).
    #[arg(long, value_name = "FILE.json")]
    pub suite: Option<PathBuf>,
    /// Valve preset of the plant during tuning.
    #[arg(long, value_enum, default_value = "fast")]
    pub valves: Valves,
    /// Cost evaluations per controller (the same for all; the baseline's for each joint).
    #[arg(long, default_value_t = DEFAULT_BUDGET)]
    pub budget: usize,
    /// Base seed of the sensor noise.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Controller(s) to tune (a second round of one of them from its first round's result).
    #[arg(long, value_enum, default_value = "all")]
    pub controller: Which,
    /// Plant structure(s) the training cost is summed over (the gains of assets/arm.toml are
    /// tuned on the truth plant; docs/control.md says why not on both).
    #[arg(long, value_enum, default_value = "truth")]
    pub structure: Structure,
    /// Train on N plants drawn from `[sim.uncertainty]` around each structure's plant instead
    /// of on the plant itself (0: the plant itself).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub plants: usize,
    /// Seed of the first drawn training plant (plant i uses S + i); keep the seeds apart from
    /// those of the figures (`step-test --plant-seed`, 1000 by default).
    #[arg(long, default_value_t = 2000, value_name = "S")]
    pub plant_seed: u64,
}

/// Runs `pneumarm tune`.
pub fn run(args: &TuneArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    let training = match &args.suite {
        Some(p) => super::step_test::load_suite(Some(p), cfg.n())?,
        None => Suite::from_json(TUNING_SUITE_JSON, cfg.n())
            .map_err(|e| CliError::Failed(anyhow::anyhow!("built-in training set: {e}")))?,
    };
    if !(4..=10_000).contains(&args.budget) {
        return Err(CliError::usage(format!(
            "--budget {}: must be in 4..=10000",
            args.budget
        )));
    }
    let opts = RunOptions {
        valves: args.valves.into(),
        features: Default::default(),
        seed: args.seed,
        record: false,
        plant: None,
    };
    let mut out = String::new();
    let prefix = match opts.valves {
        pneumarm::config::sim::ValvePreset::Fast => "",
        pneumarm::config::sim::ValvePreset::Slow => "slow.",
    };
    if args.plants > 100 {
        return Err(CliError::usage(format!(
            "--plants {}: must be in 0..=100",
            args.plants
        )));
    }
    let plants: Vec<TrainingPlant> = args
        .structure
        .plants(&cfg)
        .into_iter()
        .flat_map(|c| match args.plants {
            0 => vec![TrainingPlant::configured(c)],
            k => TrainingPlant::drawn(&c, k, args.plant_seed),
        })
        .collect();
    let mut order = kinds(args.controller);
    // Baseline first (the order does not change any result).
    order.reverse();
    for kind in order {
        let start = Gains::configured(&cfg, kind, &opts);
        let t = tune(&plants, start, &training, &opts, args.budget).map_err(anyhow::Error::from)?;
        eprintln!(
            "{}: training cost {:.4} → {:.4} in {} evaluations",
            name(kind),
            t.start_cost,
            t.cost,
            t.evaluations
        );
        match t.gains {
            Gains::Baseline(g) => {
                let list = |pj: &pneumarm::config::gains::PerJoint| {
                    let v: Vec<String> = (0..cfg.n()).map(|j| format!("{:.6e}", pj.get(j))).collect();
                    format!("[{}]", v.join(", "))
                };
                out.push_str(&format!(
                    "[control.{prefix}baseline]\nkp_pa_per_rad = {}\nki_pa_per_rad_s = {}\nkd_pa_per_rad_s = {}\n\n",
                    list(&g.kp_pa_per_rad),
                    list(&g.ki_pa_per_rad_s),
                    list(&g.kd_pa_per_rad_s)
                ))
            }
            Gains::Paper(g) => out.push_str(&format!(
                "[control.{prefix}paper]\nkp = {:.6}\nki_per_s = {:.6}\n\n",
                g.kp, g.ki_per_s
            )),
            Gains::Proposed(g) => out.push_str(&format!(
                "[control.{prefix}proposed]\nbandwidth = {:.6}\ndamping = {:.6}\nintegral = {:.6}\nhysteresis_share = {:.6}\nlag_share = {:.6}\n",
                g.bandwidth, g.damping, g.integral, g.hysteresis_share, g.lag_share
            )),
        }
    }
    print!("{out}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pneumarm::config::sim::{HysteresisModel, MuscleModel, PneumaticsModel};

    #[test]
    fn both_structures_are_the_truth_plant_and_the_nominal_models_own() {
        let cfg = ArmConfig::builtin().unwrap();
        let plants = Structure::Both.plants(&cfg);
        assert_eq!(plants.len(), 2);
        assert_eq!(plants[0], cfg);
        let t = plants[1].sim.truth;
        assert_eq!(
            (t.muscle, t.hysteresis, t.pneumatics, t.stribeck),
            (
                MuscleModel::Fit,
                HysteresisModel::Play,
                PneumaticsModel::Lag,
                false
            )
        );
        // Only the structure differs: the parameters and everything else stay.
        assert_eq!(t.tondu, cfg.sim.truth.tondu);
        assert_eq!(plants[1].control, cfg.control);
        assert_eq!(Structure::Nominal.plants(&cfg), vec![plants[1].clone()]);
        assert_eq!(Structure::Truth.plants(&cfg), vec![cfg]);
    }
}
