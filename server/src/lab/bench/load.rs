//! `pneumarm bench load`: the runtime targets of docs/design.md §7. For each spin window, sleep slice
//! and client count, a fresh server (control loop + HTTP on 127.0.0.1:0, in this process, started
//! exactly as `serve` starts it) runs while that many WebSocket clients stream state at
//! `--client-rate-hz`. Printed per row:
//! - the loop's periods during the measurement, from the start time of every cycle the loop
//!   recorded (p50/p99/max, p99 of |period − nominal|) and the overruns it counted;
//! - how late its coarse sleeps woke (p50/p99/p99.9; the data for choosing `control.spin_us`),
//!   the share of a core spent spinning and the loop thread's whole CPU share;
//! - the clients' state latency: receipt time minus the state's `time_s` (the start of the cycle
//!   that produced it), both on the loop's clock. It includes the state's age in the latest-value
//!   channel when the client's timer fired (0 to 1 loop period) and the transport.
//!
//! - with `--foxglove N`, what N `/foxglove` subscribers of every channel received: state
//!   frames per subscriber and second, their latency p99;
//! - with `--record on`, what the recording holds: seconds, cycles missing, cycles dropped.
//!
//! Rows repeated (`--repeat`) with `--record off,on` or `--foxglove 0,N` are interleaved, and a
//! summary compares the medians of their p99 period errors, value against value.
//!
//! Clients connect spread over the warm-up second, so their send timers have independent phases,
//! as browsers that connect at different times do. Loopback only, bounded in time.
//!
//! The printed table and its summary are in `load/table.rs`, the clients in `load_clients.rs`.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::Context;
use clap::Args;
use pneumarm::config::ArmConfig;

use super::load_clients::{self, ClientReport, ServerClock, Switches};
use super::machine::{machine_load, other_qos_holders, steal_ticks, thread_cpu_ns};
use super::median_p99;
use crate::cli::error::CliError;
use crate::cli::http::Background;
use crate::cli::serve::{Started, start};
use crate::plant::spec::PlantSpec;
use crate::runtime::clock::{WakeCounts, WakeStats};

mod table;

use table::{RowKey, compare, header, row};

/// Longest measurement per row, s: the loop's history (60 s) must still hold all of it.
const MAX_SECONDS: f64 = 59.0;
/// Warm-up before each measurement (clients connect during its first 800 ms).
const WARM_UP: Duration = Duration::from_secs(1);

/// Arguments of `pneumarm bench load`.
#[derive(Debug, Args)]
pub struct LoadBenchArgs {
    /// WebSocket client counts, one measurement each.
    #[arg(long, value_delimiter = ',', default_value = "0,50,200")]
    pub clients: Vec<usize>,
    /// State rate each client subscribes to, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub client_rate_hz: f64,
    /// Measured seconds per row (after 1 s of warm-up), at most 59.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Plant backend.
    #[arg(long, default_value = "sim")]
    pub plant: PlantSpec,
    /// Arm config (TOML); default: the built-in arm (500 Hz loop).
    #[arg(long, value_name = "FILE")]
    pub config: Option<std::path::PathBuf>,
    /// Spin windows to compare, µs (overrides `control.spin_us`, the largest window when
    /// adaptive; default: the config's).
    #[arg(long, value_delimiter = ',', value_name = "US")]
    pub spin_us: Vec<f64>,
    /// Spin modes to compare: `adaptive`, `fixed` (overrides `control.spin_adaptive`).
    #[arg(long, value_delimiter = ',', value_name = "MODE")]
    pub spin_mode: Vec<SpinMode>,
    /// Sleep slices to compare, µs (overrides `control.sleep_slice_us`; default: the config's).
    #[arg(long, value_delimiter = ',', value_name = "US")]
    pub sleep_slice_us: Vec<f64>,
    /// CPU idle-latency requests to compare, µs or `off` (overrides
    /// `control.cpu_latency_qos_us`), e.g. `off,0` for without and with.
    #[arg(long, value_delimiter = ',', value_name = "US|off", value_parser = parse_qos)]
    pub cpu_latency_qos_us: Vec<i64>,
    /// Without and with an MCAP recording of every cycle, e.g. `off,on` (each row is run once
    /// per value, interleaved; a recorded row checks its file holds every cycle).
    #[arg(long, value_delimiter = ',', default_value = "off")]
    pub record: Vec<RecordRow>,
    /// Foxglove subscriber counts (each subscribes to every `/foxglove` channel), e.g. `0,20`
    /// (each row is run once per value, interleaved).
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub foxglove: Vec<usize>,
    /// Runs every row this many times, interleaved (pairs of `--record off,on`).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Where the clients run: `process` (a child process, so the server's process holds only
    /// what `serve` holds) or `thread` (a runtime inside the bench's process).
    #[arg(long, default_value = "process")]
    pub clients_in: ClientsIn,
}

