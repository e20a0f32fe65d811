//! MCAP recordings of the control loop (docs/recording.md): every cycle's state, every
//! event, every command received and the config, JSON-encoded with JSON Schemas generated from
//! the serde types ([`channels`]), in zstd chunks closed every 250 ms, rotated past
//! `[recording] max_file_mb`. The loop only copies its snapshot into a bounded queue of its own
//! ([`crate::runtime::publish::RecordTap`]); a normal-priority thread ([`session`]) writes.

pub mod channels;
pub mod file;
pub mod read;
pub mod replay;
pub mod session;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use pneumarm::config::{ArmConfig, RecordingCompression};
use pneumarm::protocol::{EventKind, RecordingStatus};
use tokio::sync::broadcast;

use crate::runtime::RuntimeHandle;
use channels::CommandRecord;
use file::{FileError, McapFile};
use session::Shared;

/// Commands the log holds for a lagging reader (a recording drains it every 10 ms).
pub const COMMAND_LOG: usize = 1024;

/// Why a recording did not start or stop.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A recording runs already.
    #[error("a recording is running ({0}); DELETE /api/recording first")]
    Active(String),
    /// Nothing is being recorded.
    #[error("no recording is running")]
    NotRecording,
    /// A name that is not a plain file name.
    #[error(
        "recording name `{0}`: use letters, digits, `-`, `_` and `.` only (at most 100, not starting with `.`)"
    )]
    BadName(String),
    /// The file could not be created or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// The writer thread could not be started.
    #[error("cannot start the recorder thread: {0}")]
    Thread(std::io::Error),
}

struct Session {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    shared: Arc<Shared>,
}

/// Starts, stops and reports recordings; held by the API.
pub struct Recorder {
    rt: RuntimeHandle,
    config_json: Vec<u8>,
    compression: RecordingCompression,
    max_file_bytes: u64,
    dir: PathBuf,
    utc0_ns: u64,
    commands: broadcast::Sender<CommandRecord>,
    session: Mutex<Option<Session>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("dir", &self.dir).finish()
    }
}

