//! `pneumarm bench hold`: the hold in real time. The control loop `serve` runs (planner,
//! supervisor, the proposed controller, the monotonic clock) moves the simulated arm (the default
//! truth plant) to each goal of `tests/data/hold_goals.csv`, one fresh loop per goal from the
//! start pose, and from 1 s after `goal_reached` for `--hold-s` (15 s) the true tool position
//! (forward kinematics of the simulator's true angles, not of the measured ones) is sampled at
//! loop rate. Two paths:
//! - `in-process`: `serve --plant sim`, the arm stepped in the loop's thread, sampled after every
//!   step;
//! - `can-udp`: `serve --plant can-udp:A:B` against the six emulated CANopen nodes of
//!   `pneumarm can-nodes --udp B:A --arm sim`, here run on a thread of this process (at the
//!   priority `can-nodes` asks for) so that their simulator's true angles can be read; master and
//!   nodes talk over the UDP tunnel on 127.0.0.1 exactly as the two processes do. The arm steps at
//!   1 kHz behind the nodes; every fifth step (the loop rate, 200 Hz) is sampled.
//!
//! Run k of every path comes before run k + 1 of any, so both paths see the same stretch of load.
//! Prints the load average per run; per goal the mean, max and p99 true tool error, the mean of
//! the tool the loop measures (from its history), the loop's p99 period and, over CAN, in how many
//! cycles the synchronous window closed before every node's feedback to that SYNC was in (the
//! loop then runs on the previous sample); per path the median over runs of the run's mean error
//! and the p99 over all samples of all runs, against the targets of issue 12 (median of the mean
//! <= 1 mm, p99 <= 3 mm).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, ValueEnum};
use pneumarm::config::ArmConfig;
use pneumarm::kinematics::Chain;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::{EventKind, Mode};

use super::machine::machine_load;
use super::median_p99;
use crate::can::canopen::node::NodeConfig;
use crate::can::nodeset::{self, NodeSet, RunOptions};
use crate::can::udp::UdpTransport;
use crate::cli::error::CliError;
use crate::cli::serve::{Loop, start_loop};
use crate::plant::can::CanPlant;
use crate::plant::sim::SimPlant;
use crate::plant::spec::PlantSpec;
use crate::plant::{Observed, Plant};
use crate::runtime::CommandKind;
use crate::runtime::clock::MonotonicClock;

/// Rest at the start pose before the goal is sent, s.
const SETTLE_S: f64 = 1.0;
/// The window starts this long after `goal_reached`, s.
const SKIP_S: f64 = 1.0;
/// Longest a move may take to report `goal_reached`, s.
const MOVE_TIMEOUT_S: f64 = 20.0;
/// Targets (issue 12, real time), m.
const TARGET_MEDIAN_MEAN_M: f64 = 1.0e-3;
const TARGET_P99_M: f64 = 3.0e-3;
/// The emulated nodes' plant step, s (as `pneumarm can-nodes` runs them).
const NODE_STEP_S: f64 = 0.001;
/// The nodes' SYNC timeout, µs (`can-nodes --sync-timeout-ms` default).
const NODE_SYNC_TIMEOUT_US: u64 = 100_000;

/// Which path to the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HoldPath {
    /// `serve --plant sim`.
    InProcess,
    /// `serve --plant can-udp:…` against the emulated nodes over UDP on 127.0.0.1.
    CanUdp,
    /// Both, in-process first.
    Both,
}

/// Arguments of `pneumarm bench hold`.
#[derive(Debug, Args)]
pub struct HoldBenchArgs {
    /// Path to the arm.
    #[arg(long, value_enum, default_value = "both")]
    pub path: HoldPath,
    /// Runs per path (each over every goal).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Goals (CSV `x_m,y_m`, `#` comments); default: tests/data/hold_goals.csv of the checkout.
    #[arg(long, value_name = "FILE")]
    pub goals: Option<PathBuf>,
    /// Length of the window, s.
    #[arg(long, default_value_t = 15.0)]
    pub hold_s: f64,
    /// Seed of the simulator's sensor noise (every run the same: runs differ by timing only).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The in-process loop's rate, Hz (default: the config's; 200 runs it at the CAN bus rate,
    /// to tell the bus from the rate). The CAN path always runs at the bus rate.
    #[arg(long)]
    pub rate_hz: Option<f64>,
}

