//! The operator lease through the router with `oneshot` (docs/api.md, "The operator lease"): one
//! holder at a time, the second told who holds it, take-over, release, the header on motion and
//! mode commands, stop and e-stop without it, the holder in the state and never the id, a
//! `lease` event on every change, and a stale lease freed.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::in_process::{InProcess, server};
use pneumarm::protocol::{EventKind, LeaseReason};
use serde_json::{Value, json};

async fn call(
    s: &InProcess,
    method: &str,
    uri: &str,
    lease: Option<&str>,
    body: Option<Value>,
) -> (StatusCode, Value) {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(l) = lease {
        req = req.header("x-pneumarm-lease", l);
    }
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    let req = req
        .body(body.map_or_else(Body::empty, |b| Body::from(b.to_string())))
        .unwrap();
    common::in_process::oneshot(&s.state, req).await
}

async fn acquire(s: &InProcess, path: &str, client: &str) -> (StatusCode, Value) {
    call(s, "POST", path, None, Some(json!({ "client": client }))).await
}

fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or("")
}

/// The next `lease` event of `events` within 5 s.
async fn lease_event(
    events: &mut tokio::sync::broadcast::Receiver<pneumarm_server::runtime::Event>,
) -> (Option<String>, Option<String>, LeaseReason) {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let e = tokio::time::timeout(left, events.recv())
            .await
            .expect("a lease event within 5 s")
            .unwrap();
        if let EventKind::Lease {
            holder,
            previous,
            reason,
        } = e.kind
        {
            return (holder, previous, reason);
        }
    }
}

