//! The hold, in lockstep on a fake clock (deterministic, no sockets, no real time): the whole
//! control loop (`ControlLoop::cycle`, planner, supervisor, the proposed controller) moves the
//! simulated arm (the default truth plant) to each goal of `tests/data/hold_goals.csv`, and from
//! 1 s after `goal_reached` for 15 s the true tool position (forward kinematics of the plant's
//! true angles, not of the measured ones) is sampled every cycle. Three times: with the arm
//! stepped in the loop's thread at the configured rate; behind the emulated CANopen nodes at the
//! bus rate (feedback taken in the synchronous window, set-points applied at the next SYNC); and
//! in-process with the loop told the bus's rate and latency, which the CAN path must match goal
//! by goal (the bus adds nothing the loop is not told about).
//! Each run prints a `# figure:` line per goal and whether it meets the targets (mean <= 0.5 mm
//! and max <= 2 mm at every goal, `goal_reached` at every goal). In-process every target is met
//! and asserted; over CAN the max is not, at the two goals where the arm leans one way all along
//! (docs/results.md, "The hold on the truth plant": the loop's 7.5 ms of bus latency lowers the
//! proposed controller's bandwidth), and the test guards the measured figures against
//! regression, at a margin above them (the run is deterministic).
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

use std::sync::mpsc::sync_channel;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use pneumarm::JointVec;
use pneumarm::config::{ArmConfig, IN_PROCESS_LATENCY_PERIODS};
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::{EventKind, Mode};
use pneumarm_server::can::canopen::node::NodeConfig;
use pneumarm_server::can::frame::CanFrame;
use pneumarm_server::can::nodeset::NodeSet;
use pneumarm_server::can::transport::{CanTransport, MemoryTransport};
use pneumarm_server::plant::can::{CanPlant, CanSpec};
use pneumarm_server::plant::sim::SimPlant;
use pneumarm_server::plant::spec::CAN_LATENCY_PERIODS;
use pneumarm_server::plant::{Observed, Plant};
use pneumarm_server::runtime::clock::{Clock, FakeClock};
use pneumarm_server::runtime::planner::Planner;
use pneumarm_server::runtime::{CommandKind, Runtime, RuntimeParts};

/// The emulated nodes' plant step, µs (as `pneumarm can-nodes` runs them).
const NODE_STEP_US: u64 = 1000;
/// Rest before the goal is sent, s.
const SETTLE_S: f64 = 1.0;
/// The hold window starts this long after `goal_reached` and lasts `HOLD_S`, s.
const SKIP_S: f64 = 1.0;
const HOLD_S: f64 = 15.0;
/// Longest a move may take to report `goal_reached`, s.
const MOVE_TIMEOUT_S: f64 = 20.0;
/// Targets, m.
const TARGET_MEAN_M: f64 = 0.5e-3;
const TARGET_MAX_M: f64 = 2.0e-3;
/// Bounds per path (in-process, over CAN) on the worst goal's mean and max true tool error, m:
/// the means about 20 % above the figures measured on the default truth plant (worst mean 0.118
/// / 0.155 mm); the max on both paths at its target, which both meet (worst 1.78 / 1.98 mm).
const BOUND_MEAN_M: [f64; 2] = [0.14e-3, 0.19e-3];
const BOUND_MAX_M: [f64; 2] = [TARGET_MAX_M, TARGET_MAX_M];

/// How far apart, per goal, the CAN path's mean and max true tool error may be from those of the
/// loop in-process at the bus's rate and latency, m: what the bus itself adds (its frames'
/// rounding, the nodes' timing, the real latency against the declared one; measured 0.012 mm
/// and 0.12 mm at most). An encoder step 190 ppm off the wire's made the means 0.07 mm apart.
const BUS_MEAN_M: f64 = 0.03e-3;
const BUS_MAX_M: f64 = 0.25e-3;

type Truth = Arc<Mutex<JointVec>>;

/// The simulated arm, publishing its true angles after every step.
fn watched(cfg: &ArmConfig) -> (impl Plant + 'static, Truth) {
    let sim = SimPlant::new(cfg, 1).unwrap();
    let truth: Truth = Arc::new(Mutex::new(
        sim.simulator().true_angles_rad().iter().copied().collect(),
    ));
    let published = truth.clone();
    let arm = Observed::new(sim, move |sim: &mut SimPlant, _took| {
        let mut t = published.lock().unwrap();
        t.clear();
        t.extend(sim.simulator().true_angles_rad().iter().copied());
    });
    (arm, truth)
}

