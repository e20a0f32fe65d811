//! The last 60 s of loop samples at loop rate. The loop pushes without blocking or allocating: it
//! `try_lock`s the ring and, when a reader holds it, parks samples in a small pending buffer that
//! the next cycle flushes.

use std::sync::{Arc, Mutex, TryLockError};

use arrayvec::ArrayVec;
use pneumarm::MAX_JOINTS;
use pneumarm::protocol::{HistorySample, Mode};

/// One cycle's record, fixed-size so the ring is allocated once.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Seconds since start.
    pub time_s: f64,
    /// Mode in that cycle.
    pub mode: Mode,
    /// Joint count actually used.
    pub n: u8,
    /// Measured angles, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// References, rad.
    pub q_ref_rad: [f64; MAX_JOINTS],
    /// Measured pressures, Pa.
    pub pressure_pa: [[f64; 2]; MAX_JOINTS],
    /// Commanded pressures, Pa.
    pub pressure_ref_pa: [[f64; 2]; MAX_JOINTS],
    /// Tool position, m.
    pub tool_m: [f64; 2],
}

impl Sample {
    /// The wire form.
    pub fn to_wire(&self) -> HistorySample {
        let n = usize::from(self.n).min(MAX_JOINTS);
        HistorySample {
            time_s: self.time_s,
            mode: self.mode,
            q_rad: self.q_rad[..n].to_vec(),
            q_ref_rad: self.q_ref_rad[..n].to_vec(),
            pressure_pa: self.pressure_pa[..n].to_vec(),
            pressure_ref_pa: self.pressure_ref_pa[..n].to_vec(),
            tool_m: self.tool_m,
        }
    }
}

/// Fixed-capacity ring of samples, oldest overwritten first.
#[derive(Debug)]
pub struct Ring {
    buf: Vec<Sample>,
    next: usize,
    len: usize,
}

impl Ring {
    /// A ring holding `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        Self {
            buf: vec![Sample::default(); capacity.max(1)],
            next: 0,
            len: 0,
        }
    }

    /// Appends, overwriting the oldest when full.
    pub fn push(&mut self, s: Sample) {
        self.buf[self.next] = s;
        self.next = (self.next + 1) % self.buf.len();
        self.len = (self.len + 1).min(self.buf.len());
    }

    /// Samples oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Sample> {
        let cap = self.buf.len();
        let first = (self.next + cap - self.len) % cap;
        (0..self.len).map(move |i| &self.buf[(first + i) % cap])
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// The shared history: the loop writes, the API reads.
pub type SharedRing = Arc<Mutex<Ring>>;

/// The loop's side of the history: never blocks.
#[derive(Debug)]
pub struct HistoryWriter {
    ring: SharedRing,
    pending: ArrayVec<Sample, 128>,
    dropped: u64,
}

impl HistoryWriter {
    /// A writer into `ring`.
    pub fn new(ring: SharedRing) -> Self {
        Self {
            ring,
            pending: ArrayVec::new(),
            dropped: 0,
        }
    }

    /// Records a sample, or parks it when a reader holds the ring.
    pub fn push(&mut self, s: Sample) {
        match self.ring.try_lock() {
            Ok(mut ring) => {
                for p in self.pending.drain(..) {
                    ring.push(p);
                }
                ring.push(s);
            }
            Err(TryLockError::WouldBlock) | Err(TryLockError::Poisoned(_)) => {
                if self.pending.try_push(s).is_err() {
                    self.dropped += 1;
                }
            }
        }
    }

    /// Samples lost because a reader held the ring for too long.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// Start times of every sample since `from_s`, oldest first.
pub fn cycle_starts_s(ring: &SharedRing, from_s: f64) -> Vec<f64> {
    let Ok(ring) = ring.lock() else {
        return Vec::new();
    };
    ring.iter()
        .map(|s| s.time_s)
        .filter(|&t| t >= from_s)
        .collect()
}

/// Samples of the last `seconds`, decimated to at most `rate_hz`, oldest first.
pub fn read(ring: &SharedRing, seconds: f64, rate_hz: f64) -> Vec<HistorySample> {
    let Ok(ring) = ring.lock() else {
        return Vec::new();
    };
    let Some(last) = ring.iter().last().map(|s| s.time_s) else {
        return Vec::new();
    };
    let from = last - seconds;
    let step_s = 1.0 / rate_hz;
    // A tenth of a step of slack, so a jittery 500 Hz loop read at 500 Hz keeps every sample;
    // picked samples are never closer than 0.9 steps.
    let slack_s = 0.1 * step_s;
    let min_gap_s = step_s - slack_s;
    let mut last_t = f64::NEG_INFINITY;
    let mut target_t = f64::NEG_INFINITY;
    // Copy the few samples needed under the lock; convert to the wire form after releasing it.
    let mut picked: Vec<Sample> = Vec::new();
    for s in ring.iter().filter(|s| s.time_s >= from) {
        // On the grid `target_t` (within the slack), never closer than `min_gap_s`.
        if s.time_s >= target_t - slack_s && s.time_s - last_t >= min_gap_s {
            picked.push(*s);
            last_t = s.time_s;
            target_t = if target_t.is_finite() {
                (target_t + step_s).max(s.time_s + min_gap_s)
            } else {
                s.time_s + step_s
            };
        }
    }
    drop(ring);
    picked.iter().map(Sample::to_wire).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64) -> Sample {
        Sample {
            time_s: t,
            n: 2,
            ..Sample::default()
        }
    }

    #[test]
    fn ring_keeps_the_newest() {
        let mut r = Ring::new(3);
        for i in 0..5 {
            r.push(at(f64::from(i)));
        }
        let t: Vec<f64> = r.iter().map(|s| s.time_s).collect();
        assert_eq!(t, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn writer_parks_while_a_reader_holds_the_ring() {
        let ring: SharedRing = Arc::new(Mutex::new(Ring::new(100)));
        let mut w = HistoryWriter::new(ring.clone());
        {
            let _guard = ring.lock().unwrap();
            w.push(at(0.0));
            w.push(at(0.1));
        }
        w.push(at(0.2));
        assert_eq!(ring.lock().unwrap().len(), 3);
        assert_eq!(w.dropped(), 0);
    }

    #[test]
    fn read_decimates_and_windows() {
        let ring: SharedRing = Arc::new(Mutex::new(Ring::new(10_000)));
        let mut w = HistoryWriter::new(ring.clone());
        for i in 0..5000 {
            w.push(at(f64::from(i) * 0.002)); // 10 s at 500 Hz
        }
        let h = read(&ring, 2.0, 10.0);
        assert!((20..=21).contains(&h.len()), "{}", h.len());
        assert!(h[0].time_s >= 9.998 - 2.0 - 1e-9);
        assert_eq!(h[0].q_rad.len(), 2);
        let starts = cycle_starts_s(&ring, 9.0);
        assert_eq!(starts.len(), 500);
        assert!(starts.windows(2).all(|p| p[1] > p[0]));
        let all = read(&ring, 1.0, 500.0);
        assert!((500..=501).contains(&all.len()), "{}", all.len());
        // Jitter and an overrun followed by an immediate cycle never give close samples.
        let mut w = HistoryWriter::new(ring.clone());
        for t in [10.0, 10.0021, 10.0099, 10.0301, 10.03018, 10.0399, 10.05] {
            w.push(at(t));
        }
        let h: Vec<f64> = read(&ring, 0.06, 100.0).iter().map(|s| s.time_s).collect();
        assert!(h.windows(2).all(|p| p[1] - p[0] >= 0.009), "{h:?}");
    }
}
