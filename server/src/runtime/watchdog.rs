//! What keeps the valves safe when the control thread cannot: a watchdog thread that sees a
//! stalled or dead loop and puts the valves in the safe state through the plant itself, and the
//! alarms the loop checks every cycle (a stall the watchdog handled, a panic in the relay thread)
//! to latch `fault` on its own.
//!
//! The plant is shared ([`SharedPlant`]) so that the watchdog, and the shutdown path, can reach
//! the valves without the loop. The loop takes the plant's lock for each call; nobody else takes
//! it while the loop runs normally, so it is never contended (the watchdog acts only once the
//! loop has stopped publishing cycles).

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pneumarm::config::SafeState;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::protocol::{ErrorCode, Fault, Mode};

use super::Snapshot;
use super::publish::{FaultCell, StateCell};
use crate::plant::{Plant, PlantError};

/// The plant behind a lock, reachable from the loop, the watchdog and shutdown.
#[derive(Clone)]
pub struct SharedPlant(Arc<Mutex<Box<dyn Plant>>>);

impl SharedPlant {
    /// Shares `plant`.
    pub fn new(plant: Box<dyn Plant>) -> Self {
        Self(Arc::new(Mutex::new(plant)))
    }

    /// A panic inside a plant call leaves the plant usable for the safe state: the lock's poison
    /// is ignored on purpose.
    fn lock(&self) -> MutexGuard<'_, Box<dyn Plant>> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The plant if nobody is inside a call of it (a call that hangs keeps it).
    fn try_lock(&self) -> Option<MutexGuard<'_, Box<dyn Plant>>> {
        match self.0.try_lock() {
            Ok(g) => Some(g),
            Err(std::sync::TryLockError::Poisoned(p)) => Some(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => None,
        }
    }

    /// Puts the valves in `state` unless a plant call is hanging; `false` if it could not.
    pub fn try_safe_state(&self, state: SafeState) -> Result<bool, PlantError> {
        match self.try_lock() {
            Some(mut p) => p.safe_state(state).map(|()| true),
            None => Ok(false),
        }
    }
}

impl Plant for SharedPlant {
    fn joints(&self) -> usize {
        self.lock().joints()
    }
    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        self.lock().advance(dt_s)
    }
    fn read(&mut self) -> Result<Measurement, PlantError> {
        self.lock().read()
    }
    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        self.lock().write(cmd)
    }
    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        self.lock().safe_state(state)
    }
    fn health(&self) -> PlantHealth {
        self.lock().health()
    }
    fn start_up(&mut self) -> Result<(), PlantError> {
        self.lock().start_up()
    }
    fn reset(&mut self) -> Result<(), PlantError> {
        self.lock().reset()
    }
    fn set_payload_kg(&mut self, payload_kg: f64) {
        self.lock().set_payload_kg(payload_kg);
    }
}

/// Whether the control loop is running, as `GET /api/health` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// Cycles are being published.
    Running,
    /// No cycle for longer than `[safety] loop_watchdog_ms`.
    Stalled,
    /// The control thread has ended (shut down or died).
    Stopped,
}

impl Liveness {
    /// The word the health answer carries.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Stalled => "stalled",
            Self::Stopped => "stopped",
        }
    }

    fn from_u8(v: u8) -> Self {
        match v {
            0 => Self::Running,
            1 => Self::Stalled,
            _ => Self::Stopped,
        }
    }
}

/// Flags shared by the loop, the relay, the watchdog and the API.
#[derive(Debug)]
pub struct Alarms {
    /// The control thread is inside its loop (cleared however it leaves).
    pub(crate) running: AtomicBool,
    /// The watchdog put the valves in the safe state over a stall; the loop latches `fault`.
    pub(crate) stalled: AtomicBool,
    /// The relay thread caught a panic; the loop latches `fault`.
    pub(crate) relay_panicked: AtomicBool,
    liveness: AtomicU8,
}

impl Default for Alarms {
    fn default() -> Self {
        Self {
            running: AtomicBool::new(true),
            stalled: AtomicBool::new(false),
            relay_panicked: AtomicBool::new(false),
            liveness: AtomicU8::new(0),
        }
    }
}

impl Alarms {
    /// The loop's liveness as the watchdog last saw it.
    pub fn liveness(&self) -> Liveness {
        if !self.running.load(Ordering::Acquire) {
            return Liveness::Stopped;
        }
        Liveness::from_u8(self.liveness.load(Ordering::Acquire))
    }

    /// Whether the watchdog handled a stall since the last call (one atomic load when not).
    pub(crate) fn take_stall(&self) -> bool {
        self.stalled.load(Ordering::Relaxed) && self.stalled.swap(false, Ordering::AcqRel)
    }

    /// Whether the relay caught a panic since the last call (one atomic load when not).
    pub(crate) fn take_relay_panic(&self) -> bool {
        self.relay_panicked.load(Ordering::Relaxed)
            && self.relay_panicked.swap(false, Ordering::AcqRel)
    }
}