/// Whether a row records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordRow {
    /// No recording.
    Off,
    /// An MCAP recording from the server's start to the row's end (a temporary file).
    On,
}

/// What a recorded row's file holds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecordFigures {
    /// Seconds recorded (first to last state).
    pub seconds: f64,
    /// Cycles between the first recorded one and the loop's last before the stop that the
    /// file lacks.
    pub missing: u64,
    /// What the recorder counted as dropped.
    pub dropped: u64,
}

/// Where the bench's WebSocket clients run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClientsIn {
    /// A child process (`pneumarm bench load-clients`).
    Process,
    /// A tokio runtime in the bench's process.
    Thread,
}

/// How the spin window is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SpinMode {
    /// Follows the recent wake-up lateness, up to `spin_us`.
    Adaptive,
    /// Always `spin_us`.
    Fixed,
}

/// One measurement.
#[derive(Debug, Clone)]
pub struct LoadFigures {
    /// Clients connected.
    pub clients: usize,
    /// Foxglove subscribers connected.
    pub foxglove: usize,
    /// Period percentiles over the measurement.
    pub period: PeriodFigures,
    /// Overruns during the measurement.
    pub overruns: u64,
    /// The clock's coarse sleeps during the measurement.
    pub wake: WakeCounts,
    /// Share of one core the loop thread used, %.
    pub loop_cpu_pct: f64,
    /// Share of one core the server's HTTP threads used, %.
    pub http_cpu_pct: f64,
    /// Measured seconds.
    pub seconds: f64,
    /// What the clients measured (their CPU: of the client process only).
    pub clients_report: ClientReport,
    /// The recording's check, for a recorded row.
    pub record: Option<RecordFigures>,
}

/// Loop periods over one measurement, µs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeriodFigures {
    /// Periods measured.
    pub count: usize,
    /// Median period.
    pub p50_us: f64,
    /// 99th-percentile period.
    pub p99_us: f64,
    /// Longest period.
    pub max_us: f64,
    /// 99th percentile of |period − nominal|.
    pub error_p99_us: f64,
}

impl PeriodFigures {
    /// Figures of the periods between consecutive `starts_s`, against `nominal_us`.
    pub fn from_starts(starts_s: &[f64], nominal_us: f64) -> Self {
        let mut periods: Vec<f64> = starts_s.windows(2).map(|w| (w[1] - w[0]) * 1e6).collect();
        let mut errors: Vec<f64> = periods.iter().map(|p| (p - nominal_us).abs()).collect();
        let (p50, p99) = median_p99(&mut periods);
        let (_, e99) = median_p99(&mut errors);
        Self {
            count: periods.len(),
            p50_us: p50,
            p99_us: p99,
            max_us: periods.last().copied().unwrap_or(f64::NAN),
            error_p99_us: e99,
        }
    }
}

