//! `pneumarm bench soak --seconds N`: a server started as `serve` starts it (in this process, on
//! 127.0.0.1:0) under a mixed load for N seconds: WebSocket clients that connect, read a few
//! states and leave, one teleop stream, REST goals, and e-stop/reset cycles. Prints the process's
//! resident memory after the warm-up and at the end, the loop's worst p99 period error and its
//! overruns, and every answer by kind: the expected refusals (a goal while latched, a rate limit)
//! apart from errors. The clients that command take the operator lease from each other: the
//! teleop stream every second, the goals and resets before each (a teleop goal after a take-over
//! is an expected `lease_required`). Loopback only, bounded in time.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

use super::machine::machine_load;
use crate::cli::error::CliError;
use crate::cli::http::Background;
use crate::cli::serve::{Started, start};
use crate::plant::spec::PlantSpec;

/// Arguments of `pneumarm bench soak`.
#[derive(Debug, Args)]
pub struct SoakBenchArgs {
    /// Seconds of load after the warm-up.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Seconds of load before the first memory reading (by default long enough for the loop's
    /// 60 s history ring to fill).
    #[arg(long, default_value_t = 65.0)]
    pub warm_up_s: f64,
    /// Plant backend.
    #[arg(long, default_value = "sim")]
    pub plant: PlantSpec,
}

/// Answers counted by what was sent and what came back (`"goal 202"`, `"ws error latched"`).
#[derive(Default)]
struct Tally(Mutex<BTreeMap<String, u64>>);

impl Tally {
    fn add(&self, what: String) {
        if let Ok(mut m) = self.0.lock() {
            *m.entry(what).or_default() += 1;
        }
    }
}

/// Resident memory of this process, KiB.
fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// One REST request on its own connection; the status and the error code, if any (with the
/// message, for an answer the load does not expect).
fn rest(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
    lease: Option<&str>,
) -> (u16, String) {
    let Some(resp) = exchange(addr, method, path, body, lease) else {
        return (0, "io".into());
    };
    let status = resp
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let error = resp
        .split_once("\r\n\r\n")
        .and_then(|(_, b)| serde_json::from_str::<serde_json::Value>(b).ok())
        .map(|v| v["error"].clone())
        .unwrap_or_default();
    let code = error["code"].as_str().unwrap_or_default();
    if expected(status, code) {
        (status, code.to_owned())
    } else {
        // An error is counted with what the server said, its numbers masked so that one kind
        // of error is one line.
        let message: String = error["message"]
            .as_str()
            .unwrap_or_default()
            .chars()
            .map(|c| if c.is_ascii_digit() { '#' } else { c })
            .take(100)
            .collect();
        (status, format!("{code}: {message}"))
    }
}

/// One request on its own connection (with `X-Pneumarm-Lease: lease` if given): the whole
/// answer, or `None` when the connection failed.
fn exchange(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
    lease: Option<&str>,
) -> Option<String> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).ok()?;
    let _ = s.set_read_timeout(Some(Duration::from_secs(15)));
    let lease = lease.map_or_else(String::new, |l| format!("X-Pneumarm-Lease: {l}\r\n"));
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         {lease}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let mut resp = String::new();
    s.write_all(req.as_bytes()).ok()?;
    s.read_to_string(&mut resp).ok()?;
    Some(resp)
}

