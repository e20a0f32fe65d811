//! `pneumarm bench load`: the runtime targets of DESIGN.md §7. For each spin window, sleep slice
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
//! Clients connect spread over the warm-up second, so their send timers have independent phases,
//! as browsers that connect at different times do. Loopback only, bounded in time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use pneumarm::config::ArmConfig;
use pneumarm::protocol::ClientMsg;
use serde::Deserialize;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;

use super::median_p99;
use crate::api;
use crate::cli::CliError;
use crate::cli::serve::{Started, listen, start};
use crate::plant::spec::PlantSpec;
use crate::runtime::clock::{WakeCounts, WakeStats};

/// Longest measurement per row, s: the loop's history (60 s) must still hold all of it.
const MAX_SECONDS: f64 = 50.0;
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
    /// Measured seconds per row (after 1 s of warm-up), at most 50.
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
    /// Period percentiles over the measurement.
    pub period: PeriodFigures,
    /// Overruns during the measurement.
    pub overruns: u64,
    /// The clock's coarse sleeps during the measurement.
    pub wake: WakeCounts,
    /// Share of one core the loop thread used, %.
    pub loop_cpu_pct: f64,
    /// Measured seconds.
    pub seconds: f64,
    /// States the clients received.
    pub states: usize,
    /// Latency p50, ms.
    pub latency_p50_ms: f64,
    /// Latency p99, ms.
    pub latency_p99_ms: f64,
    /// Latency max, ms.
    pub latency_max_ms: f64,
    /// Clients that failed to connect or were dropped.
    pub failed_clients: usize,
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
    println!(
        "{:>8} {:>7} {:>8} {:>6} {:>7} {:>7} {:>7} {:>7} {:>10} {:>8} {:>7} {:>7} {:>8} {:>7} {:>8} {:>8} {:>7} {:>8} {:>8} {:>9}",
        "mode",
        "spin_us",
        "slice_us",
        "qos_us",
        "clients",
        "p50_us",
        "p99_us",
        "max_us",
        "err_p99_us",
        "overruns",
        "wake50",
        "wake99",
        "wake999",
        "win_us",
        "spin_cpu",
        "loop_cpu",
        "states",
        "lat50_ms",
        "lat99_ms",
        "latmax_ms"
    );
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
        for &n in &args.clients {
            let f = measure(&row_cfg, args, n)?;
            let spin_pct = 100.0 * f.wake.spin_ns as f64 * 1e-9 / f.seconds;
            println!(
                "{:>8} {:>7.0} {:>8.0} {:>6} {:>7} {:>7.0} {:>7.0} {:>7.0} {:>10.0} {:>8} {:>7.0} {:>7.0} {:>8.0} {:>7.0} {:>7.1}% {:>7.1}% {:>7} {:>8.2} {:>8.2} {:>9.2}{}",
                if mode == SpinMode::Adaptive {
                    "adaptive"
                } else {
                    "fixed"
                },
                spin,
                slice,
                if qos < 0 {
                    "off".to_string()
                } else {
                    qos.to_string()
                },
                f.clients,
                f.period.p50_us,
                f.period.p99_us,
                f.period.max_us,
                f.period.error_p99_us,
                f.overruns,
                f.wake.late_quantile_us(0.5),
                f.wake.late_quantile_us(0.99),
                f.wake.late_quantile_us(0.999),
                f.wake.mean_window_us(),
                spin_pct,
                f.loop_cpu_pct,
                f.states,
                f.latency_p50_ms,
                f.latency_p99_ms,
                f.latency_max_ms,
                if f.failed_clients > 0 {
                    format!("  ({} clients failed)", f.failed_clients)
                } else {
                    String::new()
                }
            );
        }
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
    println!(
        "wake*: how late the loop's coarse sleep woke, µs (p50/p99/p99.9); win_us: mean spin window; spin_cpu, loop_cpu: % of one core; qos_us: CPU idle-latency request held"
    );
    println!("goals (DESIGN.md §7): err_p99_us <= 100 and lat99_ms <= 10 at 200 clients");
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
) -> Result<LoadFigures, CliError> {
    let wake = Arc::new(WakeStats::new());
    let Started { rt, state } = start(cfg, &args.plant, 1, None, None, Some(wake.clone()))?;
    let start_instant = state.start;
    let handle = rt.handle();
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bench-http")
        .enable_all()
        .build()
        .context("server runtime")?;
    let (listener, addr) = server_rt
        .block_on(listen("127.0.0.1:0".parse().context("loopback address")?))
        .map_err(CliError::Failed)?;
    let stop = Arc::new(tokio::sync::Notify::new());
    let stop_server = stop.clone();
    let server = server_rt.spawn(async move {
        let _ = axum::serve(listener, api::app(state))
            .with_graceful_shutdown(async move { stop_server.notified().await })
            .await;
    });

    let client_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("bench-clients")
        .enable_all()
        .build()
        .context("client runtime")?;
    let measuring = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let url = format!("ws://{addr}/ws");
    let spread = WARM_UP.mul_f64(0.8);
    let tasks: Vec<_> = (0..clients)
        .map(|i| {
            let c = Client {
                url: url.clone(),
                rate_hz: args.client_rate_hz,
                delay: spread.mul_f64(i as f64 / clients.max(1) as f64),
                start: start_instant,
                measuring: measuring.clone(),
                done: done.clone(),
            };
            client_rt.spawn(c.run())
        })
        .collect();

    std::thread::sleep(WARM_UP);
    let stats_before = handle.snapshot().loop_stats;
    let wake_before = wake.read();
    let cpu_before = loop_thread_cpu_ns();
    let from_s = start_instant.elapsed().as_secs_f64();
    measuring.store(true, Ordering::SeqCst);
    let t_measure = Instant::now();
    std::thread::sleep(Duration::from_millis((args.seconds * 1e3).round() as u64));
    measuring.store(false, Ordering::SeqCst);
    let seconds = t_measure.elapsed().as_secs_f64();
    let stats_after = handle.snapshot().loop_stats;
    let wake_during = wake.read().since(&wake_before);
    let cpu_after = loop_thread_cpu_ns();
    let starts = handle.cycle_starts_s(from_s);
    done.store(true, Ordering::SeqCst);

    let mut latencies_ms = Vec::new();
    let mut failed = 0;
    for t in tasks {
        match client_rt.block_on(t) {
            Ok(Some(mut l)) => latencies_ms.append(&mut l),
            _ => failed += 1,
        }
    }
    stop.notify_waiters();
    let _ = server_rt.block_on(server);
    rt.shutdown();
    let states = latencies_ms.len();
    let (p50, p99) = median_p99(&mut latencies_ms);
    let max = latencies_ms.last().copied().unwrap_or(f64::NAN);
    let loop_cpu_pct = match (cpu_before, cpu_after) {
        (Some(a), Some(b)) => 100.0 * b.saturating_sub(a) as f64 * 1e-9 / seconds,
        _ => f64::NAN,
    };
    Ok(LoadFigures {
        clients,
        period: PeriodFigures::from_starts(&starts, 1e6 / cfg.control.rate_hz),
        overruns: stats_after.overruns.saturating_sub(stats_before.overruns),
        wake: wake_during,
        loop_cpu_pct,
        seconds,
        states,
        latency_p50_ms: p50,
        latency_p99_ms: p99,
        latency_max_ms: max,
        failed_clients: failed,
    })
}

