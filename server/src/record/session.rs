//! The recorder's thread: drains the loop's [`RecordTap`] (every cycle's snapshot), the events
//! and the command log into the open [`McapFile`], closes a chunk every [`FLUSH_EVERY`], starts a
//! new file past the size limit, and on a write error ends the recording with an event and the
//! error in the status. It runs at normal priority and the loop never waits for it.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pneumarm::config::RecordingCompression;
use pneumarm::protocol::EventKind;
use tokio::sync::broadcast::{self, error::TryRecvError};

use super::channels::{CommandRecord, EventRecord};
use super::file::{Channel, FileError, McapFile, rotated};
use crate::runtime::publish::RecordTap;
use crate::runtime::{Event, RuntimeHandle};

/// The open chunk is closed and handed to the OS this often: what a killed process can lose.
pub const FLUSH_EVERY: Duration = Duration::from_millis(250);
/// The thread drains its queues this often.
const DRAIN_EVERY: Duration = Duration::from_millis(10);

/// What the session and the API share: counters and the outcome.
#[derive(Debug, Default)]
pub struct Shared {
    /// Messages written.
    pub messages: AtomicU64,
    /// Bytes written, across files.
    pub bytes: Arc<AtomicU64>,
    /// Events and commands lost to a lagging receiver.
    pub lost: AtomicU64,
    /// Cycles lost to a full tap, once the session ended.
    pub dropped_at_end: AtomicU64,
    /// The file being written.
    pub path: Mutex<PathBuf>,
    /// Why the session ended on its own.
    pub error: Mutex<Option<String>>,
    /// Whether the thread still writes.
    pub running: AtomicBool,
}

/// Where a session writes and how.
pub struct Plan {
    /// The first file, already created with its channels and config.
    pub file: McapFile,
    /// Chunk compression of the following files.
    pub compression: RecordingCompression,
    /// A file past this size is closed and the recording continues in the next.
    pub max_file_bytes: u64,
    /// The config message each file starts with.
    pub config_json: Vec<u8>,
    /// UTC of the loop's time zero, ns.
    pub utc0_ns: u64,
}

/// The thread's inputs.
pub struct Inputs {
    /// The loop's tap (already open).
    pub tap: Arc<RecordTap>,
    /// The runtime (faults, announcing the end).
    pub rt: RuntimeHandle,
    /// Events, subscribed before the tap opened.
    pub events: broadcast::Receiver<Event>,
    /// Commands received.
    pub commands: broadcast::Receiver<CommandRecord>,
}

/// The log time of loop time `time_s`: UTC ns.
pub fn log_time_ns(utc0_ns: u64, time_s: f64) -> u64 {
    utc0_ns.saturating_add((time_s.max(0.0) * 1e9).round() as u64)
}

struct Writer {
    file: McapFile,
    plan_first: PathBuf,
    files: u32,
    compression: RecordingCompression,
    max_file_bytes: u64,
    config_json: Vec<u8>,
    utc0_ns: u64,
    shared: Arc<Shared>,
    buf: Vec<u8>,
}

impl Writer {
    fn put(
        &mut self,
        ch: Channel,
        time_s: f64,
        value: &impl serde::Serialize,
    ) -> Result<(), FileError> {
        self.buf.clear();
        if let Err(e) = serde_json::to_writer(&mut self.buf, value) {
            // Plain data always encodes; count it as lost rather than stop the recording.
            tracing::error!("recording: cannot encode a message: {e}");
            self.shared.lost.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        }
        self.file
            .write(ch, log_time_ns(self.utc0_ns, time_s), &self.buf)?;
        self.shared.messages.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn rotate_if_full(
        &mut self,
        now_s: f64,
        info: BTreeMap<String, String>,
    ) -> Result<(), FileError> {
        if self.file.bytes() < self.max_file_bytes {
            return Ok(());
        }
        // The next free name: never an existing file.
        let mut k = self.files;
        let next_path = loop {
            let p = rotated(&self.plan_first, k);
            if !p.exists() {
                break p;
            }
            k += 1;
        };
        let next = McapFile::create(
            &next_path,
            self.compression,
            &self.config_json,
            log_time_ns(self.utc0_ns, now_s),
            self.shared.bytes.clone(),
        )?;
        let done = std::mem::replace(&mut self.file, next);
        self.files = k + 1;
        self.shared.messages.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut p) = self.shared.path.lock() {
            *p = next_path.clone();
        }
        tracing::info!(next = %next_path.display(), "recording: continues in a new file");
        done.finish(info)
    }
}

