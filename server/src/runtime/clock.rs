//! Time for the control loop: a [`Clock`] gives monotonic seconds since its start and sleeps until
//! an absolute deadline. [`MonotonicClock`] is the real one; [`FakeClock`] jumps to each deadline at
//! once, so tests run simulated seconds in microseconds and can inject slow cycles.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A monotonic clock the control loop reads and sleeps on.
pub trait Clock: Send + Sync {
    /// Time since the clock's start.
    fn now(&self) -> Duration;
    /// Blocks until `now() >= deadline` (returns at once if it already is).
    fn sleep_until(&self, deadline: Duration);
}

/// The OS monotonic clock. Sleeps coarsely, then spins the last stretch: a plain `sleep` wakes
/// 50-100 µs late on Linux (timer slack, scheduler), more than the loop's period budget.
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    start: Instant,
    spin: Duration,
}

impl MonotonicClock {
    /// Spin window before each deadline: enough to absorb the usual wake-up latency.
    pub const DEFAULT_SPIN: Duration = Duration::from_micros(250);

    /// A clock starting now.
    pub fn new() -> Self {
        Self::starting_at(Instant::now())
    }

    /// A clock whose zero is `start` (so the loop and the API share one time base).
    pub fn starting_at(start: Instant) -> Self {
        Self {
            start,
            spin: Self::DEFAULT_SPIN,
        }
    }

    /// The instant this clock counts from.
    pub fn start(&self) -> Instant {
        self.start
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }

    fn sleep_until(&self, deadline: Duration) {
        let now = self.now();
        if deadline <= now {
            return;
        }
        let left = deadline - now;
        if left > self.spin {
            std::thread::sleep(left - self.spin);
        }
        while self.now() < deadline {
            std::hint::spin_loop();
        }
    }
}

/// A clock that only moves when told: `sleep_until` jumps to the deadline, [`FakeClock::advance`]
/// adds time (a slow cycle). Clones share one time.
#[derive(Debug, Clone, Default)]
pub struct FakeClock {
    now_ns: Arc<AtomicU64>,
}

impl FakeClock {
    /// A fake clock at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves time on by `d`.
    pub fn advance(&self, d: Duration) {
        self.now_ns.fetch_add(nanos(d), Ordering::SeqCst);
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl Clock for FakeClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.now_ns.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, deadline: Duration) {
        self.now_ns.fetch_max(nanos(deadline), Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fake_clock_jumps_and_never_goes_back() {
        let c = FakeClock::new();
        c.sleep_until(Duration::from_millis(5));
        assert_eq!(c.now(), Duration::from_millis(5));
        c.sleep_until(Duration::from_millis(2));
        assert_eq!(c.now(), Duration::from_millis(5));
        c.advance(Duration::from_micros(10));
        assert_eq!(c.now(), Duration::from_micros(5010));
    }

    #[test]
    fn monotonic_clock_reaches_the_deadline() {
        let c = MonotonicClock::new();
        let d = c.now() + Duration::from_millis(2);
        c.sleep_until(d);
        assert!(c.now() >= d);
    }
}
