//! Time for the control loop: a [`Clock`] gives monotonic seconds since its start and sleeps until
//! an absolute deadline. [`MonotonicClock`] is the real one; [`FakeClock`] jumps to each deadline at
//! once, so tests run simulated seconds in microseconds and can inject slow cycles.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::spin::SpinTuner;

/// A monotonic clock the control loop reads and sleeps on.
pub trait Clock: Send + Sync {
    /// Time since the clock's start.
    fn now(&self) -> Duration;
    /// Blocks until `now() >= deadline` (returns at once if it already is).
    fn sleep_until(&self, deadline: Duration);
}

/// The OS monotonic clock. Sleeps coarsely, then spins the last stretch (the spin window): a
/// plain `sleep` wakes late on Linux (timer slack, scheduler; on an idle VM the vCPU itself has to
/// be woken, which measured up to ~1 ms here, see `pneumarm bench load`), more than the loop's
/// period budget. Only the spin window is busy-waited, so its length is the CPU price paid for
/// punctual cycles: at most `control.spin_us`, adapted to the measured lateness
/// ([`SpinTuner`]) unless `control.spin_adaptive = false`.
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    start: Instant,
    spin: Duration,
    tuner: Option<Arc<Mutex<SpinTuner>>>,
    slice: Option<Duration>,
    wake: Option<Arc<WakeStats>>,
}

impl MonotonicClock {
    /// Spin window of a clock built without a config (tests, tools); the loop takes
    /// `control.spin_us`.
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
            tuner: None,
            slice: None,
            wake: None,
        }
    }

    /// The same clock with a fixed spin window of `spin` before each deadline.
    pub fn with_spin(mut self, spin: Duration) -> Self {
        self.spin = spin;
        self.tuner = None;
        self
    }

    /// The same clock with a spin window that follows the lateness of its sleeps, at most `max`.
    pub fn with_adaptive_spin(mut self, max: Duration) -> Self {
        self.spin = max;
        self.tuner = Some(Arc::new(Mutex::new(SpinTuner::new(max))));
        self
    }

    /// The same clock, sleeping in slices of at most `slice` (`None` or zero: one sleep).
    pub fn with_sleep_slice(mut self, slice: Option<Duration>) -> Self {
        self.slice = slice.filter(|s| !s.is_zero());
        self
    }

    /// The clock the control loop runs on for `cfg`: its `control.spin_us`,
    /// `control.spin_adaptive` and `control.sleep_slice_us` (validated on load, so the
    /// conversions cannot fail there).
    pub fn for_loop(start: Instant, cfg: &pneumarm::config::ControlConfig) -> Self {
        let us = |v: f64| Duration::try_from_secs_f64(v * 1e-6).ok();
        let spin = us(cfg.spin_us).unwrap_or(Self::DEFAULT_SPIN);
        let clock = Self::starting_at(start);
        let clock = if cfg.spin_adaptive {
            clock.with_adaptive_spin(spin)
        } else {
            clock.with_spin(spin)
        };
        clock.with_sleep_slice(us(cfg.sleep_slice_us))
    }

    /// The same clock, recording how late its coarse sleeps wake and how long it spins in
    /// `stats` (the load bench reads them).
    pub fn with_wake_stats(mut self, stats: Arc<WakeStats>) -> Self {
        self.wake = Some(stats);
        self
    }

    /// The instant this clock counts from.
    pub fn start(&self) -> Instant {
        self.start
    }

    /// The spin window now.
    pub fn spin(&self) -> Duration {
        match &self.tuner {
            Some(t) => t.lock().map_or(self.spin, |t| t.window()),
            None => self.spin,
        }
    }

    fn learn(&self, late: Duration) {
        // Only the loop thread sleeps on its clock, so the lock is never contended.
        if let Some(t) = &self.tuner
            && let Ok(mut t) = t.try_lock()
        {
            t.record(late);
        }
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
        let spin = self.spin();
        if let Some(w) = &self.wake {
            w.record_window(spin);
        }
        if left <= spin {
            // No time to sleep: not late either.
            self.learn(Duration::ZERO);
        } else {
            let wake_at = deadline - spin;
            match self.slice {
                None => std::thread::sleep(left - spin),
                Some(slice) => loop {
                    let rest = wake_at.saturating_sub(self.now());
                    if rest.is_zero() {
                        break;
                    }
                    std::thread::sleep(rest.min(slice));
                },
            }
            let late = self.now().saturating_sub(wake_at);
            self.learn(late);
            if let Some(w) = &self.wake {
                w.record_wake(late);
            }
        }
        let spin_from = self.now();
        while self.now() < deadline {
            std::hint::spin_loop();
        }
        if let Some(w) = &self.wake {
            w.record_spin(self.now().saturating_sub(spin_from));
        }
    }
}

/// Lateness of wake-ups past this land in the last bin, µs.
pub const WAKE_BINS_US: usize = 20_000;

