//! End-to-end against an independent peer: python-can + cantools emulate the six nodes from
//! `assets/arm.dbc` (tests/can_peer/nodes.py) over cannelloni on loopback UDP, and the CAN plant
//! runs start-up, set-points (one above p_max, so clamped), and a heartbeat loss against them.
//! Needs the venv of `scripts/setup.sh` (`.venv/`, or `PNEUMARM_PYTHON`); skips, saying so,
//! without it.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use pneumarm::plant::PressureCommand;
use pneumarm::protocol::ErrorCode;
use pneumarm_server::can::canopen::master::MasterConfig;
use pneumarm_server::can::udp::UdpTransport;
use pneumarm_server::plant::Plant;
use pneumarm_server::plant::can::CanPlant;
use pneumarm_server::runtime::clock::MonotonicClock;
use std::sync::Arc;

/// The two tests run one after the other: each runs a python peer and a 200 Hz loop, and on a
/// 2-core machine two at once starve each other into stale-feedback faults.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The peer's python: `PNEUMARM_PYTHON`, else the project venv. Without one the test is
/// skipped with a note, unless `PNEUMARM_CAN_PEER_REQUIRED` is set (as `scripts/test.sh` sets
/// it): then it fails.
fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("PNEUMARM_PYTHON") {
        return Some(p.into());
    }
    let venv = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python"));
    if venv.exists() {
        return Some(venv);
    }
    assert!(
        std::env::var_os("PNEUMARM_CAN_PEER_REQUIRED").is_none(),
        "PNEUMARM_CAN_PEER_REQUIRED is set but there is no .venv/bin/python"
    );
    eprintln!(
        "skipped: python CAN peer: no .venv/bin/python (run scripts/setup.sh) and no PNEUMARM_PYTHON"
    );
    None
}

/// Waits for the peer's first line, `started`, printed once its imports are done and its socket
/// is bound: the master's start-up gives the nodes 2 s to boot, and starting python with cantools
/// on a loaded machine alone can take longer than that.
fn wait_started(peer: &common::Proc) {
    let first = peer
        .lines
        .recv_timeout(Duration::from_secs(60))
        .expect("the python peer started");
    assert!(first.contains("\"started\""), "{first}");
}

/// The peer's own account of when it did not run (its summary's `stalls_s_ms`: loop gaps longer
/// than a heartbeat period, `[start s, length ms]`), for a fault message: a heartbeat the master
/// declared lost on a node the test did not silence is either the master's mistake or a stall
/// of the peer process of 40 ms or more (two periods unsent, the third due) on the shared machine.
fn stalls(summary: &str) -> String {
    let k = "\"stalls_s_ms\": ";
    let list = summary
        .find(k)
        .map(|i| &summary[i + k.len()..])
        .map(|rest| {
            if rest.starts_with("[]") {
                "[]"
            } else {
                rest.find("]]").map_or(rest, |j| &rest[..j + 2])
            }
        });
    format!(
        "the peer's own stalls [start s, length ms]: {}",
        list.unwrap_or("(not reported)")
    )
}

fn json_f64(line: &str, key: &str) -> Option<f64> {
    let k = format!("\"{key}\": ");
    let i = line.find(&k)? + k.len();
    line[i..].split([',', '}']).next()?.trim().parse().ok()
}

