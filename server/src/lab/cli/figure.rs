//! `pneumarm figure <name>`: redraws one of the paper's figures from our own computations.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::cli::error::CliError;
use crate::lab::figures;

/// The figures that can be drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FigureName {
    /// Joint angles along the path: unweighted vs barrier, with ±q_max.
    Fig4,
    /// Torque surface Φ(θ, P) of one muscle (isobars inside its working area).
    Fig6,
    /// Both muscles' torques over pressure at joint 1's angle, and the least-pressure pair.
    Fig7,
    /// Working area in the torque-angle plane and the limit derived for joint 1's torque.
    Fig8,
    /// Joint 1's angle and its load-dependent limit as the arm leans.
    Fig9,
    /// Joint 1 step responses, proposed controller vs biased PI, on the simulated arm (fast valves).
    Fig11,
    /// Fig. 11 with the slow measured valves.
    Fig11Slow,
    /// The reachable workspace for payloads 0, half the largest and the largest.
    Workspace,
}

/// Arguments of `pneumarm figure`.
#[derive(Debug, Args)]
pub struct FigureArgs {
    /// Which figure.
    #[arg(value_enum)]
    pub name: FigureName,
    /// Output SVG file (default: docs/<name>.svg).
    #[arg(long, value_name = "FILE.svg")]
    pub out: Option<PathBuf>,
    /// Folder with the data sets.
    #[arg(long, default_value = "tests/data")]
    pub data: PathBuf,
    /// Arm config for fig6, fig7, fig8, fig9, fig11 and workspace (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs `pneumarm figure`.
pub fn run(args: &FigureArgs) -> Result<(), CliError> {
    let name = args
        .name
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("docs/{name}.svg")));
    let needs_data = matches!(args.name, FigureName::Fig4);
    if needs_data && !args.data.is_dir() {
        return Err(CliError::usage(format!(
            "--data {}: not a folder",
            args.data.display()
        )));
    }
    match args.name {
        FigureName::Fig4 => figures::fig4::render(&args.data, &out)?,
        FigureName::Fig6 => {
            figures::fig6::render(&crate::cli::config::load(args.config.as_deref())?, &out)?
        }
        FigureName::Fig7 => {
            figures::fig7::render(&crate::cli::config::load(args.config.as_deref())?, &out)?
        }
        FigureName::Fig8 => {
            figures::fig8::render(&crate::cli::config::load(args.config.as_deref())?, &out)?
        }
        FigureName::Fig9 => {
            figures::fig9::render(&crate::cli::config::load(args.config.as_deref())?, &out)?
        }
        FigureName::Fig11 => figures::fig11::render(
            &crate::cli::config::load(args.config.as_deref())?,
            pneumarm::config::sim::ValvePreset::Fast,
            &out,
        )?,
        FigureName::Fig11Slow => figures::fig11::render(
            &crate::cli::config::load(args.config.as_deref())?,
            pneumarm::config::sim::ValvePreset::Slow,
            &out,
        )?,
        FigureName::Workspace => {
            figures::workspace::render(&crate::cli::config::load(args.config.as_deref())?, &out)?
        }
    }
    println!("wrote {}", out.display());
    Ok(())
}
