//! The real-time runtime (docs/design.md §3): a named OS thread runs read sensors → supervisor →
//! reference → controller → write valves at `control.rate_hz` with absolute deadlines; the
//! simulated plant steps in the same thread on the same clock.
//!
//! Talking to it: [`RuntimeHandle`] sends [`Command`]s through a bounded channel (never blocks the
//! loop: it `try_recv`s), reads the latest [`Snapshot`] from a lock-free latest-value cell,
//! subscribes to [`Event`]s on a bounded `broadcast` channel (fed by a relay thread, so the loop
//! never touches a lock or the async runtime: [`publish`]), and reads the 60 s [`history`] ring.
//! Planning (IK, durations) happens in [`planner`] on the caller's side, off the loop.
//!
//! One piece: this file is the runtime's whole surface to the rest of the server, the messages
//! in and out of the loop ([`Command`], [`Event`]; the published state is [`snapshot`]'s), the
//! handle that carries them and [`Runtime`] that starts and stops the thread, so a caller finds
//! every way into the loop in one place; what the loop does with them is in the submodules.

pub mod clock;
pub mod control_loop;
pub mod controller;
pub mod history;
pub mod payload;
pub mod planner;
pub mod publish;
pub mod qos;
pub mod reference;
pub mod snapshot;
pub mod spin;
pub mod stats;
pub mod stop_lane;
pub mod supervisor;
pub mod watchdog;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use publish::{Delivery, FaultCell, Outbox, RecordTap, Relay, StateCell};
use stop_lane::{Applied, LaneKind, StopLane};

use pneumarm::JointVec;
use pneumarm::config::ArmConfig;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::{ControllerKind, EventKind, Fault, Mode, State};
use tokio::sync::{broadcast, oneshot};

use crate::plant::{Plant, PlantError};
use clock::Clock;
pub use control_loop::ControlLoop;
use history::{Ring, SharedRing};
pub use snapshot::Snapshot;
pub use supervisor::Refusal;
use watchdog::{Alarms, Liveness, SharedPlant};

/// Commands waiting for the loop; a full queue refuses more (the API answers 503).
pub const COMMAND_QUEUE: usize = 64;
/// Events a subscriber may fall behind by before it is cut off (the default of
/// [`RuntimeParts::event_queue`]).
pub const EVENT_QUEUE: usize = 256;
/// Seconds of history kept at loop rate.
pub const HISTORY_S: f64 = 60.0;
/// Seconds of cycles the recording queue holds (the recorder drains it every few ms).
pub const RECORD_QUEUE_S: f64 = 4.0;
/// Seconds of periods the published percentiles cover.
pub const STATS_WINDOW_S: f64 = 10.0;

/// What a command asks of the loop.
#[derive(Debug, PartialEq)]
pub enum CommandKind {
    /// A planned move (the planner made and checked its trajectory).
    Move {
        /// The plan: goal, duration and trajectory.
        plan: Box<planner::Plan>,
        /// The end-effector goal it came from, if any.
        goal_m: Option<[f64; 2]>,
    },
    /// One teleop target.
    Teleop {
        /// Joint target, rad.
        q_goal_rad: JointVec,
        /// The end-effector goal, m.
        goal_m: [f64; 2],
    },
    /// Protective stop.
    Stop,
    /// Emergency stop.
    Estop,
    /// Clear a latch.
    Reset,
    /// Switch the controller.
    SetController(ControllerKind),
    /// Publish an event from outside the loop (recording started or stopped), in the loop's
    /// sequence of events.
    Announce(EventKind),
    /// Carry another payload (built off the loop): at rest only, and only if the pose stays
    /// inside the new limits.
    SetPayload(Box<PayloadChange>),
}

/// What a payload change hands the loop: everything that depends on the load, built beforehand.
pub struct PayloadChange {
    /// Mass at the tool, kg.
    pub payload_kg: f64,
    /// The nominal model carrying it: its current limits.
    pub model: pneumarm::nominal::NominalModel,
    /// Controllers on the nominal model carrying it (`None`: the stand-ins, which have no model).
    pub controllers: Option<controller::Controllers>,
}

impl std::fmt::Debug for PayloadChange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PayloadChange")
            .field("payload_kg", &self.payload_kg)
            .finish_non_exhaustive()
    }
}

