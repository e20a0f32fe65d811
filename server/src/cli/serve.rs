//! `pneumarm serve`: the control loop on a plant (simulated by default) behind the REST and
//! WebSocket API and the console. Binds loopback by default; on any other address commands need
//! a token. SIGINT, SIGTERM and SIGHUP put the valves into the safe state first, then drain the
//! connections for at most 2 s, then the process exits.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::Args;
use pneumarm::config::ArmConfig;
use std::time::Duration;

use super::error::CliError;
use super::http;
use crate::api::AppState;
use crate::plant::spec::PlantSpec;
use crate::plant::{Plant, PlantError};
use crate::runtime::clock::{MonotonicClock, WakeStats};
use crate::runtime::payload::Payloads;
use crate::runtime::planner::Planner;
use crate::runtime::{Runtime, RuntimeParts, StartError};
use pneumarm::nominal::NominalModel;

/// Arguments of `pneumarm serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on; port 0 picks a free port (the chosen address is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Arm config (TOML); default: the built-in copy of assets/arm.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Plant backend: `sim` (the simulated arm), `ideal` (a first-order stand-in for tests),
    /// `can:IFACE` (SocketCAN, e.g. can0) or `can-udp:LOCAL_PORT:REMOTE_PORT` (loopback tunnel to
    /// `pneumarm can-nodes --udp REMOTE_PORT:LOCAL_PORT`); CAN takes an optional `@RATE_HZ`
    /// (default 200; refused above 80 % worst-case bus load).
    #[arg(long, default_value = "sim")]
    pub plant: PlantSpec,
    /// Seed of the simulator's sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory of the built console served at `/` (default: web-dist/ at the repo root).
    #[arg(long, value_name = "DIR")]
    pub web_dir: Option<PathBuf>,
    /// Token for commands when bound to a non-loopback address (default: generated, printed).
    #[arg(long, value_name = "T")]
    pub token: Option<String>,
    /// Record every cycle, event and command into this new MCAP file from the start (any
    /// path; stopped cleanly on Ctrl-C). `POST /api/recording` starts one at run time.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
}

/// Runs `pneumarm serve` until Ctrl-C.
pub fn run(args: &ServeArgs) -> Result<(), CliError> {
    let mut cfg = super::config::load(args.config.as_deref())?;
    if let Some(hz) = args.plant.loop_rate_hz() {
        // With a CAN plant the loop runs at the bus cycle (docs/design.md §5).
        cfg.control.rate_hz = hz;
    }
    if let Some(periods) = args.plant.io_latency_periods() {
        cfg.control.io_latency_periods = periods;
    }
    let token = resolve_token(args.token.as_deref(), args.addr)?;
    let web_dir = args.web_dir.clone().or_else(default_web_dir);
    let Started { rt, state } = start(
        &cfg,
        &args.plant,
        args.seed,
        token.clone(),
        web_dir.clone(),
        None,
    )?;
    if let Some(path) = &args.record {
        state
            .recorder
            .start(path)
            .map_err(|e| CliError::usage(format!("--record: {e}")))?;
    }
    let recorder = state.recorder.clone();
    let announce = |local: SocketAddr| {
        println!("pneumarm listening on http://{local}");
        if let Some(load) = args.plant.bus_load(cfg.n()) {
            println!("{load}");
        }
        if let Some(t) = &token {
            println!("the console: http://{local}/#token={t}");
            println!(
                "commands need the token: {t}  (REST: Authorization: Bearer {t}; /ws: an auth message first)"
            );
        }
        tracing::info!(
            addr = %local,
            plant = %args.plant,
            rate_hz = cfg.control.rate_hz,
            web_dir = ?web_dir,
            "serving"
        );
    };
    let make_safe = |name: &'static str| {
        tracing::info!("{name}: valves to the safe state");
        if rt.stop_loop(SAFE_STATE_WAIT) {
            tracing::info!("{name}: valves in the safe state; the control loop has stopped");
        } else {
            tracing::error!("{name}: the safe state could not be confirmed");
        }
    };
    let served = http::serve_blocking(args.addr, state, announce, make_safe);
    // After the drain: the recording's summary (its last cycles, the loop stopped at the
    // signal with the valves safe), then the loop thread is joined and the process ends.
    recorder.stop_if_running();
    rt.shutdown();
    tracing::info!("stopped");
    served.map_err(CliError::Failed)
}

/// How long a shutdown waits for the loop to apply the safe state itself before it applies it
/// through the plant.
const SAFE_STATE_WAIT: Duration = Duration::from_millis(30);

