//! `pneumarm ik`: solves the redundancy resolution for every target of a CSV file and writes one
//! row per target (docs/design.md §2.6). All input is checked before the first solve.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use pneumarm::JointVec;
use pneumarm::ik::adaptive::{AdaptiveOptions, continue_from, solve_adaptive_attempt};
use pneumarm::ik::limit_fn::{ArmLimits, LimitFn};
use pneumarm::ik::path::PathSolver;
use pneumarm::ik::{self, Attempt, Method, Options};
use pneumarm::kinematics::Chain;
use pneumarm::limits::LoadLimits;
use pneumarm::{MAX_JOINTS, MIN_JOINTS};

use super::error::CliError;

/// A row counts as `ok` only with a tool position this close to the target, m.
pub const OK_RESIDUAL_M: f64 = 1e-9;

/// The cost on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Log barrier of eq. 1, strictly inside ±q_max.
    Barrier,
    /// qᵀq, limits ignored.
    Unweighted,
    /// Barrier with the load-dependent limits q_max(q) of the arm config (continuation, eq. 18);
    /// adds columns qmax1..qmaxN (the limits at the solution).
    Adaptive,
}

/// The chain, from a config file or from flags (not both).
#[derive(Debug, Clone, Args)]
pub struct ChainArgs {
    /// Arm config (TOML) whose chain and fixed limits to use.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["segments", "link_m", "qmax_deg", "base_deg"])]
    pub config: Option<PathBuf>,
    /// Number of joints, 2..=12 [default: 6].
    #[arg(long)]
    pub segments: Option<usize>,
    /// Segment pitch(es), m: one for all or one per joint, space- or comma-separated [default: 0.1].
    #[arg(long = "link-m", num_args = 1.., value_delimiter = ',', allow_negative_numbers = true)]
    pub link_m: Vec<f64>,
    /// Symmetric limit(s) q_max, degrees: one for all or one per joint [default: 30].
    #[arg(long = "qmax-deg", num_args = 1.., value_delimiter = ',', allow_negative_numbers = true)]
    pub qmax_deg: Vec<f64>,
    /// Base angle from +x, degrees [default: 0: at q = 0 the chain lies along +x].
    #[arg(long = "base-deg", allow_negative_numbers = true)]
    pub base_deg: Option<f64>,
}

/// Arguments of `pneumarm ik`.
#[derive(Debug, Args)]
pub struct IkArgs {
    /// Targets: CSV with header `x,y` (m, base frame).
    #[arg(long, value_name = "FILE.csv")]
    pub targets: PathBuf,
    /// Cost that resolves the redundancy.
    #[arg(long, value_enum, default_value_t = MethodArg::Barrier)]
    pub method: MethodArg,
    /// Solve the rows as a path: each from the previous row's solution (else each from q = 0).
    #[arg(long)]
    pub path: bool,
    /// Output CSV (default: stdout).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// The chain.
    #[command(flatten)]
    pub chain: ChainArgs,
}

/// Expands a per-joint flag (one value for all or one per joint) and checks every value.
fn per_joint(flag: &str, values: &[f64], default: f64, n: usize) -> Result<JointVec, CliError> {
    let out: JointVec = match values.len() {
        0 => std::iter::repeat_n(default, n).collect(),
        1 => std::iter::repeat_n(values[0], n).collect(),
        len if len == n => values.iter().copied().collect(),
        len => {
            return Err(CliError::usage(format!(
                "--{flag}: {len} values for {n} joints (give one value or one per joint)"
            )));
        }
    };
    if let Some((i, v)) = out
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        return Err(CliError::usage(format!(
            "--{flag}: value {} (joint {}) must be finite and > 0",
            v,
            i + 1
        )));
    }
    Ok(out)
}

/// Resolves the chain and its limits (rad) from a config file or the flags.
pub fn chain_and_limits(args: &ChainArgs) -> Result<(Chain, JointVec), CliError> {
    if let Some(path) = &args.config {
        let cfg = super::config::load(Some(path)).map_err(one_line)?;
        let chain = cfg
            .chain()
            .map_err(|e| CliError::usage(format!("{}: {e}", path.display())))?;
        return Ok((chain, cfg.qmax_rad()));
    }
    let n = args.segments.unwrap_or(6);
    if !(MIN_JOINTS..=MAX_JOINTS).contains(&n) {
        return Err(CliError::usage(format!(
            "--segments {n}: must be in {MIN_JOINTS}..={MAX_JOINTS}"
        )));
    }
    let link_m = per_joint("link-m", &args.link_m, 0.1, n)?;
    let qmax_deg = per_joint("qmax-deg", &args.qmax_deg, 30.0, n)?;
    if let Some((i, v)) = qmax_deg.iter().enumerate().find(|(_, v)| **v >= 180.0) {
        return Err(CliError::usage(format!(
            "--qmax-deg: value {v} (joint {}) must be < 180",
            i + 1
        )));
    }
    let base_deg = args.base_deg.unwrap_or(0.0);
    let chain = Chain::new(&link_m, base_deg.to_radians())
        .map_err(|e| CliError::usage(format!("chain: {e}")))?;
    Ok((chain, qmax_deg.iter().map(|d| d.to_radians()).collect()))
}

