//! The stop lane: how stop and e-stop reach the loop without the command queue, so that no
//! flood of other commands can delay or refuse them.
//!
//! A requester sets its kind's bit in a latch and then takes the next request number; the loop,
//! first thing every cycle after reading the plant, reads the newest number, takes the latch
//! (in that order, so a number it has read always comes with its bit) and applies what is
//! latched. It then hands the relay an [`Application`]: every request up to that number was
//! applied at that cycle's time. The relay keeps the last [`APPLICATIONS_KEPT`] of them in a
//! `watch` cell that requesters wait on. Nothing here can be full: a latch bit and a counter
//! take any number of requests, and the loop touches only atomics and its lock-free outbox.

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::time::Duration;

use arrayvec::ArrayVec;
use pneumarm::protocol::Mode;
use tokio::sync::watch;

/// Applications the relay keeps for requesters that wake late.
pub const APPLICATIONS_KEPT: usize = 32;
/// Longest a requester waits for the loop to apply its request before it answers 503 `stopped`
/// (the latch stays set: the loop applies it when it runs again).
pub const APPLY_WAIT: Duration = Duration::from_secs(1);

const STOP_BIT: u8 = 1;
const ESTOP_BIT: u8 = 2;

/// What the lane carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    /// Protective stop.
    Stop,
    /// Emergency stop.
    Estop,
}

impl LaneKind {
    fn bit(self) -> u8 {
        match self {
            Self::Stop => STOP_BIT,
            Self::Estop => ESTOP_BIT,
        }
    }
}

/// What the loop takes from the lane in one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Taken {
    /// The newest request number at the time it looked.
    pub upto: u64,
    /// A stop is latched.
    pub stop: bool,
    /// An e-stop is latched.
    pub estop: bool,
}

/// One cycle's application: every request numbered up to `upto` was applied at `time_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Application {
    /// The newest request number applied.
    pub upto: u64,
    /// The loop's time of the cycle that applied it, s.
    pub time_s: f64,
    /// The mode after it.
    pub mode: Mode,
}

/// A request's answer: when the loop applied it and the mode after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// The loop's time of the cycle that applied it, s (the clock of the state's `time_s`).
    pub time_s: f64,
    /// The mode after it.
    pub mode: Mode,
}

/// The lane, shared by the API (requesters), the loop and the relay.
#[derive(Debug)]
pub struct StopLane {
    latched: AtomicU8,
    requested: AtomicU64,
    attached: AtomicBool,
    applied: watch::Sender<ArrayVec<Application, APPLICATIONS_KEPT>>,
}

impl Default for StopLane {
    fn default() -> Self {
        Self {
            latched: AtomicU8::new(0),
            requested: AtomicU64::new(0),
            attached: AtomicBool::new(false),
            applied: watch::Sender::new(ArrayVec::new()),
        }
    }
}

impl StopLane {
    /// Marks the lane as read by a loop (a lane no loop reads answers `None` at once).
    pub(crate) fn attach(&self) {
        self.attached.store(true, Ordering::Release);
    }

    /// The newest request number: a command sent now was sent after every stop and e-stop
    /// numbered up to it.
    pub fn requested(&self) -> u64 {
        self.requested.load(Ordering::SeqCst)
    }

    /// Latches `kind` and returns the request's number. The bit is set before the number is
    /// taken, so a loop that has seen the number also sees the bit.
    pub fn ask(&self, kind: LaneKind) -> u64 {
        self.latched.fetch_or(kind.bit(), Ordering::SeqCst);
        self.requested.fetch_add(1, Ordering::SeqCst) + 1
    }

    /// The loop's side: the newest number, then what is latched (clearing it). Atomics only.
    pub fn take(&self) -> Taken {
        let upto = self.requested.load(Ordering::SeqCst);
        let bits = self.latched.swap(0, Ordering::SeqCst);
        Taken {
            upto,
            stop: bits & STOP_BIT != 0,
            estop: bits & ESTOP_BIT != 0,
        }
    }

    /// The relay's side: publishes an application to the waiting requesters.
    pub fn publish(&self, app: Application) {
        self.applied.send_modify(|log| {
            if log.is_full() {
                log.remove(0);
            }
            log.push(app);
        });
    }

    /// The application that covered request `n`: the first kept one with `upto >= n` (the
    /// oldest kept one if `n`'s was already dropped, which is later, never earlier).
    fn covering(log: &[Application], n: u64) -> Option<Application> {
        if log.last().is_none_or(|a| a.upto < n) {
            return None;
        }
        log.iter().find(|a| a.upto >= n).copied()
    }

    /// Asks for `kind` and waits until the loop has applied it; `None` when no loop applies it
    /// within [`APPLY_WAIT`] (or none reads the lane).
    pub async fn request(&self, kind: LaneKind) -> Option<Applied> {
        // Subscribed before asking, so the application cannot be missed.
        let mut rx = self.applied.subscribe();
        let n = self.ask(kind);
        if !self.attached.load(Ordering::Acquire) {
            return None;
        }
        let app = tokio::time::timeout(APPLY_WAIT, async {
            rx.wait_for(|log| Self::covering(log, n).is_some())
                .await
                .ok()
                .and_then(|log| Self::covering(&log, n))
        })
        .await
        .ok()
        .flatten()?;
        Some(Applied {
            time_s: app.time_s,
            mode: app.mode,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_number_always_comes_with_its_bit() {
        let lane = StopLane::default();
        assert_eq!(lane.take(), Taken::default());
        let n = lane.ask(LaneKind::Estop);
        let m = lane.ask(LaneKind::Stop);
        assert_eq!((n, m), (1, 2));
        assert_eq!(
            lane.take(),
            Taken {
                upto: 2,
                stop: true,
                estop: true
            }
        );
        assert_eq!(
            lane.take(),
            Taken {
                upto: 2,
                ..Taken::default()
            }
        );
    }

    #[test]
    fn a_request_is_covered_by_the_first_application_up_to_it() {
        let app = |upto, time_s| Application {
            upto,
            time_s,
            mode: Mode::Estop,
        };
        let log = [app(2, 1.0), app(5, 2.0), app(6, 3.0)];
        assert_eq!(StopLane::covering(&log, 1), Some(app(2, 1.0)));
        assert_eq!(StopLane::covering(&log, 3), Some(app(5, 2.0)));
        assert_eq!(StopLane::covering(&log, 6), Some(app(6, 3.0)));
        assert_eq!(StopLane::covering(&log, 7), None);
        assert_eq!(StopLane::covering(&[], 1), None);
    }

    #[test]
    fn the_kept_applications_are_the_newest() {
        let lane = StopLane::default();
        for k in 1..=(APPLICATIONS_KEPT as u64 + 3) {
            lane.publish(Application {
                upto: k,
                time_s: k as f64,
                mode: Mode::Stopped,
            });
        }
        let log = lane.applied.borrow();
        assert_eq!(log.len(), APPLICATIONS_KEPT);
        assert_eq!(log[0].upto, 4);
    }

    #[tokio::test]
    async fn a_lane_no_loop_reads_answers_none_at_once() {
        let lane = StopLane::default();
        assert_eq!(lane.request(LaneKind::Estop).await, None);
    }
}
