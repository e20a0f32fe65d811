//! `pneumarm replay FILE.mcap`: serves a recording through the same REST, WebSocket and
//! `/foxglove` interfaces as `serve`, in replay mode: arm commands get 409 `replay`, `GET
//! /api/ik` still answers (from the recorded config), `POST /api/replay` plays, pauses and seeks.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::Args;

use super::CliError;
use super::http;
use super::serve::{default_web_dir, resolve_token};
use crate::api::AppState;
use crate::record::read::Recording;
use crate::record::replay::Player;
use crate::runtime::RuntimeHandle;
use crate::runtime::planner::Planner;
use pneumarm::nominal::NominalModel;

/// Arguments of `pneumarm replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording (an MCAP file `serve --record` or `POST /api/recording` wrote).
    pub file: PathBuf,
    /// Playback speed, 0.01-100 (1 = as recorded).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Address to listen on; port 0 picks a free port (the chosen address is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Directory of the built console served at `/` (default: web-dist/ at the repo root).
    #[arg(long, value_name = "DIR")]
    pub web_dir: Option<PathBuf>,
    /// Token for `POST /api/replay` when bound to a non-loopback address (default: generated).
    #[arg(long, value_name = "T")]
    pub token: Option<String>,
}

/// Runs `pneumarm replay` until Ctrl-C.
pub fn run(args: &ReplayArgs) -> Result<(), CliError> {
    let rec = Recording::load(&args.file).map_err(|e| CliError::usage(e.to_string()))?;
    let token = resolve_token(args.token.as_deref(), args.addr)?;
    let cfg = rec.config.clone();
    let model = NominalModel::from_config(&cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let planner = Planner::new(model, cfg.control.motion);
    let (handle, feed) = RuntimeHandle::detached(&cfg);
    let first_state = &rec.states[0];
    let utc0_ns = first_state
        .0
        .saturating_sub((first_state.1.time_s.max(0.0) * 1e9) as u64);
    let (states, truncated) = (rec.states.len(), rec.truncated);
    let web_dir = args.web_dir.clone().or_else(default_web_dir);
    let mut state = AppState::new(
        handle,
        Arc::new(planner),
        Arc::new(cfg),
        token.clone(),
        web_dir,
        Instant::now(),
    );
    state.utc0_ns = utc0_ns;
    let player = Player::start(rec, args.speed, feed, state.commands.clone())
        .map_err(|e| CliError::usage(format!("--speed: {e}")))?;
    let player = Arc::new(player);
    state.replay = Some(player.clone());
    let file = args.file.display();
    let duration_s = player.status().duration_s;
    let announce = |local: SocketAddr| {
        println!("pneumarm listening on http://{local}");
        println!(
            "replaying {file} ({states} states, {duration_s:.1} s{})",
            if truncated {
                ", cut short: read to its last whole chunk"
            } else {
                ""
            }
        );
        if let Some(t) = &token {
            println!("POST /api/replay needs the token: {t}");
        }
    };
    // No control loop, so nothing to make safe: the signal only stops the replay.
    let make_safe = |name: &'static str| tracing::info!("{name}: shutting down");
    http::serve_blocking(args.addr, state, announce, make_safe).map_err(CliError::Failed)
}