/// CPU time of this process's `control-loop` thread so far, ns (Linux `schedstat`).
fn loop_thread_cpu_ns() -> Option<u64> {
    let tasks = std::fs::read_dir("/proc/self/task").ok()?;
    for t in tasks.flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if comm.trim() == "control-loop" {
            let stat = std::fs::read_to_string(t.path().join("schedstat")).ok()?;
            return stat.split_whitespace().next()?.parse().ok();
        }
    }
    None
}

/// Steal ticks of all CPUs so far (time the hypervisor ran something else), from `/proc/stat`.
fn steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?;
    cpu.split_whitespace().nth(8)?.parse().ok()
}

/// The 1/5/15-minute load averages and the CPU count, for the record.
fn machine_load() -> String {
    let avg = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let three: Vec<&str> = avg.split_whitespace().take(3).collect();
    format!("load average {} ({cpus} CPUs)", three.join(" "))
}

/// The only fields a client reads; serde skips the rest of the state without building it.
#[derive(Deserialize)]
struct Stamp {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    time_s: f64,
}

/// One benchmark client.
struct Client {
    url: String,
    rate_hz: f64,
    delay: Duration,
    start: Instant,
    measuring: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

impl Client {
    /// Connects after `delay` with Nagle off (as a browser does), subscribes, then records the
    /// latency of every state while `measuring`.
    async fn run(self) -> Option<Vec<f64>> {
        tokio::time::sleep(self.delay).await;
        // A state is ~1.5 KiB: a small read buffer, since the library zero-fills all of it on
        // every read (its 128 KiB default made the clients, not the server, the bottleneck).
        let config = WebSocketConfig::default().read_buffer_size(16 * 1024);
        let (mut ws, _) =
            tokio_tungstenite::connect_async_with_config(self.url.as_str(), Some(config), true)
                .await
                .ok()?;
        let sub = ClientMsg::Subscribe {
            rate_hz: self.rate_hz,
        }
        .to_json();
        ws.send(Message::Text(sub.into())).await.ok()?;
        let mut out = Vec::new();
        while !self.done.load(Ordering::Relaxed) {
            let next = tokio::time::timeout(Duration::from_millis(200), ws.next()).await;
            let msg = match next {
                Ok(Some(Ok(Message::Text(t)))) => t,
                Ok(Some(Ok(_))) | Err(_) => continue,
                // Dropped by the server: this client failed.
                Ok(Some(Err(_)) | None) => return None,
            };
            let now_s = self.start.elapsed().as_secs_f64();
            if self.measuring.load(Ordering::Relaxed)
                && let Ok(s) = serde_json::from_str::<Stamp>(msg.as_str())
                && s.kind == "state"
            {
                out.push((now_s - s.time_s) * 1e3);
            }
        }
        let _ = ws.close(None).await;
        Some(out)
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
