//! `pneumarm config`: load, validate and print an arm config; also the one place every command
//! loads `--config` from.

use std::path::{Path, PathBuf};

use clap::Args;
use pneumarm::config::ArmConfig;

use super::error::CliError;

/// Arguments of `pneumarm config`.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Loads `path`, or the built-in arm without one. Errors are usage errors naming the file.
pub fn load(path: Option<&Path>) -> Result<ArmConfig, CliError> {
    match path {
        None => {
            ArmConfig::builtin().map_err(|e| CliError::Failed(anyhow::anyhow!("built-in arm: {e}")))
        }
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?;
            let cfg = ArmConfig::from_toml_str(&text)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?;
            pneumarm::limits::check_config(&cfg)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?;
            Ok(cfg)
        }
    }
}

/// Runs `pneumarm config`.
pub fn run(args: &ConfigArgs) -> Result<(), CliError> {
    let cfg = load(args.config.as_deref())?;
    let text = serde_json::to_string_pretty(&cfg).map_err(anyhow::Error::from)?;
    println!("{text}");
    Ok(())
}
