//! The router driven in-process with tower's `oneshot` (no sockets): every REST endpoint, the
//! error shape, latches, the token rule, the OpenAPI document and the console fallback.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use common::in_process::{InProcess as Server, server};
use serde_json::{Value, json};

async fn call(s: &Server, method: &str, uri: &str, body: Option<&str>) -> (StatusCode, Value) {
    call_with(s, method, uri, body, None).await
}

async fn call_with(
    s: &Server,
    method: &str,
    uri: &str,
    body: Option<&str>,
    bearer: Option<&str>,
) -> (StatusCode, Value) {
    let mut req = Request::builder().method(method).uri(uri);
    // Motion and mode commands carry the operator lease, taken for each.
    if common::needs_lease(method, uri) {
        let (id, _) = s.state.lease_grant("tests", true).unwrap();
        req = req.header("x-pneumarm-lease", id.to_hex());
    }
    if let Some(t) = bearer {
        req = req.header(header::AUTHORIZATION, format!("Bearer {t}"));
    }
    if body.is_some() {
        req = req.header(header::CONTENT_TYPE, "application/json");
    }
    let req = req
        .body(body.map_or_else(Body::empty, |b| Body::from(b.to_owned())))
        .unwrap();
    common::in_process::oneshot(&s.state, req).await
}

fn assert_error(v: &Value, code: &str) {
    assert_eq!(v["error"]["code"], code, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()),
        "{v}"
    );
}

async fn wait_mode(s: &Server, mode: &str, within: Duration) -> Value {
    common::wait_mode(
        || async { call(s, "GET", "/api/state", None).await.1 },
        mode,
        within,
    )
    .await
}

#[tokio::test]
async fn health_config_state() {
    let s = server(None);
    let (st, v) = call(&s, "GET", "/api/health", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["status"], "ok");
    assert_eq!(v["version"], env!("CARGO_PKG_VERSION"));
    let (st, v) = call(&s, "GET", "/api/config", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["chain"]["segments"], 6);
    tokio::time::sleep(Duration::from_millis(50)).await;
    let (st, v) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["type"], Value::Null, "REST state is the bare object");
    assert_eq!(v["q_rad"].as_array().unwrap().len(), 6);
    // Load-dependent, inside the fixed ±30°: the upright arm at rest is just under 30°.
    let hi = v["q_limit_rad"][0][1].as_f64().unwrap();
    assert!(hi > 25f64.to_radians() && hi <= 30f64.to_radians(), "{hi}");
    assert_eq!(v["loop"]["rate_hz"], 500.0);
    assert!(v["time_s"].as_f64().unwrap() > 0.0);
}