/// One piece: one session with the Python nodes (set-points clamped and followed, a lost
/// heartbeat, the peer's summary of the bus); the steps share the bus and the processes.
#[test]
fn python_can_cantools_nodes_against_the_master() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(py) = python() else {
        return;
    };
    let (a, b) = (common::free_port(), common::free_port());
    let mut plant = CanPlant::new(
        Box::new(UdpTransport::loopback(a, b).unwrap()),
        Arc::new(MonotonicClock::new()),
        MasterConfig::new(6, 200.0),
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/can_peer/nodes.py");
    let mut cmd = Command::new(&py);
    cmd.args([
        script,
        "--udp",
        &format!("{b}:{a}"),
        "--duration",
        "6",
        "--kill-heartbeat",
        "2@3.5",
    ]);
    let mut peer = common::spawn(cmd);
    wait_started(&peer);

    // This thread is the master's control loop: the same real-time priority the server asks for.
    pneumarm_server::runtime::qos::raise_priority("test master");
    plant
        .start(Duration::from_secs(15))
        .expect("start-up against the python nodes");
    let mut cmd = PressureCommand {
        pressure_pa: std::iter::repeat_n([300e3, 100e3], 6).collect(),
    };
    cmd.pressure_pa[0] = [700e3, 100e3]; // above p_max: the master must clamp it to 600 kPa
    let t0 = Instant::now();
    let mut next = t0;
    let mut settled = None;
    let mut fault_at = None;
    let syncs_before = plant.master().syncs_sent();
    while t0.elapsed() < Duration::from_secs(5) {
        plant.advance(0.005).unwrap();
        plant.write(&cmd).unwrap();
        if settled.is_none() && t0.elapsed() > Duration::from_millis(800) {
            settled = Some(plant.read().unwrap());
        }
        if fault_at.is_none() && !plant.health().is_ok() {
            fault_at = Some(t0.elapsed());
        }
        next += Duration::from_millis(5);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let loop_s = t0.elapsed().as_secs_f64();
    let m = settled.expect("feedback before the kill");
    // The python arm: pressures are the set-points, angle → 0.5 rad / 300 kPa × (p1 − p2).
    let k = 0.5 / 300e3;
    let p0 = m.pressure_pa[0];
    assert!((p0[0] - 600e3).abs() < 1e3, "clamped: {p0:?}");
    assert!((m.q_rad[0] - k * 500e3).abs() < 0.01, "{:?}", m.q_rad);
    for i in 1..6 {
        assert!(
            (m.pressure_pa[i][0] - 300e3).abs() < 1e3,
            "{:?}",
            m.pressure_pa
        );
        assert!((m.q_rad[i] - k * 200e3).abs() < 0.01, "{:?}", m.q_rad);
    }
    let faults = plant.health().faults;

    let status = peer.child.wait().unwrap();
    // The reader ends at the peer's EOF, which disconnects the channel.
    let mut lines = Vec::new();
    while let Ok(l) = peer.lines.recv_timeout(Duration::from_secs(5)) {
        lines.push(l);
    }
    assert!(status.success(), "python peer failed: {lines:?}");
    let summary = lines
        .iter()
        .find(|l| l.contains("\"summary\""))
        .expect("summary line");
    eprintln!("python peer: {summary}");
    assert_eq!(faults.len(), 1, "{faults:?}; {}", stalls(summary));
    assert_eq!(faults[0].code, ErrorCode::CanHeartbeatLost);
    assert!(
        faults[0].message.contains("node 2"),
        "{}; {}",
        faults[0].message,
        stalls(summary)
    );
    for key in ["undecodable", "clamp_violations", "malformed_datagrams"] {
        assert_eq!(json_f64(summary, key), Some(0.0), "{key}: {summary}");
    }
    // SYNCs on the 5 ms grid, a missed slot skipped when this thread came late (no catch-up
    // burst): never faster than 5 ms, slower only by the slots the machine's load cost, and the
    // peer sees the period the master sent at.
    let sent = plant.master().syncs_sent() - syncs_before;
    let master_ms = 1e3 * loop_s / sent as f64;
    let period = json_f64(summary, "sync_period_mean_ms").unwrap();
    assert!(
        master_ms > 4.9 && (period - master_ms).abs() < 0.25,
        "SYNC period {period} ms at the peer, {master_ms} ms sent"
    );
    assert!(
        json_f64(summary, "master_heartbeat").unwrap() > 100.0,
        "{summary}"
    );
    let safe = lines
        .iter()
        .find(|l| l.contains("\"all_safe\""))
        .expect("valves safe after the kill");
    let ms = json_f64(safe, "after_kill_ms").unwrap();
    eprintln!("python peer: all valves safe {ms:.1} ms after the heartbeat was killed");
    assert!(ms < 85.0, "{safe}");
}

#[test]
fn python_nodes_drive_the_real_server_to_a_goal_and_into_fault() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(py) = python() else {
        return;
    };
    let (a, b) = (common::free_port(), common::free_port());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/can_peer/nodes.py");
    let mut cmd = Command::new(&py);
    cmd.args([
        script,
        "--udp",
        &format!("{b}:{a}"),
        "--duration",
        "14",
        "--kill-heartbeat",
        "6@9",
    ]);
    let peer = common::spawn(cmd);
    wait_started(&peer);
    let (srv, addr) = common::serve(&["--plant", &format!("can-udp:{a}:{b}")]);
    let load = srv.lines.recv_timeout(Duration::from_secs(5)).unwrap();
    assert!(load.contains("CAN bus load at 200 Hz"), "{load}");
    let (ok, s) = common::wait_state(addr, 10.0, |s| {
        s["mode"] == "idle" && s["q_rad"].as_array().is_some_and(|q| q.len() == 6)
    });
    assert!(ok, "{s}");
    let goal = [0.2, -0.15, 0.1, 0.05, -0.1, 0.15];
    let (code, body) = common::http(
        addr,
        "POST",
        "/api/joints",
        Some(&format!(r#"{{"q_rad":{goal:?}}}"#)),
    );
    assert_eq!(code, 202, "{body}");
    std::thread::sleep(Duration::from_millis(100));
    let max_err = |s: &serde_json::Value| {
        s["q_rad"].as_array().map_or(f64::INFINITY, |q| {
            q.iter()
                .zip(goal)
                .map(|(q, g)| (q.as_f64().unwrap_or(f64::NAN) - g).abs())
                .fold(0.0, f64::max)
        })
    };
    // The server drives the python arm through the bus: it leaves q = 0 towards the goal.
    // (The server's model-based controller expects muscles; the python arm is a linear
    // stand-in, so only the direction and the closed loop are checked here; the goal is
    // reached over CAN in can_serve.rs on the simulated arm.)
    let (ok, s) = common::wait_state(addr, 8.0, |s| max_err(s) < 0.5 * goal[0].abs());
    assert!(ok, "{s}");
    eprintln!(
        "python nodes: the server moved the python arm to within {:.1} mrad of the goal",
        1e3 * max_err(&s)
    );
    let (ok, s) = common::wait_state(addr, 10.0, |s| s["mode"] == "fault");
    assert!(ok, "{s}");
    let mut lines = Vec::new();
    while let Ok(l) = peer.lines.recv_timeout(Duration::from_secs(8)) {
        let done = l.contains("\"summary\"");
        lines.push(l);
        if done {
            break;
        }
    }
    let summary = lines
        .iter()
        .find(|l| l.contains("\"summary\""))
        .expect("summary");
    eprintln!("python peer: {summary}");
    assert!(
        s["faults"].to_string().contains("node 6"),
        "{}; {}",
        s["faults"],
        stalls(summary)
    );
    for key in ["undecodable", "clamp_violations", "malformed_datagrams"] {
        assert_eq!(json_f64(summary, key), Some(0.0), "{key}: {summary}");
    }
    // The valves held after the fault: pressures kept, not vented.
    assert!(!summary.contains("[0.0, 0.0]"), "{summary}");
    let safe = lines
        .iter()
        .find(|l| l.contains("\"all_safe\""))
        .expect("valves safe after the kill");
    eprintln!("python peer: {safe}");
    assert!(json_f64(safe, "after_kill_ms").unwrap() < 85.0, "{safe}");
}
