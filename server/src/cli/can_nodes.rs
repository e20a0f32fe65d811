//! `pneumarm can-nodes`: six (one per joint) emulated CANopen segment nodes in front of the
//! simulated arm, on the loopback UDP tunnel (cannelloni framing) or a SocketCAN interface, so
//! that `serve --plant can-udp:A:B` against `can-nodes --udp B:A` behaves like `--plant sim`.
//! Events (valve mode changes, a killed heartbeat, the measured time to the safe state) go to
//! stdout as JSON lines.

use std::time::Duration;

use anyhow::Context;
use clap::Args;
use pneumarm::config::ArmConfig;

use super::error::CliError;
use crate::can::canopen::node::NodeConfig;
use crate::can::codec::ValveMode;
use crate::can::nodeset::{self, NodeEvent, NodeSet, RunOptions};
use crate::can::transport::CanTransport;
use crate::can::udp::UdpTransport;
use crate::plant::Plant;
use crate::plant::sim::SimPlant;
use crate::runtime::clock::MonotonicClock;

/// Arguments of `pneumarm can-nodes`.
#[derive(Debug, Args)]
pub struct CanNodesArgs {
    /// Loopback UDP tunnel `LOCAL_PORT:REMOTE_PORT` (mirror of the server's `can-udp:REMOTE:LOCAL`).
    #[arg(long, value_name = "LOCAL:REMOTE", conflicts_with = "can")]
    pub udp: Option<String>,
    /// A SocketCAN interface instead (e.g. vcan0), Linux only.
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<std::path::PathBuf>,
    /// Arm behind the nodes: `sim` (the plant simulation) or `ideal` (a first-order stand-in).
    #[arg(long, default_value = "sim")]
    pub arm: String,
    /// Seed of the simulation's sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Nodes go to their safe state after this long without SYNC, ms.
    #[arg(long, default_value_t = 100.0)]
    pub sync_timeout_ms: f64,
    /// Stop this node's heartbeat after some seconds: `NODE@SECONDS` (fault-injection test).
    #[arg(long, value_name = "NODE@SECONDS")]
    pub kill_heartbeat: Option<String>,
    /// Exit after this many seconds (default: run until killed).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// Parses `A:B` into two ports.
pub fn parse_ports(text: &str) -> Result<(u16, u16), CliError> {
    let bad = || {
        CliError::usage(format!(
            "`{text}`: expected LOCAL_PORT:REMOTE_PORT, e.g. 5001:5000"
        ))
    };
    let (a, b) = text.split_once(':').ok_or_else(bad)?;
    Ok((a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?))
}

fn parse_kill(text: &str) -> Result<(u8, Duration), CliError> {
    let bad = || {
        CliError::usage(format!(
            "--kill-heartbeat `{text}`: expected NODE@SECONDS, e.g. 3@2.5"
        ))
    };
    let (n, s) = text.split_once('@').ok_or_else(bad)?;
    let node: u8 = n.parse().map_err(|_| bad())?;
    let secs: f64 = s.parse().map_err(|_| bad())?;
    Ok((node, Duration::try_from_secs_f64(secs).map_err(|_| bad())?))
}

fn build_arm(cfg: &ArmConfig, kind: &str, seed: u64) -> Result<Box<dyn Plant>, CliError> {
    match kind {
        "sim" => Ok(Box::new(
            SimPlant::new(cfg, seed).map_err(|e| CliError::usage(e.to_string()))?,
        )),
        "ideal" => Ok(Box::new(crate::plant::IdealPlant::new(cfg.n()))),
        other => Err(CliError::usage(format!(
            "--arm `{other}`: expected sim or ideal"
        ))),
    }
}

fn mode_name(m: ValveMode) -> &'static str {
    match m {
        ValveMode::Track => "track",
        ValveMode::Hold => "hold",
        ValveMode::Vent => "vent",
    }
}

