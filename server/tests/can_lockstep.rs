//! The simulated arm behind the emulated CAN nodes, stepped in lockstep on a fake clock (no
//! sockets, no real time, deterministic): the proposed controller holds a joint step over the
//! CANopen cycle (feedback one SYNC old, set-points applied at the next SYNC) about as well as
//! it holds the same arm in-process at the same rate.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

use std::sync::Arc;
use std::time::Duration;

use pneumarm::config::{ArmConfig, IN_PROCESS_LATENCY_PERIODS};
use pneumarm::control::{ControllerSet, Reference};
use pneumarm::plant::{Measurement, PressureCommand};
use pneumarm_server::can::canopen::node::NodeConfig;
use pneumarm_server::can::nodeset::NodeSet;
use pneumarm_server::can::transport::{CanTransport, MemoryTransport};
use pneumarm_server::plant::Plant;
use pneumarm_server::plant::can::{CanPlant, CanSpec};
use pneumarm_server::plant::sim::SimPlant;
use pneumarm_server::plant::spec::CAN_LATENCY_PERIODS;
use pneumarm_server::runtime::clock::{Clock, FakeClock};

/// The nodes' plant step, µs (as `pneumarm can-nodes` runs them).
const NODE_STEP_US: u64 = 1000;
/// Run length and the hold window at its end, s.
const RUN_S: f64 = 10.0;
const HOLD_S: f64 = 4.0;

/// A modest pose, held from rest.
const Q_REF: [f64; 6] = [0.15, -0.1, 0.1, 0.0, 0.05, -0.1];

/// Steps the loop every `period_us` against `plant` (`tick` steps whatever else runs, once per
/// node step, and moves the clock on). The loop reads `window_ticks` node steps after its
/// `advance` (the synchronous window), taking feedback in with `collect` first. Returns the
/// largest joint error in the hold window, rad.
fn hold_error<P: Plant>(
    cfg: &ArmConfig,
    plant: &mut P,
    mut tick: impl FnMut(u64),
    mut collect: impl FnMut(&mut P),
    period_us: u64,
    window_ticks: u64,
) -> f64 {
    let dt = period_us as f64 * 1e-6;
    let mut ctrl = ControllerSet::from_config(cfg).unwrap();
    let reference = Reference {
        q_rad: Q_REF.iter().copied().collect(),
    };
    let mut worst: f64 = 0.0;
    let mut started = false;
    let mut meas = Measurement::default();
    let total_us = (RUN_S * 1e6) as u64;
    let mut t = 0;
    while t < total_us {
        if t % period_us == 0 {
            plant.advance(dt).unwrap();
        }
        if t % period_us == window_ticks * NODE_STEP_US {
            collect(plant);
            if let Ok(m) = plant.read() {
                meas = m;
                if !started {
                    let held = PressureCommand {
                        pressure_pa: meas.pressure_pa.clone(),
                    };
                    ctrl.take_over(&meas, &reference, &held);
                    started = true;
                }
                let cmd = ctrl.step(dt, &meas, &reference);
                plant.write(&cmd).unwrap();
                if t as f64 * 1e-6 > RUN_S - HOLD_S {
                    for (q, r) in meas.q_rad.iter().zip(&Q_REF) {
                        worst = worst.max((q - r).abs());
                    }
                }
            }
        }
        tick(t);
        t += NODE_STEP_US;
    }
    assert!(plant.health().is_ok(), "{:?}", plant.health());
    assert!(started && meas.q_rad.len() == Q_REF.len(), "the loop ran");
    worst
}

fn over_can(mut cfg: ArmConfig) -> f64 {
    let spec = CanSpec::parse("can-udp:1:2").unwrap().unwrap();
    cfg.control.rate_hz = spec.rate_hz;
    cfg.control.io_latency_periods = CAN_LATENCY_PERIODS;
    let (master_end, mut node_end) = MemoryTransport::pair(4096);
    let clock = Arc::new(FakeClock::new());
    // No waiting inside `advance` on a fake clock: the nodes answer the SYNC in `tick`, and the
    // loop takes their feedback in (the synchronous window) before it reads.
    let mut plant = CanPlant::new(
        Box::new(master_end),
        clock.clone() as Arc<dyn Clock>,
        spec.master_config(&cfg),
    )
    .with_feedback_window(Duration::ZERO);
    let mut nodes = NodeSet::new(Box::new(SimPlant::new(&cfg, 1).unwrap()), |id| NodeConfig {
        safe_state: cfg.safety.safe_state,
        p_max_pa: cfg.muscle.p_max_pa,
        ..NodeConfig::new(id)
    })
    .unwrap();
    let mut out = Vec::new();
    let period_us = (1e6 / spec.rate_hz) as u64;
    let tick = |t: u64| {
        // The nodes: frames in (a SYNC is answered at once), one arm step, frames out; then
        // the clock moves on.
        while let Some(f) = node_end.recv(Duration::ZERO).unwrap() {
            nodes.on_frame(t, &f, &mut out);
        }
        nodes.step(t, NODE_STEP_US as f64 * 1e-6, &mut out).unwrap();
        for f in out.drain(..) {
            node_end.send(&f).unwrap();
        }
        clock.advance(Duration::from_micros(NODE_STEP_US));
    };
    let collect = |p: &mut CanPlant| p.collect_feedback(Duration::ZERO);
    hold_error(&cfg, &mut plant, tick, collect, period_us, 1)
}

fn in_process(mut cfg: ArmConfig, rate_hz: f64) -> f64 {
    cfg.control.rate_hz = rate_hz;
    cfg.control.io_latency_periods = IN_PROCESS_LATENCY_PERIODS;
    let mut plant = SimPlant::new(&cfg, 1).unwrap();
    hold_error(&cfg, &mut plant, |_| {}, |_| {}, (1e6 / rate_hz) as u64, 0)
}

#[test]
fn the_sim_arm_holds_over_can_about_as_well_as_in_process() {
    let cfg = ArmConfig::builtin().unwrap();
    let can = over_can(cfg.clone());
    let local = in_process(cfg, CanSpec::parse("can-udp:1:2").unwrap().unwrap().rate_hz);
    eprintln!(
        "# figure: worst joint error in the hold, over CAN {:.3}°, in-process {:.3}°",
        can.to_degrees(),
        local.to_degrees()
    );
    // The bus adds a period of latency: some loss, not a different arm.
    assert!(
        can < 1.0f64.to_radians() && can < 2.0 * local.max(0.1f64.to_radians()),
        "over CAN {:.3}°, in-process {:.3}°",
        can.to_degrees(),
        local.to_degrees()
    );
}
