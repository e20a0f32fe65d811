//! One control cycle ([`ControlLoop::cycle`]) and the fixed-rate thread around it ([`run`]).
//!
//! The cycle allocates nothing in steady state: every vector is fixed-capacity, the snapshot is
//! written into a recycled buffer of the lock-free state cell, history goes to a preallocated
//! ring. Only rare paths (a command's reply, an event, a fault) touch the heap. It takes no lock
//! a normal-priority thread can hold it up on ([`super::publish`]; the history ring only with
//! `try_lock`). It does not log while it runs either (a log line is a write to stderr under its
//! lock, which blocks when a pipe is full): the relay logs the events it delivers.
//!
//! One piece: [`ControlLoop`]'s methods are the steps of one cycle (sense, handle commands,
//! supervise, track, actuate, publish) over the same state, and each reads as a stage of
//! [`ControlLoop::cycle`]; [`run`] is the fixed-rate thread around it. The parts that stand on
//! their own are already beside it: the supervisor, the controllers, the reference source, the
//! ways out in `publish.rs`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::Duration;

use arrayvec::ArrayVec;
use pneumarm::config::{ArmConfig, SafeState};
use pneumarm::kinematics::Chain;
use pneumarm::limits::LimitPairs;
use pneumarm::nominal::NominalModel;
use pneumarm::plant::{Measurement, PressureCommand};
use pneumarm::protocol::{ControllerKind, ErrorCode, EventKind, Fault, Mode};
use pneumarm::{JointVec, MAX_JOINTS};
use tokio::sync::oneshot;

use super::clock::Clock;
use super::controller::{Controllers, zero_pressures};
use super::history::{HistoryWriter, Sample, SharedRing};
use super::publish::{FaultCell, Outbox, Outgoing, RecordTap, StateCell, StateWriter};
use super::reference::ReferenceSource;
use super::stats::PeriodStats;
use super::stop_lane::{Application, StopLane};
use super::supervisor::{Refusal, Request, Supervisor};
use super::{Command, CommandKind, Event, Reply, STATS_WINDOW_S, StartError, zeros};
use crate::plant::Plant;

/// Commands handled per cycle at most, so a flood cannot stretch a cycle.
const COMMANDS_PER_CYCLE: usize = 8;
/// A move counts as reached when the tool is this close to its goal, m.
const GOAL_TOL_M: f64 = 1e-3;
/// Joint goals count as reached within this, rad.
const JOINT_TOL_RAD: f64 = 2e-3;
/// After a move's reference ends, wait at most this long for the arm to settle, s.
const SETTLE_S: f64 = 3.0;
/// Load-dependent limits are refreshed every this many cycles (they follow the pose slowly).
const LIMITS_EVERY: u64 = 10;
/// Loop statistics are summarised every this many cycles.
const STATS_EVERY: u64 = 50;

/// The loop's channels to the rest of the server.
pub(crate) struct LoopIo {
    /// Commands in.
    pub cmd_rx: Receiver<Command>,
    /// Latest state out.
    pub state: StateCell,
    /// Events and replies out.
    pub outbox: Outbox,
    /// The history ring.
    pub history: SharedRing,
    /// Active faults.
    pub faults: FaultCell,
    /// The watchdog's and the relay's alarms.
    pub alarms: Arc<super::watchdog::Alarms>,
    /// Every cycle's snapshot, while a recording runs.
    pub record: Arc<RecordTap>,
    /// Stop and e-stop, checked first every cycle.
    pub lane: Arc<StopLane>,
}

