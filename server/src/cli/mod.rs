//! Command line: one subcommand per file in this folder; `main` maps errors to exit codes
//! (2 = bad input, found before any work; 1 = failure while working).

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

pub use error::CliError;

pub mod can_nodes;
pub mod config;
pub mod error;
pub mod export;
pub mod http;
pub mod ik;
pub mod limits;
pub mod replay;
pub mod serve;
pub mod workspace;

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
    /// The reachable workspace under a payload: summary, JSON (as GET /api/workspace) or SVG.
    Workspace(workspace::WorkspaceArgs),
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

/// The lab's subcommands (`crate::lab`): measurement, tuning and figures, not needed to run the
/// arm. `--help` lists them under their own heading.
pub const LAB_COMMANDS: [&str; 4] = ["bench", "figure", "step-test", "tune"];

/// The command line with the lab's subcommands listed apart in `--help` (clap has no headings
/// for subcommands: they are hidden from the main list and named in the help template).
pub fn command() -> clap::Command {
    let mut cmd = Cli::command();
    let mut lab = String::new();
    for name in LAB_COMMANDS {
        if let Some(sub) = cmd.find_subcommand(name) {
            let about = sub.get_about().map(ToString::to_string).unwrap_or_default();
            lab.push_str(&format!("  {name:<9}  {about}\n"));
        }
        cmd = cmd.mut_subcommand(name, |s| s.hide(true));
    }
    cmd.help_template(format!(
        "{{about-with-newline}}\n{{usage-heading}} {{usage}}\n\nCommands:\n{{subcommands}}\n\n\
         Lab commands (measure, tune, draw):\n{lab}\nOptions:\n{{options}}{{after-help}}"
    ))
}

/// Parses the arguments, runs the command, maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = match command()
        .try_get_matches()
        .and_then(|m| Cli::from_arg_matches(&m))
    {
        Ok(cli) => cli,
        // Usage errors exit 2, `--help` and `--version` 0, as clap decides.
        Err(e) => e.exit(),
    };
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
        Command::Workspace(args) => workspace::run(&args),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn help_lists_every_subcommand_once_with_the_lab_apart() {
        let help = command().render_help().to_string();
        let (product, lab) = help.split_once("Lab commands").expect("a lab heading");
        let names: Vec<String> = Cli::command()
            .get_subcommands()
            .filter(|s| !s.is_hide_set())
            .map(|s| s.get_name().to_owned())
            .collect();
        assert!(names.len() >= 9, "{names:?}");
        for name in &names {
            let listed = |text: &str| {
                text.lines()
                    .any(|l| l.trim_start().starts_with(&format!("{name} ")))
            };
            let in_lab = LAB_COMMANDS.contains(&name.as_str());
            assert_eq!(listed(lab), in_lab, "{name} in the lab list:\n{help}");
            assert_eq!(listed(product), !in_lab, "{name} in the main list:\n{help}");
        }
        // Hidden from the list, still a command.
        assert!(
            command()
                .try_get_matches_from(["pneumarm", "figure", "fig4", "--out", "x.svg"])
                .is_ok()
        );
    }
}
