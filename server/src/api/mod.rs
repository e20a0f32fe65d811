//! The HTTP side (docs/design.md §4): `fn app(state) -> Router` with the REST API under `/api`, the
//! OpenAPI document at `/api/openapi.json`, the `/ws` WebSocket and the console's static files at
//! `/`. Handlers only talk to the loop through [`RuntimeHandle`] (bounded and latest-value
//! channels), never hold a lock across `.await`.

pub mod command_log;
pub mod commands;
pub mod error;
pub mod extract;
pub mod foxglove;
pub mod gates;
pub mod lease;
pub mod limits;
pub mod openapi;
pub mod operator;
pub mod recording;
pub mod rest;
pub mod server;
pub mod web;
pub mod ws;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::atomic::AtomicUsize;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::Router;
use axum::extract::Request;
use axum::extract::ws::Utf8Bytes;
use axum::middleware;
use axum::routing::{get, post, put};
use pneumarm::config::ArmConfig;
use pneumarm::protocol::ServerMsg;
use tokio::sync::broadcast;
use tokio::sync::{Semaphore, watch};

use crate::record::channels::CommandRecord;
use crate::record::{self as rec, Recorder};
use crate::runtime::RuntimeHandle;
use crate::runtime::payload::Payloads;
use crate::runtime::planner::Planner;
use error::ApiError;

/// Everything a handler needs; cheap to clone.
#[derive(Clone)]
pub struct AppState {
    /// The control loop.
    pub rt: RuntimeHandle,
    /// The planner (IK, durations), used on blocking threads.
    pub planner: Arc<Planner>,
    /// The payload's bound and the workspaces computed so far.
    pub payloads: Arc<Payloads>,
    /// The arm in use.
    pub cfg: Arc<ArmConfig>,
    /// Token commands need; `None` = open (loopback bind).
    pub token: Option<Arc<str>>,
    /// The console's files; `None` or missing → a page saying how to build it.
    pub web_dir: Option<PathBuf>,
    /// Zero of the loop's clock (state `time_s` counts from it).
    pub start: Instant,
    /// The latest state encoded once for every WebSocket client: (loop cycle, the `state`
    /// message's JSON, shared by reference count).
    pub state_cache: Arc<Mutex<(u64, Utf8Bytes)>>,
    /// The `Host` and `Origin` rules ([`gates`]).
    pub policy: Arc<gates::Policy>,
    /// WebSocket clients open now (`[server] max_ws_clients`).
    pub ws_clients: Arc<AtomicUsize>,
    /// `GET /api/history` answers that may be built at once.
    pub history_slots: Arc<Semaphore>,
    /// Set to `true` on shutdown: WebSocket clients close with 1001.
    pub shutdown: Arc<watch::Sender<bool>>,
    /// UTC of the loop's time zero, ns (log times of recordings and `/foxglove`).
    pub utc0_ns: u64,
    /// Every command received, for whoever records or watches them.
    pub commands: broadcast::Sender<CommandRecord>,
    /// MCAP recordings.
    pub recorder: Arc<Recorder>,
    /// Numbers WebSocket clients in the command log.
    pub next_client: Arc<AtomicU64>,
    /// The recording replayed, in replay mode (arm commands are refused with 409 `replay`).
    pub replay: Option<Arc<rec::replay::Player>>,
    /// The operator lease ([`operator`]).
    pub lease: operator::SharedLease,
}

impl AppState {
    /// Seconds on the loop's clock now.
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// A new state for `rt` and the rest (the cache starts empty).
    pub fn new(
        rt: RuntimeHandle,
        planner: Arc<Planner>,
        cfg: Arc<ArmConfig>,
        token: Option<Arc<str>>,
        web_dir: Option<PathBuf>,
        start: Instant,
    ) -> Self {
        let utc0_ns = rec::unix_ns_now().saturating_sub(start.elapsed().as_nanos() as u64);
        let (commands, _) = broadcast::channel(rec::COMMAND_LOG);
        let recorder = Arc::new(Recorder::new(rt.clone(), &cfg, utc0_ns, commands.clone()));
        Self {
            rt,
            planner,
            payloads: Arc::new(Payloads::new(&cfg, false)),
            token,
            web_dir,
            start,
            state_cache: Arc::new(Mutex::new((u64::MAX, Utf8Bytes::default()))),
            policy: Arc::new(gates::Policy::new(&cfg.server, None)),
            ws_clients: Arc::new(AtomicUsize::new(0)),
            history_slots: Arc::new(Semaphore::new(limits::HISTORY_CONCURRENT)),
            shutdown: Arc::new(watch::Sender::new(false)),
            utc0_ns,
            commands,
            recorder,
            next_client: Arc::new(AtomicU64::new(1)),
            lease: operator::shared(cfg.safety.lease_timeout_ms),
            cfg,
            replay: None,
        }
    }