/// The node side of the bus: six emulated nodes in front of the watched arm, on the fake clock.
struct Nodes {
    set: NodeSet,
    end: MemoryTransport,
    clock: Arc<FakeClock>,
    out: Vec<CanFrame>,
    t_us: u64,
}

impl Nodes {
    /// One node step: frames in (a SYNC is answered at once), one arm step, frames out; then
    /// the clock moves on.
    fn tick(&mut self) {
        while let Some(f) = self.end.recv(Duration::ZERO).unwrap() {
            self.set.on_frame(self.t_us, &f, &mut self.out);
        }
        self.set
            .step(self.t_us, NODE_STEP_US as f64 * 1e-6, &mut self.out)
            .unwrap();
        for f in self.out.drain(..) {
            self.end.send(&f).unwrap();
        }
        self.clock.advance(Duration::from_micros(NODE_STEP_US));
        self.t_us += NODE_STEP_US;
    }
}

/// The CAN plant as the loop sees it: `advance` sends the SYNC, lets the nodes answer within one
/// node step and takes their feedback in (the synchronous window of `serve --plant can-…`).
fn over_the_bus(plant: CanPlant, nodes: Arc<Mutex<Nodes>>) -> impl Plant + 'static {
    Observed::new(plant, move |plant: &mut CanPlant, _took| {
        nodes.lock().unwrap().tick();
        plant.collect_feedback(Duration::ZERO);
    })
}

/// The hold at one goal.
struct Hold {
    /// Whether the loop reported `goal_reached` (the measured tool inside its tolerance when the
    /// move ended, or within its settling time after).
    reached: bool,
    /// Mean and max true tool error in the hold, m.
    mean_m: f64,
    max_m: f64,
    /// Mean tool error from the measured angles (what the loop sees), m.
    measured_mean_m: f64,
}

/// Builds the loop on `plant`, rests, sends the goal `g`, waits for `goal_reached` and measures
/// the hold. `between` runs after every cycle (the rest of a bus period on the node side).
///
/// One piece: rest, goal, wait for `goal_reached`, measure, in order on one loop and one fake
/// clock.
fn hold_at(
    cfg: &ArmConfig,
    model: &NominalModel,
    plant: Box<dyn Plant>,
    truth: &Truth,
    g: [f64; 2],
    mut between: impl FnMut(),
) -> Result<Hold, String> {
    let (tx, rx) = sync_channel(64);
    let parts = RuntimeParts::for_arm(cfg, model);
    let (mut core, handle) = Runtime::build_with(cfg, plant, tx, rx, parts).unwrap();
    let mut events = handle.events();
    let dt = 1.0 / cfg.control.rate_hz;
    let chain = cfg.chain().unwrap();
    let mut k: u64 = 0;
    let mut cycle = |core: &mut pneumarm_server::runtime::ControlLoop| {
        core.cycle(k as f64 * dt, dt);
        k += 1;
        between();
    };
    for _ in 0..(SETTLE_S / dt) as usize {
        cycle(&mut core);
    }
    let planner = Planner::new(model.clone(), cfg.control.motion);
    let plan = planner
        .plan_goal(g, None, &handle.snapshot().q_ref_rad)
        .map_err(|e| format!("goal {g:?} not planned: {e}"))?;
    let _reply = handle
        .send(CommandKind::Move {
            plan: Box::new(plan),
            goal_m: Some(g),
        })
        .unwrap();
    // The move ends in `holding`, with `goal_reached` if the tool got there.
    let (mut reached, mut holding) = (false, false);
    for _ in 0..(MOVE_TIMEOUT_S / dt) as usize {
        cycle(&mut core);
        while let Ok(e) = events.try_recv() {
            reached |= matches!(e.kind, EventKind::GoalReached { .. });
            holding |= matches!(
                e.kind,
                EventKind::ModeChanged {
                    to: Mode::Holding,
                    ..
                }
            );
        }
        if holding {
            break;
        }
    }
    if !holding {
        return Err(format!(
            "goal {g:?}: the move did not end within {MOVE_TIMEOUT_S} s: {:?}",
            handle.snapshot().mode
        ));
    }
    for _ in 0..(SKIP_S / dt) as usize {
        cycle(&mut core);
    }
    let (mut sum, mut max, mut count, mut measured) = (0.0, 0.0f64, 0usize, 0.0);
    for _ in 0..(HOLD_S / dt) as usize {
        cycle(&mut core);
        let p = chain.forward(&truth.lock().unwrap());
        let e = (p.x - g[0]).hypot(p.y - g[1]);
        sum += e;
        max = max.max(e);
        count += 1;
        let m = handle.snapshot().tool_m;
        measured += (m[0] - g[0]).hypot(m[1] - g[1]);
    }
    let faults = handle.faults();
    if !faults.is_empty() {
        return Err(format!("goal {g:?}: faults in the hold: {faults:?}"));
    }
    Ok(Hold {
        reached,
        mean_m: sum / count as f64,
        max_m: max,
        measured_mean_m: measured / count as f64,
    })
}

