//! Stop and e-stop take the loop's stop lane (docs/runtime.md): with the command queue full
//! they are never answered `busy`, the loop applies them in its next cycle, and REST and
//! WebSocket answers carry `applied_time_s`, the loop's time of that cycle, at or after the
//! request's arrival. The loop is driven cycle by cycle here, so "the queue is full" is a state
//! the test holds, not a race it hopes to win.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use std::sync::Arc;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::in_process::duplex_listener;
use common::ws::{next_of, send};
use http_body_util::BodyExt;
use pneumarm::config::ArmConfig;
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::{ControllerKind, Mode};
use pneumarm_server::api::{AppState, app};
use pneumarm_server::plant::IdealPlant;
use pneumarm_server::runtime::planner::Planner;
use pneumarm_server::runtime::stop_lane::LaneKind;
use pneumarm_server::runtime::{
    COMMAND_QUEUE, CommandKind, ControlLoop, Refusal, Runtime, RuntimeHandle, SendError,
};
use serde_json::{Value, json};
use tower::ServiceExt;

const DT: f64 = 0.002;
const T: Duration = Duration::from_secs(5);

/// A loop that runs only when [`Driven::cycle`] is called, on the clock of `start`.
struct Driven {
    core: ControlLoop,
    h: RuntimeHandle,
    cfg: ArmConfig,
    start: Instant,
}

impl Driven {
    fn new() -> Self {
        let cfg = ArmConfig::builtin().unwrap();
        let (tx, rx) = sync_channel(COMMAND_QUEUE);
        let (mut core, h) =
            Runtime::build(&cfg, Box::new(IdealPlant::new(cfg.n())), tx, rx).unwrap();
        let start = Instant::now();
        core.cycle(start.elapsed().as_secs_f64(), DT);
        Self {
            core,
            h,
            cfg,
            start,
        }
    }

    fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn cycle(&mut self) -> f64 {
        let now_s = self.now_s();
        self.core.cycle(now_s, DT);
        now_s
    }

    /// Fills the command queue until it answers `busy`.
    fn fill_queue(&self) {
        for sent in 0.. {
            match self
                .h
                .send(CommandKind::SetController(ControllerKind::Baseline))
            {
                Ok(_) => assert!(sent < COMMAND_QUEUE, "the queue takes only {COMMAND_QUEUE}"),
                Err(SendError::Busy) => return,
                Err(e) => panic!("{e}"),
            }
        }
    }

    fn state(&self) -> AppState {
        let model = NominalModel::from_config(&self.cfg).unwrap();
        AppState::new(
            self.h.clone(),
            Arc::new(Planner::new(model, self.cfg.control.motion)),
            Arc::new(self.cfg.clone()),
            None,
            None,
            self.start,
        )
    }

    /// Cycles once as soon as `requests` stop-lane requests have been made.
    async fn cycle_after(&mut self, requests: u64) -> f64 {
        tokio::time::timeout(T, async {
            while self.h.stop_requests() < requests {
                tokio::task::yield_now().await;
            }
        })
        .await
        .expect("the request reached the lane");
        self.cycle()
    }
}

#[tokio::test]
async fn with_the_queue_full_an_estop_is_applied_in_the_next_cycle() {
    let mut d = Driven::new();
    // A reset queued before the e-stop must not clear it when both are handled in one cycle.
    let mut reset = d.h.send(CommandKind::Reset).unwrap();
    d.fill_queue();
    let h = d.h.clone();
    let asked = tokio::spawn(async move { h.stop_now(LaneKind::Estop).await });
    let cycle_s = d.cycle_after(1).await;
    let applied = asked.await.unwrap().unwrap();
    assert_eq!(applied.mode, Mode::Estop);
    assert_eq!(applied.time_s, cycle_s);
    assert_eq!(reset.try_recv().unwrap(), Err(Refusal::Superseded));
    assert_eq!(d.h.snapshot().mode, Mode::Estop);
}

