//! Replay: a recording's states, faults, events and commands published through a
//! [`RuntimeHandle`] no loop runs behind ([`RuntimeHandle::detached`]), at the recorded pace times
//! `speed`, so the REST API, `/ws`, `/foxglove` and the console work on recorded data. Play,
//! pause and seek come from `POST /api/replay`; the position is seconds from the first state.
//!
//! The clock and the published state change together, under one lock: a request that moves the
//! clock publishes the state due at the new position before it answers, and the player's tick
//! reads the clock and publishes under the same lock. So once `POST /api/replay` has answered,
//! or `GET /api/replay` shows a position, `GET /api/state` serves the state due there (never one
//! from before a seek, which a tick publishing later would show).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pneumarm::protocol::{Fault, ReplayAction, ReplayStatus, State};
use tokio::sync::broadcast;

use super::channels::CommandRecord;
use super::read::Recording;
use crate::runtime::{Feed, Snapshot};

/// The player publishes the state due this often.
const TICK: Duration = Duration::from_millis(2);
/// Slowest and fastest playback.
pub const SPEED_RANGE: (f64, f64) = (0.01, 100.0);

/// Why a replay request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// A speed outside [`SPEED_RANGE`].
    #[error("speed = {0} must be in [0.01, 100]")]
    Speed(f64),
    /// A seek without `t_s` or outside the recording.
    #[error("seek needs t_s in [0, {duration_s}] (got {t_s:?})")]
    Seek {
        /// The asked position.
        t_s: Option<f64>,
        /// The recording's length.
        duration_s: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct Clock {
    playing: bool,
    speed: f64,
    /// Position at `anchor`, s.
    at_s: f64,
    anchor: Instant,
}

impl Clock {
    fn position(&self, now: Instant, duration_s: f64) -> f64 {
        let t = if self.playing {
            self.at_s + now.saturating_duration_since(self.anchor).as_secs_f64() * self.speed
        } else {
            self.at_s
        };
        t.clamp(0.0, duration_s)
    }
}

/// The recorded states and where they start and end.
struct Track {
    states: Vec<(u64, State)>,
    /// The first state's time, s.
    t0_s: f64,
    /// From the first state to the last, s.
    duration_s: f64,
}

/// The clock and what is published, changed only together (see the module's doc).
struct Shown {
    clock: Clock,
    feed: Feed,
    /// Index of the state published last (`usize::MAX`: none yet).
    state: usize,
    faults: Vec<Fault>,
}

impl Shown {
    /// Publishes the state due at `now` if another one is shown; returns the position, s.
    fn show(&mut self, track: &Track, now: Instant) -> f64 {
        let t = self.clock.position(now, track.duration_s);
        let i = index_at(&track.states, track.t0_s, t);
        if i != self.state {
            let s = &track.states[i].1;
            self.feed
                .state
                .publish(|snap| *snap = Snapshot::from_state(s));
            if s.faults != self.faults {
                self.faults.clone_from(&s.faults);
                self.feed.faults.store(Arc::new(s.faults.clone()));
            }
            self.state = i;
        }
        t
    }
}

/// A running replay.
pub struct Player {
    path: PathBuf,
    track: Arc<Track>,
    shown: Arc<Mutex<Shown>>,
    stop: Arc<AtomicBool>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for Player {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Player").field("path", &self.path).finish()
    }
}

/// Index of the last state at or before `t_s` (from the first state's time).
fn index_at(states: &[(u64, State)], t0_s: f64, t_s: f64) -> usize {
    states
        .partition_point(|(_, s)| s.time_s - t0_s <= t_s)
        .saturating_sub(1)
}

impl Player {
    /// Starts playing `rec` at `speed` into `feed` (commands go to `commands`).
    pub fn start(
        rec: Recording,
        speed: f64,
        feed: Feed,
        commands: broadcast::Sender<CommandRecord>,
    ) -> Result<Self, ReplayError> {
        check_speed(speed)?;
        let Recording {
            path,
            states,
            events,
            commands: recorded_commands,
            ..
        } = rec;
        let t0_s = states.first().map_or(0.0, |(_, s)| s.time_s);
        let duration_s = states.last().map_or(0.0, |(_, s)| s.time_s - t0_s);
        let track = Arc::new(Track {
            states,
            t0_s,
            duration_s,
        });
        let events_tx = feed.events_tx.clone();
        let shown = Arc::new(Mutex::new(Shown {
            clock: Clock {
                playing: true,
                speed,
                at_s: 0.0,
                anchor: Instant::now(),
            },
            feed,
            state: usize::MAX,
            faults: Vec::new(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (tr, sh, st) = (track.clone(), shown.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("replay".into())
            .spawn(move || {
                let mut last_t = -1.0;
                while !st.load(Ordering::Relaxed) {
                    let Ok(t) = sh.lock().map(|mut k| k.show(&tr, Instant::now())) else {
                        break;
                    };
                    // Events and commands between the last position and this one, when moving
                    // forward; a seek back shows them again as it passes them.
                    if t > last_t {
                        let (from, to) = (t0_s + last_t, t0_s + t);
                        for (_, e) in events
                            .iter()
                            .filter(|(_, e)| e.time_s > from && e.time_s <= to)
                        {
                            let _ = events_tx.send(e.clone().into());
                        }
                        for (_, cmd) in recorded_commands
                            .iter()
                            .filter(|(_, c)| c.time_s > from && c.time_s <= to)
                        {
                            let _ = commands.send(cmd.clone());
                        }
                    }
                    last_t = t;
                    std::thread::sleep(TICK);
                }
            })
            .map_err(|_| ReplayError::Speed(speed))?;
        Ok(Self {
            path,
            track,
            shown,
            stop,
            thread: Mutex::new(Some(thread)),
        })
    }

    /// Where it stands.
    pub fn status(&self) -> ReplayStatus {
        let k = self.shown.lock().map(|k| k.clock).ok();
        self.status_of(k.as_ref(), Instant::now())
    }

    /// The status of clock `k` at `now` (`None`: the clock's lock was poisoned).
    fn status_of(&self, k: Option<&Clock>, now: Instant) -> ReplayStatus {
        let duration_s = self.track.duration_s;
        let t_s = k.map_or(0.0, |k| k.position(now, duration_s));
        ReplayStatus {
            path: self.path.display().to_string(),
            playing: k.is_some_and(|k| k.playing && t_s < duration_s),
            t_s,
            duration_s,
            speed: k.map_or(1.0, |k| k.speed),
        }
    }

    /// Plays, pauses or seeks, and sets the speed if given; the state due at the new position is
    /// published before this returns.
    pub fn control(
        &self,
        action: ReplayAction,
        t_s: Option<f64>,
        speed: Option<f64>,
    ) -> Result<ReplayStatus, ReplayError> {
        if let Some(v) = speed {
            check_speed(v)?;
        }
        let duration_s = self.track.duration_s;
        if action == ReplayAction::Seek
            && !t_s.is_some_and(|t| t.is_finite() && (0.0..=duration_s).contains(&t))
        {
            return Err(ReplayError::Seek { t_s, duration_s });
        }
        let now = Instant::now();
        let Ok(mut shown) = self.shown.lock() else {
            return Ok(self.status_of(None, now));
        };
        let k = &mut shown.clock;
        let at = k.position(now, duration_s);
        k.at_s = match action {
            ReplayAction::Seek => t_s.unwrap_or(at),
            // Play at the end starts over.
            ReplayAction::Play if at >= duration_s => 0.0,
            _ => at,
        };
        k.anchor = now;
        k.playing = match action {
            ReplayAction::Play => true,
            ReplayAction::Pause => false,
            ReplayAction::Seek => k.playing,
        };
        if let Some(v) = speed {
            k.speed = v;
        }
        shown.show(&self.track, now);
        Ok(self.status_of(Some(&shown.clock), now))
    }
}

impl Drop for Player {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.lock().ok().and_then(|mut t| t.take()) {
            let _ = t.join();
        }
    }
}

fn check_speed(v: f64) -> Result<(), ReplayError> {
    if v.is_finite() && (SPEED_RANGE.0..=SPEED_RANGE.1).contains(&v) {
        Ok(())
    } else {
        Err(ReplayError::Speed(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_shown_is_the_last_one_due() {
        let states: Vec<(u64, State)> = (0..5)
            .map(|k| {
                (
                    0,
                    State {
                        time_s: 10.0 + 0.5 * k as f64,
                        cycle: k,
                        ..State::default()
                    },
                )
            })
            .collect();
        assert_eq!(index_at(&states, 10.0, 0.0), 0);
        assert_eq!(index_at(&states, 10.0, 0.74), 1);
        assert_eq!(index_at(&states, 10.0, 99.0), 4);
    }
}
