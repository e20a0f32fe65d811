//! End-to-end against an independent peer: python-can + cantools emulate the six nodes from
//! `assets/arm.dbc` (tests/can_peer/nodes.py) over cannelloni on loopback UDP, and the CAN plant
//! runs start-up, set-points (one above p_max, so clamped), and a heartbeat loss against them.
//! Needs the venv of `scripts/setup.sh` (`.venv/`, or `PNEUMARM_PYTHON`); skips, saying so,
//! without it.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pneumarm::plant::PressureCommand;
use pneumarm_server::can::canopen::master::{MasterConfig, codes};
use pneumarm_server::can::udp::UdpTransport;
use pneumarm_server::plant::Plant;
use pneumarm_server::plant::can::CanPlant;
use pneumarm_server::runtime::clock::MonotonicClock;
use std::sync::Arc;

fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("PNEUMARM_PYTHON") {
        return Some(p.into());
    }
    let venv = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python"));
    venv.exists().then_some(venv)
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn json_f64(line: &str, key: &str) -> Option<f64> {
    let k = format!("\"{key}\": ");
    let i = line.find(&k)? + k.len();
    line[i..].split([',', '}']).next()?.trim().parse().ok()
}

#[test]
fn python_can_cantools_nodes_against_the_master() {
    let Some(py) = python() else {
        assert!(
            std::env::var_os("PNEUMARM_CAN_PEER_REQUIRED").is_none(),
            "PNEUMARM_CAN_PEER_REQUIRED is set but there is no .venv/bin/python"
        );
        eprintln!(
            "skipped: python CAN peer: no .venv/bin/python (run scripts/setup.sh) and no PNEUMARM_PYTHON"
        );
        return;
    };
    let (a, b) = (free_port(), free_port());
    let mut plant = CanPlant::new(
        Box::new(UdpTransport::loopback(a, b).unwrap()),
        Arc::new(MonotonicClock::new()),
        MasterConfig::new(6, 200.0),
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/can_peer/nodes.py");
    let mut child = Command::new(&py)
        .args([
            script,
            "--udp",
            &format!("{b}:{a}"),
            "--duration",
            "6",
            "--kill-heartbeat",
            "2@3.5",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let lines = std::thread::Builder::new()
        .name("python-peer".into())
        .spawn(move || {
            BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
                .collect::<Vec<String>>()
        })
        .unwrap();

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
    let m = settled.expect("feedback before the kill");
    // The python arm: pressures follow the set-points, angle = 0.1 °/kPa × (p1 − p2).
    assert!(
        (m.pressure_pa[0][0] - 600e3).abs() < 5e3,
        "clamped: {:?}",
        m.pressure_pa[0]
    );
    assert!(
        (m.q_rad[0].to_degrees() - 50.0).abs() < 1.5,
        "{}",
        m.q_rad[0].to_degrees()
    );
    for i in 1..6 {
        assert!(
            (m.pressure_pa[i][0] - 300e3).abs() < 5e3,
            "{:?}",
            m.pressure_pa[i]
        );
        assert!(
            (m.q_rad[i].to_degrees() - 20.0).abs() < 1.5,
            "{}",
            m.q_rad[i].to_degrees()
        );
    }
    let faults = plant.health().faults;
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0].code, codes::HEARTBEAT_LOST);
    assert!(
        faults[0].message.contains("node 2"),
        "{}",
        faults[0].message
    );

    let status = child.wait().unwrap();
    let lines = lines.join().unwrap();
    assert!(status.success(), "python peer failed: {lines:?}");
    let summary = lines
        .iter()
        .find(|l| l.contains("\"summary\""))
        .expect("summary line");
    eprintln!("python peer: {summary}");
    for key in ["undecodable", "clamp_violations", "malformed_datagrams"] {
        assert_eq!(json_f64(summary, key), Some(0.0), "{key}: {summary}");
    }
    let period = json_f64(summary, "sync_period_mean_ms").unwrap();
    assert!((period - 5.0).abs() < 0.5, "SYNC period {period} ms");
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
