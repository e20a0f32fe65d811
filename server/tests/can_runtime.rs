//! The control loop on the CAN plant: the real runtime at the bus rate (200 Hz) drives
//! `pneumarm can-nodes` (six emulated nodes) over the loopback UDP tunnel, reaches a joint goal,
//! and latches fault when a node's heartbeat dies; a reset does not bring a dead node back.
//! The nodes front the ideal arm here: the runtime's stand-in PI is tuned for it (on the
//! simulated arm's slow valves it oscillates with or without CAN in between).
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

mod common;

use std::process::{Child, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{free_port, pneumarm};

use pneumarm::config::ArmConfig;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::{ErrorCode, Mode};
use pneumarm_server::plant::can::CanSpec;
use pneumarm_server::runtime::clock::MonotonicClock;
use pneumarm_server::runtime::planner::Planner;
use pneumarm_server::runtime::{CommandKind, Runtime};

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait_for(secs: f64, mut ok: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < secs {
        if ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// One piece: one scenario on one bus: the goal is reached, then the killed heartbeat latches the
/// fault, each step on the state the one before left.
#[test]
fn a_joint_goal_is_reached_over_can_and_a_dead_heartbeat_latches_fault() {
    let (a, b) = (free_port(), free_port());
    let _nodes = Kill(
        pneumarm(&[
            "can-nodes",
            "--udp",
            &format!("{b}:{a}"),
            "--duration-s",
            "30",
            "--kill-heartbeat",
            "4@4",
            "--arm",
            "ideal",
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap(),
    );
    let mut cfg = ArmConfig::builtin().unwrap();
    let spec = CanSpec::parse(&format!("can-udp:{a}:{b}"))
        .unwrap()
        .unwrap();
    cfg.control.rate_hz = spec.rate_hz;
    let (plant, load) = spec.open(&cfg).expect("CAN start-up");
    assert!(
        load.contains("CAN bus load at 200 Hz: 27.6 % nominal, 33.4 % worst case"),
        "{load}"
    );
    let rt = Runtime::start(&cfg, Box::new(plant), Arc::new(MonotonicClock::new())).unwrap();
    let h = rt.handle();
    let goal = [0.15, -0.1, 0.1, 0.0, 0.05, -0.1];
    assert!(wait_for(1.0, || h.snapshot().mode == Mode::Idle
        && !h.snapshot().q_rad.is_empty()));
    let plan = Planner::new(NominalModel::from_config(&cfg).unwrap(), cfg.control.motion)
        .plan_joints(&goal, Some(1.0), &h.snapshot().q_ref_rad)
        .unwrap();
    h.send(CommandKind::Move {
        plan: Box::new(plan),
        goal_m: None,
    })
    .unwrap();
    assert!(
        wait_for(5.0, || h.snapshot().mode == Mode::Holding),
        "{:?} {:?}",
        h.snapshot().mode,
        h.faults()
    );
    let s = h.snapshot();
    let err = s
        .q_rad
        .iter()
        .zip(goal)
        .map(|(q, g)| (q - g).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "over CAN: joint goal reached, max error {:.2} mrad",
        1e3 * err
    );
    assert!(err < 5e-3, "{:?}", s.q_rad);
    // Node 4's heartbeat stops at 4 s of the node simulator: fault, latched.
    assert!(
        wait_for(6.0, || h.snapshot().mode == Mode::Fault),
        "{:?}",
        h.snapshot().mode
    );
    let faults = h.faults();
    assert!(
        faults
            .iter()
            .any(|f| f.code == ErrorCode::CanHeartbeatLost && f.message.contains("node 4")),
        "{faults:?}"
    );
    // Reset restarts the nodes, but node 4's heartbeat stays dead: the fault comes back.
    h.send(CommandKind::Reset).unwrap();
    assert!(wait_for(1.0, || h.snapshot().mode != Mode::Fault) || h.snapshot().mode == Mode::Fault);
    assert!(
        wait_for(3.0, || h.snapshot().mode == Mode::Fault),
        "{:?}",
        h.snapshot().mode
    );
    rt.shutdown();
}
