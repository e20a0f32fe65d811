//! `pneumarm bench load`: the runtime target of DESIGN.md §7. For each client count, a fresh
//! server (control loop + HTTP on 127.0.0.1:0, in this process) runs while that many WebSocket
//! clients stream state at `--client-rate-hz`; printed: the loop's period p50/p99/max, p99 period
//! error and overruns during the measurement, and the clients' state latency (receipt time minus
//! the state's `time_s`, both on the loop's clock) p50/p99/max. Loopback only, bounded in time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use pneumarm::config::ArmConfig;
use pneumarm::protocol::{ClientMsg, LoopStats, ServerMsg};
use tokio_tungstenite::tungstenite::Message;

use super::median_p99;
use crate::api::{self, AppState};
use crate::cli::CliError;
use crate::plant::spec::PlantSpec;
use crate::runtime::clock::MonotonicClock;
use crate::runtime::planner::Planner;
use crate::runtime::{Runtime, RuntimeParts};

/// Arguments of `pneumarm bench load`.
#[derive(Debug, Args)]
pub struct LoadBenchArgs {
    /// WebSocket client counts, one measurement each.
    #[arg(long, value_delimiter = ',', default_value = "0,50,200")]
    pub clients: Vec<usize>,
    /// State rate each client subscribes to, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub client_rate_hz: f64,
    /// Measured seconds per client count (after 1 s of warm-up).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Plant backend.
    #[arg(long, default_value = "sim")]
    pub plant: PlantSpec,
    /// Arm config (TOML); default: the built-in arm (500 Hz loop).
    #[arg(long, value_name = "FILE")]
    pub config: Option<std::path::PathBuf>,
}

/// One measurement.
#[derive(Debug, Clone)]
pub struct LoadFigures {
    /// Clients connected.
    pub clients: usize,
    /// Loop timing over the measurement.
    pub loop_stats: LoopStats,
    /// Overruns during the measurement.
    pub overruns: u64,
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

/// Runs `pneumarm bench load`.
pub fn run(args: &LoadBenchArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 120.0) {
        return Err(CliError::usage("--seconds must be in (0, 120]"));
    }
    if !(1.0..=100.0).contains(&args.client_rate_hz) {
        return Err(CliError::usage("--client-rate-hz must be in 1..=100"));
    }
    println!(
        "bench load: {} Hz loop, plant {}, clients at {} Hz, {} s each",
        cfg.control.rate_hz, args.plant, args.client_rate_hz, args.seconds
    );
    println!(
        "{:>7} {:>9} {:>9} {:>9} {:>11} {:>8} {:>8} {:>9} {:>9} {:>9}",
        "clients",
        "p50_us",
        "p99_us",
        "max_us",
        "err_p99_us",
        "overruns",
        "states",
        "lat50_ms",
        "lat99_ms",
        "latmax_ms"
    );
    for &n in &args.clients {
        let f = measure(&cfg, args, n)?;
        println!(
            "{:>7} {:>9.0} {:>9.0} {:>9.0} {:>11.0} {:>8} {:>8} {:>9.2} {:>9.2} {:>9.2}{}",
            f.clients,
            f.loop_stats.period_p50_us,
            f.loop_stats.period_p99_us,
            f.loop_stats.period_max_us,
            f.loop_stats.period_error_p99_us,
            f.overruns,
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
    println!("goals (DESIGN.md §7): err_p99_us <= 100 and lat99_ms <= 10 at 200 clients");
    Ok(())
}

/// Measures one client count on a fresh server.
pub fn measure(
    cfg: &ArmConfig,
    args: &LoadBenchArgs,
    clients: usize,
) -> Result<LoadFigures, CliError> {
    let plant = args
        .plant
        .open(cfg, 1)
        .map_err(|e| CliError::usage(format!("--plant {}: {e}", args.plant)))?;
    let planner = Planner::new(cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let parts = RuntimeParts::for_plant(cfg, &args.plant, planner.load_limits())
        .context("building the controllers")?;
    let start = Instant::now();
    let rt = Runtime::start_with(
        cfg,
        plant,
        Arc::new(MonotonicClock::starting_at(start)),
        parts,
    )
    .context("starting the control loop")?;
    let state = AppState::new(
        rt.handle(),
        Arc::new(planner),
        Arc::new(cfg.clone()),
        None,
        None,
        start,
    );
    let handle = rt.handle();
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("bench-http")
        .enable_all()
        .build()
        .context("server runtime")?;
    let listener = server_rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .context("bind 127.0.0.1:0")?;
    let addr = listener.local_addr().context("local address")?;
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
    let tasks: Vec<_> = (0..clients)
        .map(|_| {
            let url = url.clone();
            let measuring = measuring.clone();
            let done = done.clone();
            let rate = args.client_rate_hz;
            client_rt.spawn(client(url, rate, start, measuring, done))
        })
        .collect();

    std::thread::sleep(Duration::from_secs(1));
    let before = handle.snapshot().loop_stats;
    measuring.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis((args.seconds * 1e3).round() as u64));
    let after = handle.snapshot().loop_stats;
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
    Ok(LoadFigures {
        clients,
        loop_stats: after,
        overruns: after.overruns.saturating_sub(before.overruns),
        states,
        latency_p50_ms: p50,
        latency_p99_ms: p99,
        latency_max_ms: max,
        failed_clients: failed,
    })
}

/// One client: subscribes, then records the latency of every state while `measuring`.
async fn client(
    url: String,
    rate_hz: f64,
    start: Instant,
    measuring: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
) -> Option<Vec<f64>> {
    let (mut ws, _) = tokio_tungstenite::connect_async(url.as_str()).await.ok()?;
    let sub = ClientMsg::Subscribe { rate_hz }.to_json();
    ws.send(Message::Text(sub.into())).await.ok()?;
    let mut out = Vec::new();
    while !done.load(Ordering::Relaxed) {
        let next = tokio::time::timeout(Duration::from_millis(200), ws.next()).await;
        let Ok(Some(Ok(Message::Text(t)))) = next else {
            continue;
        };
        let now_s = start.elapsed().as_secs_f64();
        if let Ok(ServerMsg::State(s)) = ServerMsg::from_json(t.as_str())
            && measuring.load(Ordering::Relaxed)
        {
            out.push((now_s - s.time_s) * 1e3);
        }
    }
    let _ = ws.close(None).await;
    Some(out)
}
