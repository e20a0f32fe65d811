//! End-to-end: the real `pneumarm serve` binary on a free loopback port, driven by a real HTTP
//! client (reqwest) and real WebSocket clients (tokio-tungstenite). The ideal plant keeps the
//! timing of these tests independent of the simulator's speed in debug builds.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::net::SocketAddr;
use std::process::Command;
use std::time::{Duration, Instant};

use futures_util::SinkExt;
use pneumarm_tests::Proc;
use pneumarm_tests::ws::{TcpWs as Ws, next_of, send, take_lease};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

/// The binary on the ideal plant, its info log captured.
struct Served {
    proc: Proc,
    addr: SocketAddr,
}

impl Served {
    fn start(extra: &[&str]) -> Self {
        let mut args = vec!["--plant", "ideal"];
        args.extend_from_slice(extra);
        let (proc, addr) = pneumarm_tests::serve_capturing(&args);
        Self { proc, addr }
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }
}

async fn get(c: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = c.get(url).send().await.unwrap();
    let s = r.status().as_u16();
    (s, r.json().await.unwrap_or(Value::Null))
}

/// POSTs `body`; a motion or mode command carries the operator lease, taken for it by force.
async fn post(c: &reqwest::Client, url: &str, body: &str) -> (u16, Value) {
    let mut req = c
        .post(url)
        .header("content-type", "application/json")
        .body(body.to_owned());
    let (base, path) = url.split_at(url.find("/api/").unwrap_or(0));
    if pneumarm_tests::needs_lease("POST", path) {
        let take = c
            .post(format!("{base}/api/lease/take"))
            .header("content-type", "application/json")
            .body(r#"{"client":"tests"}"#)
            .send()
            .await
            .unwrap();
        let grant: Value = take.json().await.unwrap();
        req = req.header("x-pneumarm-lease", grant["lease_id"].as_str().unwrap());
    }
    let r = req.send().await.unwrap();
    let s = r.status().as_u16();
    (s, r.json().await.unwrap_or(Value::Null))
}

async fn wait_mode(c: &reqwest::Client, s: &Served, mode: &str, within: Duration) -> Value {
    pneumarm_tests::wait_mode(
        || async { get(c, &s.url("/api/state")).await.1 },
        mode,
        within,
    )
    .await
}

async fn connect(s: &Served, query: &str) -> Ws {
    pneumarm_tests::ws::connect(&format!("ws://{}/ws{query}", s.addr)).await
}

const T: Duration = Duration::from_secs(5);
/// How long a reply that needs the workspace may take (its first computation, in a debug build
/// at a load of 10 or more: tens of seconds).
const WORKSPACE_T: Duration = Duration::from_secs(120);

/// The next `mode_changed` event within [`T`] (skipping `lease` events and others).
async fn next_mode_change(ws: &mut Ws) -> Value {
    let deadline = Instant::now() + T;
    loop {
        let ev = next_of(
            ws,
            "event",
            deadline.saturating_duration_since(Instant::now()),
        )
        .await;
        if ev["kind"] == "mode_changed" {
            return ev;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_goals_errors_and_latches_against_the_binary() {
    let s = Served::start(&[]);
    let c = reqwest::Client::new();
    let (st, v) = get(&c, &s.url("/api/health")).await;
    assert_eq!((st, v["status"].as_str()), (200, Some("ok")));

    // Reachable goal: reached within 2 mm, then holding.
    let (st, v) = post(&c, &s.url("/api/goal"), r#"{"x_m":-0.12,"y_m":0.52}"#).await;
    assert_eq!(st, 202, "{v}");
    let held = wait_mode(&c, &s, "holding", Duration::from_secs(10)).await;
    let err = (held["tool_m"][0].as_f64().unwrap() + 0.12)
        .hypot(held["tool_m"][1].as_f64().unwrap() - 0.52);
    assert!(err < 2e-3, "tool {} is {err} m off", held["tool_m"]);

    // Unreachable: 422 with the closest point.
    let (st, v) = post(&c, &s.url("/api/goal"), r#"{"x_m":0.0,"y_m":-0.3}"#).await;
    assert_eq!(st, 422);
    assert_eq!(v["error"]["code"], "unreachable");
    assert_eq!(v["error"]["closest_m"].as_array().unwrap().len(), 2);

    // Malformed and mistyped bodies: 4xx in the error shape; the server keeps serving.
    for (body, status) in [
        ("{\"x_m\":", 400),
        ("{\"x_m\":true,\"y_m\":0}", 422),
        ("{}", 422),
    ] {
        let (st, v) = post(&c, &s.url("/api/goal"), body).await;
        assert_eq!(st, status, "{body}: {v}");
        assert!(
            v["error"]["code"].is_string() && v["error"]["message"].is_string(),
            "{v}"
        );
    }
    assert_eq!(get(&c, &s.url("/api/health")).await.0, 200);

    // E-stop latches: goals refused until reset; reset holds, never moves.
    assert_eq!(post(&c, &s.url("/api/estop"), "").await.1["mode"], "estop");
    let (st, v) = post(&c, &s.url("/api/goal"), r#"{"x_m":0.1,"y_m":0.5}"#).await;
    assert_eq!((st, v["error"]["code"].as_str()), (409, Some("latched")));
    assert_eq!(
        post(&c, &s.url("/api/reset"), "").await.1["mode"],
        "holding"
    );
    let before = get(&c, &s.url("/api/state")).await.1;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let after = get(&c, &s.url("/api/state")).await.1;
    assert_eq!(after["mode"], "holding");
    assert_eq!(before["q_ref_rad"], after["q_ref_rad"]);
    assert_eq!(
        post(&c, &s.url("/api/goal"), r#"{"x_m":0.1,"y_m":0.5}"#)
            .await
            .0,
        202
    );

    // History of the last second at 100 Hz.
    let (st, h) = get(&c, &s.url("/api/history?seconds=1&rate_hz=100")).await;
    assert_eq!(st, 200);
    let t: Vec<f64> = h["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["time_s"].as_f64().unwrap())
        .collect();
    // 100 on an idle machine; a loaded one runs fewer cycles, never more samples than asked.
    assert!((50..=101).contains(&t.len()), "{}", t.len());
    assert!(t.windows(2).all(|w| w[1] - w[0] >= 0.009), "{t:?}");
    assert!(t[t.len() - 1] - t[0] <= 1.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_hello_state_events_ping_and_errors() {
    let s = Served::start(&[]);
    let mut ws = connect(&s, "").await;
    let hello = next_of(&mut ws, "hello", T).await;
    assert_eq!(hello["protocol"], 2);
    assert_eq!(hello["joints"], 6);
    assert_eq!(hello["token_required"], false);
    send(&mut ws, json!({"type":"subscribe","rate_hz":50})).await;
    let st = next_of(&mut ws, "state", T).await;
    assert_eq!(st["q_rad"].as_array().unwrap().len(), 6);
    assert!(st["loop"]["period_p99_us"].is_number());

    send(&mut ws, json!({"type":"ping","id":7})).await;
    assert_eq!(next_of(&mut ws, "pong", T).await["id"], 7);

    // Commands need the lease on this connection; taking it is an event.
    send(&mut ws, json!({"type":"goal","x_m":0.1,"y_m":0.5,"id":8})).await;
    assert_eq!(next_of(&mut ws, "error", T).await["code"], "lease_required");
    take_lease(&mut ws, "tests", 8).await;
    let ev = next_of(&mut ws, "event", T).await;
    assert_eq!(
        (
            ev["kind"].as_str(),
            ev["holder"].as_str(),
            ev["reason"].as_str()
        ),
        (Some("lease"), Some("tests"), Some("acquired"))
    );

    // Malformed and refused messages get an error with their id; the connection stays up.
    send(
        &mut ws,
        json!({"type":"goal","x_m":"left","y_m":0.5,"id":9}),
    )
    .await;
    let e = next_of(&mut ws, "error", T).await;
    assert_eq!(
        (e["code"].as_str(), e["id"].as_u64()),
        (Some("bad_message"), Some(9))
    );
    ws.send(Message::Text("not json".into())).await.unwrap();
    assert_eq!(next_of(&mut ws, "error", T).await["code"], "bad_message");
    send(&mut ws, json!({"type":"subscribe","rate_hz":1000})).await;
    assert_eq!(next_of(&mut ws, "error", T).await["code"], "invalid");
    send(&mut ws, json!({"type":"goal","x_m":2.0,"y_m":0.0,"id":10})).await;
    // The closest point needs the workspace, which the server computes once at start: slowly in
    // a debug build on a loaded machine, so its answer gets longer than the others.
    let e = next_of(&mut ws, "error", WORKSPACE_T).await;
    assert_eq!(
        (e["code"].as_str(), e["id"].as_u64()),
        (Some("unreachable"), Some(10))
    );
    assert!(e["closest_m"].is_array());
    // The closest point may take longer than the lease lives (the workspace is computed for
    // it, slowly in a debug build): the lease is taken afresh.
    take_lease(&mut ws, "tests", 20).await;

    // E-stop over the socket: ack, the mode event, goals refused until reset.
    send(&mut ws, json!({"type":"estop","id":11})).await;
    assert_eq!(next_of(&mut ws, "ack", T).await["id"], 11);
    let ev = next_mode_change(&mut ws).await;
    assert_eq!(
        (ev["kind"].as_str(), ev["to"].as_str()),
        (Some("mode_changed"), Some("estop"))
    );
    send(&mut ws, json!({"type":"goal","x_m":0.1,"y_m":0.5,"id":12})).await;
    let e = next_of(&mut ws, "error", T).await;
    assert_eq!(
        (e["code"].as_str(), e["id"].as_u64()),
        (Some("latched"), Some(12))
    );
    send(&mut ws, json!({"type":"reset"})).await;
    let ev2 = next_mode_change(&mut ws).await;
    assert_eq!(ev2["to"], "holding");
    // In order; lease events (a retain, a take) may come between the two mode changes.
    assert!(
        ev2["seq"].as_u64().unwrap() > ev["seq"].as_u64().unwrap(),
        "events in order: {ev} then {ev2}"
    );
    send(&mut ws, json!({"type":"ping","id":13})).await;
    assert_eq!(next_of(&mut ws, "pong", T).await["id"], 13);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_teleop_watchdog_holds_the_arm_when_goals_stop() {
    let s = Served::start(&[]);
    let c = reqwest::Client::new();
    let mut ws = connect(&s, "").await;
    next_of(&mut ws, "hello", T).await;
    take_lease(&mut ws, "tests", 1).await;
    // A 50 Hz teleop stream sweeping x.
    for k in 0..40 {
        let x = 0.002 * f64::from(k);
        send(&mut ws, json!({"type":"teleop_goal","x_m":x,"y_m":0.55})).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(get(&c, &s.url("/api/state")).await.1["mode"], "teleop");
    // Goals stop: within the 250 ms watchdog (plus slack) the arm holds where it is.
    let t0 = Instant::now();
    let held = wait_mode(&c, &s, "holding", Duration::from_secs(2)).await;
    assert!(
        t0.elapsed() >= Duration::from_millis(150),
        "held too early: {:?}",
        t0.elapsed()
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    let later = get(&c, &s.url("/api/state")).await.1;
    assert_eq!(later["mode"], "holding");
    assert_eq!(
        held["q_ref_rad"], later["q_ref_rad"],
        "the reference stays put"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_never_reads_does_not_stall_the_others() {
    let s = Served::start(&[]);
    // The stalled client: asks for 100 Hz, then never reads a byte.
    let mut stalled = connect(&s, "").await;
    send(&mut stalled, json!({"type":"subscribe","rate_hz":100})).await;
    let mut good = connect(&s, "").await;
    next_of(&mut good, "hello", T).await;
    send(&mut good, json!({"type":"subscribe","rate_hz":50})).await;
    let c = reqwest::Client::new();
    let t0 = Instant::now();
    let mut states = 0;
    let mut last_time = 0.0;
    while t0.elapsed() < Duration::from_secs(3) {
        let st = next_of(&mut good, "state", T).await;
        let t = st["time_s"].as_f64().unwrap();
        assert!(t >= last_time, "states never go back in time");
        last_time = t;
        states += 1;
    }
    // 50 Hz for 3 s is 150; allow a loaded CI machine some slack.
    assert!(states >= 100, "only {states} states in 3 s");
    let r0 = Instant::now();
    assert_eq!(get(&c, &s.url("/api/health")).await.0, 200);
    assert!(r0.elapsed() < Duration::from_secs(1));
    drop(stalled);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_commands_need_it_and_watching_stays_open() {
    let s = Served::start(&["--token", "t0ken"]);
    let c = reqwest::Client::new();
    assert_eq!(get(&c, &s.url("/api/state")).await.0, 200);
    assert_eq!(post(&c, &s.url("/api/stop"), "").await.0, 401);
    let r = c
        .post(s.url("/api/stop"))
        .bearer_auth("t0ken")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let mut anon = connect(&s, "").await;
    assert_eq!(next_of(&mut anon, "hello", T).await["token_required"], true);
    next_of(&mut anon, "state", T).await;
    send(&mut anon, json!({"type":"reset","id":1})).await;
    assert_eq!(next_of(&mut anon, "error", T).await["code"], "unauthorized");
    // Without the token no lease either (401 before 409).
    send(
        &mut anon,
        json!({"type":"lease_take","client":"anon","id":4}),
    )
    .await;
    assert_eq!(next_of(&mut anon, "error", T).await["code"], "unauthorized");
    // The token comes in a first `auth` message (a URL never carries it).
    let mut op = connect(&s, "").await;
    assert_eq!(next_of(&mut op, "hello", T).await["token_required"], true);
    send(&mut op, json!({"type":"auth","token":"t0ken","id":5})).await;
    assert_eq!(next_of(&mut op, "ack", T).await["id"], 5);
    take_lease(&mut op, "operator", 3).await;
    send(&mut op, json!({"type":"reset","id":2})).await;
    assert_eq!(next_of(&mut op, "ack", T).await["id"], 2);
}

#[test]
fn ctrl_c_puts_the_valves_in_the_safe_state_and_exits_cleanly() {
    let mut s = Served::start(&[]);
    std::thread::sleep(Duration::from_millis(300));
    let pid = s.proc.child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let status = pneumarm_tests::wait_exit(&mut s.proc, Duration::from_secs(5));
    assert!(status.success(), "{status}");
    std::thread::sleep(Duration::from_millis(100));
    let log = s.proc.stderr.as_ref().unwrap().lock().unwrap().clone();
    let safe = log.find("valves in the safe state").expect(&log);
    let stopped = log.find("stopped").expect(&log);
    assert!(safe < stopped, "{log}");
}

#[test]
fn bad_flags_are_usage_errors() {
    let out = Command::new(pneumarm_tests::pneumarm_bin())
        .args(["serve", "--plant", "warp"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown plant"));
}