/// The sampling window the simulated arm writes into, shared with the bench's thread.
struct Window {
    chain: Chain,
    goal_m: [f64; 2],
    /// Whether samples are taken now.
    on: bool,
    /// Plant steps per sample (the loop period over the plant step).
    every: u32,
    steps: u32,
    errors_m: Vec<f64>,
}

type SharedWindow = Arc<Mutex<Window>>;

/// The simulated arm, sampling its true tool error into `window` every `every` steps.
fn watched(sim: SimPlant, window: SharedWindow) -> impl Plant + 'static {
    Observed::new(sim, move |sim: &mut SimPlant, _took| {
        if let Ok(mut w) = window.lock() {
            w.steps += 1;
            if w.steps >= w.every {
                w.steps = 0;
                if w.on {
                    let p = w.chain.forward(sim.simulator().true_angles_rad());
                    let e = (p.x - w.goal_m[0]).hypot(p.y - w.goal_m[1]);
                    w.errors_m.push(e);
                }
            }
        }
    })
}

/// What the master saw of the nodes' feedback, per goal.
#[derive(Debug, Default, Clone)]
struct LinkCounts {
    /// Cycles (SYNCs) in the window.
    cycles: u64,
    /// Cycles whose measurement was not the feedback to their own SYNC when the synchronous
    /// window closed (the loop then runs on the previous SYNC's sample, one period older).
    stale: u64,
    /// Longest `advance` (SYNC out, the wait for the feedback), µs.
    advance_max_us: f64,
    /// Time in `advance` per cycle, µs (for the p99).
    advance_us: Vec<f64>,
}

/// The master plant of `serve --plant can-udp:…`, counting how often the synchronous window
/// closes without every node's feedback to its SYNC; the bus path is unchanged.
fn link_watch(
    plant: CanPlant,
    window: SharedWindow,
    counts: Arc<Mutex<LinkCounts>>,
) -> impl Plant + 'static {
    Observed::new(plant, move |plant: &mut CanPlant, took: Duration| {
        let took_us = took.as_secs_f64() * 1e6;
        let on = window.lock().is_ok_and(|w| w.on);
        if on && let Ok(mut c) = counts.lock() {
            c.cycles += 1;
            c.stale += u64::from(!plant.master().feedback_fresh());
            c.advance_max_us = c.advance_max_us.max(took_us);
            c.advance_us.push(took_us);
        }
    })
}

/// The emulated nodes on a thread of their own, over the UDP tunnel, until dropped.
struct Nodes {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Nodes {
    /// Binds `local`, talks to `remote`, and runs the six nodes in front of `arm`.
    fn start(
        cfg: &ArmConfig,
        arm: impl Plant + 'static,
        local: u16,
        remote: u16,
    ) -> anyhow::Result<Self> {
        let mut transport = UdpTransport::loopback(local, remote).context("the nodes' UDP end")?;
        let (safe_state, p_max_pa) = (cfg.safety.safe_state, cfg.muscle.p_max_pa);
        let mut set = NodeSet::new(Box::new(arm), |id| NodeConfig {
            safe_state,
            p_max_pa,
            sync_timeout_us: NODE_SYNC_TIMEOUT_US,
            ..NodeConfig::new(id)
        })?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("can-nodes".into())
            .spawn(move || {
                crate::runtime::qos::raise_priority("can-nodes");
                let opts = RunOptions {
                    step_s: NODE_STEP_S,
                    duration: None,
                    kill_heartbeat: None,
                };
                let clock = MonotonicClock::new();
                nodeset::run(
                    &mut set,
                    &mut transport,
                    &clock,
                    &opts,
                    |_| {},
                    || flag.load(Ordering::Relaxed),
                )
                .context("the emulated nodes")
            })
            .context("starting the nodes' thread")?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }

