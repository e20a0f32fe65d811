//! `pneumarm export FILE.mcap --csv OUT.csv [--channel TOPIC]`: one channel of a recording as a
//! spreadsheet: a `log_time_ns` column, then every field of the JSON messages flattened
//! (`q_rad.0`, `loop.period_p99_us`, ...), in the order they first appear.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::Value;

use super::CliError;
use crate::record::channels;
use crate::record::read::{ReadError, messages};

/// Arguments of `pneumarm export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The recording.
    pub file: PathBuf,
    /// The CSV file to write.
    #[arg(long, value_name = "OUT.csv")]
    pub csv: PathBuf,
    /// The channel to export.
    #[arg(long, default_value = channels::STATE)]
    pub channel: String,
}

/// Flattens `v` into `out` as (dotted key, cell) pairs.
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_owned()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Object(m) => m.iter().for_each(|(k, x)| flatten(&key(k), x, out)),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, x)| flatten(&key(&i.to_string()), x, out)),
        Value::String(s) => out.push((prefix.to_owned(), s.clone())),
        Value::Null => out.push((prefix.to_owned(), String::new())),
        other => out.push((prefix.to_owned(), other.to_string())),
    }
}

/// Runs `pneumarm export`.
pub fn run(args: &ExportArgs) -> Result<(), CliError> {
    let (all, truncated) = messages(&args.file).map_err(|e| CliError::usage(e.to_string()))?;
    let mut columns: Vec<String> = vec!["log_time_ns".into()];
    let mut rows = Vec::new();
    for m in all.iter().filter(|m| m.topic == args.channel) {
        let v: Value = serde_json::from_slice(&m.data).map_err(|e| {
            CliError::usage(
                ReadError::BadMessage {
                    path: args.file.clone(),
                    topic: m.topic.clone(),
                    reason: e.to_string(),
                }
                .to_string(),
            )
        })?;
        let mut cells = vec![("log_time_ns".to_owned(), m.log_time_ns.to_string())];
        flatten("", &v, &mut cells);
        for (k, _) in &cells {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push(cells);
    }
    if rows.is_empty() {
        let mut found: Vec<&str> = all.iter().map(|m| m.topic.as_str()).collect();
        found.sort_unstable();
        found.dedup();
        return Err(CliError::usage(
            ReadError::NoChannel {
                path: args.file.clone(),
                topic: args.channel.clone(),
                found: found.join(", "),
            }
            .to_string(),
        ));
    }
    let mut w = csv::Writer::from_path(&args.csv)
        .with_context(|| format!("cannot write {}", args.csv.display()))?;
    w.write_record(&columns).context("writing the CSV")?;
    for cells in &rows {
        let line = columns.iter().map(|c| {
            cells
                .iter()
                .find(|(k, _)| k == c)
                .map_or("", |(_, v)| v.as_str())
        });
        w.write_record(line).context("writing the CSV")?;
    }
    w.flush().context("writing the CSV")?;
    eprintln!(
        "export: {} rows × {} columns of {} to {}{}",
        rows.len(),
        columns.len(),
        args.channel,
        args.csv.display(),
        if truncated {
            " (the recording was cut short)"
        } else {
            ""
        }
    );
    Ok(())
}
