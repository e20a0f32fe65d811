//! `pneumarm serve --plant can-udp:A:B` against `pneumarm can-nodes --udp B:A`, both the real
//! binary, over loopback only: the bus load is printed at start, a goal is reached over the CAN
//! path as with the same arm in-process, and a killed node heartbeat puts the server in fault.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

use std::time::{Duration, Instant};

use pneumarm::config::ArmConfig;
use pneumarm_tests::{free_port, http, pneumarm, serve, spawn, wait_state};
use serde_json::Value;

/// The arm behind the nodes and in the in-process reference: the simulated arm, which the server's
/// model-based controllers are built for (the `ideal` stand-in has no muscles; in-process the
/// server gives it its own PI, but behind CAN nodes the server cannot tell it apart).
const ARM: &str = "sim";

/// A reachable goal: the tool point of a modest joint pose.
fn goal() -> [f64; 2] {
    let cfg = ArmConfig::builtin().unwrap();
    let p = cfg
        .chain()
        .unwrap()
        .forward(&[0.15, -0.1, 0.1, 0.0, 0.05, -0.1]);
    [p.x, p.y]
}

fn tool_error_m(s: &Value, g: [f64; 2]) -> f64 {
    let t = &s["tool_m"];
    (t[0].as_f64().unwrap() - g[0]).hypot(t[1].as_f64().unwrap() - g[1])
}

/// Posts the goal, waits for holding within 2 mm; returns the time it took and the tool error.
fn reach(addr: std::net::SocketAddr, g: [f64; 2]) -> (f64, f64) {
    // Ready: a generous deadline, a debug build fits the limits at start-up on a loaded machine.
    let (ok, _) = wait_state(addr, 60.0, |s| {
        s["mode"] == "idle" && s["q_rad"].as_array().is_some_and(|q| q.len() == 6)
    });
    assert!(ok, "server idle with 6 joints");
    let t0 = Instant::now();
    let (code, body) = http(
        addr,
        "POST",
        "/api/goal",
        Some(&format!(r#"{{"x_m":{},"y_m":{}}}"#, g[0], g[1])),
    );
    assert_eq!(code, 202, "{body}");
    std::thread::sleep(Duration::from_millis(100));
    // Holding, with the tool within 2 mm of the goal (the arm may still creep in after the
    // trajectory ends).
    let (ok, s) = wait_state(addr, 15.0, |s| {
        s["mode"] == "holding" && tool_error_m(s, g) < 2e-3
    });
    assert!(ok, "holding within 2 mm after the move: {s}");
    (t0.elapsed().as_secs_f64(), tool_error_m(&s, g))
}

#[test]
fn a_goal_is_reached_over_can_as_in_process_and_a_dead_heartbeat_faults() {
    let g = goal();
    // The same arm in-process: the reference.
    let (ref_srv, ref_addr) = serve(&["--plant", ARM]);
    let (t_ref, e_ref) = reach(ref_addr, g);
    // Stopped before the CAN pair starts: each loop spins at real-time priority before its
    // deadlines, and three such threads on a 2-core machine starve one another.
    drop(ref_srv);

    let (a, b) = (free_port(), free_port());
    let nodes = spawn(pneumarm(&[
        "can-nodes",
        "--udp",
        &format!("{b}:{a}"),
        "--arm",
        ARM,
        "--duration-s",
        "60",
        "--kill-heartbeat",
        "5@20",
    ]));
    let (srv, addr) = serve(&["--plant", &format!("can-udp:{a}:{b}")]);
    let load = srv.lines.recv_timeout(Duration::from_secs(5)).unwrap();
    assert!(
        load.contains("CAN bus load at 200 Hz: 27.6 % nominal, 33.4 % worst case"),
        "{load}"
    );
    let (t_can, e_can) = reach(addr, g);
    eprintln!(
        "goal ({:.4}, {:.4}) m: in-process {:.2} mm in {t_ref:.2} s, over CAN {:.2} mm in {t_can:.2} s",
        g[0],
        g[1],
        1e3 * e_ref,
        1e3 * e_can
    );
    assert!(e_ref < 2e-3 && e_can < 2e-3, "{e_ref} {e_can}");
    let (_, s) = wait_state(addr, 1.0, |_| true);
    assert_eq!(
        s["loop"]["rate_hz"], 200.0,
        "the loop runs at the bus rate: {s}"
    );

    // Node 5's heartbeat stops 20 s after can-nodes started: the server latches fault.
    let (ok, s) = wait_state(addr, 25.0, |s| s["mode"] == "fault");
    assert!(ok, "{s}");
    let faults = s["faults"].to_string();
    assert!(
        faults.contains("can_heartbeat_lost") && faults.contains("node 5"),
        "{faults}"
    );
    let (code, _) = http(
        addr,
        "POST",
        "/api/goal",
        Some(&format!(r#"{{"x_m":{},"y_m":{}}}"#, g[0], g[1])),
    );
    assert_eq!(code, 409, "goals refused while the fault is latched");
    let safe = (0..50)
        .filter_map(|_| nodes.lines.recv_timeout(Duration::from_millis(100)).ok())
        .find(|l| l.contains("all_safe"));
    let safe = safe.expect("can-nodes reported every valve safe");
    eprintln!("measured: {safe}");
}

#[test]
fn a_rate_that_overloads_the_bus_is_refused_with_the_arithmetic() {
    let out = pneumarm(&[
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--plant",
        "can-udp:1:2@600",
    ])
    .output()
    .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refused") && err.contains("600 Hz") && err.contains("worst case"),
        "{err}"
    );
}