    fn stop(mut self) -> anyhow::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => anyhow::bail!("the nodes' thread panicked"),
            None => Ok(()),
        }
    }
}

impl Drop for Nodes {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Two free UDP ports on 127.0.0.1 (bound and let go: another process could take one between,
/// which fails the run with the port named).
fn free_udp_ports() -> anyhow::Result<(u16, u16)> {
    let a = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0")?;
    Ok((a.local_addr()?.port(), b.local_addr()?.port()))
}

/// The hold at one goal.
struct Hold {
    reached: bool,
    /// From the goal sent to `goal_reached` (or the move's end without it), s.
    move_s: f64,
    /// True tool error, m, one per loop period of the window.
    errors_m: Vec<f64>,
    /// Mean tool error from the measured angles (the loop's history), m.
    measured_mean_m: f64,
    /// Loop overruns during the goal.
    overruns: u64,
    /// The loop's p99 period at the window's end, µs.
    period_p99_us: f64,
    /// Over CAN: what the master saw of the feedback in the window.
    link: Option<LinkCounts>,
}

/// One goal on `path`: a fresh loop (and for CAN fresh nodes) from the start pose, rest, the
/// goal, `goal_reached`, the window.
///
/// One piece: start, rest, goal, wait, window, stop, in the order they happen in real time.
fn hold_at(
    cfg: &ArmConfig,
    model: &NominalModel,
    path: HoldPath,
    seed: u64,
    goal_m: [f64; 2],
    hold_s: f64,
    rate_hz: Option<f64>,
) -> Result<Hold, CliError> {
    let window: SharedWindow = Arc::new(Mutex::new(Window {
        chain: cfg.chain().map_err(|e| CliError::usage(e.to_string()))?,
        goal_m,
        on: false,
        every: 1,
        steps: 0,
        errors_m: Vec::new(),
    }));
    let arm = watched(
        SimPlant::new(cfg, seed).map_err(|e| CliError::Failed(e.into()))?,
        window.clone(),
    );
    let mut cfg = cfg.clone();
    // In-process the loop steps the arm; over CAN the nodes do, and the loop opens the master.
    let (spec, mut in_loop, nodes) = if path == HoldPath::CanUdp {
        let (master, node) = free_udp_ports().context("free UDP ports")?;
        let spec: PlantSpec = format!("can-udp:{master}:{node}")
            .parse()
            .map_err(|e: String| CliError::Failed(anyhow::anyhow!(e)))?;
        // As `serve` sets them for a CAN plant.
        if let (Some(hz), Some(periods)) = (spec.loop_rate_hz(), spec.io_latency_periods()) {
            cfg.control.rate_hz = hz;
            cfg.control.io_latency_periods = periods;
        }
        if let Ok(mut w) = window.lock() {
            w.every = (1.0 / (cfg.control.rate_hz * NODE_STEP_S)).round().max(1.0) as u32;
        }
        let nodes = Nodes::start(&cfg, arm, node, master)?;
        (spec, None, Some(nodes))
    } else {
        if let Some(hz) = rate_hz {
            cfg.control.rate_hz = hz;
        }
        (PlantSpec::Sim, Some(arm), None)
    };
    let counts = Arc::new(Mutex::new(LinkCounts::default()));
    let Loop { rt, planner, start } =
        start_loop(&cfg, &spec, model, None, || match (in_loop.take(), &spec) {
            (Some(arm), _) => Ok(Box::new(arm) as Box<dyn Plant>),
            (None, PlantSpec::Can(can)) => Ok(Box::new(link_watch(
                can.open(&cfg)?.0,
                window.clone(),
                counts.clone(),
            ))),
            (None, other) => other.open(&cfg, seed),
        })?;
    let handle = rt.handle();
    let mut events = handle.events();
    std::thread::sleep(secs(SETTLE_S));
    let plan = planner
        .plan_goal(goal_m, None, &handle.snapshot().q_ref_rad)
        .map_err(|e| CliError::usage(format!("goal {goal_m:?} not planned: {e}")))?;
    let overruns0 = handle.snapshot().loop_stats.overruns;
    let sent = Instant::now();
    let _reply = handle
        .send(CommandKind::Move {
            plan: Box::new(plan),
            goal_m: Some(goal_m),
        })
        .map_err(|e| CliError::Failed(anyhow::anyhow!("goal {goal_m:?}: {e}")))?;
    // `goal_reached` comes when the measured tool is inside its tolerance at the move's end or
    // within its settling time after; a move that ends without it starts the window from its end.
    let (mut reached_at, mut ended_at) = (None, None);
    while reached_at.is_none() && ended_at.is_none_or(|t: Instant| t.elapsed().as_secs_f64() < 5.0)
    {
        if sent.elapsed().as_secs_f64() > MOVE_TIMEOUT_S {
            return Err(CliError::Failed(anyhow::anyhow!(
                "goal {goal_m:?}: no goal_reached within {MOVE_TIMEOUT_S} s (mode {:?}, faults {:?})",
                handle.snapshot().mode,
                handle.faults()
            )));
        }
        match events.try_recv() {
            Ok(e) => {
                let at = start + secs(e.time_s);
                match e.kind {
                    EventKind::GoalReached { .. } => reached_at = Some(at),
                    EventKind::ModeChanged {
                        to: Mode::Holding, ..
                    } => ended_at = Some(at),
                    EventKind::ModeChanged { to, .. } if to != Mode::Moving => {
                        return Err(CliError::Failed(anyhow::anyhow!(
                            "goal {goal_m:?}: the loop went to {to:?}: {:?}",
                            handle.faults()
                        )));
                    }
                    _ => {}
                }
            }
            Err(tokio::sync::broadcast::error::TryRecvError::Empty) => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => return Err(CliError::Failed(anyhow::anyhow!("events: {e}"))),
        }
    }
    let from = reached_at.or(ended_at).unwrap_or_else(Instant::now);
    let move_s = from.saturating_duration_since(sent).as_secs_f64();
    sleep_until(from + secs(SKIP_S));
    if let Ok(mut w) = window.lock() {
        w.on = true;
    }
    std::thread::sleep(secs(hold_s));
    let errors_m = window
        .lock()
        .map(|mut w| {
            w.on = false;
            std::mem::take(&mut w.errors_m)
        })
        .unwrap_or_default();
    let measured: Vec<f64> = handle
        .history(hold_s, cfg.control.rate_hz)
        .iter()
        .map(|s| (s.tool_m[0] - goal_m[0]).hypot(s.tool_m[1] - goal_m[1]))
        .collect();
    let stats = handle.snapshot().loop_stats;
    let overruns = stats.overruns - overruns0;
    let faults = handle.faults();
    rt.shutdown();
    if let Some(n) = nodes {
        n.stop().map_err(CliError::Failed)?;
    }
    if !faults.is_empty() {
        return Err(CliError::Failed(anyhow::anyhow!(
            "goal {goal_m:?}: faults in the hold: {faults:?}"
        )));
    }
    Ok(Hold {
        reached: reached_at.is_some(),
        move_s,
        errors_m,
        measured_mean_m: mean(&measured),
        overruns,
        period_p99_us: stats.period_p99_us,
        link: (path == HoldPath::CanUdp)
            .then(|| counts.lock().map(|c| c.clone()).unwrap_or_default()),
    })
}

/// `s` seconds (zero for a negative or non-finite `s`).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::ZERO)
}

fn sleep_until(t: Instant) {
    std::thread::sleep(t.saturating_duration_since(Instant::now()));
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Mean, max and p99 of a sample, mm.
fn figures_mm(errors_m: &[f64]) -> (f64, f64, f64) {
    let mut v: Vec<f64> = errors_m.iter().map(|e| e * 1e3).collect();
    let m = mean(&v);
    let max = v.iter().copied().fold(0.0, f64::max);
    let (_, p99) = median_p99(&mut v);
    (m, max, p99)
}

/// The loop's timing and, over CAN, the feedback the master saw in the window.
fn print_link(h: &Hold) {
    let mut line = format!("    loop period p99 {:.0} µs", h.period_p99_us);
    if let Some(c) = &h.link {
        let mut us = c.advance_us.clone();
        let (_, p99) = median_p99(&mut us);
        line += &format!(
            "; feedback stale when the window closed in {} of {} cycles ({:.2} %), advance p99 \
             {p99:.0} µs, max {:.0} µs",
            c.stale,
            c.cycles,
            100.0 * c.stale as f64 / c.cycles.max(1) as f64,
            c.advance_max_us
        );
    }
    println!("{line}");
}

/// The goals of a CSV file (`x_m,y_m`, a header and `#` comments skipped).
fn read_goals(path: &Path) -> Result<Vec<[f64; 2]>, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::usage(format!("--goals {}: {e}", path.display())))?;
    let mut goals = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("x_m") {
            continue;
        }
        let bad = || {
            CliError::usage(format!(
                "--goals {} line {}: `{line}`: expected x_m,y_m",
                path.display(),
                i + 1
            ))
        };
        let (x, y) = line.split_once(',').ok_or_else(bad)?;
        let (x, y): (f64, f64) = (
            x.trim().parse().map_err(|_| bad())?,
            y.trim().parse().map_err(|_| bad())?,
        );
        if !(x.is_finite() && y.is_finite()) {
            return Err(bad());
        }
        goals.push([x, y]);
    }
    if goals.is_empty() {
        return Err(CliError::usage(format!(
            "--goals {}: no goals",
            path.display()
        )));
    }
    Ok(goals)
}