fn info(shared: &Shared, tap: &RecordTap) -> BTreeMap<String, String> {
    BTreeMap::from([
        (
            "messages".to_owned(),
            shared.messages.load(Ordering::Relaxed).to_string(),
        ),
        (
            "dropped".to_owned(),
            (tap.dropped() + shared.lost.load(Ordering::Relaxed)).to_string(),
        ),
    ])
}

/// Runs the session until `stop` is set or a write fails.
///
/// One piece: the recorder thread's loop (drain the tap, write, rotate, stop on a failed write)
/// over the state it owns.
pub fn run(plan: Plan, inputs: Inputs, shared: Arc<Shared>, stop: Arc<AtomicBool>) {
    let Inputs {
        tap,
        rt,
        mut events,
        mut commands,
    } = inputs;
    let first = plan.file.path().to_path_buf();
    let mut w = Writer {
        file: plan.file,
        plan_first: first,
        files: 1,
        compression: plan.compression,
        max_file_bytes: plan.max_file_bytes,
        config_json: plan.config_json,
        utc0_ns: plan.utc0_ns,
        shared: shared.clone(),
        buf: Vec::with_capacity(4096),
    };
    let result = (|| -> Result<(), FileError> {
        let mut last_flush = Instant::now();
        let mut now_s = 0.0;
        loop {
            // Read the flag first, so what was queued before it was set is still written.
            let stopping = stop.load(Ordering::Acquire);
            if stopping {
                tap.close();
            }
            let faults = rt.faults();
            while let Some(snap) = tap.pop() {
                now_s = snap.time_s;
                w.put(Channel::State, snap.time_s, &snap.to_state(&faults))?;
            }
            loop {
                match events.try_recv() {
                    Ok(e) => {
                        let t = e.time_s;
                        w.put(Channel::Events, t, &EventRecord::from(e))?;
                    }
                    Err(TryRecvError::Lagged(n)) => {
                        shared.lost.fetch_add(n, Ordering::Relaxed);
                    }
                    Err(TryRecvError::Empty | TryRecvError::Closed) => break,
                }
            }
            loop {
                match commands.try_recv() {
                    Ok(c) => w.put(Channel::Commands, c.time_s, &c)?,
                    Err(TryRecvError::Lagged(n)) => {
                        shared.lost.fetch_add(n, Ordering::Relaxed);
                    }
                    Err(TryRecvError::Empty | TryRecvError::Closed) => break,
                }
            }
            if stopping {
                return Ok(());
            }
            if last_flush.elapsed() >= FLUSH_EVERY {
                last_flush = Instant::now();
                w.file.flush()?;
                w.rotate_if_full(now_s, info(&shared, &tap))?;
            }
            std::thread::sleep(DRAIN_EVERY);
        }
    })();
    tap.close();
    let path = w.file.path().display().to_string();
    let end = match result {
        Ok(()) => w.file.finish(info(&shared, &tap)),
        Err(e) => Err(e),
    };
    shared.dropped_at_end.store(
        tap.dropped() + shared.lost.load(Ordering::Relaxed),
        Ordering::Relaxed,
    );
    let error = match end {
        Ok(()) => {
            tracing::info!(path, "recording stopped");
            None
        }
        Err(e) => {
            tracing::error!("recording stopped: {e}");
            Some(e.to_string())
        }
    };
    if let Ok(mut slot) = shared.error.lock() {
        slot.clone_from(&error);
    }
    shared.running.store(false, Ordering::Release);
    rt.announce(EventKind::RecordingStopped { path, error });
}