/// Runs `pneumarm bench load`.
///
/// One piece: the benchmark's body: the rows of settings, each measured and printed in order.
pub fn run(args: &LoadBenchArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= MAX_SECONDS) {
        return Err(CliError::usage(format!(
            "--seconds must be in (0, {MAX_SECONDS}]"
        )));
    }
    if !(1.0..=100.0).contains(&args.client_rate_hz) {
        return Err(CliError::usage("--client-rate-hz must be in 1..=100"));
    }
    let spins = or_default(&args.spin_us, cfg.control.spin_us);
    let slices = or_default(&args.sleep_slice_us, cfg.control.sleep_slice_us);
    let qoses = if args.cpu_latency_qos_us.is_empty() {
        vec![cfg.control.cpu_latency_qos_us]
    } else {
        args.cpu_latency_qos_us.clone()
    };
    let modes = if args.spin_mode.is_empty() {
        vec![if cfg.control.spin_adaptive {
            SpinMode::Adaptive
        } else {
            SpinMode::Fixed
        }]
    } else {
        args.spin_mode.clone()
    };
    println!(
        "bench load: {} Hz loop, plant {}, clients at {} Hz, {} s each; {}",
        cfg.control.rate_hz,
        args.plant,
        args.client_rate_hz,
        args.seconds,
        machine_load()
    );
    let holders = other_qos_holders();
    if !holders.is_empty() {
        println!(
            "note: other processes hold {} ({}): rows with qos off are not off",
            crate::runtime::qos::CPU_DMA_LATENCY,
            holders.join(", ")
        );
    }
    println!("{}", header());
    let mut summary = Vec::new();
    let steal0 = steal_ticks();
    let t0 = Instant::now();
    let rows = modes
        .iter()
        .flat_map(|m| spins.iter().map(move |s| (*m, *s)))
        .flat_map(|(m, s)| slices.iter().map(move |l| (m, s, *l)))
        .flat_map(|(m, s, l)| qoses.iter().map(move |q| (m, s, l, *q)));
    for (mode, spin, slice, qos) in rows {
        let mut row_cfg = cfg.clone();
        row_cfg.control.spin_us = spin;
        row_cfg.control.spin_adaptive = mode == SpinMode::Adaptive;
        row_cfg.control.sleep_slice_us = slice;
        row_cfg.control.cpu_latency_qos_us = qos;
        row_cfg.validate().map_err(|e| {
            CliError::usage(format!(
                "--spin-us / --sleep-slice-us / --cpu-latency-qos-us: {e}"
            ))
        })?;
        for _ in 0..args.repeat.max(1) {
            for &rec in &args.record {
                for &fox in &args.foxglove {
                    for &n in &args.clients {
                        let f = measure(&row_cfg, args, n, fox, rec == RecordRow::On)?;
                        println!("{}", row(mode, spin, slice, qos, &f));
                        let key = RowKey {
                            mode,
                            spin_us: spin,
                            slice_us: slice,
                            qos_us: qos,
                            clients: n,
                        };
                        summary.push((key, rec, fox, f.period.error_p99_us));
                    }
                }
            }
        }
    }
    for line in compare(&summary) {
        println!("{line}");
    }
    if let (Some(a), Some(b)) = (steal0, steal_ticks()) {
        // /proc/stat counts in USER_HZ (100 on Linux) ticks, summed over the CPUs.
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let pct = 100.0 * (b.saturating_sub(a)) as f64
            / 100.0
            / (t0.elapsed().as_secs_f64() * cpus as f64);
        println!(
            "host steal during the run: {pct:.1} % of the CPUs; {}",
            machine_load()
        );
    }
    let holders = other_qos_holders();
    if !holders.is_empty() {
        println!(
            "note: at the end, other processes held {}: {}",
            crate::runtime::qos::CPU_DMA_LATENCY,
            holders.join(", ")
        );
    }
    println!(
        "wake*: how late the loop's coarse sleep woke, µs (p50/p99/p99.9); win_us: mean spin window; spin_cpu, loop_cpu, http_cpu (the server's HTTP threads), cli_cpu (the client process): % of one core; qos_us: CPU idle-latency request held"
    );
    println!("goals (docs/design.md §7): err_p99_us <= 100 and lat99_ms <= 10 at 200 clients");
    Ok(())
}

/// `off` or a non-negative µs count (`off` is the config's negative value).
fn parse_qos(s: &str) -> Result<i64, String> {
    if s.eq_ignore_ascii_case("off") {
        return Ok(-1);
    }
    s.parse::<u32>()
        .map(i64::from)
        .map_err(|_| format!("`{s}` is neither `off` nor a µs count"))
}

fn or_default(given: &[f64], default: f64) -> Vec<f64> {
    if given.is_empty() {
        vec![default]
    } else {
        given.to_vec()
    }
}

