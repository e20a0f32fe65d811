//! Plot history: the last few tens of seconds of joint angles and pressures, decimated to the
//! plot's resolution so the buffers stay small whatever the state rate.

use std::collections::VecDeque;

use pneumarm::protocol::State;
use pneumarm::{JointVec, PressureVec};

/// Default plot window, s (the issue asks for 10-30 s).
pub const DEFAULT_WINDOW_S: f64 = 20.0;
/// Default spacing of kept samples, s (20 Hz is finer than a plot of 20 s can show).
pub const DEFAULT_MIN_SPACING_S: f64 = 0.05;

/// One kept sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Server time, s.
    pub time_s: f64,
    /// Measured joint angles, rad.
    pub q_rad: JointVec,
    /// Joint references, rad.
    pub q_ref_rad: JointVec,
    /// Measured pressures, Pa.
    pub pressure_pa: PressureVec,
    /// Commanded pressures, Pa.
    pub pressure_ref_pa: PressureVec,
}

/// A time-windowed, decimated buffer of [`Sample`]s.
#[derive(Debug, Clone)]
pub struct History {
    window_s: f64,
    min_spacing_s: f64,
    samples: VecDeque<Sample>,
}

impl Default for History {
    fn default() -> Self {
        Self::new(DEFAULT_WINDOW_S, DEFAULT_MIN_SPACING_S)
    }
}

impl History {
    /// A buffer keeping `window_s` of samples at least `min_spacing_s` apart.
    pub fn new(window_s: f64, min_spacing_s: f64) -> Self {
        Self {
            window_s: window_s.max(0.0),
            min_spacing_s: min_spacing_s.max(0.0),
            samples: VecDeque::new(),
        }
    }

    /// Adds a state. Returns whether it was kept. Samples closer than the spacing are skipped;
    /// a clock that goes backwards (the server restarted) clears the buffer first, since old and
    /// new times cannot share one axis.
    pub fn push(&mut self, state: &State) -> bool {
        let t = state.time_s;
        if !t.is_finite() {
            return false;
        }
        if let Some(last) = self.samples.back() {
            if t < last.time_s {
                self.samples.clear();
            } else if t - last.time_s < self.min_spacing_s * (1.0 - 1e-9) {
                // (The tolerance keeps a 100 Hz stream at 0.01 s steps from losing every fifth
                // kept sample to rounding.)
                return false;
            }
        }
        self.samples.push_back(Sample {
            time_s: t,
            q_rad: state
                .q_rad
                .iter()
                .copied()
                .take(pneumarm::MAX_JOINTS)
                .collect(),
            q_ref_rad: state
                .q_ref_rad
                .iter()
                .copied()
                .take(pneumarm::MAX_JOINTS)
                .collect(),
            pressure_pa: state
                .pressure_pa
                .iter()
                .copied()
                .take(pneumarm::MAX_JOINTS)
                .collect(),
            pressure_ref_pa: state
                .pressure_ref_pa
                .iter()
                .copied()
                .take(pneumarm::MAX_JOINTS)
                .collect(),
        });
        while self
            .samples
            .front()
            .is_some_and(|s| t - s.time_s > self.window_s)
        {
            self.samples.pop_front();
        }
        true
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// Number of kept samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when nothing is kept.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The kept samples, oldest first.
    pub fn samples(&self) -> impl Iterator<Item = &Sample> {
        self.samples.iter()
    }

    /// The plot window, s.
    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// A plot series `[t − t_latest, value]` (so the x axis reads "seconds ago", ending at 0),
    /// skipping samples for which `value` has nothing (e.g. a joint index out of range).
    pub fn series(&self, value: impl Fn(&Sample) -> Option<f64>) -> Vec<[f64; 2]> {
        let Some(latest) = self.samples.back().map(|s| s.time_s) else {
            return Vec::new();
        };
        self.samples
            .iter()
            .filter_map(|s| value(s).map(|v| [s.time_s - latest, v]))
            .collect()
    }

    /// Largest measured or commanded pressure in the window, Pa (scales the bars).
    pub fn max_pressure_pa(&self) -> f64 {
        self.samples
            .iter()
            .flat_map(|s| s.pressure_pa.iter().chain(s.pressure_ref_pa.iter()))
            .flat_map(|p| p.iter().copied())
            .filter(|p| p.is_finite())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t: f64, q0: f64) -> State {
        State {
            time_s: t,
            q_rad: vec![q0, 0.0],
            q_ref_rad: vec![q0 + 0.01, 0.0],
            pressure_pa: vec![[100_000.0, 200_000.0], [1.0, 2.0]],
            pressure_ref_pa: vec![[110_000.0, 650_000.0], [1.0, 2.0]],
            ..State::default()
        }
    }

    #[test]
    fn keeps_only_the_window_and_decimates() {
        let mut h = History::new(10.0, 0.05);
        // 30 s of states at 100 Hz: every other one is kept, and only the last 10 s.
        for i in 0..3000 {
            h.push(&state(f64::from(i) * 0.01, 0.0));
        }
        assert!(h.len() >= 199 && h.len() <= 202, "{}", h.len());
        let first = h.samples().next().unwrap().time_s;
        let last = h.samples().last().unwrap().time_s;
        assert!(
            last - first <= 10.0 + 1e-9 && last - first > 9.9,
            "{first}..{last}"
        );
        assert!(!h.push(&state(29.995, 0.0)), "too close to the last sample");
    }

    #[test]
    fn series_reads_seconds_ago() {
        let mut h = History::new(20.0, 0.0);
        for (t, q) in [(1.0, 0.1), (2.0, 0.2), (3.5, 0.3)] {
            h.push(&state(t, q));
        }
        let s = h.series(|s| s.q_rad.first().copied());
        assert_eq!(s, vec![[-2.5, 0.1], [-1.5, 0.2], [0.0, 0.3]]);
        assert!(h.series(|s| s.q_rad.get(7).copied()).is_empty());
        assert_eq!(h.max_pressure_pa(), 650_000.0);
    }

    #[test]
    fn a_restarted_server_clears_the_plot() {
        let mut h = History::new(20.0, 0.0);
        h.push(&state(100.0, 0.1));
        h.push(&state(101.0, 0.1));
        assert!(h.push(&state(0.5, 0.2)));
        assert_eq!(h.len(), 1);
        assert!(!h.push(&state(f64::NAN, 0.2)));
        h.clear();
        assert!(h.is_empty() && h.series(|s| s.q_rad.first().copied()).is_empty());
    }
}