impl Recorder {
    /// A recorder of `rt` with `cfg`'s `[recording]` settings; `utc0_ns` is the UTC of the
    /// loop's time zero; `commands` is the API's command log.
    pub fn new(
        rt: RuntimeHandle,
        cfg: &ArmConfig,
        utc0_ns: u64,
        commands: broadcast::Sender<CommandRecord>,
    ) -> Self {
        Self {
            rt,
            config_json: serde_json::to_vec(cfg).unwrap_or_default(),
            compression: cfg.recording.compression,
            max_file_bytes: (cfg.recording.max_file_mb * 1e6) as u64,
            dir: PathBuf::from(&cfg.recording.dir),
            utc0_ns,
            commands,
            session: Mutex::new(None),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Option<Session>> {
        // A panicked holder left plain data behind; carry on with it.
        self.session.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The path `name` (a remote client's choice) gives inside `[recording] dir`, or the
    /// default name at `now_unix_s` when absent; the directory is created if missing.
    pub fn path_for(&self, name: Option<&str>, now_unix_s: u64) -> Result<PathBuf, RecordError> {
        let name = match name {
            Some(n) => check_name(n)?,
            None => format!("pneumarm-{}.mcap", utc_stamp(now_unix_s)),
        };
        if let Err(e) = std::fs::create_dir_all(&self.dir) {
            return Err(FileError::Io {
                path: self.dir.clone(),
                source: e,
            }
            .into());
        }
        Ok(self.dir.join(name))
    }

    /// Starts recording into `path` (created new). A second start while one runs is refused.
    pub fn start(&self, path: &Path) -> Result<RecordingStatus, RecordError> {
        let mut slot = self.lock();
        if let Some(s) = slot.as_ref()
            && s.shared.running.load(Ordering::Acquire)
        {
            return Err(RecordError::Active(current_path(&s.shared)));
        }
        if let Some(mut old) = slot.take()
            && let Some(t) = old.thread.take()
        {
            let _ = t.join();
        }
        let shared = Arc::new(Shared {
            path: Mutex::new(path.to_path_buf()),
            running: AtomicBool::new(true),
            ..Shared::default()
        });
        let file = McapFile::create(
            path,
            self.compression,
            &self.config_json,
            unix_ns_now(),
            shared.bytes.clone(),
        )?;
        shared.messages.store(1, Ordering::Relaxed);
        // Subscribe first, open the tap second: nothing after the start is missed.
        let events = self.rt.events();
        let commands = self.commands.subscribe();
        let tap = self.rt.record_tap();
        tap.open();
        let stop = Arc::new(AtomicBool::new(false));
        let plan = session::Plan {
            file,
            compression: self.compression,
            max_file_bytes: self.max_file_bytes,
            config_json: self.config_json.clone(),
            utc0_ns: self.utc0_ns,
        };
        let inputs = session::Inputs {
            tap: tap.clone(),
            rt: self.rt.clone(),
            events,
            commands,
        };
        let (sh, st) = (shared.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || session::run(plan, inputs, sh, st))
            .map_err(|e| {
                tap.close();
                RecordError::Thread(e)
            })?;
        let path_text = path.display().to_string();
        tracing::info!(path = %path_text, "recording");
        self.rt
            .announce(EventKind::RecordingStarted { path: path_text });
        *slot = Some(Session {
            stop,
            thread: Some(thread),
            shared,
        });
        Ok(status_of(slot.as_ref(), &self.rt))
    }

    /// Stops the recording (writes the summary) and returns its final status. Blocks until the
    /// writer has finished: call it off the async runtime.
    pub fn stop(&self) -> Result<RecordingStatus, RecordError> {
        let mut slot = self.lock();
        let Some(s) = slot.as_mut() else {
            return Err(RecordError::NotRecording);
        };
        if !s.shared.running.load(Ordering::Acquire) {
            return Err(RecordError::NotRecording);
        }
        s.stop.store(true, Ordering::Release);
        if let Some(t) = s.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the recorder thread panicked");
            s.shared.running.store(false, Ordering::Release);
        }
        Ok(status_of(slot.as_ref(), &self.rt))
    }

    /// Stops a running recording, if any (server shutdown).
    pub fn stop_if_running(&self) {
        match self.stop() {
            Ok(_) | Err(RecordError::NotRecording) => {}
            Err(e) => tracing::error!("stopping the recording: {e}"),
        }
    }

    /// The current (or last) recording's status.
    pub fn status(&self) -> RecordingStatus {
        status_of(self.lock().as_ref(), &self.rt)
    }
}

fn current_path(shared: &Shared) -> String {
    shared
        .path
        .lock()
        .map(|p| p.display().to_string())
        .unwrap_or_default()
}

fn status_of(session: Option<&Session>, rt: &RuntimeHandle) -> RecordingStatus {
    let Some(s) = session else {
        return RecordingStatus::default();
    };
    let active = s.shared.running.load(Ordering::Acquire);
    let lost = s.shared.lost.load(Ordering::Relaxed);
    RecordingStatus {
        active,
        path: Some(current_path(&s.shared)),
        messages: s.shared.messages.load(Ordering::Relaxed),
        bytes: s.shared.bytes.load(Ordering::Relaxed),
        dropped: if active {
            rt.record_tap().dropped() + lost
        } else {
            s.shared.dropped_at_end.load(Ordering::Relaxed)
        },
        error: s.shared.error.lock().ok().and_then(|e| e.clone()),
    }
}

/// A remote client's file name: plain, inside the directory, `.mcap` added when missing.
fn check_name(name: &str) -> Result<String, RecordError> {
    let ok = !name.is_empty()
        && name.len() <= 100
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !ok {
        return Err(RecordError::BadName(name.into()));
    }
    Ok(if name.ends_with(".mcap") {
        name.into()
    } else {
        format!("{name}.mcap")
    })
}

/// UTC now, ns since the Unix epoch.
pub fn unix_ns_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// `YYYYMMDDTHHMMSSZ` of `unix_s` (the civil-from-days algorithm of the proleptic Gregorian
/// calendar).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_stay_inside_the_directory() {
        assert_eq!(check_name("run-1").unwrap(), "run-1.mcap");
        assert_eq!(check_name("a.b.mcap").unwrap(), "a.b.mcap");
        for bad in ["", "../x", "a/b", ".hidden", "x y", "/abs", "a\\b"] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn utc_stamps_are_civil_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        // 2024-02-29T12:34:56Z, a leap day.
        assert_eq!(utc_stamp(1_709_210_096), "20240229T123456Z");
    }
}