/// Takes the operator lease as `client` (`POST /api/lease/take`): its id.
fn take_lease(addr: SocketAddr, client: &str) -> Option<String> {
    let body = format!(r#"{{"client":"{client}"}}"#);
    let resp = exchange(addr, "POST", "/api/lease/take", &body, None)?;
    let (_, json) = resp.split_once("\r\n\r\n")?;
    let v: serde_json::Value = serde_json::from_str(json).ok()?;
    v["lease_id"].as_str().map(str::to_owned)
}

/// Whether an answer is one the load expects (success, or a refusal the protocol promises).
fn expected(status: u16, code: &str) -> bool {
    (200..300).contains(&status)
        || matches!(
            code,
            "latched" | "rate_limited" | "moving" | "lease_required"
        )
}

/// Runs `pneumarm bench soak`.
pub fn run(args: &SoakBenchArgs) -> Result<(), CliError> {
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 86_400.0) {
        return Err(CliError::usage("--seconds must be in (0, 86400]"));
    }
    if !(args.warm_up_s.is_finite() && (0.0..=3_600.0).contains(&args.warm_up_s)) {
        return Err(CliError::usage("--warm-up-s must be in [0, 3600]"));
    }
    let warm_up = Duration::try_from_secs_f64(args.warm_up_s)
        .map_err(|_| CliError::usage("--warm-up-s must be in [0, 3600]"))?;
    let cfg = pneumarm::config::ArmConfig::builtin().map_err(|e| CliError::usage(e.to_string()))?;
    let Started { rt, state } = start(&cfg, &args.plant, 1, None, None, None)?;
    let handle = rt.handle();
    let server = Background::start(state, "http").map_err(CliError::Failed)?;
    let addr = server.addr();
    println!(
        "bench soak: {:.0} s after {:.0} s of warm-up, plant {}, {}",
        args.seconds,
        args.warm_up_s,
        args.plant,
        machine_load()
    );

    let tally = Arc::new(Tally::default());
    let running = Arc::new(AtomicBool::new(true));
    let clients_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("soak-clients")
        .enable_all()
        .build()
        .context("client runtime")?;
    let url = format!("ws://{addr}/ws");
    spawn_watchers(&clients_rt, &url, &tally, &running);
    spawn_teleop(&clients_rt, &url, &tally, &running);
    let threads = spawn_rest_clients(addr, &tally, &running)?;

    std::thread::sleep(warm_up);
    let rss0 = rss_kib();
    let stats0 = handle.snapshot().loop_stats;
    let t0 = Instant::now();
    let mut worst_error_p99_us: f64 = 0.0;
    let mut min_rss = rss0;
    let mut max_rss = rss0;
    while t0.elapsed().as_secs_f64() < args.seconds {
        std::thread::sleep(Duration::from_secs(1));
        let s = handle.snapshot().loop_stats;
        worst_error_p99_us = worst_error_p99_us.max(s.period_error_p99_us);
        let r = rss_kib();
        min_rss = min_rss.min(r);
        max_rss = max_rss.max(r);
    }
    let rss1 = rss_kib();
    let stats1 = handle.snapshot().loop_stats;
    running.store(false, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    clients_rt.shutdown_timeout(Duration::from_secs(2));
    server.stop();
    rt.shutdown();

    let growth_pct = 100.0 * (rss1 as f64 - rss0 as f64) / rss0.max(1) as f64;
    println!(
        "memory: {:.1} MiB after the warm-up, {:.1} MiB at the end ({growth_pct:+.2} %; \
         {:.1}-{:.1} MiB during)",
        rss0 as f64 / 1024.0,
        rss1 as f64 / 1024.0,
        min_rss as f64 / 1024.0,
        max_rss as f64 / 1024.0
    );
    println!(
        "loop: worst sliding p99 period error {worst_error_p99_us:.1} µs, {} overruns in {:.0} s",
        stats1.overruns.saturating_sub(stats0.overruns),
        t0.elapsed().as_secs_f64()
    );
    print_answers(&tally);
    Ok(())
}

/// Four `/ws` watchers that come and go: each connects, reads five states, closes and comes
/// back 200 ms later.
fn spawn_watchers(
    rt: &tokio::runtime::Runtime,
    url: &str,
    tally: &Arc<Tally>,
    running: &Arc<AtomicBool>,
) {
    for k in 0..4u64 {
        let (url, tally, running) = (url.to_owned(), tally.clone(), running.clone());
        rt.spawn(async move {
            tokio::time::sleep(Duration::from_millis(50 * k)).await;
            while running.load(Ordering::Relaxed) {
                match tokio_tungstenite::connect_async(url.as_str()).await {
                    Ok((mut ws, _)) => {
                        let mut states = 0;
                        while states < 5 {
                            match ws.next().await {
                                Some(Ok(Message::Text(_))) => states += 1,
                                Some(Ok(_)) => {}
                                _ => break,
                            }
                        }
                        let _ = ws.close(None).await;
                        tally.add("ws watcher visit".into());
                    }
                    Err(_) => tally.add("ws watcher connect failed (error)".into()),
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        });
    }
}

/// One teleop stream at 20 Hz on a small circle that takes the operator lease back every
/// second, reconnecting if dropped; the errors it is sent back are tallied.
fn spawn_teleop(
    rt: &tokio::runtime::Runtime,
    url: &str,
    tally: &Arc<Tally>,
    running: &Arc<AtomicBool>,
) {
    let (url, tally, running) = (url.to_owned(), tally.clone(), running.clone());
    rt.spawn(async move {
        let t0 = Instant::now();
        while running.load(Ordering::Relaxed) {
            let Ok((ws, _)) = tokio_tungstenite::connect_async(url.as_str()).await else {
                tally.add("ws teleop connect failed (error)".into());
                tokio::time::sleep(Duration::from_millis(200)).await;
                continue;
            };
            let (mut tx, mut rx) = ws.split();
            let reader_tally = tally.clone();
            let reader = tokio::spawn(async move {
                while let Some(Ok(m)) = rx.next().await {
                    if let Message::Text(t) = m
                        && let Ok(v) = serde_json::from_str::<serde_json::Value>(t.as_str())
                        && v["type"] == "error"
                    {
                        let code = v["code"].as_str().unwrap_or("?").to_owned();
                        let tag = if expected(409, &code) { "" } else { " (error)" };
                        reader_tally.add(format!("ws teleop error {code}{tag}"));
                    }
                }
            });
            let mut tick = tokio::time::interval(Duration::from_millis(50));
            let mut ticks = 0u64;
            while running.load(Ordering::Relaxed) {
                tick.tick().await;
                // The lease, taken back every second (from the goals and resets).
                if ticks.is_multiple_of(20) {
                    let take = serde_json::json!({"type": "lease_take", "client": "soak-teleop"});
                    if tx
                        .send(Message::Text(take.to_string().into()))
                        .await
                        .is_err()
                    {
                        tally.add("ws teleop dropped (error)".into());
                        break;
                    }
                    tally.add("ws teleop lease_take sent".into());
                }
                ticks += 1;
                let a = t0.elapsed().as_secs_f64() * 0.5;
                let msg = serde_json::json!({
                    "type": "teleop_goal",
                    "x_m": 0.1 + 0.03 * a.cos(),
                    "y_m": 0.5 + 0.03 * a.sin(),
                });
                if tx
                    .send(Message::Text(msg.to_string().into()))
                    .await
                    .is_err()
                {
                    tally.add("ws teleop dropped (error)".into());
                    break;
                }
                tally.add("ws teleop_goal sent".into());
            }
            reader.abort();
        }
    });
}

/// REST goals, and e-stop/reset cycles, on threads of their own.
fn spawn_rest_clients(
    addr: SocketAddr,
    tally: &Arc<Tally>,
    running: &Arc<AtomicBool>,
) -> anyhow::Result<Vec<std::thread::JoinHandle<()>>> {
    let mut threads = Vec::new();
    for (name, period, steps) in [
        (
            "soak-goals",
            Duration::from_millis(700),
            vec![("POST", "/api/goal", r#"{"x_m":0.12,"y_m":0.48}"#, "goal")],
        ),
        (
            "soak-estop",
            Duration::from_millis(1500),
            vec![
                ("POST", "/api/estop", "", "estop"),
                ("POST", "/api/reset", "", "reset"),
            ],
        ),
    ] {
        let (tally, running) = (tally.clone(), running.clone());
        let t = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                while running.load(Ordering::Relaxed) {
                    for (method, path, body, what) in &steps {
                        // Motion and mode commands take the lease first (a take-over).
                        let lease = (*what != "estop").then(|| take_lease(addr, name)).flatten();
                        let (status, code) = rest(addr, method, path, body, lease.as_deref());
                        let tag = if expected(status, &code) {
                            ""
                        } else {
                            " (error)"
                        };
                        tally.add(format!("{what} {status} {code}").trim_end().to_owned() + tag);
                        std::thread::sleep(period / steps.len() as u32);
                    }
                }
            })
            .context("starting a client thread")?;
        threads.push(t);
    }
    Ok(threads)
}

/// Prints every kind of answer with its count, and how many were errors other than the
/// expected refusals.
fn print_answers(tally: &Tally) {
    let answers = tally.0.lock().map(|m| m.clone()).unwrap_or_default();
    let errors: u64 = answers
        .iter()
        .filter(|(k, _)| k.ends_with("(error)"))
        .map(|(_, n)| n)
        .sum();
    println!("answers over the whole run (warm-up included):");
    for (what, n) in &answers {
        println!("  {n:>8}  {what}");
    }
    println!(
        "errors (other than the expected refusals): {errors}; {}",
        machine_load()
    );
}
