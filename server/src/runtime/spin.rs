//! The adaptive spin window of the loop's clock: how long before each deadline the clock stops
//! sleeping and busy-waits. It follows the p99 of how late the recent coarse sleeps woke (plus a
//! margin), between [`MIN_SPIN_US`] and the configured largest window. Late wake-ups come from
//! an idle VM whose vCPU must be woken (≈ 1 ms here) and from a busy machine's scheduler (tens
//! of µs): spinning long costs a core only while wake-ups are late, which on this machine is
//! when it is otherwise idle. Pure: fed with measured lateness, no clock of its own.

use std::time::Duration;

/// Smallest window, µs.
pub const MIN_SPIN_US: u32 = 50;
/// Added to the lateness quantile, µs.
pub const MARGIN_US: u32 = 50;
/// Lateness bins, µs wide.
const BIN_US: u32 = 10;
/// Wake-ups the quantile covers (2 s at 500 Hz).
const WINDOW: usize = 1000;
/// The window is recomputed every this many wake-ups.
const UPDATE_EVERY: u32 = 25;
/// The lateness quantile the window covers.
const QUANTILE: f64 = 0.99;

/// Sliding-window p99 of wake-up lateness → spin window. Allocates once, in [`SpinTuner::new`].
#[derive(Debug, Clone)]
pub struct SpinTuner {
    max_us: u32,
    ring: Vec<u16>,
    next: usize,
    filled: usize,
    hist: Vec<u32>,
    since_update: u32,
    window_us: u32,
}

impl SpinTuner {
    /// A tuner whose window never exceeds `max` (and starts there, so the first cycles are
    /// punctual while it learns).
    pub fn new(max: Duration) -> Self {
        let max_us = u32::try_from(max.as_micros())
            .unwrap_or(u32::MAX)
            .max(MIN_SPIN_US);
        let bins = (max_us / BIN_US + 1) as usize;
        Self {
            max_us,
            ring: vec![0; WINDOW],
            next: 0,
            filled: 0,
            hist: vec![0; bins],
            since_update: 0,
            window_us: max_us,
        }
    }

    /// The current spin window.
    pub fn window(&self) -> Duration {
        Duration::from_micros(u64::from(self.window_us))
    }

    /// Records how late a coarse sleep woke (zero when the cycle left no time to sleep).
    pub fn record(&mut self, late: Duration) {
        let late_us = u32::try_from(late.as_micros()).unwrap_or(u32::MAX);
        let bin = ((late_us / BIN_US) as usize).min(self.hist.len() - 1);
        if self.filled == WINDOW {
            let old = usize::from(self.ring[self.next]);
            self.hist[old] -= 1;
        } else {
            self.filled += 1;
        }
        // `bin` < hist.len() ≤ u16::MAX + 1 for any window a config allows (< one period).
        self.ring[self.next] = u16::try_from(bin).unwrap_or(u16::MAX);
        self.hist[usize::from(self.ring[self.next])] += 1;
        self.next = (self.next + 1) % WINDOW;
        self.since_update += 1;
        if self.since_update >= UPDATE_EVERY {
            self.since_update = 0;
            self.window_us = (self.quantile_us() + MARGIN_US).clamp(MIN_SPIN_US, self.max_us);
        }
    }

    /// Upper edge of the bin holding the p99 lateness, µs.
    fn quantile_us(&self) -> u32 {
        let rank = ((QUANTILE * self.filled as f64).ceil() as usize).max(1);
        let mut seen = 0;
        for (i, &c) in self.hist.iter().enumerate() {
            seen += c as usize;
            if seen >= rank {
                return (i as u32 + 1) * BIN_US;
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn us(v: u32) -> Duration {
        Duration::from_micros(v.into())
    }

    #[test]
    fn the_window_follows_the_p99_of_recent_lateness() {
        let mut t = SpinTuner::new(us(1000));
        assert_eq!(t.window(), us(1000), "starts at the largest window");
        // Prompt wake-ups (≈ 20 µs) with 0.5 % outliers at 900 µs: the p99 ignores the outliers.
        for k in 0..WINDOW {
            t.record(us(if k % 200 == 0 { 900 } else { 20 }));
        }
        assert_eq!(t.window(), us(30 + MARGIN_US));
        // Wake-ups turn late (an idle VM): within a window the spin covers them.
        for _ in 0..WINDOW {
            t.record(us(700));
        }
        assert_eq!(t.window(), us(710 + MARGIN_US));
        // Later than the largest window allows: capped.
        for _ in 0..WINDOW {
            t.record(us(5000));
        }
        assert_eq!(t.window(), us(1000));
        // No time left to sleep at all: the window shrinks so the loop sleeps again.
        for _ in 0..WINDOW {
            t.record(Duration::ZERO);
        }
        assert_eq!(t.window(), us(MIN_SPIN_US.max(BIN_US + MARGIN_US)));
    }
}
