//! `pneumarm limits`: the load-dependent limits of every joint at a given pose (docs/design.md §2.5):
//! the torque each joint must hold there, the feed-forward pressure pair, the feasible interval,
//! the symmetric q_max and the margin.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use pneumarm::config::ArmConfig;
use pneumarm::limits::{LoadLimits, margin};
use serde::Serialize;

use super::error::CliError;

/// Arguments of `pneumarm limits`.
#[derive(Debug, Args)]
pub struct LimitsArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Joint angles in degrees, one per joint, comma-separated (e.g. 10,0,-5,0,0,0).
    #[arg(long = "q-deg", value_name = "A,B,...", allow_hyphen_values = true)]
    pub q_deg: String,
    /// Payload at the tool, kg (0 ..= the arm's largest); default: the config's.
    #[arg(long = "payload-kg", value_name = "M", allow_hyphen_values = true)]
    pub payload_kg: Option<f64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One joint's row of the report (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointReport {
    /// 1-based joint index.
    pub joint: usize,
    /// The joint's angle, rad.
    pub q_rad: f64,
    /// τ_req: the torque the muscles must supply at q, N·m (positive drives +q).
    pub torque_nm: f64,
    /// Minimal-pressure pair `[muscle 1, muscle 2]`, Pa gauge; `None` if no pair holds the
    /// torque at this angle.
    pub pressure_pa: Option<[f64; 2]>,
    /// Feasible interval `[θ_lo, θ_hi]` for this torque, rad.
    pub limit_rad: Option<[f64; 2]>,
    /// Symmetric limit min(−θ_lo, θ_hi), rad.
    pub qmax_rad: Option<f64>,
    /// 1 = centred, 0 = at the limit, negative = beyond it.
    pub margin: Option<f64>,
    /// Why a value is missing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LimitsReport {
    /// One row per joint, base first.
    pub joints: Vec<JointReport>,
}

/// Parses `a,b,c` degrees and checks the count and the mechanical range.
pub fn parse_q_deg(text: &str, cfg: &ArmConfig) -> Result<Vec<f64>, CliError> {
    let n = cfg.n();
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CliError::usage(format!("--q-deg: `{s}` is not a number of degrees"))
                })
        })
        .collect::<Result<_, _>>()?;
    if values.len() != n {
        return Err(CliError::usage(format!(
            "--q-deg: the arm has {n} joints, got {} angles",
            values.len()
        )));
    }
    for (i, (q, stop)) in values.iter().zip(cfg.mechanical_rad()).enumerate() {
        if q.abs() > stop.to_degrees() + 1e-9 {
            return Err(CliError::usage(format!(
                "--q-deg: joint {} at {q}° is outside its mechanical range ±{}° (limits.mechanical_deg)",
                i + 1,
                stop.to_degrees()
            )));
        }
    }
    Ok(values.iter().map(|d| d.to_radians()).collect())
}

/// Computes the report for the pose `q_rad`.
pub fn report(
    cfg: &ArmConfig,
    limits: &LoadLimits,
    q_rad: &[f64],
) -> Result<LimitsReport, CliError> {
    let chain = cfg.chain().map_err(|e| CliError::Failed(e.into()))?;
    let torques = limits
        .torques_nm(&chain, q_rad)
        .map_err(|e| CliError::usage(e.to_string()))?;
    let joints = q_rad
        .iter()
        .zip(&torques)
        .enumerate()
        .map(|(i, (&q, &tau))| {
            let mut errors = Vec::new();
            let pressure = limits
                .pressures_for_torque(i, q, tau)
                .map_err(|e| errors.push(e.to_string()))
                .ok();
            let limit = limits
                .limit_for_torque_rad(i, tau)
                .map_err(|e| errors.push(e.to_string()))
                .ok();
            let qmax = limits
                .qmax_for_torque_rad(i, tau)
                .map_err(|e| errors.push(e.to_string()))
                .ok();
            errors.dedup();
            JointReport {
                joint: i + 1,
                q_rad: q,
                torque_nm: tau,
                pressure_pa: pressure,
                limit_rad: limit,
                qmax_rad: qmax,
                margin: limit.map(|l| margin(q, l)),
                error: (!errors.is_empty()).then(|| errors.join("; ")),
            }
        })
        .collect();
    Ok(LimitsReport { joints })
}

fn opt(v: Option<f64>, scale: f64, width: usize, prec: usize) -> String {
    v.map_or_else(
        || format!("{:>width$}", "-"),
        |v| format!("{:>width$.prec$}", v * scale),
    )
}

/// The report as a readable table (degrees, kPa).
pub fn table(report: &LimitsReport) -> String {
    let mut out = String::from(
        "joint   q (°)   τ_req (N·m)   P1 (kPa)   P2 (kPa)   θ_lo (°)   θ_hi (°)   q_max (°)   margin\n",
    );
    let deg = 180.0 / std::f64::consts::PI;
    for j in &report.joints {
        let _ = writeln!(
            out,
            "{:>5} {:>7.2} {:>13.4} {} {} {} {} {} {}",
            j.joint,
            j.q_rad * deg,
            j.torque_nm,
            opt(j.pressure_pa.map(|p| p[0]), 1e-3, 10, 1),
            opt(j.pressure_pa.map(|p| p[1]), 1e-3, 10, 1),
            opt(j.limit_rad.map(|l| l[0]), deg, 10, 2),
            opt(j.limit_rad.map(|l| l[1]), deg, 10, 2),
            opt(j.qmax_rad, deg, 11, 2),
            opt(j.margin, 1.0, 8, 3),
        );
    }
    for j in report.joints.iter().filter(|j| j.error.is_some()) {
        let _ = writeln!(
            out,
            "joint {}: {}",
            j.joint,
            j.error.as_deref().unwrap_or("")
        );
    }
    out
}

/// Runs `pneumarm limits`.
pub fn run(args: &LimitsArgs) -> Result<(), CliError> {
    let cfg = super::workspace::with_payload(
        super::config::load(args.config.as_deref())?,
        args.payload_kg,
    )?;
    let q = parse_q_deg(&args.q_deg, &cfg)?;
    let limits = LoadLimits::from_config(&cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let report = report(&cfg, &limits, &q)?;
    if args.json {
        let text = serde_json::to_string_pretty(&report).map_err(anyhow::Error::from)?;
        println!("{text}");
    } else {
        print!("{}", table(&report));
    }
    Ok(())
}
