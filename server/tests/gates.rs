//! The gates (docs/api.md, "Gates") through the router with `oneshot`: their documented order (413,
//! 415, 421, 403, 401, 409 `lease_required`, then the handler's 400/422), what each admits, that a
//! refusal changes no state, and that a panicking handler answers 500 `internal` while the server
//! goes on.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::routing::get;
use common::in_process::{InProcess, server};
use http_body_util::BodyExt;
use pneumarm_server::api::{AppState, app, guarded};
use serde_json::Value;
use tower::ServiceExt;

const TOKEN: &str = "s3cret";

async fn send(router: Router, req: Request<Body>) -> (StatusCode, Value) {
    let resp = router.oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    let v = serde_json::from_slice(&bytes)
        .unwrap_or(Value::String(String::from_utf8_lossy(&bytes).into()));
    (status, v)
}

/// A request built from header pairs.
fn req(method: &str, uri: &str, headers: &[(&str, &str)], body: Body) -> Request<Body> {
    let mut r = Request::builder().method(method).uri(uri);
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    r.body(body).unwrap()
}

fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or("")
}

async fn mode(s: &InProcess) -> String {
    let (_, v) = send(
        app(s.state.clone()),
        req("GET", "/api/state", &[], Body::empty()),
    )
    .await;
    v["mode"].as_str().unwrap().to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gates_answer_in_their_documented_order_and_change_nothing() {
    let s = server(Some(TOKEN));
    let before = mode(&s).await;
    let big = "x".repeat(70 * 1024);
    let goal = r#"{"x_m":0.3,"y_m":0.2}"#;
    let bearer = format!("Bearer {TOKEN}");
    let (lease, _) = s.state.lease_grant("operator", false).unwrap();
    let lease = lease.to_hex();
    // Every gate failing at once; each row mends the gate that answered, in order.
    let mut headers: Vec<(&str, &str)> = vec![
        ("host", "attacker.example:8080"),
        ("origin", "http://evil.example"),
        ("content-type", "text/plain"),
    ];
    let rows: [(&str, StatusCode, &str); 6] = [
        ("big", StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large"),
        (
            "text",
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
        ),
        ("host", StatusCode::MISDIRECTED_REQUEST, "forbidden_host"),
        ("origin", StatusCode::FORBIDDEN, "forbidden_origin"),
        ("token", StatusCode::UNAUTHORIZED, "unauthorized"),
        ("lease", StatusCode::CONFLICT, "lease_required"),
    ];
    for (i, (what, status, want)) in rows.iter().enumerate() {
        let body = if i == 0 { big.clone() } else { goal.to_owned() };
        let (st, v) = send(
            app(s.state.clone()),
            req("POST", "/api/goal", &headers, Body::from(body)),
        )
        .await;
        assert_eq!((st, code(&v)), (*status, *want), "gate {what}: {v}");
        match *what {
            "text" => headers[2] = ("content-type", "application/json; charset=utf-8"),
            "host" => headers[0] = ("host", "127.0.0.1:8080"),
            "origin" => headers[1] = ("origin", "http://127.0.0.1:8080"),
            "token" => headers.push(("authorization", &bearer)),
            _ => {}
        }
    }
    assert_eq!(mode(&s).await, before, "no refusal changed the state");
    // Past every gate: the handler's own checks.
    headers.push(("x-pneumarm-lease", &lease));
    let (st, v) = send(
        app(s.state.clone()),
        req("POST", "/api/goal", &headers, Body::from("{not json")),
    )
    .await;
    assert_eq!((st, code(&v)), (StatusCode::BAD_REQUEST, "bad_json"), "{v}");
    let (st, v) = send(
        app(s.state.clone()),
        req(
            "POST",
            "/api/goal",
            &headers,
            Body::from(r#"{"x_m":"far"}"#),
        ),
    )
    .await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid"),
        "{v}"
    );
}

/// A request: method, path, headers, body.
type Case<'a> = (&'a str, &'a str, &'a [(&'a str, &'a str)], &'a str);

async fn call(
    s: &InProcess,
    method: &str,
    uri: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> (StatusCode, Value) {
    let body = if body.is_empty() {
        Body::empty()
    } else {
        Body::from(body.to_owned())
    };
    send(app(s.state.clone()), req(method, uri, headers, body)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn what_each_gate_admits() {
    let s = server(None);
    let json = ("content-type", "application/json");
    let (lease, _) = s.state.lease_grant("operator", false).unwrap();
    let lease_hex = lease.to_hex();
    let lease = ("x-pneumarm-lease", lease_hex.as_str());
    let admitted: [Case; 4] = [
        // Reads from a foreign origin are answered (the browser keeps the answer from the page).
        (
            "GET",
            "/api/state",
            &[("origin", "http://evil.example")],
            "",
        ),
        // Body-less commands need no content type; scripts send no Origin.
        ("POST", "/api/estop", &[("host", "localhost:8080")], ""),
        ("POST", "/api/reset", &[("host", "[::1]:8080"), lease], ""),
        // The console's own origin may write.
        (
            "PUT",
            "/api/controller",
            &[
                ("host", "127.0.0.1:9"),
                ("origin", "http://127.0.0.1:9"),
                json,
                lease,
            ],
            r#"{"kind":"baseline"}"#,
        ),
    ];
    for (method, uri, headers, body) in admitted {
        let (st, v) = call(&s, method, uri, headers, body).await;
        assert!(st.is_success(), "{method} {uri} {headers:?}: {st} {v}");
    }
    // Every route is behind the Host gate, the console's files and 404s too.
    for path in ["/", "/api/health", "/api/nothing", "/index.html"] {
        let (st, v) = call(&s, "GET", path, &[("host", "rebound.example")], "").await;
        assert_eq!(
            (st, code(&v)),
            (StatusCode::MISDIRECTED_REQUEST, "forbidden_host"),
            "{path}"
        );
    }
    // A WebSocket upgrade from a foreign origin, or `null`, is refused before the upgrade.
    for origin in ["http://evil.example", "null"] {
        let upgrade = [
            ("host", "127.0.0.1:8080"),
            ("origin", origin),
            ("connection", "upgrade"),
            ("upgrade", "websocket"),
            ("sec-websocket-version", "13"),
            ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ=="),
        ];
        let (st, v) = call(&s, "GET", "/ws", &upgrade, "").await;
        assert_eq!(
            (st, code(&v)),
            (StatusCode::FORBIDDEN, "forbidden_origin"),
            "{origin}"
        );
    }
}

async fn boom() -> &'static str {
    panic!("a handler bug")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_handler_answers_500_and_the_server_goes_on() {
    let s = server(None);
    let routes: Router<AppState> = Router::new().route("/boom", get(boom));
    let router = guarded(routes, &s.state).with_state(s.state.clone());
    let (st, v) = send(router, req("GET", "/boom", &[], Body::empty())).await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        "{v}"
    );
    // The loop and the API are unaffected.
    let (st, v) = send(
        app(s.state.clone()),
        req("GET", "/api/health", &[], Body::empty()),
    )
    .await;
    assert_eq!(
        (st, v["loop"].as_str()),
        (StatusCode::OK, Some("running")),
        "{v}"
    );
    let (st, _) = send(
        app(s.state.clone()),
        req("POST", "/api/estop", &[], Body::empty()),
    )
    .await;
    assert_eq!(st, StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_is_503_once_the_loop_has_stopped() {
    let s = server(None);
    let (st, _) = send(
        app(s.state.clone()),
        req("GET", "/api/health", &[], Body::empty()),
    )
    .await;
    assert_eq!(st, StatusCode::OK);
    let InProcess { state, rt } = s;
    assert!(rt.stop_loop(std::time::Duration::from_secs(1)));
    let (st, v) = send(app(state), req("GET", "/api/health", &[], Body::empty())).await;
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{v}");
    assert_eq!(
        (v["status"].as_str(), v["loop"].as_str()),
        (Some("unavailable"), Some("stopped"))
    );
    rt.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn history_answers_are_bounded() {
    let s = server(None);
    // 60 s at the loop rate would be tens of MiB: refused before anything is built.
    let rate = s.state.cfg.control.rate_hz;
    let (st, v) = send(
        app(s.state.clone()),
        req(
            "GET",
            &format!("/api/history?seconds=60&rate_hz={rate}"),
            &[],
            Body::empty(),
        ),
    )
    .await;
    assert_eq!(
        (st, code(&v)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid"),
        "{v}"
    );
    // The largest answer allowed stays within 4 MiB.
    let max = pneumarm_server::api::rest::history_samples_within(4 << 20, s.state.cfg.n());
    let secs = (max as f64 / rate).floor();
    let (st, v) = send(
        app(s.state.clone()),
        req(
            "GET",
            &format!("/api/history?seconds={secs}&rate_hz={rate}"),
            &[],
            Body::empty(),
        ),
    )
    .await;
    assert_eq!(st, StatusCode::OK, "{v}");
    assert!(serde_json::to_vec(&v).unwrap().len() <= 4 << 20);
}

/// A request that trips one gate: what it is, its headers, its body, the status it gets.
type Trip<'a> = (&'a str, Vec<(&'a str, &'a str)>, &'a str, StatusCode);

/// Every gate refusal a route really answers is listed for that route in the OpenAPI document,
/// with the error body: each operation of the document is sent requests that trip one gate each
/// (a rebound Host, a foreign Origin on a write, an oversized body, a text body, a write without
/// the token, a motion or mode command without the lease), and the status it gets must be among the operation's responses.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_every_gate_refusal_of_every_route() {
    use utoipa::OpenApi;
    let s = server(Some(TOKEN));
    let doc = serde_json::to_value(pneumarm_server::api::openapi::ApiDoc::openapi()).unwrap();
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 15, "{}", paths.len());
    let big = "x".repeat(70 * 1024);
    let mut checked = 0;
    for (path, item) in paths {
        for (method, op) in item.as_object().unwrap() {
            let method = method.to_uppercase();
            let write = method != "GET";
            let host = ("host", "127.0.0.1:8080");
            let json = ("content-type", "application/json");
            let bearer = format!("Bearer {TOKEN}");
            let auth = ("authorization", bearer.as_str());
            let mut trips: Vec<Trip> = vec![
                (
                    "rebound Host",
                    vec![("host", "rebound.example")],
                    "",
                    StatusCode::MISDIRECTED_REQUEST,
                ),
                (
                    "oversized body",
                    vec![host, json, auth],
                    &big,
                    StatusCode::PAYLOAD_TOO_LARGE,
                ),
                (
                    "text body",
                    vec![host, ("content-type", "text/plain"), auth],
                    "{}",
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                ),
            ];
            if write {
                trips.push((
                    "foreign Origin",
                    vec![host, ("origin", "http://evil.example"), auth],
                    "",
                    StatusCode::FORBIDDEN,
                ));
                trips.push(("no token", vec![host], "", StatusCode::UNAUTHORIZED));
            }
            if common::needs_lease(&method, path) {
                trips.push((
                    "token but no lease",
                    vec![host, auth],
                    "",
                    StatusCode::CONFLICT,
                ));
            }
            for (what, headers, body, want) in trips {
                let (st, v) = call(&s, &method, path, &headers, body).await;
                assert_eq!(st, want, "{method} {path} with a {what}: {v}");
                let listed = &op["responses"][st.as_str()];
                assert!(
                    listed["content"]["application/json"]["schema"].is_object(),
                    "{method} {path}: the OpenAPI document lacks its {st} ({what}) with a JSON body"
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 70, "{checked}");
}
