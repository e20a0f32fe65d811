//! The load bench's WebSocket clients. By default they run in a process of their own (the hidden
//! `pneumarm bench load-clients`, which `bench load` spawns), so the server process holds only
//! what `serve` holds and the clients' work is not counted as the server's; `--clients-in
//! thread` runs them on a runtime inside the bench process instead, for comparison.
//!
//! Latency is receipt time minus the state's `time_s`, both on the server's clock: in another
//! process that clock is rebuilt from `CLOCK_MONOTONIC` (what `Instant` reads on Linux) and the
//! monotonic time of the server's zero, passed on the command line.
//!
//! Foxglove subscribers ([`FoxgloveClient`]) connect to `/foxglove` with the `foxglove.sdk.v1`
//! subprotocol, subscribe to every advertised channel and decode every message-data frame, as
//! Foxglove or Lichtblick with a plot of every channel would; their state latency is measured the
//! same way, from the `time_s` in the frame's JSON.
//!
//! The child is driven over its stdin, one word a line: `measure` starts recording, `stop` (or end
//! of input) ends it; it then prints one JSON line ([`ClientReport`]) and exits. It gives up by
//! itself after `--timeout-s`.

use std::io::{BufRead, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use pneumarm::protocol::ClientMsg;
use serde::{Deserialize, Deserializer, Serialize};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;

use super::median_p99;
use crate::cli::error::CliError;

/// Arguments of the hidden `pneumarm bench load-clients`.
#[derive(Debug, Args)]
pub struct LoadClientsArgs {
    /// The server's WebSocket URL (loopback only).
    #[arg(long)]
    pub url: String,
    /// Clients to connect.
    #[arg(long)]
    pub clients: usize,
    /// The server's `/foxglove` URL (loopback only), for `--foxglove` subscribers.
    #[arg(long)]
    pub foxglove_url: Option<String>,
    /// Foxglove subscribers to connect (every channel each).
    #[arg(long, default_value_t = 0)]
    pub foxglove: usize,
    /// State rate each client subscribes to, Hz.
    #[arg(long)]
    pub rate_hz: f64,
    /// Clients connect spread over this many ms.
    #[arg(long, default_value_t = 800)]
    pub spread_ms: u64,
    /// `CLOCK_MONOTONIC` at the server's time zero, ns.
    #[arg(long)]
    pub epoch_ns: u64,
    /// Gives up after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout_s: f64,
}

/// What the clients measured: one JSON line on the child's stdout.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClientReport {
    /// States received while measuring.
    pub states: usize,
    /// Latency p50, ms.
    #[serde(deserialize_with = "null_as_nan")]
    pub latency_p50_ms: f64,
    /// Latency p99, ms.
    #[serde(deserialize_with = "null_as_nan")]
    pub latency_p99_ms: f64,
    /// Latency max, ms.
    #[serde(deserialize_with = "null_as_nan")]
    pub latency_max_ms: f64,
    /// Clients that failed to connect or were dropped.
    pub failed: usize,
    /// CPU the clients used while measuring, % of one core (NaN where unknown).
    #[serde(deserialize_with = "null_as_nan")]
    pub cpu_pct: f64,
    /// What the Foxglove subscribers received while measuring.
    #[serde(default)]
    pub foxglove: FoxgloveReport,
}

/// What the Foxglove subscribers received while measuring.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FoxgloveReport {
    /// Subscribers that stayed connected.
    pub subscribers: usize,
    /// State frames received, all subscribers.
    pub states: usize,
    /// Frames of the other channels (limits, events, commands, config) received.
    pub other_frames: usize,
    /// State latency p99, ms.
    #[serde(default, deserialize_with = "null_as_nan")]
    pub latency_p99_ms: f64,
    /// Subscribers that failed to connect or subscribe, or were dropped.
    pub failed: usize,
}

impl FoxgloveReport {
    /// The report of what `results` (one per subscriber; `None`: it failed) received.
    pub fn of(results: Vec<Option<FoxgloveReceived>>) -> Self {
        let mut latencies = Vec::new();
        let mut r = Self::default();
        for got in results {
            match got {
                Some(mut g) => {
                    r.subscribers += 1;
                    r.states += g.state_latencies_ms.len();
                    r.other_frames += g.other_frames;
                    latencies.append(&mut g.state_latencies_ms);
                }
                None => r.failed += 1,
            }
        }
        r.latency_p99_ms = median_p99(&mut latencies).1;
        r
    }
}