/// Runs `pneumarm bench hold`.
pub fn run(args: &HoldBenchArgs) -> Result<(), CliError> {
    if let Some(hz) = args.rate_hz
        && !(hz.is_finite() && (50.0..=2000.0).contains(&hz))
    {
        return Err(CliError::usage("--rate-hz must be in [50, 2000]"));
    }
    if args.runs == 0 || args.runs > 100 {
        return Err(CliError::usage("--runs must be in 1..=100"));
    }
    if !(args.hold_s.is_finite() && args.hold_s > 0.0 && args.hold_s <= 50.0) {
        return Err(CliError::usage(
            "--hold-s must be in (0, 50] (the loop keeps 60 s of history)",
        ));
    }
    let goals_path = args.goals.clone().unwrap_or_else(|| {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/data/hold_goals.csv"
        ))
    });
    let goals = read_goals(&goals_path)?;
    let cfg = ArmConfig::builtin().map_err(|e| CliError::usage(e.to_string()))?;
    let model = NominalModel::from_config(&cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let paths = match args.path {
        HoldPath::Both => vec![HoldPath::InProcess, HoldPath::CanUdp],
        p => vec![p],
    };
    let per_goal_s = SETTLE_S + 3.0 + SKIP_S + args.hold_s;
    println!(
        "bench hold: {} goals of {}, {} run(s) per path, window {} s from {SKIP_S} s after \
         goal_reached; about {:.1} min per run; seed {}; {}",
        goals.len(),
        goals_path.display(),
        args.runs,
        args.hold_s,
        goals.len() as f64 * per_goal_s / 60.0,
        args.seed,
        machine_load()
    );
    // Run k of every path before run k + 1 of any: both paths see the same stretch of load.
    let mut tallies: Vec<Tally> = paths.iter().map(|&p| Tally::new(p, goals.len())).collect();
    for run in 1..=args.runs {
        for t in &mut tallies {
            t.run(&cfg, &model, args, &goals, run)?;
        }
    }
    println!(
        "summary (targets: median of the mean <= {:.1} mm, p99 <= {:.1} mm):",
        TARGET_MEDIAN_MEAN_M * 1e3,
        TARGET_P99_M * 1e3
    );
    for t in &mut tallies {
        t.per_goal(&goals);
    }
    for t in &mut tallies {
        println!("  {}", t.summary(args.runs * goals.len()));
    }
    println!("{}", machine_load());
    Ok(())
}