/// The token commands need: `--token`, or generated on a non-loopback address, or none.
pub(crate) fn resolve_token(
    given: Option<&str>,
    addr: SocketAddr,
) -> Result<Option<Arc<str>>, CliError> {
    Ok(match (given, addr.ip().is_loopback()) {
        (Some(""), _) => return Err(CliError::usage("--token must not be empty")),
        (Some(t), _) => Some(t.into()),
        (None, true) => None,
        (None, false) => Some(generate_token()?.into()),
    })
}

/// A running control loop and the API state around it: what `serve` and `bench load` share.
pub(crate) struct Started {
    /// The control thread.
    pub rt: Runtime,
    /// What the router serves.
    pub state: AppState,
}

/// Builds the planner (it fits the load-dependent limits: before the plant opens, so a plant that
/// needs its cycles at once, CAN, does not wait for the fit) and the controllers, opens `plant`,
/// starts the loop on the clock `cfg.control` asks for (recording its wake-ups into `wake` if
/// given) and makes the API state on the same time base.
pub(crate) fn start(
    cfg: &ArmConfig,
    plant: &PlantSpec,
    seed: u64,
    token: Option<Arc<str>>,
    web_dir: Option<PathBuf>,
    wake: Option<Arc<WakeStats>>,
) -> Result<Started, CliError> {
    // The one nominal model (its limits fitted once), shared by the planner and the controllers.
    let model = NominalModel::from_config(cfg).map_err(|e| CliError::usage(e.to_string()))?;
    let Loop { rt, planner, start } =
        start_loop(cfg, plant, &model, wake, || plant.open(cfg, seed))?;
    let mut state = AppState::new(
        rt.handle(),
        Arc::new(planner),
        Arc::new(cfg.clone()),
        token,
        web_dir,
        start,
    );
    state.payloads = Arc::new(Payloads::new(cfg, plant.model_controllers()));
    crate::api::commands::warm_workspace(state.payloads.clone(), cfg.masses.payload_kg);
    Ok(Started { rt, state })
}

/// A running control loop without the API around it: what `serve` starts and `bench hold`
/// measures.
pub(crate) struct Loop {
    /// The control thread.
    pub rt: Runtime,
    /// The planner on the loop's nominal model.
    pub planner: Planner,
    /// The loop's time base (its clock's zero).
    pub start: Instant,
}

/// The loop of [`start`]: controllers and planner on `model` (the parts built before the plant
/// opens), the plant `open` returns (a `plant` backend, or the bench's wrapper of one), the clock
/// `cfg.control` asks for.
pub(crate) fn start_loop(
    cfg: &ArmConfig,
    plant: &PlantSpec,
    model: &NominalModel,
    wake: Option<Arc<WakeStats>>,
    open: impl FnOnce() -> Result<Box<dyn Plant>, PlantError>,
) -> Result<Loop, CliError> {
    let parts = RuntimeParts::for_plant(cfg, plant, model);
    let planner = Planner::new(model.clone(), cfg.control.motion);
    let opened = open().map_err(|e| CliError::usage(format!("--plant {plant}: {e}")))?;
    let start = Instant::now();
    let mut clock = MonotonicClock::for_loop(start, &cfg.control);
    if let Some(w) = wake {
        clock = clock.with_wake_stats(w);
    }
    let rt = Runtime::start_with(cfg, opened, Arc::new(clock), parts).map_err(|e| match e {
        // The link's start-up fails as opening it does: the plant named, exit 2.
        StartError::Plant(e) => CliError::usage(format!("--plant {plant}: {e}")),
        e => CliError::Failed(anyhow::Error::new(e).context("starting the control loop")),
    })?;
    Ok(Loop { rt, planner, start })
}

/// `web-dist/` next to the workspace, if the binary runs from a checkout; else `./web-dist`.
pub(crate) fn default_web_dir() -> Option<PathBuf> {
    let repo = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../web-dist"));
    if repo.is_dir() {
        return Some(repo);
    }
    Some(PathBuf::from("web-dist"))
}

/// 128 bits from the OS random source, as hex.
fn generate_token() -> Result<String, CliError> {
    let mut bits = [0u8; 16];
    getrandom::fill(&mut bits)
        .map_err(|e| CliError::Failed(anyhow::anyhow!("no OS random source for the token: {e}")))?;
    Ok(bits.iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_generated_token_is_128_bits_of_hex_and_new_each_time() {
        let a = generate_token().unwrap();
        let b = generate_token().unwrap();
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()), "{a}");
        assert_ne!(a, b);
        let wide: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        assert_eq!(resolve_token(None, wide).unwrap().unwrap().len(), 32);
        let local: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        assert!(resolve_token(None, local).unwrap().is_none());
    }
}
