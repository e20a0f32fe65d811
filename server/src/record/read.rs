//! Reading recordings back (replay, export): every message of a file, in file order, up to the
//! last whole chunk of a file cut short (a killed recorder), with errors that name the file.

use std::path::{Path, PathBuf};

use pneumarm::config::ArmConfig;
use pneumarm::protocol::State;

use super::channels::{self, CommandRecord, EventRecord};

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// Not an MCAP file.
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// An MCAP file without the channel asked for.
    #[error("{path} has no {topic} messages (it holds: {found}); is it a pneumarm recording?")]
    NoChannel {
        /// The file.
        path: PathBuf,
        /// The channel looked for.
        topic: String,
        /// The channels it has.
        found: String,
    },
    /// A message that does not decode as its channel's type.
    #[error("{path}: a {topic} message does not decode: {reason}")]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// Its channel.
        topic: String,
        /// Why.
        reason: String,
    },
}

/// One message: channel, log time (UTC ns) and JSON payload.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMessage {
    /// The channel's topic.
    pub topic: String,
    /// Log time, UTC ns.
    pub log_time_ns: u64,
    /// The payload.
    pub data: Vec<u8>,
}

/// Every message of `path`, in file order; `true` if the file ends early (cut short: read up
/// to its last whole chunk).
pub fn messages(path: &Path) -> Result<(Vec<RawMessage>, bool), ReadError> {
    let buf = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.into(),
        source,
    })?;
    let stream =
        mcap::MessageStream::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| ReadError::NotMcap {
                path: path.into(),
                reason: e.to_string(),
            })?;
    let mut out = Vec::new();
    let mut truncated = false;
    for m in stream {
        match m {
            Ok(m) => out.push(RawMessage {
                topic: m.channel.topic.clone(),
                log_time_ns: m.log_time,
                data: m.data.into_owned(),
            }),
            Err(e) if out.is_empty() => {
                return Err(ReadError::NotMcap {
                    path: path.into(),
                    reason: e.to_string(),
                });
            }
            Err(e) => {
                tracing::warn!(
                    "{}: ends early ({e}); read up to its last whole chunk",
                    path.display()
                );
                truncated = true;
                break;
            }
        }
    }
    Ok((out, truncated))
}

/// A recording decoded: its states, events, commands and config.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// Every state with its log time, in order.
    pub states: Vec<(u64, State)>,
    /// Every event with its log time.
    pub events: Vec<(u64, EventRecord)>,
    /// Every command with its log time.
    pub commands: Vec<(u64, CommandRecord)>,
    /// The arm config it was recorded with.
    pub config: ArmConfig,
    /// Whether the file ended early.
    pub truncated: bool,
}

impl Recording {
    /// Reads and decodes `path`; it must hold states and a config.
    pub fn load(path: &Path) -> Result<Self, ReadError> {
        let (raw, truncated) = messages(path)?;
        let bad = |topic: &str, e: serde_json::Error| ReadError::BadMessage {
            path: path.into(),
            topic: topic.into(),
            reason: e.to_string(),
        };
        let (mut states, mut events, mut commands, mut config) =
            (Vec::new(), Vec::new(), Vec::new(), None);
        for m in &raw {
            match m.topic.as_str() {
                channels::STATE => states.push((
                    m.log_time_ns,
                    serde_json::from_slice(&m.data).map_err(|e| bad(&m.topic, e))?,
                )),
                channels::EVENTS => events.push((
                    m.log_time_ns,
                    serde_json::from_slice(&m.data).map_err(|e| bad(&m.topic, e))?,
                )),
                channels::COMMANDS => commands.push((
                    m.log_time_ns,
                    serde_json::from_slice(&m.data).map_err(|e| bad(&m.topic, e))?,
                )),
                channels::CONFIG if config.is_none() => {
                    config = Some(
                        serde_json::from_slice::<ArmConfig>(&m.data)
                            .map_err(|e| bad(&m.topic, e))?,
                    );
                }
                _ => {}
            }
        }
        let found = || {
            let mut t: Vec<&str> = raw.iter().map(|m| m.topic.as_str()).collect();
            t.sort_unstable();
            t.dedup();
            if t.is_empty() {
                "no messages".to_owned()
            } else {
                t.join(", ")
            }
        };
        if states.is_empty() {
            return Err(ReadError::NoChannel {
                path: path.into(),
                topic: channels::STATE.into(),
                found: found(),
            });
        }
        let Some(config) = config else {
            return Err(ReadError::NoChannel {
                path: path.into(),
                topic: channels::CONFIG.into(),
                found: found(),
            });
        };
        if let Err(e) = config
            .validate()
            .and_then(|()| pneumarm::limits::check_config(&config))
        {
            return Err(ReadError::BadMessage {
                path: path.into(),
                topic: channels::CONFIG.into(),
                reason: e.to_string(),
            });
        }
        Ok(Self {
            path: path.into(),
            states,
            events,
            commands,
            config,
            truncated,
        })
    }
}