fn path_name(p: HoldPath) -> &'static str {
    match p {
        HoldPath::InProcess => "in-process",
        HoldPath::CanUdp => "can-udp",
        HoldPath::Both => "both",
    }
}

/// One path's figures over its runs.
struct Tally {
    path: HoldPath,
    /// Each run's mean true tool error, mm.
    run_means_mm: Vec<f64>,
    /// Every sample of every run, m.
    all_m: Vec<f64>,
    /// Per goal: each run's mean, mm, and every sample, m.
    goals: Vec<(Vec<f64>, Vec<f64>)>,
    unreached: usize,
}

impl Tally {
    fn new(path: HoldPath, goals: usize) -> Self {
        Self {
            path,
            run_means_mm: Vec::new(),
            all_m: Vec::new(),
            goals: vec![(Vec::new(), Vec::new()); goals],
            unreached: 0,
        }
    }

    /// Run `run` over every goal, printed as it goes.
    fn run(
        &mut self,
        cfg: &ArmConfig,
        model: &NominalModel,
        args: &HoldBenchArgs,
        goals: &[[f64; 2]],
        run: usize,
    ) -> Result<(), CliError> {
        let name = path_name(self.path);
        let t0 = Instant::now();
        println!("{name} run {run}/{}: {}", args.runs, machine_load());
        let mut run_m = Vec::new();
        for (i, &g) in goals.iter().enumerate() {
            let h = hold_at(
                cfg,
                model,
                self.path,
                args.seed,
                g,
                args.hold_s,
                args.rate_hz,
            )?;
            let (m, max, p99) = figures_mm(&h.errors_m);
            println!(
                "  goal {} ({:.4}, {:.4}): goal_reached {} after {:.2} s, {} samples, true tool \
                 mean {m:.3} max {max:.3} p99 {p99:.3} mm (measured tool mean {:.3} mm), {} overruns",
                i + 1,
                g[0],
                g[1],
                if h.reached { "yes" } else { "NO" },
                h.move_s,
                h.errors_m.len(),
                h.measured_mean_m * 1e3,
                h.overruns
            );
            print_link(&h);
            self.unreached += usize::from(!h.reached);
            self.goals[i].0.push(m);
            self.goals[i].1.extend(&h.errors_m);
            run_m.extend(&h.errors_m);
        }
        let (m, max, p99) = figures_mm(&run_m);
        println!(
            "{name} run {run}: mean {m:.3} max {max:.3} p99 {p99:.3} mm over {} samples in {:.0} s; {}",
            run_m.len(),
            t0.elapsed().as_secs_f64(),
            machine_load()
        );
        self.run_means_mm.push(m);
        self.all_m.extend(run_m);
        Ok(())
    }

