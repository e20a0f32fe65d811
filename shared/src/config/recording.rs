//! `[recording]`: where MCAP recordings of the control loop go and how they are written.

use serde::{Deserialize, Serialize};

use super::ConfigError;

/// How recorded chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum RecordingCompression {
    /// Zstandard, the MCAP tools' default.
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// `[recording]`: MCAP recordings of the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Directory of the recordings `POST /api/recording` starts (relative: to the server's
    /// working directory); created when missing.
    #[serde(default = "default_recording_dir")]
    pub dir: String,
    /// Chunk compression.
    #[serde(default)]
    pub compression: RecordingCompression,
    /// A recording continues in a new file once its file passes this size, MB (10⁶ bytes).
    #[serde(default = "default_max_file_mb")]
    pub max_file_mb: f64,
}

impl RecordingConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mb = self.max_file_mb;
        if !(mb.is_finite() && mb >= 1.0) {
            return Err(ConfigError::invalid(
                "recording.max_file_mb",
                mb,
                "must be ≥ 1",
            ));
        }
        if self.dir.is_empty() {
            return Err(ConfigError::invalid(
                "recording.dir",
                "\"\"",
                "must name a directory",
            ));
        }
        Ok(())
    }
}

fn default_recording_dir() -> String {
    "recordings".into()
}

fn default_max_file_mb() -> f64 {
    1024.0
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            dir: default_recording_dir(),
            compression: RecordingCompression::default(),
            max_file_mb: default_max_file_mb(),
        }
    }
}
