//! How much one request, message or connection may take (docs/api.md, "Limits"), and the
//! per-connection command rate limit (a token bucket on an injected clock).

use std::time::Duration;

/// Largest request body, bytes (413 beyond).
pub const BODY_LIMIT_BYTES: usize = 64 * 1024;
/// Largest WebSocket message or frame, bytes (close 1009 beyond).
pub const WS_MESSAGE_LIMIT_BYTES: usize = 64 * 1024;
/// A request's head must arrive within this from the connection's accept or the first byte
/// after an idle spell.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(5);
/// A connection with no request for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(60);
/// A REST request (body read included) must be answered within this (408 beyond).
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);
/// Connections accepted beyond `[server] max_connections`, which answer only stop and e-stop.
pub const HEADROOM_CONNECTIONS: usize = 32;
/// A headroom connection's request head must arrive within this.
pub const HEADROOM_HEADER_TIMEOUT: Duration = Duration::from_secs(1);
/// Largest `GET /api/history` answer, bytes (the query is refused with 422 beyond).
pub const HISTORY_ANSWER_BYTES: usize = 4 * 1024 * 1024;
/// `GET /api/history` answers built at a time (503 beyond).
pub const HISTORY_CONCURRENT: usize = 4;
/// How long open connections get to finish after a shutdown signal.
pub const DRAIN_DEADLINE: Duration = Duration::from_secs(2);

/// A token bucket: `rate_per_s` commands a second on average, bursts of up to one second's
/// worth. Time is passed in (seconds on any monotonic clock).
#[derive(Debug, Clone)]
pub struct RateLimit {
    rate_per_s: f64,
    tokens: f64,
    last_s: Option<f64>,
}

impl RateLimit {
    /// A full bucket for `rate_per_s` (> 0) commands a second.
    pub fn new(rate_per_s: f64) -> Self {
        Self {
            rate_per_s,
            tokens: rate_per_s,
            last_s: None,
        }
    }

    /// Takes one command's token at `now_s`; `false` (nothing taken) when the bucket is empty.
    pub fn try_take(&mut self, now_s: f64) -> bool {
        if let Some(last) = self.last_s {
            let dt = (now_s - last).max(0.0);
            self.tokens = (self.tokens + dt * self.rate_per_s).min(self.rate_per_s);
        }
        self.last_s = Some(now_s);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_of_one_seconds_worth_then_the_rate() {
        let mut r = RateLimit::new(100.0);
        let burst = (0..1000).filter(|_| r.try_take(0.0)).count();
        assert_eq!(burst, 100);
        // 0.5 s later: 50 more, then none.
        let more = (0..1000).filter(|_| r.try_take(0.5)).count();
        assert_eq!(more, 50);
        // Steady 100/s at 1 ms steps for 1 s: one every 10 ms.
        let steady = (1..=1000)
            .filter(|k| r.try_take(0.5 + *k as f64 * 1e-3))
            .count();
        assert!((99..=101).contains(&steady), "{steady}");
    }

    #[test]
    fn a_long_pause_refills_only_one_second() {
        let mut r = RateLimit::new(10.0);
        assert!(r.try_take(0.0));
        let after = (0..100).filter(|_| r.try_take(1000.0)).count();
        assert_eq!(after, 10);
        // A clock that steps back takes nothing and gives nothing.
        assert!(!r.try_take(999.0));
    }
}