/// The loop's state: plant, supervisor, reference, controllers and the outgoing channels.
pub struct ControlLoop {
    n: usize,
    chain: Chain,
    plant: Box<dyn Plant>,
    controllers: Controllers,
    kind: ControllerKind,
    sup: Supervisor,
    safe_state: SafeState,
    reference: ReferenceSource,
    teleop_speed_rad_s: f64,
    move_end_s: f64,
    goal_m: Option<[f64; 2]>,
    goal_q: JointVec,
    q_ref: JointVec,
    /// The nominal model whose current limits the references keep inside (`None`: the fixed
    /// design range, for the stand-in controllers).
    model: Option<NominalModel>,
    design_limits: LimitPairs,
    limits: LimitPairs,
    payload_kg: f64,
    meas: Measurement,
    cmd: PressureCommand,
    started: bool,
    stats: PeriodStats,
    cycles: u64,
    cmd_rx: Receiver<Command>,
    state: StateWriter,
    outbox: Outbox,
    history: HistoryWriter,
    faults: FaultCell,
    alarms: Arc<super::watchdog::Alarms>,
    record: Arc<RecordTap>,
    seq: u64,
    replies: ArrayVec<(oneshot::Sender<Reply>, Reply), COMMANDS_PER_CYCLE>,
    lane: Arc<StopLane>,
    /// The newest stop-lane request applied.
    lane_upto: u64,
    /// This cycle's stop-lane application, answered after publishing.
    lane_applied: Option<Application>,
}

impl ControlLoop {
    /// A loop for `cfg` on `plant`, idle at the plant's first reading.
    pub(crate) fn new(
        cfg: &ArmConfig,
        plant: Box<dyn Plant>,
        io: LoopIo,
        parts: super::RuntimeParts,
    ) -> Result<Self, StartError> {
        let n = cfg.n();
        let design_limits: LimitPairs = cfg.qmax_rad().iter().map(|&m| [-m, m]).collect();
        Ok(Self {
            model: parts.model,
            limits: design_limits.clone(),
            design_limits,
            payload_kg: cfg.masses.payload_kg,
            n,
            chain: cfg.chain()?,
            plant,
            controllers: parts.controllers,
            kind: ControllerKind::default(),
            sup: Supervisor::new(cfg.safety.teleop_watchdog_ms / 1000.0),
            safe_state: cfg.safety.safe_state,
            reference: ReferenceSource::Hold,
            teleop_speed_rad_s: parts.teleop_speed_rad_s,
            move_end_s: 0.0,
            goal_m: None,
            goal_q: zeros(n),
            q_ref: zeros(n),
            meas: Measurement::default(),
            cmd: PressureCommand {
                pressure_pa: zero_pressures(n),
            },
            started: false,
            stats: PeriodStats::new(cfg.control.rate_hz, STATS_WINDOW_S),
            cycles: 0,
            cmd_rx: io.cmd_rx,
            state: StateWriter::new(io.state),
            outbox: io.outbox,
            history: HistoryWriter::new(io.history),
            faults: io.faults,
            alarms: io.alarms,
            record: io.record,
            seq: 0,
            replies: ArrayVec::new(),
            lane: {
                io.lane.attach();
                io.lane
            },
            lane_upto: 0,
            lane_applied: None,
        })
    }

    /// Hands events and replies to `outbox` from now on (the relay thread's).
    pub(crate) fn set_outbox(&mut self, outbox: Outbox) {
        self.outbox = outbox;
    }

    /// The supervisor's mode.
    pub fn mode(&self) -> Mode {
        self.sup.mode()
    }

    /// Records a period (start to start) for the published statistics, µs.
    pub fn record_period(&mut self, period_us: f64) {
        self.stats.record(period_us);
    }

    /// Counts a missed deadline.
    pub fn record_overrun(&mut self) {
        self.stats.overrun();
    }

