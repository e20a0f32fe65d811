//! `pneumarm bench <what>`: measured figures for the targets of docs/design.md §7, printed as text.
//! One file per subject; build with `--release` for meaningful numbers.

use clap::{Args, Subcommand};

use crate::cli::error::CliError;

pub mod estop;
pub mod hold;
pub mod ik;
pub mod limits;
pub mod load;
pub mod load_clients;
pub mod machine;
pub mod sim;
pub mod soak;
pub mod workspace;

/// Arguments of `pneumarm bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure.
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// The subjects that can be benchmarked.
#[derive(Debug, Subcommand)]
pub enum BenchWhat {
    /// E-stop/reset pairs through 300 REST connections at their rate limit and 200 WebSocket
    /// clients (one flooding `set_controller`): share accepted, arrival/send → applied.
    Estop(estop::EstopBenchArgs),
    /// The e-stop bench's load generator (started by `bench estop`, at lower priority).
    #[command(hide = true)]
    EstopClients(estop::EstopClientsArgs),
    /// The hold in real time at the goals of `tests/data/hold_goals.csv`, in-process and over
    /// CAN (UDP): true tool error from 1 s after `goal_reached`, per goal and over runs.
    Hold(hold::HoldBenchArgs),
    /// IK on the `tests/data` sets: time per solve, share reached and at the best optimum.
    Ik(ik::IkBenchArgs),
    /// Load-dependent limits: fit build time and error, q ↦ q_max(q), pressure pairs.
    Limits(limits::LimitsBenchArgs),
    /// Control loop timing and WebSocket state latency with 0, 50, 200 clients (loopback).
    Load(load::LoadBenchArgs),
    /// The load bench's client process (started by `bench load`).
    #[command(hide = true)]
    LoadClients(load_clients::LoadClientsArgs),
    /// Plant simulation speed (× real time), alone and in closed loop; controller step cost.
    Sim(sim::SimBenchArgs),
    /// The server under a mixed load for N seconds: memory, loop timing, every answer by kind.
    Soak(soak::SoakBenchArgs),
    /// The reachable workspace: computing it per payload, and `GET /api/workspace` from the cache.
    Workspace(workspace::WorkspaceBenchArgs),
}

/// Runs `pneumarm bench`.
pub fn run(args: &BenchArgs) -> Result<(), CliError> {
    match &args.what {
        BenchWhat::Estop(a) => estop::run(a),
        BenchWhat::EstopClients(a) => estop::run_clients(a),
        BenchWhat::Hold(a) => hold::run(a),
        BenchWhat::Ik(a) => ik::run(a),
        BenchWhat::Limits(a) => limits::run(a),
        BenchWhat::Load(a) => load::run(a),
        BenchWhat::LoadClients(a) => load_clients::run(a),
        BenchWhat::Sim(a) => sim::run(a),
        BenchWhat::Soak(a) => soak::run(a),
        BenchWhat::Workspace(a) => workspace::run(a),
    }
}

/// Median and p99 of a sample (sorted in place); (NaN, NaN) when empty.
pub fn median_p99(samples: &mut [f64]) -> (f64, f64) {
    if samples.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

#[cfg(test)]
mod tests {
    #[test]
    fn median_and_p99() {
        let mut v: Vec<f64> = (1..=101).rev().map(f64::from).collect();
        assert_eq!(super::median_p99(&mut v), (51.0, 100.0));
        assert!(super::median_p99(&mut []).0.is_nan());
    }
}
