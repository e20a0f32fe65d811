//! Command line: one subcommand per file in this folder; `main` maps errors to exit codes
//! (2 = bad input, found before any work; 1 = failure while working).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod can_nodes;
pub mod config;
pub mod limits;
pub mod step_test;
pub mod tune;

/// An error that ends the command.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input (files, flags, values): exit code 2.
    #[error("{0}")]
    Usage(String),
    /// Failure while working: exit code 1.
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl CliError {
    /// Shorthand for a usage error.
    pub fn usage(msg: impl Into<String>) -> Self {
        Self::Usage(msg.into())
    }
}

/// pneumarm: redundancy resolution and control of arms driven by antagonistic pneumatic muscles.
#[derive(Debug, Parser)]
#[command(name = "pneumarm", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load and validate an arm config, then print it as JSON (the built-in arm without --config).
    Config(config::ConfigArgs),
    /// Load-dependent joint limits at a pose: required torques, pressure pairs, limits, margins.
    Limits(limits::LimitsArgs),
    /// Emulated CANopen segment nodes in front of the simulated arm (loopback UDP or SocketCAN).
    CanNodes(can_nodes::CanNodesArgs),
    /// Run a suite of joint steps on the simulated arm and report rise time, overshoot, settling,
    /// IAE and steady-state error per controller.
    StepTest(step_test::StepTestArgs),
    /// Tune both controllers by the same procedure on the training steps; prints the gains.
    Tune(tune::TuneArgs),
}

/// Parses the arguments, runs the command, maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Usage(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Config(args) => config::run(&args),
        Command::Limits(args) => limits::run(&args),
        Command::CanNodes(args) => can_nodes::run(&args),
        Command::StepTest(args) => step_test::run(&args),
        Command::Tune(args) => tune::run(&args),
    }
}
