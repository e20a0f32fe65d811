//! One MCAP file of a recording: created new (an existing file is never overwritten), its
//! schemas and channels registered, the config written first, then messages in chunks that are
//! closed and handed to the OS every [`FLUSH_EVERY`](super::session::FLUSH_EVERY) (so a killed
//! process leaves whole chunks up to then), and the summary written by [`McapFile::finish`].

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;
use mcap::{Compression, WriteOptions, Writer};
use pneumarm::config::RecordingCompression;

use super::channels::{self, ChannelDef};

/// The recorded channels, in the order of [`channels::recorded`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `/pneumarm/state`.
    State = 0,
    /// `/pneumarm/events`.
    Events = 1,
    /// `/pneumarm/commands`.
    Commands = 2,
    /// `/pneumarm/config`.
    Config = 3,
}

/// Why a file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file's directory does not exist.
    #[error("cannot record to {path}: the directory {dir} does not exist")]
    NoDirectory {
        /// The file.
        path: PathBuf,
        /// Its directory.
        dir: PathBuf,
    },
    /// The file exists already.
    #[error("cannot record to {0}: the file exists (recordings never overwrite)")]
    Exists(PathBuf),
    /// Opening or writing failed (permissions, disk full...).
    #[error("cannot write the recording {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The MCAP writer failed other than in I/O.
    #[error("cannot write the recording {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: mcap::McapError,
    },
}

/// Counts the bytes that reach the file.
struct Counting {
    inner: BufWriter<File>,
    file_bytes: Arc<AtomicU64>,
    total_bytes: Arc<AtomicU64>,
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.file_bytes.fetch_add(n as u64, Ordering::Relaxed);
        self.total_bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// An open MCAP file.
pub struct McapFile {
    writer: Writer<NoSeek<Counting>>,
    ids: [u16; 4],
    sequence: [u32; 4],
    path: PathBuf,
    file_bytes: Arc<AtomicU64>,
}

/// Creates `path` (never an existing file) for writing.
fn create(path: &Path) -> Result<File, FileError> {
    let dir = match path.parent() {
        Some(d) if d.as_os_str().is_empty() => Path::new("."),
        Some(d) => d,
        None => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(FileError::NoDirectory {
            path: path.into(),
            dir: dir.into(),
        });
    }
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|e| match e.kind() {
            ErrorKind::AlreadyExists => FileError::Exists(path.into()),
            _ => FileError::Io {
                path: path.into(),
                source: e,
            },
        })
}

impl McapFile {
    /// Creates `path`, registers the channels and writes `config_json` at `log_time_ns`.
    /// `total_bytes` counts every byte of the recording across its files.
    pub fn create(
        path: &Path,
        compression: RecordingCompression,
        config_json: &[u8],
        log_time_ns: u64,
        total_bytes: Arc<AtomicU64>,
    ) -> Result<Self, FileError> {
        let file = create(path)?;
        let file_bytes = Arc::new(AtomicU64::new(0));
        let out = Counting {
            inner: BufWriter::with_capacity(256 * 1024, file),
            file_bytes: file_bytes.clone(),
            total_bytes,
        };
        let options = WriteOptions::new()
            .compression(match compression {
                RecordingCompression::Zstd => Some(Compression::Zstd),
                RecordingCompression::None => None,
            })
            // Chunks close when the session flushes (time-based), not by size.
            .chunk_size(None)
            // Chunks are built in memory and written whole: the file only ever grows by
            // complete records.
            .disable_seeking(true)
            .library(concat!("pneumarm ", env!("CARGO_PKG_VERSION")));
        let mcap_err = |source| mcap_error(path, source);
        let mut writer = options.create(NoSeek::new(out)).map_err(mcap_err)?;
        let mut ids = [0u16; 4];
        for (
            slot,
            ChannelDef {
                topic,
                schema_name,
                schema,
            },
        ) in ids.iter_mut().zip(channels::recorded())
        {
            let schema_id = writer
                .add_schema(schema_name, channels::SCHEMA_ENCODING, schema.as_bytes())
                .map_err(mcap_err)?;
            *slot = writer
                .add_channel(schema_id, topic, channels::ENCODING, &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        let mut f = Self {
            writer,
            ids,
            sequence: [0; 4],
            path: path.into(),
            file_bytes,
        };
        f.write(Channel::Config, log_time_ns, config_json)?;
        f.flush()?;
        Ok(f)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes written to the file so far.
    pub fn bytes(&self) -> u64 {
        self.file_bytes.load(Ordering::Relaxed)
    }

    fn mcap_err(&self, source: mcap::McapError) -> FileError {
        mcap_error(&self.path, source)
    }

    /// Adds one message to the open chunk.
    pub fn write(
        &mut self,
        channel: Channel,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), FileError> {
        let c = channel as usize;
        self.sequence[c] = self.sequence[c].wrapping_add(1);
        let header = MessageHeader {
            channel_id: self.ids[c],
            sequence: self.sequence[c],
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.mcap_err(e))
    }

    /// Closes the open chunk and hands everything to the OS.
    pub fn flush(&mut self) -> Result<(), FileError> {
        self.writer.flush().map_err(|e| self.mcap_err(e))
    }

    /// Writes `info` as a metadata record, then the summary and footer.
    pub fn finish(mut self, info: BTreeMap<String, String>) -> Result<(), FileError> {
        self.writer
            .write_metadata(&Metadata {
                name: "pneumarm.recording".into(),
                metadata: info,
            })
            .map_err(|e| self.mcap_err(e))?;
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(())
    }
}

/// The error of `source` writing `path`: an I/O error as itself (its message says what the OS
/// said, "No space left on device"; the MCAP writer's own message for it does not).
fn mcap_error(path: &Path, source: mcap::McapError) -> FileError {
    match source {
        mcap::McapError::Io(source) => FileError::Io {
            path: path.into(),
            source,
        },
        source => FileError::Mcap {
            path: path.into(),
            source,
        },
    }
}

/// The name of the `k`-th file (from 0) of a recording that starts at `first`:
/// `run.mcap`, `run.1.mcap`, `run.2.mcap`...
pub fn rotated(first: &Path, k: u32) -> PathBuf {
    if k == 0 {
        return first.into();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    first.with_file_name(format!("{stem}.{k}.mcap"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_names_count_up_beside_the_first() {
        let p = Path::new("/r/run.mcap");
        assert_eq!(rotated(p, 0), Path::new("/r/run.mcap"));
        assert_eq!(rotated(p, 2), Path::new("/r/run.2.mcap"));
    }
}