fn goals() -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/data/hold_goals.csv"
    ))
    .unwrap();
    let goals: Vec<[f64; 2]> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("x_m"))
        .map(|l| {
            let mut v = l.split(',').map(|s| s.trim().parse::<f64>().unwrap());
            [v.next().unwrap(), v.next().unwrap()]
        })
        .collect();
    assert_eq!(goals.len(), 8, "{text}");
    goals
}

fn in_process(cfg: &ArmConfig, model: &NominalModel, g: [f64; 2]) -> Result<Hold, String> {
    let mut cfg = cfg.clone();
    cfg.control.io_latency_periods = IN_PROCESS_LATENCY_PERIODS;
    let (plant, truth) = watched(&cfg);
    hold_at(&cfg, model, Box::new(plant), &truth, g, || {})
}

/// The bus the CAN path runs on (its rate is the loop's).
fn bus() -> CanSpec {
    CanSpec::parse("can-udp:1:2").unwrap().unwrap()
}

/// In-process, with the loop told exactly what it is told over CAN (the bus's rate and
/// latency): the same controller design and predictor, without the bus.
fn in_process_as_on_the_bus(
    cfg: &ArmConfig,
    model: &NominalModel,
    g: [f64; 2],
) -> Result<Hold, String> {
    let mut cfg = cfg.clone();
    cfg.control.rate_hz = bus().rate_hz;
    cfg.control.io_latency_periods = CAN_LATENCY_PERIODS;
    let (plant, truth) = watched(&cfg);
    hold_at(&cfg, model, Box::new(plant), &truth, g, || {})
}

fn over_can(cfg: &ArmConfig, model: &NominalModel, g: [f64; 2]) -> Result<Hold, String> {
    let spec = bus();
    let mut cfg = cfg.clone();
    cfg.control.rate_hz = spec.rate_hz;
    cfg.control.io_latency_periods = CAN_LATENCY_PERIODS;
    let (master_end, node_end) = MemoryTransport::pair(4096);
    let clock = Arc::new(FakeClock::new());
    let plant = CanPlant::new(
        Box::new(master_end),
        clock.clone() as Arc<dyn Clock>,
        spec.master_config(&cfg),
    )
    .with_feedback_window(Duration::ZERO);
    let (arm, truth) = watched(&cfg);
    let set = NodeSet::new(Box::new(arm), |id| NodeConfig {
        safe_state: cfg.safety.safe_state,
        p_max_pa: cfg.muscle.p_max_pa,
        ..NodeConfig::new(id)
    })
    .unwrap();
    let nodes = Arc::new(Mutex::new(Nodes {
        set,
        end: node_end,
        clock,
        out: Vec::new(),
        t_us: 0,
    }));
    let period_ticks = (1e6 / spec.rate_hz) as u64 / NODE_STEP_US;
    let side = nodes.clone();
    let mut rig = over_the_bus(plant, nodes);
    // Boot-up: the bus cycles until every node's feedback is in (what `CanPlant::start` waits
    // for in real time).
    let dt = 1.0 / spec.rate_hz;
    for _ in 0..(2.0 * spec.rate_hz) as usize {
        if rig.read().is_ok_and(|m| m.q_rad.len() == cfg.n()) {
            break;
        }
        rig.advance(dt).unwrap();
        let mut n = side.lock().unwrap();
        for _ in 1..period_ticks {
            n.tick();
        }
    }
    hold_at(&cfg, model, Box::new(rig), &truth, g, move || {
        let mut n = side.lock().unwrap();
        for _ in 1..period_ticks {
            n.tick();
        }
    })
}

