//! Command line: one subcommand per file in this folder; `main` maps errors to exit codes
//! (2 = bad input, found before any work; 1 = failure while working).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod can_nodes;
pub mod config;
pub mod export;
pub mod ik;
pub mod limits;
pub mod replay;
pub mod serve;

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
    /// Solve the redundancy resolution for every target of a CSV file (one row out per row in).
    Ik(ik::IkArgs),
    /// Measure the figures of docs/design.md §7 (`bench ik`, ...); build with --release.
    Bench(crate::lab::bench::BenchArgs),
    /// Redraw one of the paper's figures as SVG (`figure fig4 --out docs/fig4.svg`).
    Figure(crate::lab::cli::figure::FigureArgs),
    /// Load-dependent joint limits at a pose: required torques, pressure pairs, limits, margins.
    Limits(limits::LimitsArgs),
    /// Run the arm (simulated by default) in the real-time loop behind the REST/WebSocket API
    /// and the console; Ctrl-C puts the valves into the safe state and stops.
    Serve(serve::ServeArgs),
    /// Serve a recording through the same REST/WebSocket/Foxglove interfaces, read-only.
    Replay(replay::ReplayArgs),
    /// Write one channel of a recording as CSV.
    Export(export::ExportArgs),
    /// Emulated CANopen segment nodes in front of the simulated arm (loopback UDP or SocketCAN).
    CanNodes(can_nodes::CanNodesArgs),
    /// Run a suite of joint steps on the simulated arm and report rise time, overshoot, settling,
    /// IAE and steady-state error per controller.
    StepTest(crate::lab::cli::step_test::StepTestArgs),
    /// Tune both controllers by the same procedure on the training steps; prints the gains.
    Tune(crate::lab::cli::tune::TuneArgs),
}

/// Parses the arguments, runs the command, maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logs();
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
        Command::Ik(args) => ik::run(&args),
        Command::Bench(args) => crate::lab::bench::run(&args),
        Command::Figure(args) => crate::lab::cli::figure::run(&args),
        Command::Limits(args) => limits::run(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Export(args) => export::run(&args),
        Command::CanNodes(args) => can_nodes::run(&args),
        Command::StepTest(args) => crate::lab::cli::step_test::run(&args),
        Command::Tune(args) => crate::lab::cli::tune::run(&args),
    }
}

/// Logs to stderr (stdout carries results), `RUST_LOG` filters, default `info`.
fn init_logs() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // A second init (tests calling `main` twice) is harmless.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
