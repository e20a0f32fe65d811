//! The server in this process: the control loop on the ideal plant and the router's state, for
//! tests that drive the router with `oneshot` or serve it over in-memory connections whose
//! buffers the test sizes ([`DuplexListener`]).

use std::sync::{Arc, OnceLock};
use std::time::Instant;

use axum::serve::Listener;
use pneumarm::config::ArmConfig;
use pneumarm::nominal::NominalModel;
use pneumarm_server::api::AppState;
use pneumarm_server::plant::IdealPlant;
use pneumarm_server::runtime::clock::MonotonicClock;
use pneumarm_server::runtime::payload::Payloads;
use pneumarm_server::runtime::planner::Planner;
use pneumarm_server::runtime::{EVENT_QUEUE, Runtime, RuntimeParts};
use tokio::io::DuplexStream;
use tokio::sync::mpsc;

/// A running loop and the state the router serves (the loop stops when this is dropped).
pub struct InProcess {
    /// What handlers get.
    pub state: AppState,
    /// The control thread.
    pub rt: Runtime,
}

/// The built-in arm on the ideal plant, with the planner's load-dependent limits; commands need
/// `token` if given.
pub fn server(token: Option<&str>) -> InProcess {
    server_with(token, EVENT_QUEUE)
}

/// [`server`] with a per-subscriber event queue of `event_queue`.
pub fn server_with(token: Option<&str>, event_queue: usize) -> InProcess {
    let cfg = ArmConfig::builtin().unwrap();
    let model = NominalModel::from_config(&cfg).unwrap();
    let start = Instant::now();
    let rt = Runtime::start_with(
        &cfg,
        Box::new(IdealPlant::new(cfg.n())),
        Arc::new(MonotonicClock::starting_at(start)),
        RuntimeParts {
            model: Some(model.clone()),
            event_queue,
            ..RuntimeParts::stand_in(&cfg)
        },
    )
    .unwrap();
    let mut state = AppState::new(
        rt.handle(),
        Arc::new(Planner::new(model, cfg.control.motion)),
        Arc::new(cfg),
        token.map(Into::into),
        None,
        start,
    );
    // One payload cache for every server of the test binary, as a process has one: the largest
    // payload and each payload's workspace are computed once, not once per test at the same
    // time (a dozen concurrent computations on two cores outlast the request timeout).
    static PAYLOADS: OnceLock<Arc<Payloads>> = OnceLock::new();
    state.payloads = PAYLOADS
        .get_or_init(|| Arc::new(Payloads::new(&state.cfg, false)))
        .clone();
    InProcess { state, rt }
}

/// `req` through the whole router of `state` with `oneshot`: the status and the body as JSON
/// (or as a JSON string when it is not JSON).
pub async fn oneshot(
    state: &AppState,
    req: axum::http::Request<axum::body::Body>,
) -> (axum::http::StatusCode, serde_json::Value) {
    use http_body_util::BodyExt;
    use tower::ServiceExt;
    let resp = pneumarm_server::api::app(state.clone())
        .oneshot(req)
        .await
        .unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    let v = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::String(
        String::from_utf8_lossy(&bytes).into(),
    ));
    (status, v)
}

/// Accepts in-memory connections handed to it by [`DuplexConnector::connect`]: `axum::serve`
/// runs on it as on a TCP listener, and each connection's buffer is as small as the test says.
pub struct DuplexListener {
    rx: mpsc::Receiver<DuplexStream>,
}

/// Opens connections to a [`DuplexListener`].
#[derive(Clone)]
pub struct DuplexConnector {
    tx: mpsc::Sender<DuplexStream>,
}

/// A listener and the connector that dials it.
pub fn duplex_listener() -> (DuplexListener, DuplexConnector) {
    let (tx, rx) = mpsc::channel(16);
    (DuplexListener { rx }, DuplexConnector { tx })
}

impl DuplexConnector {
    /// A new connection whose buffer holds `buffer` bytes each way.
    pub async fn connect(&self, buffer: usize) -> DuplexStream {
        let (client, server) = tokio::io::duplex(buffer);
        self.tx.send(server).await.unwrap();
        client
    }
}

impl Listener for DuplexListener {
    type Io = DuplexStream;
    type Addr = &'static str;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.rx.recv().await {
            Some(io) => (io, "in-memory"),
            // No connector left: no connection will ever come.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok("in-memory")
    }
}