    /// One cycle at `now_s`, `dt_s` after the previous one.
    pub fn cycle(&mut self, now_s: f64, dt_s: f64) {
        if self.alarms.take_stall() {
            let message = "the control loop stalled; the watchdog put the valves in the safe state";
            self.raise_fault(now_s, ErrorCode::LoopStalled, message);
        }
        if self.alarms.take_relay_panic() {
            let message = "the loop's relay thread panicked; events or replies may have been lost";
            self.raise_fault(now_s, ErrorCode::RelayPanic, message);
        }
        if let Err(e) = self.sense(dt_s) {
            self.raise_fault(now_s, ErrorCode::Plant, &e.to_string());
        }
        if self.cycles.is_multiple_of(LIMITS_EVERY) {
            self.limits = match &self.model {
                Some(m) => m.limits_rad(&self.meas.q_rad),
                None => self.design_limits.clone(),
            };
        }
        if !self.started {
            // Idle holds wherever the arm is found.
            self.started = true;
            self.hold_measured();
        }
        self.take_lane(now_s);
        let health = self.plant.health();
        if !health.is_ok() && self.sup.mode() != Mode::Fault {
            for f in &health.faults {
                self.raise_fault(now_s, f.code, &f.message);
            }
        }
        for _ in 0..COMMANDS_PER_CYCLE {
            match self.cmd_rx.try_recv() {
                Ok(c) => self.handle(c, now_s),
                Err(_) => break,
            }
        }
        if self.sup.tick(now_s) {
            self.hold_measured();
            self.emit(
                now_s,
                EventKind::ModeChanged {
                    from: Mode::Teleop,
                    to: Mode::Holding,
                },
            );
        }
        self.track(now_s, dt_s);
        self.actuate(now_s, dt_s);
        self.publish(now_s);
        // Answer after publishing, so a requester that got its answer sees the new state.
        if let Some(app) = self.lane_applied.take() {
            self.outbox.push(Outgoing::Applied(self.lane.clone(), app));
        }
        for (tx, r) in self.replies.drain(..) {
            self.outbox.push(Outgoing::Reply(tx, r));
        }
        self.outbox.flush();
    }

    fn sense(&mut self, dt_s: f64) -> Result<(), crate::plant::PlantError> {
        self.plant.advance(dt_s)?;
        self.meas = self.plant.read()?;
        if self.meas.q_rad.len() != self.n {
            return Err(crate::plant::PlantError::Link(format!(
                "{} angles for {} joints",
                self.meas.q_rad.len(),
                self.n
            )));
        }
        Ok(())
    }

    fn hold_measured(&mut self) {
        self.reference = ReferenceSource::Hold;
        self.goal_m = None;
        self.q_ref.clear();
        self.q_ref.extend(self.meas.q_rad.iter().copied());
        self.clamp_ref();
    }

    fn clamp_ref(&mut self) {
        for (q, [lo, hi]) in self.q_ref.iter_mut().zip(&self.limits) {
            *q = q.clamp(*lo, *hi);
        }
    }

    /// The stop lane, before any queued command: what is latched is applied now, and every
    /// request up to the newest number is answered with this cycle's time.
    fn take_lane(&mut self, now_s: f64) {
        let taken = self.lane.take();
        // Stop and e-stop are never refused (the supervisor keeps the stronger latch).
        if taken.stop {
            let _ = self.decide(CommandKind::Stop, now_s);
        }
        if taken.estop {
            let _ = self.decide(CommandKind::Estop, now_s);
        }
        if taken.upto > self.lane_upto {
            self.lane_upto = taken.upto;
            self.lane_applied = Some(Application {
                upto: taken.upto,
                time_s: now_s,
                mode: self.sup.mode(),
            });
        }
    }

    /// Applies `kind` and announces a mode change; the mode after it.
    fn decide(&mut self, kind: CommandKind, now_s: f64) -> Reply {
        let before = self.sup.mode();
        let result = self.apply(kind, now_s);
        let after = self.sup.mode();
        if after != before {
            self.emit(
                now_s,
                EventKind::ModeChanged {
                    from: before,
                    to: after,
                },
            );
        }
        result.map(|()| after)
    }

    fn handle(&mut self, c: Command, now_s: f64) {
        let result = if c.kind == CommandKind::Reset && c.sent_after < self.lane_upto {
            Err(Refusal::Superseded)
        } else {
            self.decide(c.kind, now_s)
        };
        if let Some(reply) = c.reply {
            // At most COMMANDS_PER_CYCLE commands are handled per cycle, so this always fits.
            let _ = self.replies.try_push((reply, result));
        }
    }