/// How late a [`MonotonicClock`]'s coarse sleeps wake (1 µs bins) and how long it spins: the data
/// to choose the spin window from. Lock-free and allocation-free after construction, so the loop
/// thread can record into it.
#[derive(Debug)]
pub struct WakeStats {
    late_us: Vec<AtomicU64>,
    spin_ns: AtomicU64,
    window_ns: AtomicU64,
    calls: AtomicU64,
}

impl Default for WakeStats {
    fn default() -> Self {
        Self::new()
    }
}

impl WakeStats {
    /// Empty statistics.
    pub fn new() -> Self {
        Self {
            late_us: (0..WAKE_BINS_US).map(|_| AtomicU64::new(0)).collect(),
            spin_ns: AtomicU64::new(0),
            window_ns: AtomicU64::new(0),
            calls: AtomicU64::new(0),
        }
    }

    fn record_wake(&self, late: Duration) {
        let bin = usize::try_from(late.as_micros())
            .unwrap_or(usize::MAX)
            .min(WAKE_BINS_US - 1);
        self.late_us[bin].fetch_add(1, Ordering::Relaxed);
    }

    fn record_window(&self, window: Duration) {
        self.window_ns.fetch_add(nanos(window), Ordering::Relaxed);
        self.calls.fetch_add(1, Ordering::Relaxed);
    }

    fn record_spin(&self, spun: Duration) {
        self.spin_ns.fetch_add(nanos(spun), Ordering::Relaxed);
    }

    /// The counts so far (subtract two of them for an interval).
    pub fn read(&self) -> WakeCounts {
        WakeCounts {
            late_us: self
                .late_us
                .iter()
                .map(|c| c.load(Ordering::Relaxed))
                .collect(),
            spin_ns: self.spin_ns.load(Ordering::Relaxed),
            window_ns: self.window_ns.load(Ordering::Relaxed),
            calls: self.calls.load(Ordering::Relaxed),
        }
    }
}

/// A copy of [`WakeStats`] at one moment.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WakeCounts {
    /// Coarse sleeps by how late they woke, 1 µs bins.
    pub late_us: Vec<u64>,
    /// Time spent spinning, ns.
    pub spin_ns: u64,
    /// Sum of the spin windows of every sleep, ns.
    pub window_ns: u64,
    /// Sleeps (`sleep_until` calls with time left).
    pub calls: u64,
}

impl WakeCounts {
    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &WakeCounts) -> WakeCounts {
        WakeCounts {
            late_us: self
                .late_us
                .iter()
                .enumerate()
                .map(|(i, c)| c.saturating_sub(earlier.late_us.get(i).copied().unwrap_or(0)))
                .collect(),
            spin_ns: self.spin_ns.saturating_sub(earlier.spin_ns),
            window_ns: self.window_ns.saturating_sub(earlier.window_ns),
            calls: self.calls.saturating_sub(earlier.calls),
        }
    }

    /// Mean spin window, µs; NaN without sleeps.
    pub fn mean_window_us(&self) -> f64 {
        if self.calls == 0 {
            return f64::NAN;
        }
        self.window_ns as f64 / self.calls as f64 / 1e3
    }

    /// Coarse sleeps counted.
    pub fn sleeps(&self) -> u64 {
        self.late_us.iter().sum()
    }

    /// The `q` quantile of the lateness, µs (bin resolution); NaN without samples.
    pub fn late_quantile_us(&self, q: f64) -> f64 {
        let total = self.sleeps();
        if total == 0 {
            return f64::NAN;
        }
        let rank = ((q * total as f64).ceil() as u64).clamp(1, total);
        let mut seen = 0;
        for (i, c) in self.late_us.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return i as f64;
            }
        }
        (WAKE_BINS_US - 1) as f64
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
    fn monotonic_clock_reaches_the_deadline_and_counts_its_sleeps() {
        let stats = Arc::new(WakeStats::new());
        let c = MonotonicClock::new()
            .with_spin(Duration::from_micros(100))
            .with_wake_stats(stats.clone());
        let before = stats.read();
        let d = c.now() + Duration::from_millis(2);
        c.sleep_until(d);
        assert!(c.now() >= d);
        let got = stats.read().since(&before);
        assert_eq!(got.sleeps(), 1);
        assert_eq!(got.mean_window_us(), 100.0);
        assert!(got.late_quantile_us(1.0).is_finite());
    }

    #[test]
    fn wake_quantiles_come_from_the_bins() {
        let mut late_us = vec![0; WAKE_BINS_US];
        late_us[10] = 98;
        late_us[500] = 2;
        let w = WakeCounts {
            late_us,
            spin_ns: 5,
            window_ns: 3000,
            calls: 2,
        };
        assert_eq!(w.mean_window_us(), 1.5);
        assert_eq!(w.sleeps(), 100);
        assert_eq!(w.late_quantile_us(0.5), 10.0);
        assert_eq!(w.late_quantile_us(0.98), 10.0);
        assert_eq!(w.late_quantile_us(0.99), 500.0);
        let none = w.since(&w);
        assert_eq!(none.sleeps(), 0);
        assert!(none.late_quantile_us(0.5).is_nan());
    }
}