impl PartialEq for PayloadChange {
    fn eq(&self, other: &Self) -> bool {
        self.payload_kg == other.payload_kg
    }
}

/// The loop's answer to a command: the mode after it, or why it was refused.
pub type Reply = Result<Mode, Refusal>;

/// A command with an optional reply slot.
#[derive(Debug)]
pub struct Command {
    /// What to do.
    pub kind: CommandKind,
    /// Where the loop answers (a oneshot send never blocks).
    pub reply: Option<oneshot::Sender<Reply>>,
    /// The stop lane's newest request number when it was sent ([`StopLane::requested`]): a
    /// reset sent before a stop or e-stop that the loop has applied is refused, never clears it.
    pub sent_after: u64,
}

/// A published event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Sequence number, from 1, without gaps.
    pub seq: u64,
    /// Seconds since start.
    pub time_s: f64,
    /// What happened.
    pub kind: EventKind,
}

/// The publishing side of a [`RuntimeHandle`] that no control loop feeds: a replay publishes
/// recorded states, faults and events through it.
pub struct Feed {
    /// The state cell's writer.
    pub state: publish::StateWriter,
    /// The fault list.
    pub faults: FaultCell,
    /// The event channel.
    pub events_tx: broadcast::Sender<Event>,
}

/// Why a command did not reach the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SendError {
    /// The command queue is full.
    #[error("the control loop's command queue is full")]
    Busy,
    /// The loop has stopped.
    #[error("the control loop is not running")]
    Stopped,
    /// The loop refused the command.
    #[error(transparent)]
    Refused(#[from] Refusal),
}

