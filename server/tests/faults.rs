//! Faults of the control thread itself (docs/api.md, the fault codes): a panic in the loop
//! latches `fault` with the valves in the safe state; a stalled loop gets the safe state from the
//! watchdog through the plant, and latches `fault` when it runs again; liveness says which.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pneumarm::config::{ArmConfig, SafeState};
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::protocol::Mode;
use pneumarm_server::plant::{IdealPlant, Plant, PlantError};
use pneumarm_server::runtime::clock::{Clock, MonotonicClock};
use pneumarm_server::runtime::watchdog::Liveness;
use pneumarm_server::runtime::{CommandKind, Runtime, RuntimeHandle, SendError};

/// A plant that panics in `read` once `panic` is set and records every safe state it is put in
/// (and from which thread).
struct Recording {
    inner: IdealPlant,
    panic: Arc<AtomicBool>,
    safe: Arc<Mutex<Vec<(SafeState, String)>>>,
}

impl Plant for Recording {
    fn joints(&self) -> usize {
        self.inner.joints()
    }
    fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
        self.inner.advance(dt_s)
    }
    fn read(&mut self) -> Result<Measurement, PlantError> {
        assert!(!self.panic.load(Ordering::SeqCst), "a sensor driver bug");
        self.inner.read()
    }
    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        self.inner.write(cmd)
    }
    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        let thread = std::thread::current().name().unwrap_or("?").to_owned();
        self.safe.lock().unwrap().push((state, thread));
        self.inner.safe_state(state)
    }
    fn health(&self) -> PlantHealth {
        PlantHealth::default()
    }
}

/// The monotonic clock, except that one `sleep_until` blocks for `stall` once `stall_now` is set.
struct StallingClock {
    inner: MonotonicClock,
    stall_now: Arc<AtomicBool>,
    stall: Duration,
}

impl Clock for StallingClock {
    fn now(&self) -> Duration {
        self.inner.now()
    }
    fn sleep_until(&self, deadline: Duration) {
        if self.stall_now.swap(false, Ordering::SeqCst) {
            std::thread::sleep(self.stall);
        }
        self.inner.sleep_until(deadline);
    }
}

fn cfg() -> ArmConfig {
    let mut cfg = ArmConfig::builtin().unwrap();
    cfg.safety.safe_state = SafeState::Vent;
    cfg.safety.loop_watchdog_ms = 100.0;
    cfg
}

fn wait_until(what: &str, within: Duration, cond: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < within, "not within {within:?}: {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn has_fault(h: &RuntimeHandle, code: &str) -> bool {
    h.faults().iter().any(|f| f.code.as_str() == code)
}

#[test]
fn a_panic_in_the_loop_latches_fault_with_the_valves_safe() {
    let cfg = cfg();
    let panic = Arc::new(AtomicBool::new(false));
    let safe = Arc::new(Mutex::new(Vec::new()));
    let plant = Recording {
        inner: IdealPlant::new(cfg.n()),
        panic: panic.clone(),
        safe: safe.clone(),
    };
    let rt = Runtime::start(&cfg, Box::new(plant), Arc::new(MonotonicClock::new())).unwrap();
    let h = rt.handle();
    wait_until("running", Duration::from_secs(2), || {
        h.liveness() == Liveness::Running
    });
    assert!(safe.lock().unwrap().is_empty());
    panic.store(true, Ordering::SeqCst);
    wait_until("the loop ends", Duration::from_secs(2), || {
        h.liveness() == Liveness::Stopped
    });
    assert_eq!(h.snapshot().mode, Mode::Fault);
    assert!(has_fault(&h, "loop_panic"), "{:?}", h.faults());
    let calls = safe.lock().unwrap().clone();
    assert!(
        calls
            .iter()
            .any(|(s, t)| *s == SafeState::Vent && t == "control-loop"),
        "{calls:?}"
    );
    // The watchdog sees the thread gone and applies the safe state through the plant as well.
    wait_until("the watchdog's safe state", Duration::from_secs(2), || {
        safe.lock()
            .unwrap()
            .iter()
            .any(|(s, t)| *s == SafeState::Vent && t == "loop-watchdog")
    });
    // Commands get a clear refusal, not a hang.
    assert_eq!(
        h.send(CommandKind::Reset).map(|_| ()),
        Err(SendError::Stopped)
    );
    rt.shutdown();
}

#[test]
fn a_stalled_loop_gets_the_safe_state_from_the_watchdog_and_latches_fault() {
    let cfg = cfg();
    let safe = Arc::new(Mutex::new(Vec::new()));
    let plant = Recording {
        inner: IdealPlant::new(cfg.n()),
        panic: Arc::new(AtomicBool::new(false)),
        safe: safe.clone(),
    };
    let stall_now = Arc::new(AtomicBool::new(false));
    let clock = StallingClock {
        inner: MonotonicClock::new(),
        stall_now: stall_now.clone(),
        stall: Duration::from_millis(800),
    };
    let rt = Runtime::start(&cfg, Box::new(plant), Arc::new(clock)).unwrap();
    let h = rt.handle();
    wait_until("running", Duration::from_secs(2), || {
        h.liveness() == Liveness::Running && h.cycle() > 10
    });
    stall_now.store(true, Ordering::SeqCst);
    wait_until("stalled", Duration::from_secs(2), || {
        h.liveness() == Liveness::Stalled
    });
    wait_until("the watchdog's safe state", Duration::from_secs(2), || {
        safe.lock()
            .unwrap()
            .iter()
            .any(|(s, t)| *s == SafeState::Vent && t == "loop-watchdog")
    });
    // The loop runs again, latches fault itself and says it runs.
    wait_until("fault latched by the loop", Duration::from_secs(3), || {
        h.snapshot().mode == Mode::Fault && h.liveness() == Liveness::Running
    });
    assert!(has_fault(&h, "loop_stalled"), "{:?}", h.faults());
    rt.shutdown();
}
