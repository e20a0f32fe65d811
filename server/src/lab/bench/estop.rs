//! `pneumarm bench estop`: does the e-stop get through a flood? A server started as `serve`
//! starts it (in this process, on 127.0.0.1:0) while a load generator in a child process, at
//! lower priority (`nice`; on a real installation the clients are other machines), holds
//! `--rest` keep-alive REST connections each sending `PUT /api/controller` at its rate limit and
//! `--ws` WebSocket clients, one of them flooding `set_controller` as fast as it can. Meanwhile
//! a thread of this process sends `--pairs` e-stop/reset pairs on a connection of its own. The
//! bench takes the operator lease first: the e-stop sender's resets and the REST flood carry it
//! (the lease holder floods, and its commands fill the queue); the WebSocket flood has no lease
//! and is refused `lease_required` at the gate.
//! Prints the share of e-stops accepted, arrival → applied (`arrival_time_s` →
//! `applied_time_s` of the answer, both the server's clock) and send → applied (the sender shares
//! that clock: same process) as p99 and max. Loopback only, bounded in time.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

use super::machine::machine_load;
use super::median_p99;
use crate::cli::error::CliError;
use crate::cli::http::Background;
use crate::cli::serve::{Started, start};
use crate::plant::spec::PlantSpec;

/// Niceness of the load generator: below the server, as clients on other machines would be.
pub const CLIENT_NICE: u8 = 10;

/// Arguments of `pneumarm bench estop`.
#[derive(Debug, Args)]
pub struct EstopBenchArgs {
    /// REST connections, each at its rate limit.
    #[arg(long, default_value_t = 300)]
    pub rest: usize,
    /// WebSocket clients (the first floods `set_controller`).
    #[arg(long, default_value_t = 200)]
    pub ws: usize,
    /// E-stop/reset pairs.
    #[arg(long, default_value_t = 1000)]
    pub pairs: usize,
    /// Plant backend.
    #[arg(long, default_value = "sim")]
    pub plant: PlantSpec,
}

/// Arguments of the hidden `pneumarm bench estop-clients` (the load generator).
#[derive(Debug, Args)]
pub struct EstopClientsArgs {
    /// The server's address (loopback only).
    #[arg(long)]
    pub addr: SocketAddr,
    /// REST connections.
    #[arg(long)]
    pub rest: usize,
    /// WebSocket clients.
    #[arg(long)]
    pub ws: usize,
    /// Commands per second of each REST connection.
    #[arg(long)]
    pub rate_hz: f64,
    /// The operator lease the REST connections' commands carry (the lease holder floods).
    #[arg(long)]
    pub lease: String,
}

/// What the load generator did: one JSON line on its stdout.
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct LoadReport {
    /// REST answers by class: 2xx, 429, 503, other (0 for an I/O failure).
    pub rest_2xx: u64,
    /// 429 `rate_limited`.
    pub rest_429: u64,
    /// 503 (`busy` when the command queue is full).
    pub rest_503: u64,
    /// Anything else, I/O failures included.
    pub rest_other: u64,
    /// `set_controller` messages the flooding WebSocket client sent.
    pub ws_flood_sent: u64,
    /// WebSocket clients connected.
    pub ws_connected: u64,
}

/// One request on a keep-alive connection, carrying the operator lease if given; the status
/// and body (status 0: I/O failed).
fn call(
    s: &mut TcpStream,
    addr: SocketAddr,
    method: &str,
    path: &str,
    lease: Option<&str>,
) -> (u16, String) {
    let lease = lease.map_or_else(String::new, |l| format!("X-Pneumarm-Lease: {l}\r\n"));
    let req =
        format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{lease}Content-Length: 0\r\n\r\n");
    if s.write_all(req.as_bytes()).is_err() {
        return (0, String::new());
    }
    read_response(s).unwrap_or((0, String::new()))
}

fn read_response(s: &mut TcpStream) -> Option<(u16, String)> {
    let mut buf = Vec::with_capacity(512);
    let mut byte = [0u8; 1];
    while !buf.ends_with(b"\r\n\r\n") {
        s.read_exact(&mut byte).ok()?;
        buf.push(byte[0]);
    }
    let head = String::from_utf8_lossy(&buf);
    let status = head.split_whitespace().nth(1)?.parse().ok()?;
    let len: usize = head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse().ok())?
        })
        .unwrap_or(0);
    let mut body = vec![0u8; len];
    s.read_exact(&mut body).ok()?;
    Some((status, String::from_utf8_lossy(&body).into_owned()))
}

