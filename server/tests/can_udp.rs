//! The CAN plant against the real `pneumarm can-nodes` binary over the loopback UDP tunnel
//! (cannelloni framing): start-up, set-points reaching the simulated valves, and a killed node
//! heartbeat putting the master in fault and every valve in the safe state in time.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Proc, free_port, pneumarm, spawn};
use pneumarm::plant::PressureCommand;
use pneumarm::protocol::ErrorCode;
use pneumarm_server::can::canopen::master::MasterConfig;
use pneumarm_server::can::udp::UdpTransport;
use pneumarm_server::plant::Plant;
use pneumarm_server::plant::can::CanPlant;
use pneumarm_server::runtime::clock::MonotonicClock;

fn start_nodes(local: u16, remote: u16, extra: &[&str]) -> Proc {
    let udp = format!("{local}:{remote}");
    let mut args = vec!["can-nodes", "--udp", &udp, "--duration-s", "30"];
    args.extend_from_slice(extra);
    spawn(pneumarm(&args))
}

fn plant(local: u16, remote: u16) -> CanPlant {
    let t = UdpTransport::loopback(local, remote).unwrap();
    let cfg = MasterConfig::new(6, 200.0);
    CanPlant::new(Box::new(t), Arc::new(MonotonicClock::new()), cfg)
}

/// Runs the plant at 200 Hz with absolute deadlines for `secs`, calling `cmd` each cycle, at the
/// real-time priority the server's control thread asks for.
fn run(p: &mut CanPlant, secs: f64, mut each: impl FnMut(&mut CanPlant, f64) -> bool) {
    pneumarm_server::runtime::qos::raise_priority("test master");
    let t0 = Instant::now();
    let period = Duration::from_millis(5);
    let mut next = t0;
    while t0.elapsed().as_secs_f64() < secs {
        p.advance(0.005).unwrap();
        if !each(p, t0.elapsed().as_secs_f64()) {
            return;
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
}

#[test]
fn set_points_reach_the_simulated_valves_over_udp() {
    let (a, b) = (free_port(), free_port());
    let _nodes = start_nodes(b, a, &[]);
    let mut p = plant(a, b);
    p.start(Duration::from_secs(5)).expect("start-up");
    let m0 = p.read().unwrap();
    assert_eq!(m0.q_rad.len(), 6);
    // Joint 1: more pressure in muscle 1 than the settled pair; the rest hold their pair.
    let mut cmd = PressureCommand {
        pressure_pa: m0.pressure_pa.clone(),
    };
    cmd.pressure_pa[0] = [450e3, 100e3];
    run(&mut p, 1.5, |p, _| {
        p.write(&cmd).unwrap();
        true
    });
    assert!(p.health().is_ok(), "{:?}", p.health());
    let m = p.read().unwrap();
    let [p1, p2] = m.pressure_pa[0];
    assert!(
        (p1 - 450e3).abs() < 20e3 && (p2 - 100e3).abs() < 20e3,
        "{p1} {p2}"
    );
    assert!(
        (m.q_rad[0] - m0.q_rad[0]).abs() > 0.01,
        "joint 1 moved: {} → {}",
        m0.q_rad[0],
        m.q_rad[0]
    );
    assert_eq!(p.master().lost_frames().iter().sum::<u64>(), 0);
}

#[test]
fn a_killed_heartbeat_faults_and_every_valve_goes_safe_in_time() {
    let (a, b) = (free_port(), free_port());
    let nodes = start_nodes(b, a, &["--kill-heartbeat", "3@1.0"]);
    let mut p = plant(a, b);
    p.start(Duration::from_secs(5)).expect("start-up");
    let hold = PressureCommand {
        pressure_pa: p.read().unwrap().pressure_pa,
    };
    let mut fault_at = None;
    run(&mut p, 3.0, |p, t| {
        p.write(&hold).unwrap();
        if !p.health().is_ok() {
            fault_at = Some(t);
            return false;
        }
        true
    });
    let faults = p.health().faults;
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0].code, ErrorCode::CanHeartbeatLost);
    assert!(
        faults[0].message.contains("node 3"),
        "{}",
        faults[0].message
    );
    assert!(fault_at.is_some());
    // Keep the bus cycling so the safe set-points are applied and reported.
    run(&mut p, 0.3, |_, _| true);
    let mut all_safe = None;
    while let Ok(line) = nodes.lines.recv_timeout(Duration::from_secs(2)) {
        if line.contains(r#""event":"all_safe""#) {
            all_safe = Some(line);
            break;
        }
    }
    let line = all_safe.expect("can-nodes reported every valve safe");
    let ms = |key: &str| -> f64 {
        let i = line.find(key).unwrap() + key.len() + 2;
        line[i..].split([',', '}']).next().unwrap().parse().unwrap()
    };
    let after_last = ms("\"after_last_heartbeat_ms");
    eprintln!("measured: {line}");
    // Bound: 3 heartbeat periods (60 ms) + one 5 ms cycle after the last heartbeat; 20 ms of
    // slack for the scheduler of a shared, loaded 2-core machine (the figure is printed above).
    assert!(after_last > 55.0 && after_last < 85.0, "{line}");
}
