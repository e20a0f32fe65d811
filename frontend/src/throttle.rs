//! Rate limits for what the console sends while the pointer moves: the teleop stream of a drag
//! and the IK preview requests of a hover. Time is passed in (s), so both are testable.

/// Sends teleop goals during a drag at most every `interval_s`, and at least every
/// `keepalive_s` while the drag lasts even if the pointer rests (the server's teleop watchdog
/// holds the arm when goals stop coming, docs/design.md §3).
#[derive(Debug, Clone)]
pub struct TeleopThrottle {
    interval_s: f64,
    keepalive_s: f64,
    last: Option<(f64, [f64; 2])>,
}

/// Default teleop goal spacing, s (20 Hz).
pub const TELEOP_INTERVAL_S: f64 = 0.05;
/// Default keep-alive, s: well inside the default 250 ms watchdog.
pub const TELEOP_KEEPALIVE_S: f64 = 0.1;

impl Default for TeleopThrottle {
    fn default() -> Self {
        Self::new(TELEOP_INTERVAL_S, TELEOP_KEEPALIVE_S)
    }
}

impl TeleopThrottle {
    /// A throttle with the given spacing and keep-alive, s.
    pub fn new(interval_s: f64, keepalive_s: f64) -> Self {
        Self {
            interval_s,
            keepalive_s: keepalive_s.max(interval_s),
            last: None,
        }
    }

    /// Called every frame of a drag with the pointer's goal; returns the goal to send now, if any.
    pub fn drag(&mut self, now_s: f64, goal_m: [f64; 2]) -> Option<[f64; 2]> {
        let send = match self.last {
            None => true,
            Some((t, g)) => {
                let dt = now_s - t;
                // A clock that jumps backwards must not silence the stream.
                dt < 0.0 || (dt >= self.interval_s && g != goal_m) || dt >= self.keepalive_s
            }
        };
        if send {
            self.last = Some((now_s, goal_m));
            Some(goal_m)
        } else {
            None
        }
    }

    /// The drag ended: returns the final goal if the pointer moved since the last one sent, so the
    /// arm ends where the pointer was let go.
    pub fn release(&mut self, goal_m: [f64; 2]) -> Option<[f64; 2]> {
        let last = self.last.take();
        match last {
            Some((_, g)) if g == goal_m => None,
            _ => Some(goal_m),
        }
    }

    /// True while a drag is being streamed.
    pub fn active(&self) -> bool {
        self.last.is_some()
    }
}

/// Asks for an IK preview of the hovered point: one request in flight at a time, at most every
/// `interval_s`, and only when the point moved by more than `min_move_m`.
#[derive(Debug, Clone)]
pub struct PreviewThrottle {
    interval_s: f64,
    min_move_m: f64,
    in_flight: bool,
    last: Option<(f64, [f64; 2])>,
}

impl Default for PreviewThrottle {
    fn default() -> Self {
        Self::new(0.12, 0.001)
    }
}

impl PreviewThrottle {
    /// A throttle with the given spacing (s) and dead band (m).
    pub fn new(interval_s: f64, min_move_m: f64) -> Self {
        Self {
            interval_s,
            min_move_m,
            in_flight: false,
            last: None,
        }
    }

    /// The pointer hovers at `target_m`: returns true when a request for it should go out now
    /// (the caller then sends it and calls [`Self::done`] when the answer arrives).
    pub fn hover(&mut self, now_s: f64, target_m: [f64; 2]) -> bool {
        if self.in_flight {
            return false;
        }
        let due = match self.last {
            None => true,
            Some((t, p)) => {
                let moved = ((p[0] - target_m[0]).powi(2) + (p[1] - target_m[1]).powi(2)).sqrt();
                moved > self.min_move_m && (now_s - t >= self.interval_s || now_s < t)
            }
        };
        if due {
            self.in_flight = true;
            self.last = Some((now_s, target_m));
        }
        due
    }

    /// The request's answer (or failure) arrived.
    pub fn done(&mut self) {
        self.in_flight = false;
    }

    /// True while a request is out.
    pub fn in_flight(&self) -> bool {
        self.in_flight
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drag_is_throttled_and_kept_alive() {
        let mut t = TeleopThrottle::new(0.05, 0.1);
        let mut sent = Vec::new();
        // 60 Hz frames for 1 s with the pointer moving every frame: about 20 Hz go out.
        for i in 0..60 {
            let now = f64::from(i) / 60.0;
            if let Some(g) = t.drag(now, [f64::from(i) * 1e-3, 0.4]) {
                sent.push((now, g));
            }
        }
        assert!((17..=21).contains(&sent.len()), "{}", sent.len());
        for w in sent.windows(2) {
            assert!(w[1].0 - w[0].0 >= 0.05 - 1e-9);
        }
        // A resting pointer still sends every 100 ms, never more often.
        let mut rest = 0;
        for i in 60..120 {
            if t.drag(f64::from(i) / 60.0, [0.5, 0.4]).is_some() {
                rest += 1;
            }
        }
        assert!((9..=11).contains(&rest), "{rest}");
        assert!(t.active());
        assert_eq!(t.release([0.5, 0.4]), None, "already sent");
        assert!(!t.active());
        assert_eq!(
            t.drag(5.0, [0.1, 0.1]),
            Some([0.1, 0.1]),
            "a new drag starts at once"
        );
        assert_eq!(
            t.release([0.2, 0.1]),
            Some([0.2, 0.1]),
            "the release point goes out"
        );
    }

    #[test]
    fn previews_wait_for_the_answer_and_for_motion() {
        let mut p = PreviewThrottle::new(0.1, 0.001);
        assert!(p.hover(0.0, [0.1, 0.4]));
        assert!(!p.hover(0.5, [0.2, 0.4]), "one at a time");
        p.done();
        assert!(!p.hover(0.6, [0.1, 0.4]), "did not move");
        assert!(p.hover(0.6, [0.2, 0.4]));
        p.done();
        assert!(!p.hover(0.65, [0.3, 0.4]), "too soon");
        assert!(p.hover(0.71, [0.3, 0.4]));
        assert!(p.in_flight());
    }
}