#[test]
fn the_arm_holds_every_goal_in_process_and_over_can() {
    let cfg = ArmConfig::builtin().unwrap();
    let model = NominalModel::from_config(&cfg).unwrap();
    let goals = goals();
    type Run = fn(&ArmConfig, &NominalModel, [f64; 2]) -> Result<Hold, String>;
    let runs: [(&str, Run); 3] = [
        ("in-process", in_process),
        ("over CAN", over_can),
        ("in-process as on the bus", in_process_as_on_the_bus),
    ];
    // One thread per path.
    let results: Vec<(&str, Vec<Result<Hold, String>>)> = std::thread::scope(|s| {
        let handles: Vec<_> = runs
            .iter()
            .map(|&(name, run)| {
                let (cfg, model, goals) = (&cfg, &model, &goals);
                s.spawn(move || (name, goals.iter().map(|&g| run(cfg, model, g)).collect()))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut misses = Vec::new();
    let mut target_misses = 0;
    for (p, (name, holds)) in results.iter().enumerate().take(BOUND_MAX_M.len()) {
        let (mut worst_mean, mut worst_max) = (0.0f64, 0.0f64);
        for (g, h) in goals.iter().zip(holds) {
            match h {
                Ok(h) => {
                    let meets = h.reached && h.mean_m <= TARGET_MEAN_M && h.max_m <= TARGET_MAX_M;
                    target_misses += usize::from(!meets);
                    eprintln!(
                        "# figure: hold {name} at ({:.4}, {:.4}) m: goal_reached {}, true tool mean {:.3} mm, max {:.3} mm (measured tool mean {:.3} mm){}",
                        g[0],
                        g[1],
                        h.reached,
                        1e3 * h.mean_m,
                        1e3 * h.max_m,
                        1e3 * h.measured_mean_m,
                        if meets { "" } else { "; misses the target" }
                    );
                    worst_mean = worst_mean.max(h.mean_m);
                    worst_max = worst_max.max(h.max_m);
                    if !h.reached {
                        misses.push(format!("{name}: no goal_reached at {g:?}"));
                    }
                }
                Err(e) => misses.push(format!("{name}: {e}")),
            }
        }
        if worst_mean > BOUND_MEAN_M[p] || worst_max > BOUND_MAX_M[p] {
            misses.push(format!(
                "{name}: worst mean {:.3} mm (bound {:.2}), worst max {:.3} mm (bound {:.2})",
                1e3 * worst_mean,
                1e3 * BOUND_MEAN_M[p],
                1e3 * worst_max,
                1e3 * BOUND_MAX_M[p]
            ));
        }
    }
    eprintln!(
        "# figure: hold targets (mean <= {} mm, max <= {} mm, goal_reached) missed at {target_misses} of {} goal runs",
        1e3 * TARGET_MEAN_M,
        1e3 * TARGET_MAX_M,
        2 * goals.len()
    );
    // The bus adds nothing the loop is not told about: over CAN the hold is the in-process one
    // at the bus's rate and latency, goal by goal.
    for (g, (can, twin)) in goals.iter().zip(results[1].1.iter().zip(&results[2].1)) {
        let (Ok(can), Ok(twin)) = (can, twin) else {
            misses.push(format!(
                "in-process as on the bus at {g:?}: {twin:?}",
                twin = twin.as_ref().err()
            ));
            continue;
        };
        eprintln!(
            "# figure: hold in-process as on the bus at ({:.4}, {:.4}) m: true tool mean {:.3} mm, max {:.3} mm (over CAN {:+.3} / {:+.3} mm)",
            g[0],
            g[1],
            1e3 * twin.mean_m,
            1e3 * twin.max_m,
            1e3 * (can.mean_m - twin.mean_m),
            1e3 * (can.max_m - twin.max_m)
        );
        if (can.mean_m - twin.mean_m).abs() > BUS_MEAN_M
            || (can.max_m - twin.max_m).abs() > BUS_MAX_M
        {
            misses.push(format!(
                "over CAN at {g:?}: mean {:.3} / max {:.3} mm against {:.3} / {:.3} mm in-process at the bus's rate and latency (allowed {:.2} / {:.2} mm apart)",
                1e3 * can.mean_m,
                1e3 * can.max_m,
                1e3 * twin.mean_m,
                1e3 * twin.max_m,
                1e3 * BUS_MEAN_M,
                1e3 * BUS_MAX_M
            ));
        }
    }
    assert!(misses.is_empty(), "the hold regressed: {misses:#?}");
}
