//! `pneumarm bench ik`: the IK figures of docs/design.md §7 on the `tests/data` sets: median and p99
//! time per solve (random targets from q = 0; path points warm-started), share of targets
//! reached and at the best-known optimum, and the ratio to casadi + IPOPT on the same targets,
//! measured in the same run by `scripts/ipopt/ik_ipopt.py` (skipped, and said so, without it).

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use pneumarm::config::ArmConfig;
use pneumarm::ik::adaptive::{AdaptiveOptions, consistent_targets, solve_adaptive};
use pneumarm::ik::limit_fn::{ArmLimits, LimitFn};
use pneumarm::ik::naive::{NaiveOutcome, naive_composite, naive_refresh};
use pneumarm::ik::path::PathSolver;
use pneumarm::ik::{self, Method, Options};
use pneumarm::kinematics::Chain;
use pneumarm::limits::LoadLimits;

use super::median_p99;
use crate::cli::error::CliError;
use crate::cli::ik::is_ok;

/// The IPOPT peer, relative to the repository root.
const IPOPT_SCRIPT: &str = "scripts/ipopt/ik_ipopt.py";

/// A relative cost gap at most this counts as "at the best optimum".
pub const OPTIMUM_GAP: f64 = 1e-9;

/// Arguments of `pneumarm bench ik`.
#[derive(Debug, Args)]
pub struct IkBenchArgs {
    /// Folder with `optimum_random.csv` and `optimum_path.csv`.
    #[arg(long, default_value = "tests/data")]
    pub data: PathBuf,
    /// Timed passes over each set (after one warm-up pass).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Random targets for the load-dependent (adaptive) part.
    #[arg(long, default_value_t = 1000)]
    pub adaptive_targets: usize,
    /// Python with casadi for the IPOPT peer (`scripts/ipopt/requirements.txt`).
    #[arg(long, default_value = ".venv/bin/python")]
    pub peer_python: PathBuf,
}

/// Runs the IPOPT peer on the random set: its JSON summary, or why it did not run.
fn ipopt_peer(python: &Path, data: &Path) -> Result<serde_json::Value, String> {
    let out = std::process::Command::new(python)
        .arg(IPOPT_SCRIPT)
        .arg("--data")
        .arg(data)
        .output()
        .map_err(|e| format!("{}: {e}", python.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("").to_owned();
        return Err(format!("{IPOPT_SCRIPT} failed ({}): {last}", out.status));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).map_err(|e| format!("{IPOPT_SCRIPT} printed no summary: {e}"))
}

/// Reads an answer-key CSV (`x,y,f_best,q1..`): rows of numbers.
fn read_key(path: &Path) -> Result<Vec<Vec<f64>>, CliError> {
    let file = path.display();
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| CliError::usage(format!("{file}: {e}")))?;
    let mut out = Vec::new();
    for (k, rec) in reader.records().enumerate() {
        let rec = rec.map_err(|e| CliError::usage(format!("{file}: {e}")))?;
        let row: Result<Vec<f64>, _> = rec.iter().map(str::parse).collect();
        let row =
            row.map_err(|_| CliError::usage(format!("{file}: line {}: not a number", k + 2)))?;
        if row.len() < 3 {
            return Err(CliError::usage(format!(
                "{file}: line {}: too few columns",
                k + 2
            )));
        }
        out.push(row);
    }
    Ok(out)
}

