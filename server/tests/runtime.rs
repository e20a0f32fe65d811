//! The runtime driven cycle by cycle with time passed in (a fake clock), and the fixed-rate
//! thread on a [`FakeClock`]: supervisor latches, watchdog, goals, timing statistics.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::sync::mpsc::sync_channel;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use pneumarm::JointVec;
use pneumarm::config::{ArmConfig, SafeState};
use pneumarm::nominal::NominalModel;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::protocol::{EventKind, Mode};
use pneumarm_server::plant::{IdealPlant, Observed, Plant, PlantError};
use pneumarm_server::runtime::clock::{Clock, FakeClock};
use pneumarm_server::runtime::planner::Planner;
use pneumarm_server::runtime::{
    COMMAND_QUEUE, CommandKind, ControlLoop, Refusal, Runtime, RuntimeHandle, SendError,
};

const DT: f64 = 0.002;

fn cfg() -> ArmConfig {
    ArmConfig::builtin().unwrap()
}

fn build(cfg: &ArmConfig) -> (ControlLoop, RuntimeHandle) {
    let (tx, rx) = sync_channel(COMMAND_QUEUE);
    Runtime::build(cfg, Box::new(IdealPlant::new(cfg.n())), tx, rx).unwrap()
}

/// Runs cycles from `t` for `secs`, returning the new time.
fn run_for(core: &mut ControlLoop, t: &mut f64, secs: f64) {
    let end = *t + secs;
    while *t < end {
        *t += DT;
        core.cycle(*t, DT);
    }
}

fn q(v: &[f64]) -> JointVec {
    v.iter().copied().collect()
}

fn answer(
    core: &mut ControlLoop,
    h: &RuntimeHandle,
    t: &mut f64,
    kind: CommandKind,
) -> Result<Mode, Refusal> {
    let mut rx = h.send(kind).unwrap();
    *t += DT;
    core.cycle(*t, DT);
    rx.try_recv().unwrap()
}

/// A joint move to `goal` from the reference `h` publishes (before the first cycle: the ideal
/// plant's rest at q = 0), planned as the API plans it.
fn moves(h: &RuntimeHandle, goal: &[f64]) -> CommandKind {
    static PLANNER: OnceLock<Planner> = OnceLock::new();
    let planner = PLANNER.get_or_init(|| {
        let cfg = cfg();
        Planner::new(NominalModel::from_config(&cfg).unwrap(), cfg.control.motion)
    });
    let mut from = h.snapshot().q_ref_rad;
    if from.is_empty() {
        from = q(&[0.0; 6]);
    }
    let plan = planner.plan_joints(goal, Some(0.5), &from).unwrap();
    CommandKind::Move {
        plan: Box::new(plan),
        goal_m: None,
    }
}

/// Starts a move of joint 1 to `q1_rad` and runs 0.3 s of it.
fn mid_move(core: &mut ControlLoop, h: &RuntimeHandle, t: &mut f64, q1_rad: f64) {
    let goal = [q1_rad, 0.0, 0.0, 0.0, 0.0, 0.0];
    answer(core, h, t, moves(h, &goal)).unwrap();
    run_for(core, t, 0.3);
}

#[test]
fn a_move_ends_in_holding_at_the_goal() {
    let cfg = cfg();
    let (mut core, h) = build(&cfg);
    let mut events = h.events();
    let mut t = 0.0;
    run_for(&mut core, &mut t, 0.1);
    assert_eq!(h.snapshot().mode, Mode::Idle);
    let goal = [0.2, -0.1, 0.1, 0.0, 0.05, -0.2];
    assert_eq!(
        answer(&mut core, &h, &mut t, moves(&h, &goal)),
        Ok(Mode::Moving)
    );
    run_for(&mut core, &mut t, 0.2);
    assert_eq!(h.snapshot().mode, Mode::Moving);
    run_for(&mut core, &mut t, 2.0);
    let s = h.snapshot();
    assert_eq!(s.mode, Mode::Holding);
    for (m, g) in s.q_rad.iter().zip(goal) {
        assert!((m - g).abs() < 2e-3, "{:?}", s.q_rad);
    }
    let e1 = events.try_recv().unwrap();
    let e2 = events.try_recv().unwrap();
    assert_eq!(
        e1.kind,
        EventKind::ModeChanged {
            from: Mode::Idle,
            to: Mode::Moving
        }
    );
    assert_eq!(
        e2.kind,
        EventKind::ModeChanged {
            from: Mode::Moving,
            to: Mode::Holding
        }
    );
    assert_eq!(e2.seq, e1.seq + 1);
    // The history holds every cycle at loop rate.
    let hist = h.history(1.0, 500.0);
    assert!((499..=501).contains(&hist.len()), "{}", hist.len());
}