/// Why the runtime did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The plant does not fit the config.
    #[error("the plant has {plant} joints; the config has {config}")]
    JointCount {
        /// Joints of the plant.
        plant: usize,
        /// Joints of the config.
        config: usize,
    },
    /// The config is unusable.
    #[error(transparent)]
    Config(#[from] pneumarm::config::ConfigError),
    /// The thread could not be started.
    #[error("cannot start the control thread: {0}")]
    Thread(#[from] std::io::Error),
    /// The link to the arm did not come up ([`Plant::start_up`]).
    #[error("the plant did not start: {0}")]
    Plant(PlantError),
}

/// What the loop is built with besides the plant: controllers and the nominal model.
pub struct RuntimeParts {
    /// The joint controllers.
    pub controllers: controller::Controllers,
    /// Largest joint speed of the teleop tracker, rad/s (the planner's move speed limit).
    pub teleop_speed_rad_s: f64,
    /// The nominal model whose current limits the loop keeps references inside (`None`: the
    /// fixed ±q_max).
    pub model: Option<NominalModel>,
    /// Events each subscriber may fall behind by; one further and it is cut off (a WebSocket
    /// client is closed with 1008).
    pub event_queue: usize,
}

impl RuntimeParts {
    /// PI stand-ins and fixed limits: cheap, for the ideal plant and tests.
    pub fn stand_in(cfg: &ArmConfig) -> Self {
        Self {
            controllers: controller::Controllers::stand_in(cfg),
            teleop_speed_rad_s: cfg.control.motion.max_velocity_rad_s,
            model: None,
            event_queue: EVENT_QUEUE,
        }
    }

    /// `pneumarm::control`'s controllers on `model` (the planner's), whose current limits the
    /// loop also keeps.
    pub fn for_arm(cfg: &ArmConfig, model: &NominalModel) -> Self {
        Self {
            controllers: controller::Controllers::for_arm(cfg, model.clone()),
            teleop_speed_rad_s: cfg.control.motion.max_velocity_rad_s,
            model: Some(model.clone()),
            event_queue: EVENT_QUEUE,
        }
    }

    /// The parts `plant` needs: model-based for plants with muscles, stand-ins for the ideal one;
    /// the loop keeps the current limits of `model` either way.
    pub fn for_plant(
        cfg: &ArmConfig,
        plant: &crate::plant::spec::PlantSpec,
        model: &NominalModel,
    ) -> Self {
        if plant.model_controllers() {
            Self::for_arm(cfg, model)
        } else {
            Self {
                model: Some(model.clone()),
                ..Self::stand_in(cfg)
            }
        }
    }
}

/// The cheap, cloneable side of the runtime that the API holds.
#[derive(Debug, Clone)]
pub struct RuntimeHandle {
    cmd_tx: SyncSender<Command>,
    state: StateCell,
    events_tx: broadcast::Sender<Event>,
    history: SharedRing,
    faults: FaultCell,
    alarms: Arc<Alarms>,
    record: Arc<RecordTap>,
    lane: Arc<StopLane>,
}

impl RuntimeHandle {
    /// Whether the control loop is running (the watchdog's view).
    pub fn liveness(&self) -> Liveness {
        self.alarms.liveness()
    }

    /// A handle no loop runs behind, and its [`Feed`]: commands find the loop stopped (503
    /// `stopped`, if the API let them through), states come from whoever holds the feed.
    pub fn detached(cfg: &ArmConfig) -> (Self, Feed) {
        let (cmd_tx, _) = sync_channel(1);
        let state = publish::state_cell();
        let (events_tx, _) = broadcast::channel(EVENT_QUEUE);
        let faults = publish::fault_cell();
        let history: SharedRing = Arc::new(Mutex::new(Ring::new(
            (cfg.control.rate_hz * HISTORY_S).ceil() as usize,
        )));
        let feed = Feed {
            state: publish::StateWriter::new(state.clone()),
            faults: faults.clone(),
            events_tx: events_tx.clone(),
        };
        let handle = Self {
            cmd_tx,
            state,
            events_tx,
            history,
            faults,
            alarms: Arc::new(Alarms::default()),
            record: Arc::new(RecordTap::new(1)),
            lane: Arc::new(StopLane::default()),
        };
        (handle, feed)
    }

    /// The loop's recording queue.
    pub fn record_tap(&self) -> Arc<RecordTap> {
        self.record.clone()
    }

    /// Queues an event for the loop to publish in its sequence; `false` if the command queue
    /// is full or the loop stopped (the event is lost, and logged).
    pub fn announce(&self, kind: EventKind) -> bool {
        match self.cmd_tx.try_send(Command {
            kind: CommandKind::Announce(kind),
            reply: None,
            sent_after: self.lane.requested(),
        }) {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!("event not published, the loop's queue refused it: {e}");
                false
            }
        }
    }

    /// Queues `kind` without waiting; the receiver gets the loop's answer.
    pub fn send(&self, kind: CommandKind) -> Result<oneshot::Receiver<Reply>, SendError> {
        let (tx, rx) = oneshot::channel();
        self.cmd_tx
            .try_send(Command {
                kind,
                reply: Some(tx),
                sent_after: self.lane.requested(),
            })
            .map_err(|e| match e {
                TrySendError::Full(_) => SendError::Busy,
                TrySendError::Disconnected(_) => SendError::Stopped,
            })?;
        Ok(rx)
    }

    /// A stop or e-stop through the stop lane: never queued behind other commands, never
    /// refused as busy; answers when the loop has applied it (at most
    /// [`stop_lane::APPLY_WAIT`] later, else [`SendError::Stopped`]).
    pub async fn stop_now(&self, kind: LaneKind) -> Result<Applied, SendError> {
        self.lane.request(kind).await.ok_or(SendError::Stopped)
    }

    /// Stop and e-stop requests made through the stop lane so far.
    pub fn stop_requests(&self) -> u64 {
        self.lane.requested()
    }

    /// Sends `kind` and waits for the loop's answer.
    pub async fn request(&self, kind: CommandKind) -> Result<Mode, SendError> {
        let rx = self.send(kind)?;
        Ok(rx.await.map_err(|_| SendError::Stopped)??)
    }

    /// The latest snapshot (a copy).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot::clone(&self.state.load())
    }

    /// The latest snapshot, shared: no copy, and the loop is never held up by it (it publishes
    /// into a fresh buffer while this one is held).
    pub fn latest(&self) -> Arc<Snapshot> {
        self.state.load_full()
    }

    /// Cycles the loop has run (the latest snapshot's), read without copying the snapshot.
    pub fn cycle(&self) -> u64 {
        self.state.load().cycle
    }

    /// Subscribes to events from now on.
    pub fn events(&self) -> broadcast::Receiver<Event> {
        self.events_tx.subscribe()
    }

    /// The active faults.
    pub fn faults(&self) -> Vec<Fault> {
        Vec::clone(&self.faults.load())
    }

    /// The latest state in wire form.
    pub fn state(&self) -> State {
        self.snapshot().to_state(&self.faults())
    }

    /// Start times of every recorded cycle since `from_s`, s, oldest first (undecimated: the load
    /// bench derives exact period statistics from them).
    pub fn cycle_starts_s(&self, from_s: f64) -> Vec<f64> {
        history::cycle_starts_s(&self.history, from_s)
    }

    /// Recorded samples of the last `seconds`, decimated to `rate_hz`.
    pub fn history(&self, seconds: f64, rate_hz: f64) -> Vec<pneumarm::protocol::HistorySample> {
        history::read(&self.history, seconds, rate_hz)
    }
}