/// Runs `pneumarm bench ik`.
///
/// One piece: the benchmark's body, measuring and printing its table in order.
pub fn run(args: &IkBenchArgs) -> Result<(), CliError> {
    let random = read_key(&args.data.join("optimum_random.csv"))?;
    let path = read_key(&args.data.join("optimum_path.csv"))?;
    let repeat = args.repeat.max(1);
    let chain = Chain::new(&[0.1; 6], 0.0).map_err(anyhow::Error::from)?;
    let qmax = [30f64.to_radians(); 6];
    let zeros = [0.0; 6];
    let barrier = Options::default();
    if cfg!(debug_assertions) {
        println!("note: debug build; run `cargo run --release -p pneumarm-server -- bench ik`");
    }

    // Random targets from q = 0.
    let (mut reached, mut at_best) = (0, 0);
    let mut iterations = 0;
    for row in &random {
        let a = ik::solve_attempt(&chain, &qmax, [row[0], row[1]], &zeros, [0.0; 2], &barrier);
        if is_ok(&a, Method::Barrier, &qmax) {
            reached += 1;
            iterations += a.solution.iterations;
            if (a.solution.cost - row[2]) / row[2].abs().max(1e-300) <= OPTIMUM_GAP {
                at_best += 1;
            }
        }
    }
    let mut times_us = Vec::with_capacity(random.len() * repeat);
    for _ in 0..repeat {
        for row in &random {
            let t = Instant::now();
            let a = ik::solve(&chain, &qmax, black_box([row[0], row[1]]), &zeros, &barrier);
            times_us.push(t.elapsed().as_secs_f64() * 1e6);
            black_box(a).ok();
        }
    }
    let (median, p99) = median_p99(&mut times_us);
    let n = random.len().max(1) as f64;
    println!(
        "ik random ({} targets from q = 0, barrier, {repeat} passes):",
        random.len()
    );
    println!("  median {median:.2} µs, p99 {p99:.2} µs per solve");
    println!(
        "  reached {:.1} %, at the best optimum {:.1} % (gap ≤ {OPTIMUM_GAP:e}), mean iterations {:.2}",
        100.0 * reached as f64 / n,
        100.0 * at_best as f64 / n,
        iterations as f64 / reached.max(1) as f64
    );
    match ipopt_peer(&args.peer_python, &args.data) {
        Ok(peer) => {
            let num = |k: &str| peer[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "  {} on the same targets, this run: median {:.0} µs, p99 {:.0} µs, reached {:.1} %, at the best optimum {:.1} % (gap ≤ {:e}); median ratio {:.0}×",
                peer["solver"].as_str().unwrap_or("IPOPT"),
                num("median_us"),
                num("p99_us"),
                num("reached_pct"),
                num("at_best_pct"),
                num("gap"),
                num("median_us") / median
            );
        }
        Err(why) => println!(
            "  IPOPT peer not run ({why}); for it: .venv/bin/python -m pip install -r scripts/ipopt/requirements.txt"
        ),
    }

    // The path, warm-started point to point.
    for method in [Method::Barrier, Method::Unweighted] {
        let opts = Options {
            method,
            ..Options::default()
        };
        let mut times_us = Vec::with_capacity(path.len() * repeat);
        let (mut ok, mut jumps, mut exceeding, mut worst) = (0, 0, 0, 0.0f64);
        let mut cost_gap: f64 = 0.0;
        for pass in 0..=repeat {
            let mut solver = PathSolver::new(&chain, &qmax, &zeros, &opts);
            for (k, row) in path.iter().enumerate() {
                let t = Instant::now();
                let p = solver.next_point(black_box([row[0], row[1]]));
                let dt = t.elapsed().as_secs_f64() * 1e6;
                if pass == 0 {
                    ok += usize::from(is_ok(&p.attempt, method, &qmax));
                    jumps += usize::from(p.branch_jump);
                    let r = ik::cost::limit_ratio(&p.attempt.solution.q_rad, &qmax);
                    worst = worst.max(r);
                    exceeding += usize::from(r > 1.0);
                    if method == Method::Barrier {
                        cost_gap = cost_gap.max((p.attempt.solution.cost - row[2]).abs() / row[2]);
                    }
                } else if k > 0 {
                    times_us.push(dt);
                }
            }
        }
        let (median, p99) = median_p99(&mut times_us);
        let name = match method {
            Method::Barrier => "barrier",
            Method::Unweighted => "unweighted",
        };
        println!(
            "ik path ({} points, {name}, warm-started, {repeat} passes):",
            path.len()
        );
        println!("  median {median:.2} µs, p99 {p99:.2} µs per point");
        print!(
            "  ok {ok}/{}, branch jumps {jumps}, beyond ±q_max on {exceeding} points, max |q|/q_max {worst:.3}",
            path.len()
        );
        if method == Method::Barrier {
            print!(", max relative cost gap to optimum_path {cost_gap:.1e}");
        }
        println!();
    }
    adaptive(repeat, args.adaptive_targets)
}