/// The e-stop sender's figures, ms, and its counts.
#[derive(Default)]
struct Pairs {
    arrival_to_applied_ms: Vec<f64>,
    send_to_applied_ms: Vec<f64>,
    accepted: usize,
    refused: Vec<String>,
    reset_retries: u64,
}

/// Takes the operator lease for the bench (`POST /api/lease`): its id.
fn take_lease(addr: SocketAddr) -> anyhow::Result<String> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
    s.set_read_timeout(Some(Duration::from_secs(15)))?;
    let body = r#"{"client":"bench-estop"}"#;
    let req = format!(
        "POST /api/lease HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes())?;
    let (status, answer) = read_response(&mut s).context("the lease's answer")?;
    let v: serde_json::Value = serde_json::from_str(&answer).unwrap_or_default();
    match v["lease_id"].as_str() {
        Some(id) if status == 200 => Ok(id.to_owned()),
        _ => anyhow::bail!("POST /api/lease: {status} {answer}"),
    }
}

/// Resets refused in a row before the bench gives up (a reset is refused `busy` while the flood
/// fills the queue, or `latched` when it overtook its e-stop; never this often).
const MAX_RESET_RETRIES: u64 = 5_000;

fn run_pairs(addr: SocketAddr, start: Instant, pairs: usize, lease: &str) -> anyhow::Result<Pairs> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(Duration::from_secs(15)))?;
    let mut out = Pairs::default();
    for _ in 0..pairs {
        let sent_s = start.elapsed().as_secs_f64();
        let (status, body) = call(&mut s, addr, "POST", "/api/estop", None);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
        match (
            status,
            v["applied_time_s"].as_f64(),
            v["arrival_time_s"].as_f64(),
        ) {
            (200, Some(applied), Some(arrival)) if v["mode"] == "estop" => {
                out.accepted += 1;
                out.arrival_to_applied_ms.push(1e3 * (applied - arrival));
                out.send_to_applied_ms.push(1e3 * (applied - sent_s));
            }
            _ => out.refused.push(format!("{status} {body}")),
        }
        // The reset (which needs the lease) shares the command queue with the flood: `busy` is
        // expected; try again.
        let mut refused = 0;
        loop {
            let (status, answer) = call(&mut s, addr, "POST", "/api/reset", Some(lease));
            if status == 200 {
                break;
            }
            if status == 0 {
                anyhow::bail!("the e-stop connection failed");
            }
            refused += 1;
            if refused > MAX_RESET_RETRIES {
                anyhow::bail!("{refused} resets refused in a row, the last: {status} {answer}");
            }
            out.reset_retries += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    Ok(out)
}

/// The load generator: `pneumarm bench estop-clients` in a child process at nice
/// [`CLIENT_NICE`], told to stop on its stdin, answering with its [`LoadReport`] on its stdout.
struct LoadGenerator {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl LoadGenerator {
    /// Starts it against `addr` with the clients of `args` at `rate_hz`, the REST ones carrying
    /// `lease`, and waits for its `ready`.
    fn start(
        addr: SocketAddr,
        args: &EstopBenchArgs,
        rate_hz: f64,
        lease: &str,
    ) -> Result<Self, CliError> {
        let exe = std::env::current_exe().context("the bench's own binary")?;
        let mut child = Command::new("nice")
            .arg("-n")
            .arg(CLIENT_NICE.to_string())
            .arg(exe)
            .args(["bench", "estop-clients", "--addr", &addr.to_string()])
            .args([
                "--rest",
                &args.rest.to_string(),
                "--ws",
                &args.ws.to_string(),
            ])
            .args(["--rate-hz", &rate_hz.to_string(), "--lease", lease])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting the load generator (nice)")?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err(CliError::Failed(anyhow::anyhow!(
                "the load generator's pipes"
            )));
        };
        let mut stdout = BufReader::new(stdout);
        let mut line = String::new();
        stdout.read_line(&mut line).context("the load generator")?;
        if line.trim() != "ready" {
            let _ = child.kill();
            return Err(CliError::Failed(anyhow::anyhow!(
                "the load generator did not start: {line}"
            )));
        }
        Ok(Self {
            child,
            stdin,
            stdout,
        })
    }

    /// Stops it and reads its report (empty if it said nothing readable).
    fn stop(mut self) -> LoadReport {
        let _ = writeln!(self.stdin, "stop");
        let mut line = String::new();
        let _ = self.stdout.read_line(&mut line);
        let _ = self.child.wait();
        serde_json::from_str(&line).unwrap_or_default()
    }
}