/// The running control thread.
pub struct Runtime {
    handle: RuntimeHandle,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    watchdog: Option<JoinHandle<()>>,
    relay: Relay,
    plant: SharedPlant,
    safe_state: pneumarm::config::SafeState,
}

impl Runtime {
    /// Starts the control thread on `plant` with `clock`, inside the fixed ±q_max.
    pub fn start(
        cfg: &ArmConfig,
        plant: Box<dyn Plant>,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, StartError> {
        Self::start_with(cfg, plant, clock, RuntimeParts::stand_in(cfg))
    }

    /// [`Runtime::start`] with prepared [`RuntimeParts`] (build them before opening a plant that
    /// needs its cycles at once, such as CAN: the model-based parts take a limit fit).
    pub fn start_with(
        cfg: &ArmConfig,
        plant: Box<dyn Plant>,
        clock: Arc<dyn Clock>,
        parts: RuntimeParts,
    ) -> Result<Self, StartError> {
        let (cmd_tx, cmd_rx) = sync_channel(COMMAND_QUEUE);
        let plant = SharedPlant::new(plant);
        let (mut core, handle) =
            Self::build_with(cfg, Box::new(plant.clone()), cmd_tx, cmd_rx, parts)?;
        let alarms = handle.alarms.clone();
        let relay_alarms = alarms.clone();
        let (relay, outbox) = Relay::start(Delivery::new(handle.events_tx.clone()), move || {
            relay_alarms.relay_panicked.store(true, Ordering::Release);
        })?;
        core.set_outbox(outbox);
        let stop = Arc::new(AtomicBool::new(false));
        let stop_flag = stop.clone();
        let period = std::time::Duration::from_nanos((1e9 / cfg.control.rate_hz).round() as u64);
        let qos_us = cfg.control.cpu_latency_qos();
        let running = watchdog::RunningGuard(alarms.clone());
        let mut link = plant.clone();
        let (started_tx, started_rx) = sync_channel(1);
        let thread = std::thread::Builder::new()
            .name("control-loop".into())
            .spawn(move || {
                let _running = running;
                // Held exactly as long as the loop runs; released when it ends.
                let _qos = qos::CpuLatencyQos::hold(qos_us);
                // Real-time priority before the link comes up: from the NMT start on, the nodes
                // time out a master silent for 60 ms, so the start-up and the step to the first
                // cycle must not wait behind the machine's other work.
                qos::raise_priority("control thread");
                // The link comes up here, so the first cycle follows its start-up at once.
                let started = link.start_up();
                let up = started.is_ok();
                // The receiver waits for this; it is gone only if `start_with` has panicked.
                let _ = started_tx.send(started);
                if up {
                    control_loop::run(core, clock.as_ref(), period, &stop_flag);
                }
            })?;
        let started = started_rx
            .recv()
            .unwrap_or_else(|_| Err(PlantError::Link("the control thread ended at start".into())));
        if let Err(e) = started {
            // The thread has ended (or ends now) without running the loop.
            thread.join().ok();
            return Err(StartError::Plant(e));
        }
        // Return once the first cycle has published, so callers never see an empty state.
        let t0 = std::time::Instant::now();
        while handle.cycle() == 0 && t0.elapsed() < std::time::Duration::from_secs(2) {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        let limit = Duration::try_from_secs_f64(cfg.safety.loop_watchdog_ms / 1000.0)
            .unwrap_or(Duration::from_millis(200));
        let watchdog = watchdog::start(watchdog::Watched {
            alarms,
            state: handle.state.clone(),
            faults: handle.faults.clone(),
            plant: plant.clone(),
            safe_state: cfg.safety.safe_state,
            limit,
            stop: stop.clone(),
        })?;
        Ok(Self {
            handle,
            stop,
            thread: Some(thread),
            watchdog: Some(watchdog),
            relay,
            plant,
            safe_state: cfg.safety.safe_state,
        })
    }

    /// Builds the loop and its handle without starting a thread (tests drive
    /// [`ControlLoop::cycle`] directly; events and replies are delivered inline).
    pub fn build(
        cfg: &ArmConfig,
        plant: Box<dyn Plant>,
        cmd_tx: SyncSender<Command>,
        cmd_rx: Receiver<Command>,
    ) -> Result<(ControlLoop, RuntimeHandle), StartError> {
        Self::build_with(cfg, plant, cmd_tx, cmd_rx, RuntimeParts::stand_in(cfg))
    }

    /// [`Runtime::build`] with prepared parts.
    pub fn build_with(
        cfg: &ArmConfig,
        plant: Box<dyn Plant>,
        cmd_tx: SyncSender<Command>,
        cmd_rx: Receiver<Command>,
        parts: RuntimeParts,
    ) -> Result<(ControlLoop, RuntimeHandle), StartError> {
        if plant.joints() != cfg.n() {
            return Err(StartError::JointCount {
                plant: plant.joints(),
                config: cfg.n(),
            });
        }
        let state = publish::state_cell();
        let (events_tx, _) = broadcast::channel(parts.event_queue.max(1));
        let capacity = (cfg.control.rate_hz * HISTORY_S).ceil() as usize;
        let history: SharedRing = Arc::new(Mutex::new(Ring::new(capacity)));
        let faults = publish::fault_cell();
        let alarms = Arc::new(Alarms::default());
        let record = Arc::new(RecordTap::new(
            (cfg.control.rate_hz * RECORD_QUEUE_S).ceil() as usize,
        ));
        let lane = Arc::new(StopLane::default());
        let io = control_loop::LoopIo {
            cmd_rx,
            state: state.clone(),
            outbox: Outbox::inline(Delivery::new(events_tx.clone())),
            history: history.clone(),
            faults: faults.clone(),
            alarms: alarms.clone(),
            record: record.clone(),
            lane: lane.clone(),
        };
        let core = ControlLoop::new(cfg, plant, io, parts)?;
        Ok((
            core,
            RuntimeHandle {
                cmd_tx,
                state,
                events_tx,
                history,
                faults,
                alarms,
                record,
                lane,
            },
        ))
    }

    /// The handle for the API.
    pub fn handle(&self) -> RuntimeHandle {
        self.handle.clone()
    }

    /// Stops the loop: valves to the safe state, then the thread ends.
    pub fn shutdown(mut self) {
        self.stop_and_join();
    }

    /// Asks the loop to stop and waits at most `wait` for it to leave (its last act puts the
    /// valves in the safe state); a loop that does not leave in time gets the safe state
    /// through the plant directly. Returns whether the valves are known to be in the safe state.
    /// The thread is joined later by [`Runtime::shutdown`].
    pub fn stop_loop(&self, wait: Duration) -> bool {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
        let t0 = std::time::Instant::now();
        while self.handle.alarms.running.load(Ordering::Acquire) && t0.elapsed() < wait {
            std::thread::sleep(Duration::from_micros(500));
        }
        if !self.handle.alarms.running.load(Ordering::Acquire) {
            return true;
        }
        match self.plant.try_safe_state(self.safe_state) {
            Ok(done) => done,
            Err(e) => {
                tracing::error!("safe state: {e}");
                false
            }
        }
    }

    fn stop_and_join(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the control thread panicked");
        }
        if let Some(t) = self.watchdog.take()
            && t.join().is_err()
        {
            tracing::error!("the watchdog thread panicked");
        }
        // After the loop: its last events and replies still go out.
        self.relay.shutdown();
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

/// Fixed-size joint vector of `n` zeros.
pub(crate) fn zeros(n: usize) -> JointVec {
    std::iter::repeat_n(0.0, n).collect()
}