/// Continuation with the load-dependent limits of the built-in arm on 1000 seeded random targets
/// (tool positions of random poses inside their own limits), against the naive ways.
///
/// One piece: one measurement, set up, timed and printed in order.
fn adaptive(repeat: usize, count: usize) -> Result<(), CliError> {
    let cfg = ArmConfig::builtin().map_err(anyhow::Error::from)?;
    let chain = cfg.chain().map_err(anyhow::Error::from)?;
    let limits = LoadLimits::from_config(&cfg).map_err(anyhow::Error::from)?;
    let lf = ArmLimits {
        limits: &limits,
        chain: &chain,
    };
    let targets = consistent_targets(&chain, &lf, count, 40f64.to_radians(), 20240607);
    let opts = AdaptiveOptions::default();
    let consistent = |q: &[f64], t: [f64; 2]| {
        let p = chain.forward(q);
        lf.qmax_rad(q)
            .is_some_and(|m| q.iter().zip(&m).all(|(a, b)| a.abs() < *b))
            && (p.x - t[0]).hypot(p.y - t[1]) <= 1e-9
    };
    let (mut ok, mut cont, mut steps) = (0, 0, 0);
    let mut times = Vec::new();
    for pass in 0..=repeat {
        for t in &targets {
            let start = Instant::now();
            let r = solve_adaptive(&chain, &lf, black_box(*t), &opts);
            let dt = start.elapsed().as_secs_f64() * 1e6;
            if pass == 0 {
                if let Ok(r) = &r
                    && consistent(&r.solution.q_rad, *t)
                {
                    ok += 1;
                    cont += r.continuation_steps;
                    steps += r.newton_steps;
                }
            } else {
                times.push(dt);
            }
        }
    }
    let (median, p99) = median_p99(&mut times);
    let count = targets.len() as f64;
    println!(
        "ik adaptive (built-in arm, load-dependent limits, {} random self-consistent targets, {repeat} passes):",
        targets.len()
    );
    println!("  median {median:.2} µs, p99 {p99:.2} µs per solve");
    println!(
        "  self-consistent {:.1} %, mean continuation steps {:.2}, mean Newton steps {:.2}",
        100.0 * ok as f64 / count,
        cont as f64 / ok.max(1) as f64,
        steps as f64 / ok.max(1) as f64
    );
    let newton = Options::default();
    let naive: [(&str, NaiveFn); 2] = [
        (
            "naive: ξ(q) in the barrier, Jacobians through ξ",
            naive_composite,
        ),
        (
            "naive: limits refreshed, fixed-limit matrices, no homotopy",
            naive_refresh,
        ),
    ];
    for (name, f) in naive {
        let (mut good, mut conv, mut iters) = (0, 0, 0);
        let mut times = Vec::new();
        for t in &targets {
            let start = Instant::now();
            let o = f(&chain, &lf, black_box(*t), &newton);
            times.push(start.elapsed().as_secs_f64() * 1e6);
            good += usize::from(o.self_consistent);
            conv += usize::from(o.converged);
            iters += o.iterations;
        }
        let (median, p99) = median_p99(&mut times);
        println!(
            "  {name}: self-consistent {:.1} %, converged {:.1} %, median {median:.2} µs, p99 {p99:.2} µs, mean iterations {:.2}",
            100.0 * good as f64 / count,
            100.0 * conv as f64 / count,
            iters as f64 / count
        );
    }
    Ok(())
}

type NaiveFn = fn(&Chain, &dyn LimitFn, [f64; 2], &Options) -> NaiveOutcome;