/// Reads a CSV of targets with exactly the header `x,y`; every value finite. Errors name the
/// file and line.
pub fn read_targets(path: &Path) -> Result<Vec<[f64; 2]>, CliError> {
    let file = path.display();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| CliError::usage(format!("{file}: {e}")))?;
    let header = reader
        .headers()
        .map_err(|e| CliError::usage(format!("{file}: line 1: {e}")))?
        .clone();
    if header.iter().collect::<Vec<_>>() != ["x", "y"] {
        return Err(CliError::usage(format!(
            "{file}: line 1: header must be `x,y`, found `{}`",
            header.iter().collect::<Vec<_>>().join(",")
        )));
    }
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            CliError::usage(format!("{file}: line {line}: {e}"))
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let mut xy = [0.0; 2];
        for (k, (v, name)) in record.iter().zip(["x", "y"]).enumerate() {
            let value: f64 = v.parse().map_err(|_| {
                CliError::usage(format!(
                    "{file}: line {line}: {name} = `{v}` is not a number"
                ))
            })?;
            if !value.is_finite() {
                return Err(CliError::usage(format!(
                    "{file}: line {line}: {name} = {v} is not finite"
                )));
            }
            xy[k] = value;
        }
        out.push(xy);
    }
    Ok(out)
}

/// Whether an attempt counts as `ok`: converged, within [`OK_RESIDUAL_M`], and (barrier) strictly
/// inside every limit.
pub fn is_ok(attempt: &Attempt, method: Method, qmax_rad: &[f64]) -> bool {
    let s = &attempt.solution;
    attempt.error.is_none()
        && s.residual_m <= OK_RESIDUAL_M
        && (method != Method::Barrier || ik::cost::limit_ratio(&s.q_rad, qmax_rad) < 1.0)
}

/// One output row's solved part.
struct Row {
    ok: bool,
    iterations: usize,
    cost: f64,
    residual_m: f64,
    q_rad: JointVec,
    qmax_rad: Option<JointVec>,
}

/// Runs `pneumarm ik`.
pub fn run(args: &IkArgs) -> Result<(), CliError> {
    if args.method == MethodArg::Adaptive {
        return run_adaptive(args);
    }
    let (chain, qmax_rad) = chain_and_limits(&args.chain)?;
    let targets = read_targets(&args.targets)?;
    let method = match args.method {
        MethodArg::Unweighted => Method::Unweighted,
        _ => Method::Barrier,
    };
    let opts = Options {
        method,
        ..Options::default()
    };
    let sink = open_sink(args.out.as_deref())?;
    let n = chain.n();
    let zeros = vec![0.0; n];
    let mut path = PathSolver::new(&chain, &qmax_rad, &zeros, &opts);
    let solve = |t: [f64; 2]| {
        let attempt = if args.path {
            path.next_point(t).attempt
        } else {
            ik::solve_attempt(&chain, &qmax_rad, t, &zeros, [0.0; 2], &opts)
        };
        Row {
            ok: is_ok(&attempt, method, &qmax_rad),
            iterations: attempt.solution.iterations,
            cost: attempt.solution.cost,
            residual_m: attempt.solution.residual_m,
            q_rad: attempt.solution.q_rad,
            qmax_rad: None,
        }
    };
    finish(write_rows(sink, n, &targets, false, solve))
}