/// One piece: the lease's life on one server in order (free, acquired, refused to another, taken
/// over, returned, refused bad names), each step starting from the holder and epoch the step
/// before left.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_operator_commands_the_others_watch() {
    let s = server(None);
    let mut events = s.state.rt.events();
    let goal = json!({"x_m": 0.1, "y_m": 0.5});

    // Free: the state and GET /api/lease say so; a goal without the lease is refused.
    let (st, v) = call(&s, "GET", "/api/lease", None, None).await;
    assert_eq!((st, &v["holder"]), (StatusCode::OK, &Value::Null), "{v}");
    let (st, v) = call(&s, "POST", "/api/goal", None, Some(goal.clone())).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );

    // Alice acquires it.
    let (st, a) = acquire(&s, "/api/lease", "alice").await;
    assert_eq!(st, StatusCode::OK, "{a}");
    assert_eq!(
        (a["holder"].as_str(), a["epoch"].as_u64()),
        (Some("alice"), Some(1))
    );
    assert_eq!(a["expires_s"], 2.0);
    let alice = a["lease_id"].as_str().unwrap().to_owned();
    assert_eq!(alice.len(), 32);
    assert_eq!(
        lease_event(&mut events).await,
        (Some("alice".into()), None, LeaseReason::Acquired)
    );

    // Bob is told who holds it and since when.
    let (st, v) = acquire(&s, "/api/lease", "bob").await;
    assert_eq!((st, code(&v)), (StatusCode::CONFLICT, "lease_held"), "{v}");
    assert_eq!(v["error"]["lease"]["holder"], "alice", "{v}");
    assert!(v["error"]["lease"]["since_s"].is_number(), "{v}");

    // Everyone sees the holder, never the id.
    let (_, info) = call(&s, "GET", "/api/lease", None, None).await;
    assert_eq!(info["holder"], "alice");
    let (_, state) = call(&s, "GET", "/api/state", None, None).await;
    assert_eq!(state["lease_holder"], "alice");
    for v in [&info, &state] {
        assert!(!v.to_string().contains(&alice), "the id leaked: {v}");
    }

    // A wrong or malformed id is refused; the holder's goal goes.
    for bad in ["0".repeat(32).as_str(), "not-a-lease"] {
        let (st, v) = call(&s, "POST", "/api/goal", Some(bad), Some(goal.clone())).await;
        assert_eq!(
            (st, code(&v)),
            (StatusCode::CONFLICT, "lease_required"),
            "{v}"
        );
    }
    let (st, v) = call(&s, "POST", "/api/goal", Some(&alice), Some(goal.clone())).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");

    // Stop and e-stop never need the lease; the reset does.
    let (st, _) = call(&s, "POST", "/api/stop", None, None).await;
    assert_eq!(st, StatusCode::OK);
    let (st, _) = call(&s, "POST", "/api/estop", None, None).await;
    assert_eq!(st, StatusCode::OK);
    let (st, v) = call(&s, "POST", "/api/reset", None, None).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );
    let (st, v) = call(&s, "POST", "/api/reset", Some(&alice), None).await;
    assert_eq!(
        (st, v["mode"].as_str()),
        (StatusCode::OK, Some("holding")),
        "{v}"
    );

    // Bob takes it: the event names both, alice's id stops working, bob's works.
    let (st, b) = acquire(&s, "/api/lease/take", "bob").await;
    assert_eq!((st, b["epoch"].as_u64()), (StatusCode::OK, Some(2)), "{b}");
    let bob = b["lease_id"].as_str().unwrap().to_owned();
    assert_eq!(
        lease_event(&mut events).await,
        (Some("bob".into()), Some("alice".into()), LeaseReason::Taken)
    );
    let body = Some(json!({"kind": "baseline"}));
    let (st, v) = call(&s, "PUT", "/api/controller", Some(&alice), body.clone()).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );
    assert!(
        v["error"]["message"].as_str().unwrap().contains("bob"),
        "{v}"
    );
    let (st, v) = call(&s, "POST", "/api/lease/retain", Some(&alice), None).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );
    let (st, v) = call(&s, "PUT", "/api/controller", Some(&bob), body).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    let (st, v) = call(&s, "POST", "/api/lease/retain", Some(&bob), None).await;
    assert_eq!(
        (st, v["holder"].as_str()),
        (StatusCode::OK, Some("bob")),
        "{v}"
    );

    // Only the holder returns it.
    let (st, v) = call(&s, "DELETE", "/api/lease", Some(&alice), None).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );
    let (st, v) = call(&s, "DELETE", "/api/lease", Some(&bob), None).await;
    assert_eq!((st, &v["holder"]), (StatusCode::OK, &Value::Null), "{v}");
    assert_eq!(
        lease_event(&mut events).await,
        (None, Some("bob".into()), LeaseReason::Released)
    );
    let (_, state) = call(&s, "GET", "/api/state", None, None).await;
    assert_eq!(state["lease_holder"], Value::Null, "{state}");

    // Bad names are refused and change nothing; a name outside the charset is told the rule.
    for bad in [
        json!({"client": ""}),
        json!({"client": "x".repeat(65)}),
        json!({}),
        json!({"client": "bob\u{202e}ecila"}),
        json!({"client": "<img src=x>"}),
    ] {
        let (st, v) = call(&s, "POST", "/api/lease", None, Some(bad.clone())).await;
        assert_eq!(
            (st, code(&v)),
            (StatusCode::UNPROCESSABLE_ENTITY, "invalid"),
            "{v}"
        );
        if bad["client"]
            .as_str()
            .is_some_and(|c| c.len() > 3 && c.len() < 20)
        {
            let message = v["error"]["message"].as_str().unwrap_or_default();
            assert!(message.contains("a letter, a digit"), "{v}");
        }
    }
    let (_, info) = call(&s, "GET", "/api/lease", None, None).await;
    assert_eq!(
        (&info["holder"], info["epoch"].as_u64()),
        (&Value::Null, Some(2))
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_without_commands_goes_stale_and_is_freed() {
    let s = server(None);
    let mut events = s.state.rt.events();
    let (_, a) = acquire(&s, "/api/lease", "alice").await;
    let alice = a["lease_id"].as_str().unwrap().to_owned();
    assert_eq!(lease_event(&mut events).await.2, LeaseReason::Acquired);
    let timeout_s = s.state.cfg.safety.lease_timeout_ms / 1000.0;
    // Retained for longer than the timeout, it stays.
    let t0 = Instant::now();
    let mut quiet = t0;
    while t0.elapsed().as_secs_f64() < 1.5 * timeout_s {
        // The retain is answered after this instant: the lease lives at least until then.
        quiet = Instant::now();
        let (st, v) = call(&s, "POST", "/api/lease/retain", Some(&alice), None).await;
        assert_eq!(st, StatusCode::OK, "{v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Then silence: freed once the timeout has passed since the last retain, and not before.
    let freed = loop {
        let (_, info) = call(&s, "GET", "/api/lease", None, None).await;
        if info["holder"].is_null() {
            break quiet.elapsed().as_secs_f64();
        }
        assert!(
            quiet.elapsed().as_secs_f64() < timeout_s + 2.0,
            "never freed"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(freed >= timeout_s, "freed after {freed} s");
    assert_eq!(
        lease_event(&mut events).await,
        (None, Some("alice".into()), LeaseReason::Expired)
    );
    let (st, v) = call(
        &s,
        "POST",
        "/api/goal",
        Some(&alice),
        Some(json!({"x_m": 0.1, "y_m": 0.5})),
    )
    .await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::CONFLICT, "lease_required"),
        "{v}"
    );
    // Free again: another client acquires it.
    let (st, v) = acquire(&s, "/api/lease", "bob").await;
    assert_eq!((st, v["epoch"].as_u64()), (StatusCode::OK, Some(2)), "{v}");
}
