//! `pneumarm bench workspace`: computing the reachable workspace (docs/limits.md, "The reachable
//! workspace") for payloads 0, half the largest and the largest, on one thread (target ≤ 1 s
//! each on one core), and `GET /api/workspace` answered from the cache through the router of an
//! in-process server on the ideal plant (target < 5 ms).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use axum::body::Body;
use axum::http::Request;
use clap::Args;
use pneumarm::limits::max_payload_kg;
use pneumarm::nominal::NominalModel;
use pneumarm::workspace::{WorkspaceOptions, for_arm};
use tower::ServiceExt as _;

use super::median_p99;
use crate::api::AppState;
use crate::cli::error::CliError;
use crate::plant::IdealPlant;
use crate::runtime::clock::MonotonicClock;
use crate::runtime::planner::Planner;
use crate::runtime::{Runtime, RuntimeParts};

/// Arguments of `pneumarm bench workspace`.
#[derive(Debug, Args)]
pub struct WorkspaceBenchArgs {
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Computations timed per payload.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Cached `GET /api/workspace` requests timed.
    #[arg(long, default_value_t = 200)]
    pub requests: usize,
}

/// CPU time this thread has used, s (Linux `schedstat`; `None` elsewhere).
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = stat.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Runs `pneumarm bench workspace`.
pub fn run(args: &WorkspaceBenchArgs) -> Result<(), CliError> {
    let cfg = crate::cli::config::load(args.config.as_deref())?;
    if cfg!(debug_assertions) {
        println!(
            "note: debug build; run `cargo run --release -p pneumarm-server -- bench workspace`"
        );
    }
    let max_kg = max_payload_kg(&cfg, 50.0);
    let opts = WorkspaceOptions::default();
    for kg in [0.0, 0.5 * max_kg, max_kg] {
        let mut wall_s = Vec::new();
        let mut cpu_s = Vec::new();
        let mut area_m2 = 0.0;
        let mut vertices = 0;
        for _ in 0..args.runs.max(1) {
            let (t, c) = (Instant::now(), thread_cpu_s());
            let region = for_arm(&cfg, kg, &opts).map_err(|e| CliError::usage(e.to_string()))?;
            wall_s.push(t.elapsed().as_secs_f64());
            if let (Some(c0), Some(c1)) = (c, thread_cpu_s()) {
                cpu_s.push(c1 - c0);
            }
            area_m2 = region.area_m2;
            vertices = region.polygons.iter().map(Vec::len).sum();
        }
        let (wall, _) = median_p99(&mut wall_s);
        let worst = wall_s.last().copied().unwrap_or(f64::NAN);
        let (cpu, _) = median_p99(&mut cpu_s);
        println!(
            "workspace at {kg:.3} kg: median {wall:.3} s wall, {cpu:.3} s CPU of its one thread, worst {worst:.3} s over {} runs (target ≤ 1 s); {area_m2:.4} m², {vertices} vertices",
            wall_s.len()
        );
    }
    cached_get(&cfg, args.requests)
}

/// Times `GET /api/workspace` through the router once the workspace is cached.
fn cached_get(cfg: &pneumarm::config::ArmConfig, requests: usize) -> Result<(), CliError> {
    let model = NominalModel::from_config(cfg).map_err(anyhow::Error::from)?;
    let start = Instant::now();
    let rt = Runtime::start_with(
        cfg,
        Box::new(IdealPlant::new(cfg.n())),
        Arc::new(MonotonicClock::starting_at(start)),
        RuntimeParts {
            model: Some(model.clone()),
            ..RuntimeParts::stand_in(cfg)
        },
    )
    .map_err(anyhow::Error::from)?;
    let state = AppState::new(
        rt.handle(),
        Arc::new(Planner::new(model, cfg.control.motion)),
        Arc::new(cfg.clone()),
        None,
        None,
        start,
    );
    state
        .payloads
        .workspace(cfg.masses.payload_kg)
        .map_err(|e| CliError::usage(e.to_string()))?;
    let app = crate::api::app(state);
    let tokio_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(anyhow::Error::from)?;
    let mut ms = Vec::with_capacity(requests);
    let mut bytes = 0;
    tokio_rt.block_on(async {
        for _ in 0..requests.max(1) {
            let req = Request::get("/api/workspace")
                .header("host", "127.0.0.1")
                .body(Body::empty())
                .map_err(anyhow::Error::from)?;
            let t = Instant::now();
            let res = app
                .clone()
                .oneshot(req)
                .await
                .map_err(anyhow::Error::from)?;
            let body = axum::body::to_bytes(res.into_body(), usize::MAX)
                .await
                .map_err(anyhow::Error::from)?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            bytes = body.len();
        }
        Ok::<_, CliError>(())
    })?;
    let (m, p) = median_p99(&mut ms);
    println!(
        "GET /api/workspace from the cache (router, in process): median {m:.3} ms, p99 {p:.3} ms over {} requests, {bytes} bytes (target < 5 ms)",
        ms.len()
    );
    drop(rt);
    Ok(())
}