/// `--method adaptive`: the arm of `--config` (or the built-in one) with its load-dependent
/// limits.
fn run_adaptive(args: &IkArgs) -> Result<(), CliError> {
    let c = &args.chain;
    if c.segments.is_some()
        || !c.link_m.is_empty()
        || !c.qmax_deg.is_empty()
        || c.base_deg.is_some()
    {
        return Err(CliError::usage(
            "--method adaptive takes the whole arm (masses, muscles) from --config FILE or the built-in arm, not from chain flags",
        ));
    }
    let cfg = super::config::load(c.config.as_deref()).map_err(one_line)?;
    let name = c
        .config
        .as_ref()
        .map_or("built-in arm".to_string(), |p| p.display().to_string());
    let chain = cfg
        .chain()
        .map_err(|e| CliError::usage(format!("{name}: {e}")))?;
    let limits =
        LoadLimits::from_config(&cfg).map_err(|e| CliError::usage(format!("{name}: {e}")))?;
    let targets = read_targets(&args.targets)?;
    let sink = open_sink(args.out.as_deref())?;
    let lf = ArmLimits {
        limits: &limits,
        chain: &chain,
    };
    let opts = AdaptiveOptions::default();
    let n = chain.n();
    let mut prev: Option<(JointVec, [f64; 2])> = None;
    let solve = |t: [f64; 2]| {
        let warm = match (&prev, args.path) {
            (Some((q, l)), true) => continue_from(&chain, &lf, t, q, *l, &opts).ok(),
            _ => None,
        };
        let result = match warm {
            Some(r) => Ok(r),
            None => solve_adaptive_attempt(&chain, &lf, t, &opts),
        };
        match result {
            Ok(r) => {
                let s = r.solution;
                let inside = s.q_rad.iter().zip(&r.qmax_rad).all(|(q, m)| q.abs() < *m);
                prev = Some((s.q_rad.clone(), s.lambda));
                Row {
                    ok: inside && s.residual_m <= OK_RESIDUAL_M,
                    iterations: r.newton_steps,
                    cost: s.cost,
                    residual_m: s.residual_m,
                    q_rad: s.q_rad,
                    qmax_rad: Some(r.qmax_rad),
                }
            }
            Err(f) => {
                let q = if f.last_q_rad.len() == n {
                    f.last_q_rad
                } else {
                    std::iter::repeat_n(f64::NAN, n).collect()
                };
                let p = chain.forward(&q);
                Row {
                    ok: false,
                    iterations: 0,
                    cost: f64::NAN,
                    residual_m: (p.x - t[0]).hypot(p.y - t[1]),
                    qmax_rad: Some(
                        lf.qmax_rad(&q)
                            .unwrap_or_else(|| std::iter::repeat_n(f64::NAN, n).collect()),
                    ),
                    q_rad: q,
                }
            }
        }
    };
    finish(write_rows(sink, n, &targets, true, solve))
}

/// Collapses a usage error to one line (config errors can quote TOML over several).
fn one_line(e: CliError) -> CliError {
    match e {
        CliError::Usage(msg) => {
            CliError::Usage(msg.split_whitespace().collect::<Vec<_>>().join(" "))
        }
        other => other,
    }
}

fn open_sink(out: Option<&Path>) -> Result<Box<dyn Write>, CliError> {
    Ok(match out {
        Some(p) => Box::new(
            std::fs::File::create(p)
                .map_err(|e| CliError::usage(format!("{}: {e}", p.display())))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    })
}

fn finish(result: Result<(), csv::Error>) -> Result<(), CliError> {
    match result {
        Ok(()) => Ok(()),
        // A reader that closed the pipe early (`| head`) got what it wanted.
        Err(e) if matches!(e.kind(), csv::ErrorKind::Io(io) if io.kind() == std::io::ErrorKind::BrokenPipe) => {
            Ok(())
        }
        Err(e) => Err(CliError::Failed(anyhow::Error::from(e))),
    }
}

/// Solves every target (timing the solve alone) and writes its row.
fn write_rows(
    sink: Box<dyn Write>,
    n: usize,
    targets: &[[f64; 2]],
    with_qmax: bool,
    mut solve: impl FnMut([f64; 2]) -> Row,
) -> Result<(), csv::Error> {
    let mut out = csv::Writer::from_writer(sink);
    let mut header: Vec<String> = [
        "x",
        "y",
        "ok",
        "iterations",
        "cost",
        "residual_m",
        "time_us",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    header.extend((1..=n).map(|i| format!("q{i}")));
    if with_qmax {
        header.extend((1..=n).map(|i| format!("qmax{i}")));
    }
    out.write_record(&header)?;
    for t in targets {
        let start = Instant::now();
        let r = solve(*t);
        let time_us = start.elapsed().as_secs_f64() * 1e6;
        let mut row = vec![
            t[0].to_string(),
            t[1].to_string(),
            r.ok.to_string(),
            r.iterations.to_string(),
            r.cost.to_string(),
            format!("{:e}", r.residual_m),
            format!("{time_us:.3}"),
        ];
        row.extend(r.q_rad.iter().map(|q| q.to_string()));
        if let Some(m) = &r.qmax_rad {
            row.extend(m.iter().map(|q| q.to_string()));
        }
        out.write_record(&row)?;
    }
    out.flush()?;
    Ok(())
}