/// Runs `pneumarm can-nodes`.
///
/// One piece: the subcommand's body in the order it runs (parse, open the transport, start the
/// nodes, serve until stopped).
pub fn run(args: &CanNodesArgs) -> Result<(), CliError> {
    let cfg = super::config::load(args.config.as_deref())?;
    let mut transport: Box<dyn CanTransport> = match (&args.udp, &args.can) {
        (Some(ports), None) => {
            let (local, remote) = parse_ports(ports)?;
            Box::new(
                UdpTransport::loopback(local, remote)
                    .map_err(|e| CliError::usage(e.to_string()))?,
            )
        }
        #[cfg(target_os = "linux")]
        (None, Some(iface)) => Box::new(
            crate::can::socketcan::SocketCanTransport::open(
                iface,
                &crate::can::socketcan::NODE_FILTERS,
            )
            .map_err(|e| CliError::usage(e.to_string()))?,
        ),
        _ => return Err(CliError::usage("give --udp LOCAL:REMOTE or --can IFACE")),
    };
    let kill = args.kill_heartbeat.as_deref().map(parse_kill).transpose()?;
    let duration = args
        .duration_s
        .map(|s| {
            Duration::try_from_secs_f64(s).map_err(|_| CliError::usage(format!("--duration-s {s}")))
        })
        .transpose()?;
    if !(args.sync_timeout_ms.is_finite() && args.sync_timeout_ms > 0.0) {
        return Err(CliError::usage(format!(
            "--sync-timeout-ms {}: must be > 0",
            args.sync_timeout_ms
        )));
    }
    let arm = build_arm(&cfg, &args.arm, args.seed)?;
    let p_max = cfg.muscle.p_max_pa;
    let safe_state = cfg.safety.safe_state;
    let sync_timeout_us = (args.sync_timeout_ms * 1e3) as u64;
    let mut set = NodeSet::new(arm, |id| NodeConfig {
        safe_state,
        p_max_pa: p_max,
        sync_timeout_us,
        ..NodeConfig::new(id)
    })
    .map_err(|e| CliError::Failed(e.into()))?;
    let clock = MonotonicClock::new();
    let opts = RunOptions {
        step_s: 0.001,
        duration,
        kill_heartbeat: kill,
    };
    eprintln!(
        "can-nodes: {} nodes ({} arm) on {}",
        cfg.n(),
        args.arm,
        transport.describe()
    );
    let mut killed: Option<(u8, u64, Option<u64>)> = None;
    let mut safe_nodes: Vec<u8> = Vec::new();
    let n = cfg.n();
    let report = |e: &NodeEvent| match *e {
        NodeEvent::Valve { node, mode, at_us } => {
            println!(
                r#"{{"event":"valve","node":{node},"mode":"{}","t_s":{:.6}}}"#,
                mode_name(mode),
                at_us as f64 * 1e-6
            );
            if let Some((k, kill_us, last_us)) = killed {
                if mode != ValveMode::Track && !safe_nodes.contains(&node) {
                    safe_nodes.push(node);
                }
                if safe_nodes.len() == n {
                    let after_last = last_us.map(|l| (at_us - l) as f64 * 1e-3);
                    println!(
                        r#"{{"event":"all_safe","killed_node":{k},"t_s":{:.6},"after_kill_ms":{:.3},"after_last_heartbeat_ms":{}}}"#,
                        at_us as f64 * 1e-6,
                        (at_us - kill_us) as f64 * 1e-3,
                        after_last.map_or("null".to_string(), |v| format!("{v:.3}"))
                    );
                    killed = None;
                }
            }
        }
        NodeEvent::HeartbeatKilled {
            node,
            at_us,
            last_sent_us,
        } => {
            println!(
                r#"{{"event":"heartbeat_killed","node":{node},"t_s":{:.6},"last_sent_s":{}}}"#,
                at_us as f64 * 1e-6,
                last_sent_us.map_or("null".to_string(), |v| format!("{:.6}", v as f64 * 1e-6))
            );
            killed = Some((node, at_us, last_sent_us));
            safe_nodes.clear();
        }
    };
    crate::runtime::qos::raise_priority("can-nodes");
    nodeset::run(&mut set, transport.as_mut(), &clock, &opts, report, || {
        false
    })
    .context("can-nodes")?;
    Ok(())
}