#[tokio::test]
async fn a_reachable_goal_is_reached_and_the_arm_holds() {
    let s = server(None);
    let (st, v) = call(&s, "POST", "/api/goal", Some(r#"{"x_m":0.15,"y_m":0.5}"#)).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");
    assert!(v["duration_s"].as_f64().unwrap() >= 0.2);
    assert_eq!(v["q_goal_rad"].as_array().unwrap().len(), 6);
    let (_, moving) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(moving["goal_m"], json!([0.15, 0.5]));
    let st = wait_mode(&s, "holding", Duration::from_secs(10)).await;
    let tool = &st["tool_m"];
    let err = (tool[0].as_f64().unwrap() - 0.15).hypot(tool[1].as_f64().unwrap() - 0.5);
    assert!(err < 2e-3, "tool {tool} is {err} m from the goal");
}

#[tokio::test]
async fn an_unreachable_goal_gets_422_with_the_closest_point() {
    let s = server(None);
    for uri in ["/api/goal"] {
        let (st, v) = call(&s, "POST", uri, Some(r#"{"x_m":1.0,"y_m":0.0}"#)).await;
        assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY);
        assert_error(&v, "unreachable");
        let c = v["error"]["closest_m"].as_array().unwrap();
        let r = c[0].as_f64().unwrap().hypot(c[1].as_f64().unwrap());
        assert!(r <= 0.6 + 1e-9, "{v}");
    }
    let (st, v) = call(&s, "GET", "/api/ik?x_m=1.0&y_m=0.0", None).await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY);
    assert_error(&v, "unreachable");
    assert_eq!(call(&s, "GET", "/api/state", None).await.1["mode"], "idle");
}

/// One piece: a table of bad bodies sent in turn to one server, then the check that it still
/// answers.
#[tokio::test]
async fn bad_bodies_get_4xx_in_the_error_shape_and_the_server_keeps_running() {
    let s = server(None);
    let cases: &[(&str, &str, StatusCode, &str)] = &[
        (
            "/api/goal",
            "{not json",
            StatusCode::BAD_REQUEST,
            "bad_json",
        ),
        ("/api/goal", "", StatusCode::BAD_REQUEST, "bad_json"),
        (
            "/api/goal",
            r#"{"x_m":NaN,"y_m":0.5}"#,
            StatusCode::BAD_REQUEST,
            "bad_json",
        ),
        (
            "/api/goal",
            r#"{"x_m":"0.1","y_m":0.5}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/goal",
            r#"{"x_m":0.1}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/goal",
            r#"{"x_m":0.1,"y_m":0.5,"z_m":1}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/goal",
            r#"{"x_m":0.1,"y_m":0.5,"duration_s":-1}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/goal",
            "42",
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/joints",
            r#"{"q_rad":[0,0,0]}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/joints",
            r#"{"q_rad":[0,0,0,0,0,0.7]}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
        (
            "/api/joints",
            r#"{"q_rad":"all"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
        ),
    ];
    for (uri, body, status, code) in cases {
        let (st, v) = call(&s, "POST", uri, Some(body)).await;
        assert_eq!(st, *status, "{uri} {body}: {v}");
        assert_eq!(v["error"]["code"], *code, "{uri} {body}: {v}");
        assert_error(&v, code);
    }
    let (st, v) = call(&s, "PUT", "/api/controller", Some(r#"{"kind":"fuzzy"}"#)).await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY);
    assert_error(&v, "invalid");
    for uri in [
        "/api/ik?x_m=a&y_m=0",
        "/api/ik?x_m=0.1",
        "/api/history?seconds=100",
        "/api/history?rate_hz=0",
    ] {
        let (st, v) = call(&s, "GET", uri, None).await;
        assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{uri}: {v}");
        assert_error(&v, "invalid");
    }
    let (st, v) = call(&s, "GET", "/api/nothing", None).await;
    assert_eq!(st, StatusCode::NOT_FOUND);
    assert_error(&v, "not_found");
    // Still serving, still idle.
    let (st, v) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["mode"], "idle");
}

#[tokio::test]
async fn estop_latches_goals_are_refused_until_reset() {
    let s = server(None);
    let (st, v) = call(&s, "POST", "/api/estop", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["mode"], "estop");
    for (uri, body) in [
        ("/api/goal", r#"{"x_m":0.1,"y_m":0.5}"#),
        ("/api/joints", r#"{"q_rad":[0,0,0,0,0,0]}"#),
    ] {
        let (st, v) = call(&s, "POST", uri, Some(body)).await;
        assert_eq!(st, StatusCode::CONFLICT, "{v}");
        assert_error(&v, "latched");
    }
    // A stop does not weaken the e-stop.
    assert_eq!(call(&s, "POST", "/api/stop", None).await.1["mode"], "estop");
    let (st, v) = call(&s, "POST", "/api/reset", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["mode"], "holding");
    let (st, _) = call(&s, "POST", "/api/goal", Some(r#"{"x_m":0.1,"y_m":0.5}"#)).await;
    assert_eq!(st, StatusCode::ACCEPTED);
    let (_, v) = call(&s, "POST", "/api/stop", None).await;
    assert_eq!(v["mode"], "stopped");
    let (st, v) = call(&s, "POST", "/api/goal", Some(r#"{"x_m":0.1,"y_m":0.5}"#)).await;
    assert_eq!(st, StatusCode::CONFLICT);
    assert_error(&v, "latched");
}

#[tokio::test]
async fn ik_joints_controller_history() {
    let s = server(None);
    let (st, v) = call(&s, "GET", "/api/ik?x_m=0.1&y_m=0.5", None).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    assert_eq!(v["q_rad"].as_array().unwrap().len(), 6);
    assert_eq!(v["q_limit_rad"].as_array().unwrap().len(), 6);
    assert!(v["iterations"].as_u64().is_some());
    let (st, v) = call(
        &s,
        "POST",
        "/api/joints",
        Some(r#"{"q_rad":[0.1,0,0,0,0,-0.1],"duration_s":1.0}"#),
    )
    .await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["duration_s"], 1.0);
    let (st, v) = call(&s, "PUT", "/api/controller", Some(r#"{"kind":"baseline"}"#)).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    wait_mode(&s, "holding", Duration::from_secs(10)).await;
    let (_, st) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(st["controller"], "baseline");
    let (st, v) = call(&s, "PUT", "/api/controller", Some(r#"{"kind":"paper"}"#)).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    let (_, st) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(st["controller"], "paper");
    let (st, v) = call(&s, "GET", "/api/history?seconds=0.5&rate_hz=100", None).await;
    assert_eq!(st, StatusCode::OK);
    let t: Vec<f64> = v["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["time_s"].as_f64().unwrap())
        .collect();
    // 50 on an idle machine; a loaded one runs fewer cycles, never closer samples.
    assert!((20..=51).contains(&t.len()), "{} samples", t.len());
    assert!(t.windows(2).all(|w| w[1] - w[0] >= 0.009), "{t:?}");
    assert_eq!(v["samples"][0]["q_rad"].as_array().unwrap().len(), 6);
}

#[tokio::test]
async fn with_a_token_commands_need_it_and_watching_stays_open() {
    let s = server(Some("s3cret"));
    assert_eq!(call(&s, "GET", "/api/state", None).await.0, StatusCode::OK);
    let (st, v) = call(&s, "POST", "/api/estop", None).await;
    assert_eq!(st, StatusCode::UNAUTHORIZED);
    assert_error(&v, "unauthorized");
    let (st, _) = call_with(&s, "POST", "/api/estop", None, Some("wrong")).await;
    assert_eq!(st, StatusCode::UNAUTHORIZED);
    let (st, v) = call_with(&s, "POST", "/api/estop", None, Some("s3cret")).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["mode"], "estop");
}

#[tokio::test]
async fn the_openapi_document_lists_every_route() {
    let s = server(None);
    let (st, v) = call(&s, "GET", "/api/openapi.json", None).await;
    assert_eq!(st, StatusCode::OK);
    assert!(v["openapi"].as_str().unwrap().starts_with("3."));
    let paths = v["paths"].as_object().unwrap();
    for (p, m) in [
        ("/api/health", "get"),
        ("/api/config", "get"),
        ("/api/state", "get"),
        ("/api/goal", "post"),
        ("/api/joints", "post"),
        ("/api/ik", "get"),
        ("/api/stop", "post"),
        ("/api/estop", "post"),
        ("/api/reset", "post"),
        ("/api/controller", "put"),
        ("/api/history", "get"),
        ("/api/payload", "get"),
        ("/api/payload", "put"),
        ("/api/workspace", "get"),
        // POST/DELETE would start a recording in the working directory: server/tests/recording.rs.
        ("/api/recording", "get"),
        ("/api/lease", "get"),
        ("/api/lease", "post"),
        ("/api/lease", "delete"),
        ("/api/lease/take", "post"),
        ("/api/lease/retain", "post"),
    ] {
        assert!(
            paths.get(p).and_then(|x| x.get(m)).is_some(),
            "{m} {p} missing"
        );
        // And the route really exists with that method (not a 404/405).
        let body = if m == "get" { None } else { Some("{}") };
        let (st, _) = call(&s, &m.to_uppercase(), p, body).await;
        assert!(
            st != StatusCode::NOT_FOUND && st != StatusCode::METHOD_NOT_ALLOWED,
            "{m} {p}: {st}"
        );
    }
    // And /api/replay (404 outside a replay: server/tests/recording.rs drives it).
    assert!(paths["/api/replay"]["post"].is_object());
    assert_eq!(
        paths.len(),
        18,
        "undocumented or extra paths: {:?}",
        paths.keys()
    );
    assert!(v["components"]["schemas"]["State"].is_object());
    assert!(v["components"]["schemas"]["ErrorBody"].is_object());
    // The ranges this server's config sets are in the document.
    let history = paths["/api/history"]["get"]["parameters"]
        .as_array()
        .unwrap();
    let rate = history.iter().find(|p| p["name"] == "rate_hz").unwrap();
    assert_eq!(
        rate["schema"]["maximum"], s.state.cfg.control.rate_hz,
        "{rate}"
    );
    // The error codes are listed, every one, as their wire names.
    let listed: Vec<&str> = v["components"]["schemas"]["ErrorCode"]["enum"]
        .as_array()
        .expect("ErrorCode is an enum of strings")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let all: Vec<&str> = pneumarm::protocol::ErrorCode::ALL
        .iter()
        .map(|c| c.as_str())
        .collect();
    assert_eq!(listed, all);
}

#[tokio::test]
async fn without_a_console_the_root_says_how_to_build_it() {
    let s = server(None);
    let (st, v) = call(&s, "GET", "/", None).await;
    assert_eq!(st, StatusCode::OK);
    assert!(v.as_str().unwrap().contains("console is not built"), "{v}");
}

#[tokio::test]
async fn a_console_directory_is_served_at_the_root() {
    let dir = std::env::temp_dir().join(format!("pneumarm-web-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("index.html"),
        "<!doctype html><title>console</title>",
    )
    .unwrap();
    let mut s = server(None);
    s.state.web_dir = Some(dir.clone());
    let (st, v) = call(&s, "GET", "/", None).await;
    assert_eq!(st, StatusCode::OK);
    assert!(v.as_str().unwrap().contains("<title>console</title>"));
    assert_eq!(call(&s, "GET", "/api/health", None).await.0, StatusCode::OK);
    std::fs::remove_dir_all(dir).ok();
}

async fn payload_kg(s: &Server) -> f64 {
    call(s, "GET", "/api/payload", None).await.1["mass_kg"]
        .as_f64()
        .unwrap()
}

#[tokio::test]
async fn the_payload_changes_the_workspace_and_bad_values_change_nothing() {
    let s = server(None);
    let (st, v) = call(&s, "GET", "/api/payload", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["mass_kg"], 0.05);
    let max_kg = v["max_kg"].as_f64().unwrap();
    assert!(max_kg > 0.1, "{v}");
    let (st, w0) = call(&s, "GET", "/api/workspace", None).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(w0["payload_kg"], 0.05);
    let area0 = w0["area_m2"].as_f64().unwrap();
    assert!(area0 > 0.05, "{area0}");
    assert!(w0["polygons"][0].as_array().unwrap().len() > 100);
    let too_big = format!("{{\"mass_kg\": {}}}", max_kg + 0.01);
    for body in [
        "{\"mass_kg\": -0.1}",
        "{\"mass_kg\": \"NaN\"}",
        "{\"mass_kg\": \"abc\"}",
        too_big.as_str(),
        "{\"mass_kg\": 1e300}",
        "{}",
        "{\"mass_kg\": 0.1, \"extra\": 1}",
        "[0.1]",
    ] {
        let (st, v) = call(&s, "PUT", "/api/payload", Some(body)).await;
        assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {v}");
        assert_error(&v, "invalid");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(m.contains(&format!("max_kg = {max_kg}")), "{body}: {m}");
        assert_eq!(payload_kg(&s).await, 0.05, "{body} changed the payload");
    }
    let (st, v) = call(&s, "PUT", "/api/payload", Some("{\"mass_kg\": 0.3}")).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    assert_eq!(v["mass_kg"], 0.3);
    let (_, state) = call(&s, "GET", "/api/state", None).await;
    assert_eq!(state["payload_kg"], 0.3);
    let (_, w1) = call(&s, "GET", "/api/workspace", None).await;
    assert_eq!(w1["payload_kg"], 0.3);
    // A heavier load shrinks the limits of a leaning arm, and so the region.
    let area1 = w1["area_m2"].as_f64().unwrap();
    assert!(area1 < 0.95 * area0, "{area1} vs {area0}");
}

#[tokio::test]
async fn the_payload_changes_at_rest_and_only_where_the_pose_stays_inside() {
    let s = server(None);
    let max = call(&s, "GET", "/api/payload", None).await.1["max_kg"]
        .as_f64()
        .unwrap();
    // A pose curled evenly at every joint that the default payload's current limits hold and
    // the heaviest payload's do not, from the middle of that band (so the small tracking error
    // of the held pose does not matter); the first joint the heavy limits refuse is named.
    let cfg = pneumarm::config::ArmConfig::builtin().unwrap();
    let model = |kg: f64| {
        let mut c = cfg.clone();
        c.masses.payload_kg = kg;
        pneumarm::nominal::NominalModel::from_config(&c).unwrap()
    };
    let (light, heavy) = (model(cfg.masses.payload_kg), model(max));
    let outside = |m: &pneumarm::nominal::NominalModel, q: &[f64]| match m.current_limits_rad(q) {
        Ok(l) => q
            .iter()
            .zip(&l)
            .position(|(q, [lo, hi])| !(lo..=hi).contains(&q)),
        Err(_) => Some(0),
    };
    let band: Vec<(Vec<f64>, usize)> = (1..100)
        .map(|k| vec![0.005 * f64::from(k); 6])
        .filter_map(|q| {
            (outside(&light, &q).is_none())
                .then(|| outside(&heavy, &q).map(|j| (q.clone(), j + 1)))
                .flatten()
        })
        .collect();
    assert!(band.len() >= 3, "no pose the payloads tell apart");
    let (q, joint) = band[band.len() / 2].clone();
    let (st, v) = call(
        &s,
        "POST",
        "/api/joints",
        Some(&json!({ "q_rad": q }).to_string()),
    )
    .await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");
    let body = format!("{{\"mass_kg\": {max}}}");
    let (st, v) = call(&s, "PUT", "/api/payload", Some(&body)).await;
    assert_eq!(st, StatusCode::CONFLICT, "{v}");
    assert_error(&v, "moving");
    wait_mode(&s, "holding", Duration::from_secs(10)).await;
    let (st, v) = call(&s, "PUT", "/api/payload", Some(&body)).await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_error(&v, "invalid");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains(&format!("joint {joint}")),
        "joint {joint} at {q:?}: {v}"
    );
    assert_eq!(payload_kg(&s).await, 0.05);
}

#[tokio::test]
async fn an_unreachable_goal_is_clamped_to_the_closest_reachable_point_on_request() {
    let s = server(None);
    let goal = "{\"x_m\": 0.0, \"y_m\": 0.2}";
    let (st, refused) = call(&s, "POST", "/api/goal", Some(goal)).await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY);
    assert_error(&refused, "unreachable");
    let closest: Vec<f64> = serde_json::from_value(refused["error"]["closest_m"].clone()).unwrap();
    let clamped = "{\"x_m\": 0.0, \"y_m\": 0.2, \"clamp\": true}";
    let (st, v) = call(&s, "POST", "/api/goal", Some(clamped)).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["clamped"], true);
    let goal_m: Vec<f64> = serde_json::from_value(v["goal_m"].clone()).unwrap();
    assert_eq!(
        goal_m, closest,
        "the refusal's closest_m is where a clamped goal goes"
    );
    // About the inner edge of the band: nearer than the straight arm's 0.6 m.
    assert!(goal_m[1] > 0.4 && goal_m[1] < 0.55, "{goal_m:?}");
    let state = wait_mode(&s, "holding", Duration::from_secs(20)).await;
    let tool: Vec<f64> = serde_json::from_value(state["tool_m"].clone()).unwrap();
    let d = (tool[0] - goal_m[0]).hypot(tool[1] - goal_m[1]);
    assert!(d < 5e-3, "tool {tool:?}, goal {goal_m:?}");
    // A reachable goal is not moved.
    let (st, v) = call(
        &s,
        "POST",
        "/api/goal",
        Some("{\"x_m\": 0.1, \"y_m\": 0.5, \"clamp\": true}"),
    )
    .await;
    assert_eq!(st, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["clamped"], false);
    assert_eq!(v["goal_m"], json!([0.1, 0.5]));
}
