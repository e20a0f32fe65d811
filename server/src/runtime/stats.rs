//! Loop timing over a sliding window: periods in 1 µs bins, updated in O(1) per cycle without
//! allocating (the buffers are sized once at start), percentiles read by scanning the bins.

use pneumarm::protocol::LoopStats;

/// Periods longer than this land in the last bin (the exact maximum is kept separately).
const BINS: usize = 20_000;

/// Sliding-window statistics of the loop period and its error from the nominal period.
#[derive(Debug, Clone)]
pub struct PeriodStats {
    rate_hz: f64,
    nominal_us: f64,
    window: Vec<(u16, u16)>,
    next: usize,
    filled: usize,
    period_hist: Vec<u32>,
    error_hist: Vec<u32>,
    max_us: f64,
    overruns: u64,
}

fn bin(us: f64) -> u16 {
    // Saturating float→int cast is the intent: negative → 0, huge → last bin.
    (us.round() as u64).min(BINS as u64 - 1) as u16
}

impl PeriodStats {
    /// Statistics for a loop at `rate_hz` over the last `window_s` seconds.
    pub fn new(rate_hz: f64, window_s: f64) -> Self {
        let len = ((rate_hz * window_s).ceil() as usize).max(1);
        Self {
            rate_hz,
            nominal_us: 1e6 / rate_hz,
            window: vec![(0, 0); len],
            next: 0,
            filled: 0,
            period_hist: vec![0; BINS],
            error_hist: vec![0; BINS],
            max_us: 0.0,
            overruns: 0,
        }
    }

    /// Records one period (start to start), µs.
    pub fn record(&mut self, period_us: f64) {
        let p = bin(period_us);
        let e = bin((period_us - self.nominal_us).abs());
        if self.filled == self.window.len() {
            let (op, oe) = self.window[self.next];
            self.period_hist[op as usize] -= 1;
            self.error_hist[oe as usize] -= 1;
        } else {
            self.filled += 1;
        }
        self.window[self.next] = (p, e);
        self.next = (self.next + 1) % self.window.len();
        self.period_hist[p as usize] += 1;
        self.error_hist[e as usize] += 1;
        self.max_us = self.max_us.max(period_us);
    }

    /// Counts a missed deadline.
    pub fn overrun(&mut self) {
        self.overruns += 1;
    }

    /// Missed deadlines since start.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    fn quantile(&self, hist: &[u32], q: f64) -> f64 {
        if self.filled == 0 {
            return 0.0;
        }
        let rank = ((q * self.filled as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in hist.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return i as f64;
            }
        }
        (BINS - 1) as f64
    }

    /// The published figures: percentiles over the window, maximum and overruns since start.
    pub fn summary(&self) -> LoopStats {
        LoopStats {
            rate_hz: self.rate_hz,
            period_p50_us: self.quantile(&self.period_hist, 0.50),
            period_p99_us: self.quantile(&self.period_hist, 0.99),
            period_max_us: self.max_us,
            period_error_p99_us: self.quantile(&self.error_hist, 0.99),
            overruns: self.overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_follow_the_window() {
        let mut s = PeriodStats::new(500.0, 0.2); // 100 samples
        for i in 0..100 {
            s.record(if i < 98 { 2000.0 } else { 2500.0 });
        }
        let l = s.summary();
        assert_eq!(l.period_p50_us, 2000.0);
        assert_eq!(l.period_p99_us, 2500.0);
        assert_eq!(l.period_error_p99_us, 500.0);
        assert_eq!(l.period_max_us, 2500.0);
        // The slow periods slide out of the window; the maximum stays.
        for _ in 0..100 {
            s.record(2010.0);
        }
        let l = s.summary();
        assert_eq!(l.period_p99_us, 2010.0);
        assert_eq!(l.period_error_p99_us, 10.0);
        assert_eq!(l.period_max_us, 2500.0);
        s.overrun();
        assert_eq!(s.summary().overruns, 1);
    }
}
