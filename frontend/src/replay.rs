//! The replay time bar's logic (a server started with `pneumarm replay`): whether the server
//! replays, where the replay stands between the server's answers, and the `POST /api/replay`
//! requests that play, pause and seek. The console asks `GET /api/replay` once each time its
//! link opens (404: a live arm, no bar) and, while replaying, every [`POLL_EVERY_S`].

use pneumarm::protocol::{ReplayAction, ReplayRequest, ReplayStatus};

/// The replay's status endpoint (`GET`) and control endpoint (`POST`).
pub const URL: &str = "/api/replay";
/// How often a replaying console asks where the replay stands, s.
pub const POLL_EVERY_S: f64 = 0.25;

/// What the console knows about a replay.
#[derive(Debug, Clone, Default, PartialEq)]
enum Known {
    /// Not asked yet on this link.
    #[default]
    Unknown,
    /// The server serves a live arm.
    Live,
    /// The server replays; the status and when it arrived (console clock, s).
    Replaying(ReplayStatus, f64),
}

/// The time bar's state.
#[derive(Debug, Clone, Default)]
pub struct ReplayBar {
    known: Known,
    asked_at_s: Option<f64>,
    in_flight: bool,
}

impl ReplayBar {
    /// The link (re)opened: the server behind it may be another one; ask again.
    pub fn link_opened(&mut self) {
        *self = Self::default();
    }

    /// Whether to send `GET /api/replay` now; if so, the request counts as sent.
    pub fn poll(&mut self, now_s: f64) -> bool {
        let due = match (&self.known, self.asked_at_s) {
            (Known::Live, _) => false,
            (_, None) => true,
            (Known::Unknown, Some(_)) => false,
            (Known::Replaying(..), Some(t)) => now_s - t >= POLL_EVERY_S,
        };
        if due && !self.in_flight {
            self.in_flight = true;
            self.asked_at_s = Some(now_s);
            true
        } else {
            false
        }
    }

    /// The answer to `GET /api/replay` (or to a `POST`), arriving at `now_s`. A 404 means a live
    /// arm; any other failure leaves what is known (the next poll asks again).
    pub fn answer(&mut self, now_s: f64, status: u16, body: &str) {
        self.in_flight = false;
        match status {
            200 => {
                if let Ok(s) = serde_json::from_str::<ReplayStatus>(body) {
                    self.known = Known::Replaying(s, now_s);
                }
            }
            404 => self.known = Known::Live,
            _ => {
                if self.known == Known::Unknown {
                    // Asked but not told: ask again at the next poll.
                    self.asked_at_s = None;
                }
            }
        }
    }

    /// The answer to a `POST /api/replay` the bar sent (it does not count as a poll in flight).
    pub fn control_answer(&mut self, now_s: f64, status: u16, body: &str) {
        let in_flight = self.in_flight;
        if status == 200 {
            self.answer(now_s, status, body);
        }
        self.in_flight = in_flight;
    }

    /// The replay's status, if the server replays.
    pub fn status(&self) -> Option<&ReplayStatus> {
        match &self.known {
            Known::Replaying(s, _) => Some(s),
            _ => None,
        }
    }

    /// Where the replay stands at `now_s`, s from the recording's start: the last answer moved
    /// on at its speed while it plays, within the recording.
    pub fn position_s(&self, now_s: f64) -> Option<f64> {
        let Known::Replaying(s, at_s) = &self.known else {
            return None;
        };
        let moved = if s.playing {
            (now_s - at_s).max(0.0) * s.speed
        } else {
            0.0
        };
        Some((s.t_s + moved).clamp(0.0, s.duration_s))
    }

    /// The request of the play/pause button: pause while playing, else play.
    pub fn toggle(&self) -> Option<ReplayRequest> {
        let s = self.status()?;
        Some(ReplayRequest {
            action: if s.playing {
                ReplayAction::Pause
            } else {
                ReplayAction::Play
            },
            t_s: None,
            speed: None,
        })
    }

    /// The request of a seek to the bar's fraction `at` (0 = start, 1 = end).
    pub fn seek(&self, at: f64) -> Option<ReplayRequest> {
        let s = self.status()?;
        Some(ReplayRequest {
            action: ReplayAction::Seek,
            t_s: Some(at.clamp(0.0, 1.0) * s.duration_s),
            speed: None,
        })
    }
}

/// `12.3 / 60.0 s`: the position and the length.
pub fn time_text(position_s: f64, duration_s: f64) -> String {
    format!("{position_s:.1} / {duration_s:.1} s")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(playing: bool, t_s: f64) -> String {
        serde_json::to_string(&ReplayStatus {
            path: "run.mcap".into(),
            playing,
            t_s,
            duration_s: 60.0,
            speed: 2.0,
        })
        .unwrap()
    }

    #[test]
    fn a_live_server_is_asked_once_per_link() {
        let mut bar = ReplayBar::default();
        assert!(bar.poll(0.0));
        assert!(!bar.poll(0.1), "one request in flight");
        bar.answer(0.2, 404, r#"{"error":{}}"#);
        assert!(bar.status().is_none());
        assert!(!bar.poll(10.0), "a live arm is not asked again");
        bar.link_opened();
        assert!(bar.poll(11.0), "a new link may be another server");
    }

    #[test]
    fn a_failed_first_question_is_asked_again() {
        let mut bar = ReplayBar::default();
        assert!(bar.poll(0.0));
        bar.answer(0.1, 0, "request failed");
        assert!(bar.poll(0.2));
    }

    #[test]
    fn a_replay_is_polled_and_its_position_moves_at_its_speed() {
        let mut bar = ReplayBar::default();
        assert!(bar.poll(1.0));
        bar.answer(1.0, 200, &status(true, 10.0));
        assert_eq!(bar.position_s(1.0), Some(10.0));
        assert_eq!(bar.position_s(2.5), Some(13.0));
        assert_eq!(bar.position_s(100.0), Some(60.0), "not past the end");
        assert!(!bar.poll(1.0 + POLL_EVERY_S / 2.0));
        assert!(bar.poll(1.0 + POLL_EVERY_S));
        bar.answer(1.3, 200, &status(false, 12.0));
        assert_eq!(bar.position_s(5.0), Some(12.0), "paused: it stands");
    }

    #[test]
    fn the_buttons_ask_for_the_opposite_and_seeks_land_inside() {
        let mut bar = ReplayBar::default();
        assert_eq!(bar.toggle(), None, "no bar without a replay");
        bar.poll(0.0);
        bar.answer(0.0, 200, &status(true, 10.0));
        assert_eq!(bar.toggle().unwrap().action, ReplayAction::Pause);
        let seek = bar.seek(0.5).unwrap();
        assert_eq!((seek.action, seek.t_s), (ReplayAction::Seek, Some(30.0)));
        assert_eq!(bar.seek(1.5).unwrap().t_s, Some(60.0));
        // A control answer updates the status without touching the poll in flight.
        assert!(bar.poll(1.0));
        bar.control_answer(1.1, 200, &status(false, 30.0));
        assert_eq!(bar.toggle().unwrap().action, ReplayAction::Play);
        assert!(!bar.poll(5.0), "the poll is still in flight");
        // A refused control request leaves the status.
        bar.control_answer(1.2, 422, "{}");
        assert_eq!(bar.position_s(9.0), Some(30.0));
        assert_eq!(time_text(12.345, 60.0), "12.3 / 60.0 s");
    }
}