/// serde_json writes NaN as `null`; read it back as NaN.
fn null_as_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl ClientReport {
    /// The report of `latencies_ms` (sorted in place) from all clients, `failed` of them lost.
    pub fn from_latencies(latencies_ms: &mut [f64], failed: usize, cpu_pct: f64) -> Self {
        let (p50, p99) = median_p99(latencies_ms);
        Self {
            states: latencies_ms.len(),
            latency_p50_ms: p50,
            latency_p99_ms: p99,
            latency_max_ms: latencies_ms.last().copied().unwrap_or(f64::NAN),
            failed,
            cpu_pct,
            foxglove: FoxgloveReport::default(),
        }
    }
}

/// Where a client reads the server's clock.
#[derive(Debug, Clone, Copy)]
pub enum ServerClock {
    /// In the server's process: its zero.
    Local(Instant),
    /// In another process: `CLOCK_MONOTONIC` of its zero, ns.
    Monotonic(u64),
}

impl ServerClock {
    /// Seconds on the server's clock now.
    pub fn now_s(&self) -> f64 {
        match self {
            Self::Local(start) => start.elapsed().as_secs_f64(),
            Self::Monotonic(epoch_ns) => (monotonic_ns() as f64 - *epoch_ns as f64) * 1e-9,
        }
    }
}

/// `CLOCK_MONOTONIC` now, ns.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    u64::try_from(t.tv_sec).unwrap_or(0) * 1_000_000_000 + u64::try_from(t.tv_nsec).unwrap_or(0)
}

/// `CLOCK_MONOTONIC` at `start`, ns.
pub fn monotonic_ns_at(start: Instant) -> u64 {
    monotonic_ns().saturating_sub(u64::try_from(start.elapsed().as_nanos()).unwrap_or(0))
}