/// Clears [`Alarms::running`] when the control thread leaves its body, by return or by panic.
pub(crate) struct RunningGuard(pub(crate) Arc<Alarms>);

impl Drop for RunningGuard {
    fn drop(&mut self) {
        self.0.running.store(false, Ordering::Release);
    }
}

/// What the watchdog watches and acts through.
pub(crate) struct Watched {
    pub alarms: Arc<Alarms>,
    pub state: StateCell,
    pub faults: FaultCell,
    pub plant: SharedPlant,
    pub safe_state: SafeState,
    /// A loop without a new cycle for this long is stalled.
    pub limit: Duration,
    /// Set by the runtime before it stops the loop on purpose.
    pub stop: Arc<AtomicBool>,
}

/// The watchdog thread; stops with the runtime.
pub(crate) fn start(w: Watched) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("loop-watchdog".into())
        .spawn(move || watch(&w))
}

fn watch(w: &Watched) {
    let tick = (w.limit / 4).max(Duration::from_millis(2));
    let mut last_cycle = w.state.load().cycle;
    let mut last_change = Instant::now();
    // Acts once per stall or death; re-armed when cycles flow again.
    let mut armed = true;
    loop {
        std::thread::sleep(tick);
        // `running` before `stop`: the runtime sets `stop` before the loop clears `running`, so
        // a loop seen ended on purpose is always seen with `stop` set.
        let running = w.alarms.running.load(Ordering::Acquire);
        if w.stop.load(Ordering::Acquire) {
            return;
        }
        let cycle = w.state.load().cycle;
        let now = Instant::now();
        if cycle != last_cycle {
            last_cycle = cycle;
            last_change = now;
            armed = true;
            w.alarms.liveness.store(0, Ordering::Release);
        }
        let stalled = now.duration_since(last_change) > w.limit;
        if !running || stalled {
            w.alarms.liveness.store(1, Ordering::Release);
        }
        if (running && !stalled) || !armed {
            continue;
        }
        let what = if running {
            "stalled"
        } else {
            "ended unexpectedly"
        };
        match w.plant.try_safe_state(w.safe_state) {
            Ok(true) => {
                armed = false;
                tracing::error!(
                    "the control loop {what}: the watchdog put the valves in the safe state"
                );
            }
            Ok(false) => {
                // A plant call hangs: nothing reaches the valves but that call. Retried each tick.
                tracing::error!(
                    "the control loop {what} inside a plant call: the valves are out of reach"
                );
                continue;
            }
            Err(e) => {
                armed = false;
                tracing::error!("the control loop {what}; the watchdog's safe state failed: {e}");
            }
        }
        if running {
            // The loop latches `fault` itself when it runs again.
            w.alarms.stalled.store(true, Ordering::Release);
        } else {
            latch_for_dead_loop(w);
        }
    }
}

/// Nobody runs the supervisor any more: the watchdog publishes the fault and the mode itself.
fn latch_for_dead_loop(w: &Watched) {
    let mut faults = Vec::clone(&w.faults.load());
    if !faults.iter().any(|f| f.code == ErrorCode::LoopDead) {
        faults.push(Fault {
            code: ErrorCode::LoopDead,
            message: "the control loop ended unexpectedly; the watchdog put the valves in the \
                      safe state; restart the server"
                .into(),
        });
        w.faults.store(Arc::new(faults));
    }
    let mut snap: Snapshot = Snapshot::clone(&w.state.load());
    if snap.mode != Mode::Fault {
        snap.mode = Mode::Fault;
        w.state.store(Arc::new(snap));
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::plant::IdealPlant;

    /// An ideal plant that logs the calls a wrapper must pass on.
    struct Logged(IdealPlant, Arc<Mutex<Vec<String>>>);

    impl Plant for Logged {
        fn joints(&self) -> usize {
            self.0.joints()
        }
        fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
            self.0.advance(dt_s)
        }
        fn read(&mut self) -> Result<Measurement, PlantError> {
            self.0.read()
        }
        fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
            self.0.write(cmd)
        }
        fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
            self.0.safe_state(state)
        }
        fn health(&self) -> PlantHealth {
            self.0.health()
        }
        fn start_up(&mut self) -> Result<(), PlantError> {
            self.1.lock().unwrap().push("start_up".into());
            Ok(())
        }
        fn reset(&mut self) -> Result<(), PlantError> {
            self.1.lock().unwrap().push("reset".into());
            Ok(())
        }
        fn set_payload_kg(&mut self, payload_kg: f64) {
            self.1.lock().unwrap().push(format!("payload {payload_kg}"));
        }
    }

    #[test]
    fn the_shared_plant_passes_on_the_calls_with_defaults() {
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut shared = SharedPlant::new(Box::new(Logged(IdealPlant::new(2), log.clone())));
        shared.start_up().unwrap();
        shared.set_payload_kg(0.25);
        shared.reset().unwrap();
        assert_eq!(*log.lock().unwrap(), ["start_up", "payload 0.25", "reset"]);
    }
}