/// Runs `pneumarm bench estop`.
pub fn run(args: &EstopBenchArgs) -> Result<(), CliError> {
    if args.pairs == 0 || args.rest > 400 || args.ws > 250 {
        return Err(CliError::usage(
            "--pairs must be > 0, --rest at most 400 and --ws at most 250 (the connection caps)",
        ));
    }
    let cfg = pneumarm::config::ArmConfig::builtin().map_err(|e| CliError::usage(e.to_string()))?;
    let rate_hz = cfg.server.commands_per_s;
    let period_ms = 1e3 / cfg.control.rate_hz;
    let Started { rt, state } = start(&cfg, &args.plant, 1, None, None, None)?;
    let handle = rt.handle();
    let start_instant = state.start;
    let server = Background::start(state, "http").map_err(CliError::Failed)?;
    let addr = server.addr();
    println!(
        "bench estop: {} e-stop/reset pairs; load generator (a child process at nice {CLIENT_NICE}, \
         below the server, as clients on other machines would be): {} REST connections at {rate_hz} \
         commands/s each, {} WebSocket clients (one flooding set_controller); plant {}, loop \
         period {period_ms:.1} ms; {}",
        args.pairs,
        args.rest,
        args.ws,
        args.plant,
        machine_load()
    );
    let lease = take_lease(addr).map_err(CliError::Failed)?;
    let load = LoadGenerator::start(addr, args, rate_hz, &lease)?;
    let stats0 = handle.snapshot().loop_stats;
    let t0 = Instant::now();
    let pairs = run_pairs(addr, start_instant, args.pairs, &lease);
    let elapsed_s = t0.elapsed().as_secs_f64();
    let stats1 = handle.snapshot().loop_stats;
    let load = load.stop();
    server.stop();
    rt.shutdown();
    let mut p = pairs.map_err(CliError::Failed)?;

    let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
    let (_, arr99) = median_p99(&mut p.arrival_to_applied_ms);
    let (_, send99) = median_p99(&mut p.send_to_applied_ms);
    println!(
        "e-stops: {}/{} accepted ({:.1} %) in {elapsed_s:.1} s; resets answered busy and sent again: {}",
        p.accepted,
        args.pairs,
        100.0 * p.accepted as f64 / args.pairs as f64,
        p.reset_retries
    );
    println!(
        "arrival -> applied: p99 {arr99:.2} ms, max {:.2} ms (target: p99 <= {:.1} ms = 2 loop \
         periods + 2 ms, max <= 20 ms)",
        max(&p.arrival_to_applied_ms),
        2.0 * period_ms + 2.0
    );
    println!(
        "send -> applied: p99 {send99:.2} ms, max {:.2} ms",
        max(&p.send_to_applied_ms)
    );
    let rest_total = load.rest_2xx + load.rest_429 + load.rest_503 + load.rest_other;
    println!(
        "load: REST {} answers ({:.0}/s reached of {:.0}/s asked): {} 2xx, {} 429, {} 503, {} \
         other; WebSocket {} connected, {} set_controller flooded; loop overruns {}; {}",
        rest_total,
        rest_total as f64 / elapsed_s,
        args.rest as f64 * rate_hz,
        load.rest_2xx,
        load.rest_429,
        load.rest_503,
        load.rest_other,
        load.ws_connected,
        load.ws_flood_sent,
        stats1.overruns.saturating_sub(stats0.overruns),
        machine_load()
    );
    for r in p.refused.iter().take(5) {
        println!("refused: {r}");
    }
    Ok(())
}