    /// Takes the command by value: a plan's trajectory moves into the reference, never copied.
    fn apply(&mut self, kind: CommandKind, now_s: f64) -> Result<(), Refusal> {
        match kind {
            CommandKind::Move { plan, goal_m } => {
                if plan.q_goal_rad.len() != self.n {
                    return Err(Refusal::BadGoal);
                }
                self.sup.request(Request::Move, now_s)?;
                self.goal_q.clone_from(&plan.q_goal_rad);
                // The trajectory starts at the reference the planner saw (a few ms ago; the
                // same one while holding). The one it replaces is freed here: a rare path, like
                // a reply.
                self.move_end_s = now_s + plan.duration_s;
                self.goal_m = goal_m;
                self.reference = ReferenceSource::Move {
                    trajectory: plan.trajectory,
                    t0_s: now_s,
                };
            }
            CommandKind::Teleop { q_goal_rad, goal_m } => {
                if q_goal_rad.len() != self.n {
                    return Err(Refusal::BadGoal);
                }
                self.sup.request(Request::Teleop, now_s)?;
                self.reference = ReferenceSource::Track {
                    target: q_goal_rad,
                    speed_rad_s: self.teleop_speed_rad_s,
                };
                self.goal_m = Some(goal_m);
            }
            CommandKind::Stop => {
                self.sup.request(Request::Stop, now_s)?;
                if self.sup.mode() == Mode::Stopped {
                    self.hold_measured();
                }
            }
            CommandKind::Estop => {
                let was = self.sup.mode();
                self.sup.request(Request::Estop, now_s)?;
                if was != Mode::Estop && self.sup.mode() == Mode::Estop {
                    self.enter_safe_state(now_s);
                }
            }
            CommandKind::Reset => {
                let was_latched = self.sup.mode().is_latched();
                self.sup.request(Request::Reset, now_s)?;
                if was_latched {
                    // The plant's own latches too (a CAN plant restarts its nodes).
                    if let Err(e) = self.plant.reset() {
                        self.push_fault(now_s, ErrorCode::PlantReset, &e.to_string());
                    }
                    self.hold_measured();
                    self.controllers
                        .restart(self.kind, &self.meas, &self.q_ref, &self.cmd);
                    if !self.faults.load().is_empty() {
                        self.faults.store(Arc::new(Vec::new()));
                    }
                }
            }
            CommandKind::Announce(kind) => self.emit(now_s, kind),
            CommandKind::SetPayload(change) => self.set_payload(*change, now_s)?,
            CommandKind::SetController(k) => {
                self.sup.request(Request::Controller, now_s)?;
                if k != self.kind {
                    self.kind = k;
                    // Bumpless: the new controller continues from the last command.
                    self.controllers
                        .switch_to(self.kind, &self.meas, &self.q_ref);
                    self.emit(now_s, EventKind::ControllerChanged { controller: k });
                }
            }
        }
        Ok(())
    }

    /// Carries another payload: refused while moving, and where the measured pose would leave
    /// the new current limits or cannot be held with it at all (joint named); else the limits, the controllers (taking over bumplessly
    /// from the last command) and the plant change together, the reference is clamped into the
    /// new limits and clients are told to fetch the new workspace.
    fn set_payload(&mut self, change: super::PayloadChange, now_s: f64) -> Result<(), Refusal> {
        let mode = self.sup.mode();
        if matches!(mode, Mode::Moving | Mode::Teleop) {
            return Err(Refusal::Moving(mode));
        }
        let limits = change
            .model
            .current_limits_rad(&self.meas.q_rad)
            .map_err(Refusal::Unholdable)?;
        if let Some((i, (q, [lo, hi]))) = self
            .meas
            .q_rad
            .iter()
            .zip(&limits)
            .enumerate()
            .find(|(_, (q, [lo, hi]))| !(lo..=hi).contains(q))
        {
            return Err(Refusal::OutsideLimits {
                joint: i + 1,
                q_rad: *q,
                lo_rad: *lo,
                hi_rad: *hi,
            });
        }
        // The old parts are freed here: a rare path, like a reply.
        self.model = Some(change.model);
        self.limits = limits;
        self.payload_kg = change.payload_kg;
        if let Some(mut c) = change.controllers {
            c.restart(self.kind, &self.meas, &self.q_ref, &self.cmd);
            self.controllers = c;
        }
        self.plant.set_payload_kg(change.payload_kg);
        self.clamp_ref();
        self.emit(
            now_s,
            EventKind::Workspace {
                payload_kg: change.payload_kg,
            },
        );
        Ok(())
    }