/// The clients' shared switches.
#[derive(Debug, Clone, Default)]
pub struct Switches {
    /// Record latencies while set.
    pub measuring: Arc<AtomicBool>,
    /// Close and report once set.
    pub done: Arc<AtomicBool>,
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
#[derive(Debug, Clone)]
pub struct Client {
    /// The server's WebSocket URL.
    pub url: String,
    /// Subscribed state rate, Hz.
    pub rate_hz: f64,
    /// Wait before connecting.
    pub delay: Duration,
    /// The server's clock.
    pub clock: ServerClock,
    /// Shared switches.
    pub switches: Switches,
}

impl Client {
    /// Connects after `delay` with Nagle off (as a browser does), subscribes, then records the
    /// latency of every state while measuring; `None` if it failed or was dropped.
    ///
    /// One piece: one client's life (connect, subscribe, measure, leave) as the loop a real client
    /// runs.
    pub async fn run(self) -> Option<Vec<f64>> {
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
        while !self.switches.done.load(Ordering::Relaxed) {
            let next = tokio::time::timeout(Duration::from_millis(200), ws.next()).await;
            let msg = match next {
                Ok(Some(Ok(Message::Text(t)))) => t,
                Ok(Some(Ok(_))) | Err(_) => continue,
                // Dropped by the server: this client failed.
                Ok(Some(Err(_)) | None) => return None,
            };
            let now_s = self.clock.now_s();
            if self.switches.measuring.load(Ordering::Relaxed)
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

/// What one Foxglove subscriber received while measuring.
#[derive(Debug, Clone, Default)]
pub struct FoxgloveReceived {
    /// Latency of every state frame, ms.
    pub state_latencies_ms: Vec<f64>,
    /// Frames of the other channels.
    pub other_frames: usize,
}

/// The part of the `advertise` message a subscriber reads.
#[derive(Deserialize)]
struct Advertise {
    op: String,
    #[serde(default)]
    channels: Vec<Advertised>,
}

#[derive(Deserialize)]
struct Advertised {
    id: u32,
    topic: String,
}

/// The field of a recorded state a subscriber reads (the rest is parsed and skipped).
#[derive(Deserialize)]
struct StateTime {
    time_s: f64,
}

/// One Foxglove subscriber of the bench.
#[derive(Debug, Clone)]
pub struct FoxgloveClient {
    /// The server's `/foxglove` URL.
    pub url: String,
    /// Wait before connecting.
    pub delay: Duration,
    /// The server's clock.
    pub clock: ServerClock,
    /// Shared switches.
    pub switches: Switches,
}

impl FoxgloveClient {
    /// Connects after `delay` with `foxglove.sdk.v1`, subscribes to every advertised channel
    /// (subscription id = channel id), decodes every message-data frame and, while measuring,
    /// records each state's latency; `None` if it failed or was dropped.
    pub async fn run(self) -> Option<FoxgloveReceived> {
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        use tokio_tungstenite::tungstenite::http::{HeaderValue, header};
        tokio::time::sleep(self.delay).await;
        let mut req = self.url.as_str().into_client_request().ok()?;
        req.headers_mut().insert(
            header::SEC_WEBSOCKET_PROTOCOL,
            HeaderValue::from_static("foxglove.sdk.v1"),
        );
        let config = WebSocketConfig::default().read_buffer_size(16 * 1024);
        let (mut ws, _) = tokio_tungstenite::connect_async_with_config(req, Some(config), true)
            .await
            .ok()?;
        // serverInfo comes first, then advertise.
        let channels = loop {
            let next = tokio::time::timeout(Duration::from_secs(10), ws.next()).await;
            let Ok(Some(Ok(msg))) = next else { return None };
            if let Message::Text(t) = msg
                && let Ok(a) = serde_json::from_str::<Advertise>(t.as_str())
                && a.op == "advertise"
            {
                break a.channels;
            }
        };
        let state_id = channels.iter().find(|c| c.topic == "/pneumarm/state")?.id;
        let subscriptions: Vec<_> = channels
            .iter()
            .map(|c| serde_json::json!({"id": c.id, "channelId": c.id}))
            .collect();
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
        ws.send(Message::Text(sub.to_string().into())).await.ok()?;
        let mut got = FoxgloveReceived::default();
        while !self.switches.done.load(Ordering::Relaxed) {
            let next = tokio::time::timeout(Duration::from_millis(200), ws.next()).await;
            let frame = match next {
                Ok(Some(Ok(Message::Binary(b)))) => b,
                Ok(Some(Ok(_))) | Err(_) => continue,
                Ok(Some(Err(_)) | None) => return None,
            };
            let now_s = self.clock.now_s();
            // Opcode 1, subscription id u32 LE, log time u64 LE, then the JSON payload.
            let (Some(&1), Some(id), Some(payload)) =
                (frame.first(), frame.get(1..5), frame.get(13..))
            else {
                return None;
            };
            let id = u32::from_le_bytes(id.try_into().ok()?);
            if !self.switches.measuring.load(Ordering::Relaxed) {
                continue;
            }
            if id == state_id {
                let s: StateTime = serde_json::from_slice(payload).ok()?;
                got.state_latencies_ms.push((now_s - s.time_s) * 1e3);
            } else {
                serde_json::from_slice::<serde::de::IgnoredAny>(payload).ok()?;
                got.other_frames += 1;
            }
        }
        let _ = ws.close(None).await;
        Some(got)
    }
}

/// `n` Foxglove subscribers of `url` whose connections are spread over `spread`.
pub fn foxglove_clients(
    url: &str,
    n: usize,
    spread: Duration,
    clock: ServerClock,
    switches: &Switches,
) -> Vec<FoxgloveClient> {
    (0..n)
        .map(|i| FoxgloveClient {
            url: url.to_string(),
            delay: spread.mul_f64(i as f64 / n.max(1) as f64),
            clock,
            switches: switches.clone(),
        })
        .collect()
}

/// `n` clients of `url` whose connections are spread over `spread`.
pub fn clients(
    url: &str,
    n: usize,
    rate_hz: f64,
    spread: Duration,
    clock: ServerClock,
    switches: &Switches,
) -> Vec<Client> {
    (0..n)
        .map(|i| Client {
            url: url.to_string(),
            rate_hz,
            delay: spread.mul_f64(i as f64 / n.max(1) as f64),
            clock,
            switches: switches.clone(),
        })
        .collect()
}

/// A single-worker runtime for clients (named threads).
pub fn client_runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("bench-clients")
        .enable_all()
        .build()
        .context("client runtime")
}

/// Waits for all clients' latencies; the count that failed.
pub fn collect(
    rt: &tokio::runtime::Runtime,
    tasks: Vec<tokio::task::JoinHandle<Option<Vec<f64>>>>,
) -> (Vec<f64>, usize) {
    let mut all = Vec::new();
    let mut failed = 0;
    for t in tasks {
        match rt.block_on(t) {
            Ok(Some(mut l)) => all.append(&mut l),
            _ => failed += 1,
        }
    }
    (all, failed)
}

/// Waits for all Foxglove subscribers and sums up what they received.
pub fn collect_foxglove(
    rt: &tokio::runtime::Runtime,
    tasks: Vec<tokio::task::JoinHandle<Option<FoxgloveReceived>>>,
) -> FoxgloveReport {
    FoxgloveReport::of(
        tasks
            .into_iter()
            .map(|t| rt.block_on(t).ok().flatten())
            .collect(),
    )
}

/// Whether `url` is a loopback WebSocket URL.
fn is_loopback(url: &str) -> bool {
    url.starts_with("ws://127.0.0.1:") || url.starts_with("ws://[::1]:")
}

/// This process's CPU time so far, s (`/proc/self/stat` utime + stime).
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) start at state, field 3.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(ticks as f64 / 100.0)
}

/// Runs the hidden `pneumarm bench load-clients` (the child side).
///
/// One piece: the child's whole life in order: check the arguments, start the clients, follow the
/// parent's words until `stop` or the timeout, print one report.
pub fn run(args: &LoadClientsArgs) -> Result<(), CliError> {
    if !is_loopback(&args.url) || !args.foxglove_url.as_deref().is_none_or(is_loopback) {
        return Err(CliError::usage(
            "--url and --foxglove-url must be ws://127.0.0.1:PORT/... or ws://[::1]:PORT/...",
        ));
    }
    let foxglove_url = match (&args.foxglove_url, args.foxglove) {
        (_, 0) => None,
        (Some(u), _) => Some(u.as_str()),
        (None, _) => return Err(CliError::usage("--foxglove needs --foxglove-url")),
    };
    if !(1.0..=100.0).contains(&args.rate_hz) {
        return Err(CliError::usage("--rate-hz must be in 1..=100"));
    }
    let rt = client_runtime()?;
    let switches = Switches::default();
    let tasks: Vec<_> = clients(
        &args.url,
        args.clients,
        args.rate_hz,
        Duration::from_millis(args.spread_ms),
        ServerClock::Monotonic(args.epoch_ns),
        &switches,
    )
    .into_iter()
    .map(|c| rt.spawn(c.run()))
    .collect();
    let fox_tasks: Vec<_> = foxglove_url
        .map(|url| {
            foxglove_clients(
                url,
                args.foxglove,
                Duration::from_millis(args.spread_ms),
                ServerClock::Monotonic(args.epoch_ns),
                &switches,
            )
        })
        .unwrap_or_default()
        .into_iter()
        .map(|c| rt.spawn(c.run()))
        .collect();
    // The parent's words come on stdin; a thread waits for them so the timeout can still act.
    let (tx, rx) = std::sync::mpsc::sync_channel::<String>(4);
    std::thread::Builder::new()
        .name("bench-stdin".into())
        .spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(l) = line else { break };
                if tx.send(l.trim().to_string()).is_err() {
                    break;
                }
            }
        })
        .context("stdin reader")?;
    let timeout = Duration::try_from_secs_f64(args.timeout_s.clamp(1.0, 600.0))
        .map_err(|_| CliError::usage("--timeout-s must be a number of seconds"))?;
    let deadline = Instant::now() + timeout;
    let mut cpu_from = None;
    let mut measured_s = 0.0;
    let mut t_measure = None;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(CliError::Failed(anyhow::anyhow!(
                "no `stop` within --timeout-s"
            )));
        }
        match rx.recv_timeout(left) {
            Ok(w) if w == "measure" => {
                cpu_from = process_cpu_s();
                t_measure = Some(Instant::now());
                switches.measuring.store(true, Ordering::SeqCst);
            }
            Ok(w) if w == "stop" => break,
            Ok(_) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            // End of input: the parent went away or is done.
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    switches.measuring.store(false, Ordering::SeqCst);
    if let Some(t) = t_measure {
        measured_s = t.elapsed().as_secs_f64();
    }
    let cpu_pct = match (cpu_from, process_cpu_s()) {
        (Some(a), Some(b)) if measured_s > 0.0 => 100.0 * (b - a) / measured_s,
        _ => f64::NAN,
    };
    switches.done.store(true, Ordering::SeqCst);
    let (mut latencies, failed) = collect(&rt, tasks);
    let mut report = ClientReport::from_latencies(&mut latencies, failed, cpu_pct);
    report.foxglove = collect_foxglove(&rt, fox_tasks);
    let line = serde_json::to_string(&report).context("report")?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}").context("stdout")?;
    out.flush().context("stdout")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_monotonic_server_clock_matches_the_local_one() {
        let start = Instant::now() - Duration::from_millis(250);
        let local = ServerClock::Local(start);
        let mono = ServerClock::Monotonic(monotonic_ns_at(start));
        let (a, b) = (local.now_s(), mono.now_s());
        assert!(a >= 0.25, "{a}");
        // Both read CLOCK_MONOTONIC: they agree to well under the latencies measured (ms).
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }

    #[test]
    fn reports_summarise_latencies_and_round_trip_as_json() {
        let mut l: Vec<f64> = (1..=100).map(f64::from).collect();
        let r = ClientReport::from_latencies(&mut l, 1, 5.0);
        assert_eq!((r.states, r.failed), (100, 1));
        assert_eq!(r.latency_max_ms, 100.0);
        assert_eq!(r.latency_p99_ms, 99.0);
        let back: ClientReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        assert!(process_cpu_s().is_some_and(|s| s >= 0.0));
        // No states at all: NaN figures survive the trip (as null).
        let none = ClientReport::from_latencies(&mut [], 2, f64::NAN);
        let back: ClientReport =
            serde_json::from_str(&serde_json::to_string(&none).unwrap()).unwrap();
        assert!(back.latency_p99_ms.is_nan() && back.cpu_pct.is_nan());
        assert_eq!((back.states, back.failed), (0, 2));
    }
}