#[tokio::test]
async fn a_reset_sent_after_the_estop_clears_it() {
    let mut d = Driven::new();
    let h = d.h.clone();
    let asked = tokio::spawn(async move { h.stop_now(LaneKind::Estop).await });
    d.cycle_after(1).await;
    assert_eq!(asked.await.unwrap().unwrap().mode, Mode::Estop);
    let mut reset = d.h.send(CommandKind::Reset).unwrap();
    d.cycle();
    assert_eq!(reset.try_recv().unwrap(), Ok(Mode::Holding));
}

async fn post(state: &AppState, path: &str) -> (StatusCode, Value) {
    post_with(state, path, &[]).await
}

async fn post_with(state: &AppState, path: &str, headers: &[(&str, &str)]) -> (StatusCode, Value) {
    let mut req = Request::builder().method("POST").uri(path);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let req = req.body(Body::empty()).unwrap();
    let resp = app(state.clone()).oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    (status, serde_json::from_slice(&bytes).unwrap())
}

#[tokio::test]
async fn rest_stop_and_estop_are_never_busy_and_say_when_they_were_applied() {
    let mut d = Driven::new();
    let state = d.state();
    let mut requests = 0;
    for (path, mode) in [("/api/stop", "stopped"), ("/api/estop", "estop")] {
        d.fill_queue();
        let (s, p) = (state.clone(), path.to_owned());
        let arrival_s = d.now_s();
        let answer = tokio::spawn(async move { post(&s, &p).await });
        requests += 1;
        let cycle_s = d.cycle_after(requests).await;
        let (status, v) = answer.await.unwrap();
        assert_eq!(status, StatusCode::OK, "{path}: {v}");
        assert_eq!(v["mode"], mode, "{v}");
        let applied_s = v["applied_time_s"].as_f64().unwrap();
        assert_eq!(applied_s, cycle_s);
        assert!(applied_s >= arrival_s, "{applied_s} < {arrival_s}");
        let handler_s = v["arrival_time_s"].as_f64().unwrap();
        assert!((arrival_s..=applied_s).contains(&handler_s), "{v}");
        // Drain the queue for the next round.
        for _ in 0..COMMAND_QUEUE {
            d.cycle();
        }
    }
    // Other commands (the reset with the operator lease) still meet the full queue as before.
    let (lease, _) = state.lease_grant("tests", false).unwrap();
    d.fill_queue();
    let (status, v) = post_with(
        &state,
        "/api/reset",
        &[("x-pneumarm-lease", &lease.to_hex())],
    )
    .await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{v}");
    assert_eq!(v["error"]["code"], "busy");
}

#[tokio::test]
async fn websocket_stop_and_estop_are_never_busy_and_say_when_they_were_applied() {
    let mut d = Driven::new();
    let state = d.state();
    let (listener, connector) = duplex_listener();
    let served = tokio::spawn(axum::serve(listener, app(state)).into_future());
    let io = connector.connect(1 << 20).await;
    let (mut ws, _) = tokio_tungstenite::client_async("ws://localhost/ws", io)
        .await
        .unwrap();
    next_of(&mut ws, "hello", T).await;
    let mut requests = 0;
    for (kind, id) in [("stop", 1), ("estop", 2)] {
        d.fill_queue();
        let arrival_s = d.now_s();
        send(&mut ws, json!({"type": kind, "id": id})).await;
        requests += 1;
        let cycle_s = d.cycle_after(requests).await;
        let ack = next_of(&mut ws, "ack", T).await;
        assert_eq!(ack["id"], id, "{ack}");
        let applied_s = ack["applied_time_s"].as_f64().unwrap();
        assert_eq!(applied_s, cycle_s);
        assert!(applied_s >= arrival_s, "{applied_s} < {arrival_s}");
        for _ in 0..COMMAND_QUEUE {
            d.cycle();
        }
    }
    assert_eq!(d.h.snapshot().mode, Mode::Estop);
    served.abort();
}