    fn enter_safe_state(&mut self, now_s: f64) {
        self.reference = ReferenceSource::Hold;
        self.goal_m = None;
        if let Err(e) = self.plant.safe_state(self.safe_state) {
            // Nothing safer is left to do in software; report it.
            self.push_fault(now_s, ErrorCode::SafeState, &e.to_string());
        }
        // The published command says what the valves now do.
        crate::plant::apply_safe_state(&mut self.cmd, self.safe_state);
    }

    fn push_fault(&mut self, now_s: f64, code: ErrorCode, message: &str) {
        let fault = Fault {
            code,
            message: message.into(),
        };
        // A rare path: a new list, published whole (readers never block the loop).
        let mut list = Vec::clone(&self.faults.load());
        list.push(fault.clone());
        self.faults.store(Arc::new(list));
        self.emit(now_s, EventKind::Fault(fault));
    }

    fn raise_fault(&mut self, now_s: f64, code: ErrorCode, message: &str) {
        let before = self.sup.mode();
        if before == Mode::Fault {
            return;
        }
        self.sup.fault();
        // Logged by the relay when it delivers the events (logging writes to stderr under a lock).
        self.push_fault(now_s, code, message);
        self.emit(
            now_s,
            EventKind::ModeChanged {
                from: before,
                to: Mode::Fault,
            },
        );
        self.enter_safe_state(now_s);
    }

    fn track(&mut self, now_s: f64, dt_s: f64) {
        let done = self.reference.sample(now_s, dt_s, &mut self.q_ref);
        self.clamp_ref();
        if self.sup.mode() != Mode::Moving || !done {
            return;
        }
        let tool = self.chain.forward(&self.meas.q_rad);
        let reached = match self.goal_m {
            Some(g) => (tool.x - g[0]).hypot(tool.y - g[1]) < GOAL_TOL_M,
            None => self
                .meas
                .q_rad
                .iter()
                .zip(&self.goal_q)
                .all(|(q, g)| (q - g).abs() < JOINT_TOL_RAD),
        };
        if reached || now_s > self.move_end_s + SETTLE_S {
            self.reference = ReferenceSource::Hold;
            self.sup.move_done();
            self.emit(
                now_s,
                EventKind::ModeChanged {
                    from: Mode::Moving,
                    to: Mode::Holding,
                },
            );
            if reached && let Some(g) = self.goal_m {
                self.emit(now_s, EventKind::GoalReached { goal_m: g });
            }
        }
    }

    fn actuate(&mut self, now_s: f64, dt_s: f64) {
        if matches!(self.sup.mode(), Mode::Estop | Mode::Fault) {
            return;
        }
        self.controllers
            .step(self.kind, dt_s, &self.meas, &self.q_ref, &mut self.cmd);
        if let Err(e) = self.plant.write(&self.cmd) {
            self.raise_fault(now_s, ErrorCode::Plant, &e.to_string());
        }
    }