/// Measures one client count on a fresh server started as `serve` starts it.
pub fn measure(
    cfg: &ArmConfig,
    args: &LoadBenchArgs,
    clients: usize,
    foxglove: usize,
    record: bool,
) -> Result<LoadFigures, CliError> {
    let wake = Arc::new(WakeStats::new());
    let Started { rt, state } = start(cfg, &args.plant, 1, None, None, Some(wake.clone()))?;
    let recorder = state.recorder.clone();
    let record_path = std::env::temp_dir().join(format!(
        "pneumarm-bench-{}-{}.mcap",
        std::process::id(),
        crate::record::unix_ns_now()
    ));
    if record {
        recorder
            .start(&record_path)
            .map_err(|e| CliError::Failed(anyhow::anyhow!("bench recording: {e}")))?;
    }
    let start_instant = state.start;
    let handle = rt.handle();
    let server = Background::start(state, "bench-http").map_err(CliError::Failed)?;
    let addr = server.addr();

    let mut side = ClientSide::start(args, clients, foxglove, addr, start_instant)?;

    std::thread::sleep(WARM_UP);
    let stats_before = handle.snapshot().loop_stats;
    let wake_before = wake.read();
    let cpu_before = (thread_cpu_ns("control-loop"), thread_cpu_ns("bench-http"));
    let from_s = start_instant.elapsed().as_secs_f64();
    side.measure(true)?;
    let t_measure = Instant::now();
    std::thread::sleep(Duration::from_millis((args.seconds * 1e3).round() as u64));
    side.measure(false)?;
    let seconds = t_measure.elapsed().as_secs_f64();
    let stats_after = handle.snapshot().loop_stats;
    let wake_during = wake.read().since(&wake_before);
    let cpu_after = (thread_cpu_ns("control-loop"), thread_cpu_ns("bench-http"));
    let starts = handle.cycle_starts_s(from_s);
    let clients_report = side.finish()?;
    let record = if record {
        Some(check_recording(&recorder, &handle, &record_path)?)
    } else {
        None
    };

    server.stop();
    rt.shutdown();
    let pct = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (Some(a), Some(b)) => 100.0 * b.saturating_sub(a) as f64 * 1e-9 / seconds,
        _ => f64::NAN,
    };
    Ok(LoadFigures {
        clients,
        foxglove,
        period: PeriodFigures::from_starts(&starts, 1e6 / cfg.control.rate_hz),
        overruns: stats_after.overruns.saturating_sub(stats_before.overruns),
        wake: wake_during,
        loop_cpu_pct: pct(cpu_before.0, cpu_after.0),
        http_cpu_pct: pct(cpu_before.1, cpu_after.1),
        seconds,
        clients_report,
        record,
    })
}

/// Stops the row's recording and checks its file: every cycle from the first recorded one to
/// the loop's last before the stop.
fn check_recording(
    recorder: &crate::record::Recorder,
    handle: &crate::runtime::RuntimeHandle,
    path: &std::path::Path,
) -> Result<RecordFigures, CliError> {
    let last_run = handle.cycle();
    let status = recorder
        .stop()
        .map_err(|e| CliError::Failed(anyhow::anyhow!("bench recording: {e}")))?;
    let rec = crate::record::read::Recording::load(path)
        .map_err(|e| CliError::Failed(anyhow::anyhow!("bench recording: {e}")))?;
    let _ = std::fs::remove_file(path);
    let first = rec.states.first().map_or(0, |(_, s)| s.cycle);
    let mut seen: Vec<u64> = rec.states.iter().map(|(_, s)| s.cycle).collect();
    seen.sort_unstable();
    seen.dedup();
    let wanted = (first..=last_run).count() as u64;
    let present = seen
        .iter()
        .filter(|c| (first..=last_run).contains(c))
        .count() as u64;
    let seconds = match (rec.states.first(), rec.states.last()) {
        (Some(a), Some(b)) => b.1.time_s - a.1.time_s,
        _ => 0.0,
    };
    Ok(RecordFigures {
        seconds,
        missing: wanted - present,
        dropped: status.dropped,
    })
}

/// The clients of one measurement, wherever they run.
enum ClientSide {
    /// No clients.
    None,
    /// On a runtime in this process.
    Thread {
        rt: tokio::runtime::Runtime,
        tasks: Vec<tokio::task::JoinHandle<Option<Vec<f64>>>>,
        foxglove: Vec<tokio::task::JoinHandle<Option<load_clients::FoxgloveReceived>>>,
        switches: Switches,
    },
    /// In a child process, driven over its stdin.
    Process {
        child: Child,
        stdin: ChildStdin,
        stdout: BufReader<ChildStdout>,
    },
}