    /// Per goal over the runs: median of the mean, max and p99 of every sample.
    fn per_goal(&mut self, goals: &[[f64; 2]]) {
        let name = path_name(self.path);
        println!(
            "{name} per goal over {} runs (median of the mean / max / p99 of all samples):",
            self.run_means_mm.len()
        );
        for (i, (g, (means, errs))) in goals.iter().zip(&mut self.goals).enumerate() {
            let (med, _) = median_p99(means);
            let (_, max, p99) = figures_mm(errs);
            println!(
                "  goal {} ({:.4}, {:.4}): {med:.3} / {max:.3} / {p99:.3} mm",
                i + 1,
                g[0],
                g[1]
            );
        }
    }

    /// The path's summary line: median over runs of the run's mean, p99 of every sample.
    fn summary(&mut self, holds: usize) -> String {
        let (median_mean, _) = median_p99(&mut self.run_means_mm);
        let (_, max, p99) = figures_mm(&self.all_m);
        let meets = median_mean <= TARGET_MEDIAN_MEAN_M * 1e3
            && p99 <= TARGET_P99_M * 1e3
            && self.unreached == 0;
        format!(
            "{}: median of the mean {median_mean:.3} mm (runs {:.3}-{:.3}), p99 {p99:.3} mm, \
             max {max:.3} mm, goal_reached missing at {} of {holds}; {}",
            path_name(self.path),
            self.run_means_mm.first().copied().unwrap_or(f64::NAN),
            self.run_means_mm.last().copied().unwrap_or(f64::NAN),
            self.unreached,
            if meets {
                "meets the targets"
            } else {
                "misses the targets"
            }
        )
    }
}