    fn publish(&mut self, now_s: f64) {
        self.cycles += 1;
        let tool = self.chain.forward(&self.meas.q_rad);
        let mut sample = Sample {
            time_s: now_s,
            mode: self.sup.mode(),
            n: self.n.min(MAX_JOINTS) as u8,
            tool_m: [tool.x, tool.y],
            ..Sample::default()
        };
        for i in 0..self.n {
            // A plant that failed to read may have left fewer angles (the fault is raised).
            sample.q_rad[i] = self.meas.q_rad.get(i).copied().unwrap_or_default();
            sample.q_ref_rad[i] = self.q_ref.get(i).copied().unwrap_or_default();
            sample.pressure_pa[i] = self.meas.pressure_pa.get(i).copied().unwrap_or_default();
            sample.pressure_ref_pa[i] = self.cmd.pressure_pa.get(i).copied().unwrap_or_default();
        }
        self.history.push(sample);
        let summarise = self.cycles % STATS_EVERY == 1;
        let stats = summarise.then(|| self.stats.summary());
        let overruns = self.stats.overruns();
        self.state.publish(|s| {
            s.time_s = now_s;
            s.cycle = self.cycles;
            s.mode = self.sup.mode();
            s.controller = self.kind;
            s.q_rad.clone_from(&self.meas.q_rad);
            s.q_ref_rad.clone_from(&self.q_ref);
            s.qd_rad_s.clone_from(&self.meas.qd_rad_s);
            s.q_limit_rad.clone_from(&self.limits);
            s.pressure_pa.clone_from(&self.meas.pressure_pa);
            s.pressure_ref_pa.clone_from(&self.cmd.pressure_pa);
            s.tool_m = [tool.x, tool.y];
            s.goal_m = self.goal_m;
            s.payload_kg = self.payload_kg;
            if let Some(st) = stats {
                s.loop_stats = st;
            }
            s.loop_stats.overruns = overruns;
        });
        self.record.push(self.state.latest());
    }

    fn emit(&mut self, now_s: f64, kind: EventKind) {
        self.seq += 1;
        self.outbox.push(Outgoing::Event(Event {
            seq: self.seq,
            time_s: now_s,
            kind,
        }));
    }

    /// After a panic in a cycle: latch `fault` (valves to the safe state) and publish it. The
    /// loop's own state may be inconsistent; only the supervisor, the plant and the cells are
    /// touched.
    pub fn fail(&mut self, now_s: f64, code: ErrorCode, message: &str) {
        self.raise_fault(now_s, code, message);
        self.outbox.flush();
        let mode = self.sup.mode();
        self.state.publish(|s| {
            s.mode = mode;
            s.time_s = now_s;
        });
    }

    /// Final act: valves to the safe state (graceful shutdown).
    pub fn shutdown(&mut self) {
        if let Err(e) = self.plant.safe_state(self.safe_state) {
            tracing::error!("safe state on shutdown: {e}");
        } else {
            tracing::info!(state = ?self.safe_state, "valves in the safe state");
        }
    }
}

/// The fixed-rate thread body: absolute deadlines `t_k = t_0 + k·period`; an overrun starts the
/// next cycle at once and re-bases the deadlines (no burst catch-up). The caller has raised the
/// thread to real-time priority (`Runtime::start_with`, before the plant's start-up).
pub fn run(mut core: ControlLoop, clock: &dyn Clock, period: Duration, stop: &AtomicBool) {
    let period_s = period.as_secs_f64();
    let mut deadline = clock.now();
    let mut last_start: Option<Duration> = None;
    while !stop.load(Ordering::Relaxed) {
        let start = clock.now();
        let dt_s = match last_start {
            Some(prev) => {
                let p = start.saturating_sub(prev);
                core.record_period(p.as_secs_f64() * 1e6);
                // A stalled thread must not make the simulator take one giant step.
                p.as_secs_f64().min(5.0 * period_s)
            }
            None => period_s,
        };
        last_start = Some(start);
        let now_s = start.as_secs_f64();
        let cycled =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| core.cycle(now_s, dt_s)));
        if cycled.is_err() {
            // The panic message went to stderr through the panic hook. The thread ends here;
            // the watchdog sees it end and applies the safe state through the plant as well.
            let message = "the control loop panicked; restart the server";
            let failed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                core.fail(now_s, ErrorCode::LoopPanic, message)
            }));
            if failed.is_err() {
                tracing::error!("the control loop panicked, and again while latching the fault");
            } else {
                tracing::error!(
                    "the control loop panicked: valves in the safe state, fault latched"
                );
            }
            return;
        }
        deadline += period;
        let now = clock.now();
        if now > deadline {
            core.record_overrun();
            deadline = now;
        } else {
            clock.sleep_until(deadline);
        }
    }
    core.shutdown();
}