impl ClientSide {
    /// Starts `n` `/ws` clients and `fox` `/foxglove` subscribers of the server at `addr` as
    /// `args.clients_in` says; they connect during the warm-up.
    fn start(
        args: &LoadBenchArgs,
        n: usize,
        fox: usize,
        addr: std::net::SocketAddr,
        start: Instant,
    ) -> anyhow::Result<Self> {
        let spread = WARM_UP.mul_f64(0.8);
        if n == 0 && fox == 0 {
            return Ok(Self::None);
        }
        let url = format!("ws://{addr}/ws");
        let fox_url = format!("ws://{addr}/foxglove");
        match args.clients_in {
            ClientsIn::Thread => {
                let rt = load_clients::client_runtime()?;
                let switches = Switches::default();
                let clock = ServerClock::Local(start);
                let list =
                    load_clients::clients(&url, n, args.client_rate_hz, spread, clock, &switches);
                let tasks = list.into_iter().map(|c| rt.spawn(c.run())).collect();
                let foxglove =
                    load_clients::foxglove_clients(&fox_url, fox, spread, clock, &switches)
                        .into_iter()
                        .map(|c| rt.spawn(c.run()))
                        .collect();
                Ok(Self::Thread {
                    rt,
                    tasks,
                    foxglove,
                    switches,
                })
            }
            ClientsIn::Process => {
                let exe = std::env::current_exe().context("the bench's own binary")?;
                let timeout_s = args.seconds + 60.0;
                let mut child = Command::new(exe)
                    .args(["bench", "load-clients", "--url", &url])
                    .args(["--clients", &n.to_string()])
                    .args(["--foxglove-url", &fox_url])
                    .args(["--foxglove", &fox.to_string()])
                    .args(["--rate-hz", &args.client_rate_hz.to_string()])
                    .args(["--spread-ms", &spread.as_millis().to_string()])
                    .args([
                        "--epoch-ns",
                        &load_clients::monotonic_ns_at(start).to_string(),
                    ])
                    .args(["--timeout-s", &timeout_s.to_string()])
                    .stdin(Stdio::piped())
                    .stdout(Stdio::piped())
                    .spawn()
                    .context("starting the client process")?;
                let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
                    let _ = child.kill();
                    anyhow::bail!("the client process has no pipes");
                };
                Ok(Self::Process {
                    child,
                    stdin,
                    stdout: BufReader::new(stdout),
                })
            }
        }
    }

    /// Starts or stops recording latencies.
    fn measure(&mut self, on: bool) -> anyhow::Result<()> {
        match self {
            Self::None => {}
            Self::Thread { switches, .. } => switches.measuring.store(on, Ordering::SeqCst),
            Self::Process { stdin, .. } => {
                let word = if on { "measure" } else { "stop" };
                writeln!(stdin, "{word}").context("telling the client process")?;
                stdin.flush().context("telling the client process")?;
            }
        }
        Ok(())
    }

    /// Closes the clients and gathers what they measured.
    fn finish(self) -> anyhow::Result<ClientReport> {
        match self {
            Self::None => Ok(ClientReport::from_latencies(&mut [], 0, f64::NAN)),
            Self::Thread {
                rt,
                tasks,
                foxglove,
                switches,
            } => {
                switches.done.store(true, Ordering::SeqCst);
                let (mut l, failed) = load_clients::collect(&rt, tasks);
                let mut report = ClientReport::from_latencies(&mut l, failed, f64::NAN);
                report.foxglove = load_clients::collect_foxglove(&rt, foxglove);
                Ok(report)
            }
            Self::Process {
                mut child,
                stdin,
                mut stdout,
            } => {
                drop(stdin);
                let mut line = String::new();
                let read = stdout.read_line(&mut line);
                let status = child.wait();
                read.context("reading the client process's report")?;
                if !status.as_ref().is_ok_and(|s| s.success()) {
                    anyhow::bail!("the client process failed ({status:?})");
                }
                serde_json::from_str(line.trim()).context("the client process's report")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_figures_come_from_consecutive_starts() {
        // 101 starts 2 ms apart, one of them 300 µs late (a long period, then a short one).
        let mut starts: Vec<f64> = (0..=100).map(|k| f64::from(k) * 0.002).collect();
        starts[50] += 300e-6;
        let f = PeriodFigures::from_starts(&starts, 2000.0);
        assert_eq!(f.count, 100);
        assert!((f.p50_us - 2000.0).abs() < 1e-6);
        assert!((f.max_us - 2300.0).abs() < 1e-6);
        // 2 of 100 periods are off by 300 µs: the p99 error sees them.
        assert!((f.error_p99_us - 300.0).abs() < 1e-6, "{f:?}");
        assert_eq!(PeriodFigures::from_starts(&[1.0], 2000.0).count, 0);
    }
}
