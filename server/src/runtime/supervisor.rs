//! The supervisor: which mode the arm is in and which requests it accepts (docs/design.md §3). Pure:
//! time is passed in, the loop acts on the transitions it returns.
//!
//! Latches: `stopped` (protective stop, holds the measured position), `estop` and `fault` (valves
//! in the safe state). While latched, motion requests are refused; `reset` clears the latch into
//! `holding` at the measured position and never starts motion.

use pneumarm::protocol::Mode;

/// A request the supervisor decides on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// A planned move (end-effector or joint goal).
    Move,
    /// One goal of a teleop stream.
    Teleop,
    /// Protective stop.
    Stop,
    /// Emergency stop.
    Estop,
    /// Clear a latch.
    Reset,
    /// Switch the controller.
    Controller,
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// A stop, e-stop or fault is latched; `reset` first.
    #[error("{0:?} is latched: reset first")]
    Latched(Mode),
    /// A reset sent before a stop or e-stop that is applied now: it does not clear it.
    #[error("a stop or e-stop arrived after this reset was sent; it stays latched (reset again)")]
    Superseded,
    /// The goal does not fit the arm (wrong joint count).
    #[error("goal does not fit the arm")]
    BadGoal,
    /// The arm is moving; the change applies at rest only.
    #[error("the arm is {0:?}: the payload changes at rest only")]
    Moving(Mode),
    /// The arm's pose would lie outside the limits the change brings.
    #[error(
        "joint {joint} at {q_rad:.4} rad would be outside its new limits [{lo_rad:.4}, {hi_rad:.4}] rad"
    )]
    OutsideLimits {
        /// Joint, 1-based.
        joint: usize,
        /// Its angle, rad.
        q_rad: f64,
        /// The new lower limit, rad.
        lo_rad: f64,
        /// The new upper limit, rad.
        hi_rad: f64,
    },
    /// The muscles cannot hold the arm's pose with the change at all.
    #[error("the pose cannot be held with the new payload: {0}")]
    Unholdable(pneumarm::limits::LimitError),
}

/// The mode state machine with the teleop watchdog.
#[derive(Debug, Clone)]
pub struct Supervisor {
    mode: Mode,
    watchdog_s: f64,
    last_teleop_s: f64,
}

impl Supervisor {
    /// Starts in `idle`; teleop goals must come at least every `watchdog_s`.
    pub fn new(watchdog_s: f64) -> Self {
        Self {
            mode: Mode::Idle,
            watchdog_s,
            last_teleop_s: f64::NEG_INFINITY,
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Decides `req` at `now_s`; on success the (possibly unchanged) new mode.
    pub fn request(&mut self, req: Request, now_s: f64) -> Result<Mode, Refusal> {
        let latched = self.mode.is_latched();
        self.mode = match req {
            Request::Move if latched => return Err(Refusal::Latched(self.mode)),
            Request::Teleop if latched => return Err(Refusal::Latched(self.mode)),
            Request::Move => Mode::Moving,
            Request::Teleop => {
                self.last_teleop_s = now_s;
                Mode::Teleop
            }
            // A protective stop never weakens a stronger latch.
            Request::Stop if matches!(self.mode, Mode::Estop | Mode::Fault) => self.mode,
            Request::Stop => Mode::Stopped,
            // A fault keeps its own code; the valves are already safe.
            Request::Estop if self.mode == Mode::Fault => self.mode,
            Request::Estop => Mode::Estop,
            Request::Reset if latched => Mode::Holding,
            Request::Reset | Request::Controller => self.mode,
        };
        Ok(self.mode)
    }

    /// A fault: latch into `fault`.
    pub fn fault(&mut self) -> Mode {
        self.mode = Mode::Fault;
        self.mode
    }

    /// The planned move has ended and settled: `moving` → `holding`.
    pub fn move_done(&mut self) -> Mode {
        if self.mode == Mode::Moving {
            self.mode = Mode::Holding;
        }
        self.mode
    }

    /// Per-cycle check: true when the teleop watchdog fired (`teleop` → `holding`).
    pub fn tick(&mut self, now_s: f64) -> bool {
        if self.mode == Mode::Teleop && now_s - self.last_teleop_s > self.watchdog_s {
            self.mode = Mode::Holding;
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latches_refuse_motion_until_reset() {
        for latch in [Request::Stop, Request::Estop] {
            let mut s = Supervisor::new(0.25);
            assert_eq!(s.request(Request::Move, 0.0), Ok(Mode::Moving));
            let m = s.request(latch, 0.1).unwrap();
            assert!(m.is_latched());
            assert_eq!(s.request(Request::Move, 0.2), Err(Refusal::Latched(m)));
            assert_eq!(s.request(Request::Teleop, 0.2), Err(Refusal::Latched(m)));
            assert_eq!(s.request(Request::Reset, 0.3), Ok(Mode::Holding));
            assert_eq!(s.request(Request::Move, 0.4), Ok(Mode::Moving));
        }
    }

    #[test]
    fn stop_never_weakens_estop_or_fault() {
        let mut s = Supervisor::new(0.25);
        s.request(Request::Estop, 0.0).unwrap();
        assert_eq!(s.request(Request::Stop, 0.1), Ok(Mode::Estop));
        s.fault();
        assert_eq!(s.request(Request::Estop, 0.2), Ok(Mode::Fault));
        assert_eq!(s.request(Request::Reset, 0.3), Ok(Mode::Holding));
    }

    #[test]
    fn reset_outside_a_latch_changes_nothing() {
        let mut s = Supervisor::new(0.25);
        assert_eq!(s.request(Request::Reset, 0.0), Ok(Mode::Idle));
        s.request(Request::Move, 0.0).unwrap();
        assert_eq!(s.request(Request::Reset, 0.1), Ok(Mode::Moving));
    }

    #[test]
    fn teleop_watchdog_holds_when_goals_stop() {
        let mut s = Supervisor::new(0.25);
        s.request(Request::Teleop, 1.0).unwrap();
        assert!(!s.tick(1.2));
        s.request(Request::Teleop, 1.2).unwrap();
        assert!(!s.tick(1.45));
        assert_eq!(s.mode(), Mode::Teleop);
        assert!(s.tick(1.46));
        assert_eq!(s.mode(), Mode::Holding);
        assert!(!s.tick(5.0));
    }
}
