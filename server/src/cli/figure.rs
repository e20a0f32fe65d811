//! `pneumarm figure <name>`: redraws one of the paper's figures from our own computations.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::CliError;
use crate::figures;

/// The figures that can be drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FigureName {
    /// Joint angles along the path: unweighted vs barrier, with ±q_max.
    Fig4,
}

/// Arguments of `pneumarm figure`.
#[derive(Debug, Args)]
pub struct FigureArgs {
    /// Which figure.
    #[arg(value_enum)]
    pub name: FigureName,
    /// Output SVG file (default: docs/<name>.svg).
    #[arg(long, value_name = "FILE.svg")]
    pub out: Option<PathBuf>,
    /// Folder with the data sets.
    #[arg(long, default_value = "tests/data")]
    pub data: PathBuf,
}

/// Runs `pneumarm figure`.
pub fn run(args: &FigureArgs) -> Result<(), CliError> {
    let name = args
        .name
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("docs/{name}.svg")));
    if !args.data.is_dir() {
        return Err(CliError::usage(format!(
            "--data {}: not a folder",
            args.data.display()
        )));
    }
    match args.name {
        FigureName::Fig4 => figures::fig4::render(&args.data, &out)?,
    }
    println!("wrote {}", out.display());
    Ok(())
}