#[test]
fn estop_latches_until_reset_and_reset_never_moves() {
    let cfg = cfg();
    let (mut core, h) = build(&cfg);
    let mut t = 0.0;
    mid_move(&mut core, &h, &mut t, 0.3);
    assert_eq!(
        answer(&mut core, &h, &mut t, CommandKind::Estop),
        Ok(Mode::Estop)
    );
    let refused = answer(&mut core, &h, &mut t, moves(&h, &[0.0; 6]));
    assert_eq!(refused, Err(Refusal::Latched(Mode::Estop)));
    run_for(&mut core, &mut t, 0.5);
    assert_eq!(h.snapshot().mode, Mode::Estop);
    assert_eq!(
        answer(&mut core, &h, &mut t, CommandKind::Reset),
        Ok(Mode::Holding)
    );
    let at_reset = h.snapshot();
    run_for(&mut core, &mut t, 1.0);
    let later = h.snapshot();
    assert_eq!(later.mode, Mode::Holding);
    // Holding where it was measured at reset: no motion starts.
    for (a, b) in at_reset.q_ref_rad.iter().zip(&later.q_ref_rad) {
        assert!((a - b).abs() < 1e-12);
    }
    assert_eq!(
        answer(&mut core, &h, &mut t, moves(&h, &[0.0; 6])),
        Ok(Mode::Moving)
    );
}

#[test]
fn stop_holds_the_measured_position_latched() {
    let cfg = cfg();
    let (mut core, h) = build(&cfg);
    let mut t = 0.0;
    mid_move(&mut core, &h, &mut t, 0.35);
    assert_eq!(
        answer(&mut core, &h, &mut t, CommandKind::Stop),
        Ok(Mode::Stopped)
    );
    let s = h.snapshot();
    assert!(
        s.q_rad[0] > 0.01 && s.q_rad[0] < 0.34,
        "stopped mid-move: {}",
        s.q_rad[0]
    );
    run_for(&mut core, &mut t, 1.0);
    let s2 = h.snapshot();
    assert_eq!(s2.mode, Mode::Stopped);
    assert!(
        (s2.q_rad[0] - s.q_ref_rad[0]).abs() < 5e-3,
        "{} vs {}",
        s2.q_rad[0],
        s.q_ref_rad[0]
    );
    let teleop = CommandKind::Teleop {
        q_goal_rad: q(&[0.0; 6]),
        goal_m: [0.0, 0.6],
    };
    assert_eq!(
        answer(&mut core, &h, &mut t, teleop),
        Err(Refusal::Latched(Mode::Stopped))
    );
}

#[test]
fn teleop_watchdog_holds_when_goals_stop() {
    let cfg = cfg();
    let (mut core, h) = build(&cfg);
    let mut t = 0.0;
    let teleop = |v: f64| CommandKind::Teleop {
        q_goal_rad: q(&[v, 0.0, 0.0, 0.0, 0.0, 0.0]),
        goal_m: [0.0, 0.6],
    };
    // Goals every 100 ms keep teleop alive.
    for k in 0..10 {
        assert_eq!(
            answer(&mut core, &h, &mut t, teleop(0.05 * f64::from(k))),
            Ok(Mode::Teleop)
        );
        run_for(&mut core, &mut t, 0.1);
        assert_eq!(h.snapshot().mode, Mode::Teleop);
    }
    // 200 ms after the last goal: still teleop; 260 ms: the 250 ms watchdog has fired.
    run_for(&mut core, &mut t, 0.1);
    assert_eq!(h.snapshot().mode, Mode::Teleop);
    run_for(&mut core, &mut t, 0.06);
    let s = h.snapshot();
    assert_eq!(s.mode, Mode::Holding);
    // Holds where it is measured to be: the reference stops moving.
    run_for(&mut core, &mut t, 0.5);
    assert!((h.snapshot().q_ref_rad[0] - s.q_ref_rad[0]).abs() < 1e-12);
}

#[test]
fn references_never_leave_the_limits() {
    let cfg = cfg();
    let (mut core, h) = build(&cfg);
    let mut t = 0.0;
    let qmax = cfg.qmax_rad()[0];
    let wild = CommandKind::Teleop {
        q_goal_rad: q(&[3.0, -3.0, 3.0, 0.0, 0.0, 0.0]),
        goal_m: [0.0, 0.6],
    };
    answer(&mut core, &h, &mut t, wild).unwrap();
    for _ in 0..500 {
        t += DT;
        core.cycle(t, DT);
        let s = h.snapshot();
        assert!(
            s.q_ref_rad.iter().all(|v| v.abs() <= qmax + 1e-12),
            "{:?}",
            s.q_ref_rad
        );
    }
}

/// A plant that reports a fault on demand (`fail`: its reads; `link_down`: its start-up), and
/// counts the cycles it is given.
struct FaultyPlant {
    inner: IdealPlant,
    fail: Arc<std::sync::atomic::AtomicBool>,
    link_down: bool,
    safe: Arc<std::sync::Mutex<Option<SafeState>>>,
    cycles: Arc<std::sync::atomic::AtomicUsize>,
}

impl FaultyPlant {
    fn new(n: usize) -> Self {
        Self {
            inner: IdealPlant::new(n),
            fail: Arc::default(),
            link_down: false,
            safe: Arc::default(),
            cycles: Arc::default(),
        }
    }
}