/// Sends `PUT /api/controller` on one keep-alive connection every `period` until `running`
/// ends, counting the answers.
async fn rest_client(
    addr: SocketAddr,
    lease: Arc<str>,
    period: Duration,
    running: Arc<AtomicBool>,
    counts: Arc<[AtomicU64; 4]>,
) {
    let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else {
        counts[3].fetch_add(1, Ordering::Relaxed);
        return;
    };
    let _ = s.set_nodelay(true);
    let body = r#"{"kind":"proposed"}"#;
    let req = format!(
        "PUT /api/controller HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         X-Pneumarm-Lease: {lease}\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut buf = vec![0u8; 4096];
    while running.load(Ordering::Relaxed) {
        tick.tick().await;
        if s.write_all(req.as_bytes()).await.is_err() {
            counts[3].fetch_add(1, Ordering::Relaxed);
            return;
        }
        // Answers are small and come whole; the status is the second word.
        let Ok(n) = s.read(&mut buf).await else {
            counts[3].fetch_add(1, Ordering::Relaxed);
            return;
        };
        let head = String::from_utf8_lossy(&buf[..n]);
        let class = match head.split_whitespace().nth(1) {
            Some(c) if c.starts_with('2') => 0,
            Some("429") => 1,
            Some("503") => 2,
            _ => 3,
        };
        counts[class].fetch_add(1, Ordering::Relaxed);
    }
}

/// Runs the hidden `pneumarm bench estop-clients`: connects, says `ready`, loads the server
/// until `stop` on stdin, then prints its [`LoadReport`].
pub fn run_clients(args: &EstopClientsArgs) -> Result<(), CliError> {
    if !args.addr.ip().is_loopback() {
        return Err(CliError::usage("--addr must be a loopback address"));
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("estop-load")
        .enable_all()
        .build()
        .context("client runtime")?;
    let running = Arc::new(AtomicBool::new(true));
    let counts: Arc<[AtomicU64; 4]> = Arc::new(Default::default());
    let flooded = Arc::new(AtomicU64::new(0));
    let connected = Arc::new(AtomicU64::new(0));
    let period = Duration::try_from_secs_f64(1.0 / args.rate_hz.clamp(1.0, 10_000.0))
        .map_err(|_| CliError::usage("--rate-hz must be a positive number"))?;
    let url = format!("ws://{}/ws", args.addr);
    let lease: Arc<str> = args.lease.as_str().into();
    rt.block_on(async {
        for k in 0..args.ws {
            let Ok((ws, _)) = tokio_tungstenite::connect_async(url.as_str()).await else {
                continue;
            };
            connected.fetch_add(1, Ordering::Relaxed);
            let (mut tx, mut rx) = ws.split();
            tokio::spawn(async move { while let Some(Ok(_)) = rx.next().await {} });
            if k == 0 {
                let (running, flooded) = (running.clone(), flooded.clone());
                tokio::spawn(async move {
                    let msg = r#"{"type":"set_controller","kind":"proposed"}"#;
                    while running.load(Ordering::Relaxed) {
                        if tx.send(Message::Text(msg.into())).await.is_err() {
                            return;
                        }
                        flooded.fetch_add(1, Ordering::Relaxed);
                        tokio::task::yield_now().await;
                    }
                });
            } else {
                // Kept open: the watcher reads states until the end.
                tokio::spawn(async move {
                    let _tx = tx;
                    std::future::pending::<()>().await;
                });
            }
        }
        for _ in 0..args.rest {
            rt_spawn_rest(args.addr, &lease, period, &running, &counts);
        }
    });
    println!("ready");
    std::io::stdout().flush().context("stdout")?;
    let mut line = String::new();
    // "stop", or the end of input when the parent goes away.
    let _ = std::io::stdin().read_line(&mut line);
    running.store(false, Ordering::Relaxed);
    rt.shutdown_timeout(Duration::from_secs(1));
    let report = LoadReport {
        rest_2xx: counts[0].load(Ordering::Relaxed),
        rest_429: counts[1].load(Ordering::Relaxed),
        rest_503: counts[2].load(Ordering::Relaxed),
        rest_other: counts[3].load(Ordering::Relaxed),
        ws_flood_sent: flooded.load(Ordering::Relaxed),
        ws_connected: connected.load(Ordering::Relaxed),
    };
    println!("{}", serde_json::to_string(&report).context("the report")?);
    Ok(())
}

fn rt_spawn_rest(
    addr: SocketAddr,
    lease: &Arc<str>,
    period: Duration,
    running: &Arc<AtomicBool>,
    counts: &Arc<[AtomicU64; 4]>,
) {
    tokio::spawn(rest_client(
        addr,
        lease.clone(),
        period,
        running.clone(),
        counts.clone(),
    ));
}
