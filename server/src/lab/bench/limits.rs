//! `pneumarm bench limits`: the cost of the load-dependent limits (docs/design.md §2.5): building
//! `LoadLimits` (the fit of ξ) and its fit error, then per call q ↦ q_max(q) and q ↦ [θ_lo, θ_hi]
//! for all joints (target ≤ 1 µs), the exact interval, and the controller's pressure pair and
//! slopes for one joint, on seeded random poses inside the design range; then the slopes at the
//! working point docs/limits.md quotes.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use pneumarm::limits::LoadLimits;

use super::median_p99;
use crate::cli::error::CliError;

/// Arguments of `pneumarm bench limits`.
#[derive(Debug, Args)]
pub struct LimitsBenchArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Random poses (seeded), each timed in a batch of `--batch` calls.
    #[arg(long, default_value_t = 2000)]
    pub poses: usize,
    /// Calls per timed batch (a single call is shorter than the clock's resolution).
    #[arg(long, default_value_t = 50)]
    pub batch: usize,
}

/// A small deterministic generator (SplitMix64) so every run times the same poses.
struct SplitMix(u64);

impl SplitMix {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

/// Median and p99 of `f` per call over the poses, ns.
fn time_ns(poses: &[Vec<f64>], batch: usize, mut f: impl FnMut(&[f64])) -> (f64, f64) {
    let batch = batch.max(1);
    let mut samples = Vec::with_capacity(poses.len());
    for q in poses {
        let t = Instant::now();
        for _ in 0..batch {
            f(black_box(q));
        }
        samples.push(t.elapsed().as_secs_f64() * 1e9 / batch as f64);
    }
    median_p99(&mut samples)
}

/// Runs `pneumarm bench limits`.
///
/// One piece: the benchmark's body, measuring and printing its lines in order.
pub fn run(args: &LimitsBenchArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    if cfg!(debug_assertions) {
        println!("note: debug build; run `cargo run --release -p pneumarm-server -- bench limits`");
    }
    let t = Instant::now();
    let limits = LoadLimits::from_config(&cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let chain = cfg.chain().map_err(anyhow::Error::from)?;
    let n = cfg.n();
    println!(
        "LoadLimits::from_config: {build_ms:.1} ms; fit error of ξ {:.4}° ({} + {} Chebyshev pieces, degree 10)",
        limits.fit_error_rad().to_degrees(),
        limits.fit(0).pieces(),
        limits.symmetric_fit(0).pieces()
    );

    // Random poses inside the design range that the muscles can hold (q_max exists).
    let design = cfg.qmax_rad();
    let mut rng = SplitMix(0x5EED);
    let mut poses = Vec::with_capacity(args.poses);
    while poses.len() < args.poses.max(1) {
        let q: Vec<f64> = design
            .iter()
            .map(|m| m * (2.0 * rng.unit() - 1.0))
            .collect();
        if limits.qmax_rad(&chain, &q).is_ok() {
            poses.push(q);
        }
    }
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(limits.qmax_rad(&chain, q)).ok();
    });
    println!(
        "qmax_rad ({n} joints, fitted ξ): median {m:.0} ns, p99 {p:.0} ns per call (target ≤ 1000 ns)"
    );
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(limits.limits_rad(&chain, q)).ok();
    });
    println!("limits_rad ({n} joints, [θ_lo, θ_hi]): median {m:.0} ns, p99 {p:.0} ns per call");
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(limits.qmax_with_jacobian(&chain, q)).ok();
    });
    println!("qmax_with_jacobian ({n} joints): median {m:.0} ns, p99 {p:.0} ns per call");
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(limits.torques_nm(&chain, q)).ok();
    });
    println!("torques_nm alone: median {m:.0} ns, p99 {p:.0} ns per call");

    let surface = limits.surface(0);
    let reserve = limits.reserve_nm();
    let tau_of = |q: &[f64]| limits.torques_nm(&chain, q).map_or(0.0, |t| t[0]);
    let (m, p) = time_ns(&poses[..poses.len().min(200)], 5, |q| {
        black_box(surface.feasible_interval_rad(tau_of(q), reserve)).ok();
    });
    println!("exact interval, one joint (grid + bisection): median {m:.0} ns, p99 {p:.0} ns");
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(surface.pressures_for_torque(q[0], tau_of(q))).ok();
    });
    println!("pressures_for_torque, one joint: median {m:.0} ns, p99 {p:.0} ns per call");
    let (m, p) = time_ns(&poses, args.batch, |q| {
        black_box(surface.pressure_slopes(q[0], tau_of(q))).ok();
    });
    println!("pressure_slopes, one joint: median {m:.0} ns, p99 {p:.0} ns per call");
    // The working point docs/limits.md quotes for the gain schedule.
    let (theta_deg, tau_nm) = (10.0_f64, 1.0);
    match surface.pressure_slopes(theta_deg.to_radians(), tau_nm) {
        Ok(sl) => {
            let bar = |pa: f64| pa / 1e5;
            let [c, e] = [sl.contracting, 1 - sl.contracting];
            println!(
                "slopes at θ = {theta_deg}°, τ = {tau_nm} N·m: pair ({:.3}, {:.3}) bar; isotorque ∂P/∂θ {:+.2} bar/rad (contracting muscle {}), {:+.2} bar/rad (stretching muscle {}); feed-forward pair dP/dθ ({:+.2}, {:+.2}) bar/rad",
                bar(sl.pressure_pa[0]),
                bar(sl.pressure_pa[1]),
                bar(sl.dp_dtheta_pa_per_rad[c]),
                c + 1,
                bar(sl.dp_dtheta_pa_per_rad[e]),
                e + 1,
                bar(sl.feedforward_dp_dtheta_pa_per_rad[0]),
                bar(sl.feedforward_dp_dtheta_pa_per_rad[1]),
            );
        }
        Err(e) => println!("slopes at θ = {theta_deg}°, τ = {tau_nm} N·m: {e}"),
    }
    Ok(())
}