    /// The same state for a server listening on `bound` (its `Host` rule admits that address).
    pub fn bound_to(mut self, bound: SocketAddr) -> Self {
        self.policy = Arc::new(gates::Policy::new(&self.cfg.server, Some(bound)));
        self
    }

    /// The latest state as a WebSocket `state` message, encoded at most once per loop cycle
    /// however many clients ask (200 clients at 50 Hz would otherwise encode 10,000 a second),
    /// and handed to each client without a copy. The loop never waits for this: its state cell
    /// is lock-free, and the cache's lock is the HTTP threads' own.
    pub fn state_json(&self) -> Utf8Bytes {
        let snap = self.rt.latest();
        if let Ok(c) = self.state_cache.lock()
            && c.0 == snap.cycle
        {
            return c.1.clone();
        }
        let json = Utf8Bytes::from(ServerMsg::State(self.wire_state(&snap)).to_json());
        if let Ok(mut c) = self.state_cache.lock()
            && (c.0 == u64::MAX || snap.cycle > c.0)
        {
            *c = (snap.cycle, json.clone());
        }
        json
    }
}

impl AppState {
    /// The wire state of `snap`: the loop's, with the active faults and the lease holder.
    pub fn wire_state(&self, snap: &crate::runtime::Snapshot) -> pneumarm::protocol::State {
        let mut st = snap.to_state(&self.rt.faults());
        st.lease_holder = self.lease_holder();
        st
    }

    /// Drops the cached `state` message (the lease holder in it changed).
    pub fn invalidate_state(&self) {
        if let Ok(mut c) = self.state_cache.lock() {
            c.0 = u64::MAX;
        }
    }
}

/// The whole HTTP application: the routes behind the gates ([`gates`], in their documented
/// order), the REST request timeout and the panic guard (a handler that panics answers 500).
pub fn app(state: AppState) -> Router {
    let api = Router::new()
        .route("/health", get(rest::health))
        .route("/config", get(rest::config))
        .route("/state", get(rest::state))
        .route("/goal", post(rest::goal))
        .route("/joints", post(rest::joints))
        .route("/ik", get(rest::ik))
        .route("/payload", get(rest::payload).put(rest::set_payload))
        .route("/workspace", get(rest::workspace))
        .route("/stop", post(rest::stop))
        .route("/estop", post(rest::estop))
        .route("/reset", post(rest::reset))
        .route("/controller", put(rest::controller))
        .route("/history", get(rest::history))
        .route(
            "/lease",
            get(operator::status)
                .post(operator::acquire)
                .delete(operator::release),
        )
        .route("/lease/take", post(operator::take))
        .route("/lease/retain", post(operator::retain))
        .route(
            "/replay",
            get(recording::replay_status).post(recording::replay),
        )
        .route(
            "/recording",
            get(recording::status)
                .post(recording::start)
                .delete(recording::stop),
        )
        .route("/openapi.json", get(openapi::document))
        .fallback(|req: Request| async move { ApiError::not_found(req.uri().path()) })
        .layer(middleware::from_fn_with_state(
            state.clone(),
            command_log::record_rest,
        ));
    let router = Router::new()
        .nest("/api", api)
        .route("/ws", get(ws::upgrade))
        .route("/foxglove", get(foxglove::upgrade));
    guarded(web::with_console(router, state.web_dir.as_deref()), &state).with_state(state)
}

/// `routes` behind the gates, the request timeout and the panic guard (the layers [`app`] puts
/// around its routes; tests put them around routes of their own).
pub fn guarded(routes: Router<AppState>, state: &AppState) -> Router<AppState> {
    routes
        .layer(middleware::from_fn_with_state(state.clone(), gates::gates))
        .layer(middleware::from_fn(gates::request_timeout))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            gates::panicked,
        ))
}