impl Plant for FaultyPlant {
    fn joints(&self) -> usize {
        self.inner.joints()
    }
    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        self.cycles
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        self.inner.advance(dt_s)
    }
    fn read(&mut self) -> Result<Measurement, PlantError> {
        if self.fail.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(PlantError::Link("sensor timeout".into()));
        }
        self.inner.read()
    }
    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        self.inner.write(cmd)
    }
    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        *self.safe.lock().unwrap() = Some(state);
        self.inner.safe_state(state)
    }
    fn health(&self) -> PlantHealth {
        PlantHealth::default()
    }
    fn start_up(&mut self) -> Result<(), PlantError> {
        if self.link_down {
            return Err(PlantError::Link("no node answers".into()));
        }
        self.inner.start_up()
    }
}

#[test]
fn a_link_that_does_not_come_up_fails_the_start_and_runs_no_cycle() {
    let cfg = cfg();
    let plant = FaultyPlant {
        link_down: true,
        ..FaultyPlant::new(cfg.n())
    };
    let cycles = plant.cycles.clone();
    let clock = Arc::new(pneumarm_server::runtime::clock::MonotonicClock::new());
    let Err(e) = Runtime::start(&cfg, Box::new(plant), clock) else {
        panic!("the runtime started without its link");
    };
    assert!(e.to_string().contains("no node answers"), "{e}");
    assert_eq!(cycles.load(std::sync::atomic::Ordering::SeqCst), 0);
}

#[test]
fn a_plant_failure_latches_fault_and_safe_state() {
    let mut cfg = cfg();
    cfg.safety.safe_state = SafeState::Vent;
    let plant = FaultyPlant::new(6);
    let (fail, safe) = (plant.fail.clone(), plant.safe.clone());
    let (tx, rx) = sync_channel(COMMAND_QUEUE);
    let (mut core, h) = Runtime::build(&cfg, Box::new(plant), tx, rx).unwrap();
    let mut t = 0.0;
    run_for(&mut core, &mut t, 0.1);
    fail.store(true, std::sync::atomic::Ordering::SeqCst);
    run_for(&mut core, &mut t, 0.01);
    assert_eq!(h.snapshot().mode, Mode::Fault);
    assert_eq!(*safe.lock().unwrap(), Some(SafeState::Vent));
    assert_eq!(h.faults()[0].code, pneumarm::protocol::ErrorCode::Plant);
    assert!(
        h.snapshot()
            .pressure_ref_pa
            .iter()
            .flatten()
            .all(|p| *p == 0.0)
    );
    assert_eq!(
        answer(&mut core, &h, &mut t, moves(&h, &[0.0; 6])),
        Err(Refusal::Latched(Mode::Fault))
    );
    fail.store(false, std::sync::atomic::Ordering::SeqCst);
    assert_eq!(
        answer(&mut core, &h, &mut t, CommandKind::Reset),
        Ok(Mode::Holding)
    );
    assert!(h.faults().is_empty());
}

#[test]
fn a_full_command_queue_refuses_instead_of_blocking() {
    let cfg = cfg();
    let (_core, h) = build(&cfg);
    let mut last = Ok(());
    for _ in 0..=COMMAND_QUEUE {
        last = h.send(CommandKind::Stop).map(|_| ());
    }
    assert_eq!(last, Err(SendError::Busy));
}

/// A plant that makes every tenth cycle take 3 ms on a fake clock (100 µs the others).
fn slow_plant(clock: FakeClock) -> impl Plant + 'static {
    let mut k = 0u32;
    Observed::new(IdealPlant::new(6), move |_: &mut IdealPlant, _took| {
        k += 1;
        let us = if k.is_multiple_of(10) { 3000 } else { 100 };
        clock.advance(Duration::from_micros(us));
    })
}

#[test]
fn the_thread_counts_overruns_without_catching_up() {
    let cfg = cfg();
    let clock = FakeClock::new();
    let plant = slow_plant(clock.clone());
    let rt = Runtime::start(&cfg, Box::new(plant), Arc::new(clock.clone())).unwrap();
    let h = rt.handle();
    // Let it run a few simulated seconds (reading the state as the API does meanwhile).
    while clock.now() < Duration::from_secs(3) {
        std::thread::yield_now();
        let _ = h.cycle();
    }
    rt.shutdown();
    let s = h.snapshot();
    let cycles = s.cycle as f64;
    let overruns = s.loop_stats.overruns as f64;
    // Every tenth cycle overruns; nothing else does.
    assert!(
        (overruns / cycles - 0.1).abs() < 0.01,
        "{overruns} of {cycles}"
    );
    // An overrun period is 3.0 ms, the next starts at once (no short catch-up period).
    assert_eq!(s.loop_stats.period_max_us, 3000.0);
    assert_eq!(s.loop_stats.period_p50_us, 2000.0);
    let sim_s = clock.now().as_secs_f64();
    // 9 cycles of 2 ms + 1 of 3 ms per 10: 2.1 ms mean.
    assert!((sim_s / cycles - 0.0021).abs() < 5e-5, "{}", sim_s / cycles);
}
