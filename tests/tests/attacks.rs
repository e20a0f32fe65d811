//! Attacks on a server reachable from a browser and a LAN, replayed against the real binary on
//! loopback, each with the defended outcome asserted: a cross-site page cannot command the arm
//! (text/plain POST, foreign Origin on writes and on the `/ws` upgrade), a DNS-rebinding Host is
//! refused on every route, slow-header connections neither keep the e-stop out nor stay open, an
//! oversized WebSocket message is refused from its header without the memory it claims, parallel
//! history queries are bounded, SIGTERM makes the valves safe first while a client holds a
//! half-sent request, and two operators: the second is refused the lease, a take-over names both, a
//! foreign page can neither take nor return it, and a lease left alone goes stale, ending teleop (a
//! planned move runs on).
//! The token never travels in a URL: a `/ws?token=` authorizes nothing, only an `auth` message
//! with the right token does, a wrong one leaves the connection a watcher, and the token is in
//! no log line.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use pneumarm_tests::{
    Proc, http, http_with, pneumarm, serve_capturing, spawn_capturing, wait_state,
};
use serde_json::Value;

/// One HTTP/1.1 request with exactly the head lines `head` (the caller sets Host); status and
/// body.
fn raw(addr: SocketAddr, head: &str, body: &str) -> (u16, String) {
    let req = format!(
        "{head}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    pneumarm_tests::raw_http(addr, &req)
}

fn code_of(body: &str) -> String {
    serde_json::from_str::<Value>(body)
        .ok()
        .and_then(|v| v["error"]["code"].as_str().map(String::from))
        .unwrap_or_default()
}

fn state(addr: SocketAddr) -> Value {
    let (code, body) = http(addr, "GET", "/api/state", None);
    assert_eq!(code, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

/// Resident memory of a process, KiB.
fn rss_kib(p: &Proc) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", p.child.id())).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

/// The built-in arm's config with `[server] max_connections` and `max_ws_clients` = `max`, in a
/// file of its own.
fn config_with_max_connections(max: usize) -> PathBuf {
    let arm = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/arm.toml"))
        .unwrap();
    let mut replaced = 0;
    let text: Vec<String> = arm
        .lines()
        .map(|l| {
            let key = l.split('=').next().unwrap_or("").trim();
            if key == "max_connections" || key == "max_ws_clients" {
                replaced += 1;
                format!("{key} = {max}")
            } else {
                l.to_owned()
            }
        })
        .collect();
    assert_eq!(replaced, 2, "assets/arm.toml sets both caps");
    let path = std::env::temp_dir().join(format!("pneumarm-attacks-{}.toml", std::process::id()));
    std::fs::write(&path, text.join("\n")).unwrap();
    path
}

/// One piece: one server taken through the attack in order: the refused writes leave the arm as it
/// was, the e-stop the page cannot clear stays latched, and the console's own origin, holding the
/// lease the page can neither take nor return, clears it at the end.
#[test]
fn a_cross_site_page_cannot_command_the_arm() {
    let (_srv, addr) = serve_capturing(&["--plant", "ideal"]);
    let before = state(addr);
    let host = format!("Host: {addr}\r\n");
    let evil = "Origin: http://evil.example\r\n";
    let goal = r#"{"x_m":0.1,"y_m":0.5}"#;
    // The "simple" cross-site POST a page can send without a preflight: text/plain.
    let (code, body) = raw(
        addr,
        &format!("POST /api/goal HTTP/1.1\r\n{host}{evil}Content-Type: text/plain\r\n"),
        goal,
    );
    assert_eq!(
        (code, code_of(&body).as_str()),
        (415, "unsupported_media_type"),
        "{body}"
    );
    // With the JSON type (a browser would preflight it) the Origin is refused.
    for origin in [evil, "Origin: null\r\n"] {
        let (code, body) = raw(
            addr,
            &format!("POST /api/goal HTTP/1.1\r\n{host}{origin}Content-Type: application/json\r\n"),
            goal,
        );
        assert_eq!(
            (code, code_of(&body).as_str()),
            (403, "forbidden_origin"),
            "{body}"
        );
    }
    let after = state(addr);
    assert_eq!(after["mode"], before["mode"], "{after}");
    assert!(after["goal_m"].is_null(), "the arm got a goal: {after}");
    // An e-stop the page tries to clear stays latched.
    assert_eq!(http(addr, "POST", "/api/estop", None).0, 200);
    let (code, body) = raw(
        addr,
        &format!("POST /api/reset HTTP/1.1\r\n{host}{evil}"),
        "",
    );
    assert_eq!(
        (code, code_of(&body).as_str()),
        (403, "forbidden_origin"),
        "{body}"
    );
    assert_eq!(state(addr)["mode"], "estop");
    // The server's own origin (the console) may, holding the lease.
    let own = format!("Origin: http://{addr}\r\n");
    let json = "Content-Type: application/json\r\n";
    let (code, body) = raw(
        addr,
        &format!("POST /api/lease HTTP/1.1\r\n{host}{own}{json}"),
        r#"{"client":"console"}"#,
    );
    assert_eq!(code, 200, "{body}");
    let lease: Value = serde_json::from_str(&body).unwrap();
    let lease = format!(
        "X-Pneumarm-Lease: {}\r\n",
        lease["lease_id"].as_str().unwrap()
    );
    // The page can neither take the operator's lease nor return it.
    for head in [
        format!("POST /api/lease/take HTTP/1.1\r\n{host}{evil}{json}"),
        format!("POST /api/lease HTTP/1.1\r\n{host}{evil}{json}"),
    ] {
        let (code, body) = raw(addr, &head, r#"{"client":"evil"}"#);
        assert_eq!(
            (code, code_of(&body).as_str()),
            (403, "forbidden_origin"),
            "{head}: {body}"
        );
    }
    let (code, body) = raw(
        addr,
        &format!("DELETE /api/lease HTTP/1.1\r\n{host}{evil}{lease}"),
        "",
    );
    assert_eq!(
        (code, code_of(&body).as_str()),
        (403, "forbidden_origin"),
        "{body}"
    );
    assert_eq!(state(addr)["lease_holder"], "console");
    let (code, body) = raw(
        addr,
        &format!("POST /api/reset HTTP/1.1\r\n{host}{own}{lease}"),
        "",
    );
    assert_eq!(code, 200, "{body}");
}

/// `POST path` with `body` as a script would send it, with the lease `lease` if given.
fn post_as(addr: SocketAddr, path: &str, body: &str, lease: Option<&str>) -> (u16, Value) {
    let header = lease.map_or_else(String::new, |l| format!("X-Pneumarm-Lease: {l}\r\n"));
    let (code, body) = http_with(addr, "POST", path, Some(body), &header);
    (code, serde_json::from_str(&body).unwrap_or(Value::Null))
}

/// One piece: one story on one server, each step starting from the lease the step before left
/// (alice's, bob's after the take-over, none once it went stale, carol's under a planned move);
/// split, each part would first replay the steps before it.
#[test]
fn two_operators_one_commands_the_other_is_told_who() {
    use pneumarm_tests::ws::{connect, next_of, send, take_lease};
    let (_srv, addr) = serve_capturing(&["--plant", "ideal"]);
    let t = Duration::from_secs(5);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        // A watcher sees every change.
        let mut watcher = connect(&format!("ws://{addr}/ws")).await;
        next_of(&mut watcher, "hello", t).await;
        let lease_event = |ev: &Value| {
            (
                ev["holder"].as_str().map(str::to_owned),
                ev["previous"].as_str().map(str::to_owned),
                ev["reason"].as_str().unwrap_or_default().to_owned(),
            )
        };
        let s = |x: &str| Some(x.to_owned());

        let (code, a) = post_as(addr, "/api/lease", r#"{"client":"alice"}"#, None);
        assert_eq!(code, 200, "{a}");
        let alice = a["lease_id"].as_str().unwrap().to_owned();
        let ev = next_lease(&mut watcher, t).await;
        assert_eq!(
            lease_event(&ev),
            (s("alice"), None, "acquired".into()),
            "{ev}"
        );

        // Bob is refused the lease and told who holds it; his goal without it is refused.
        let (code, b) = post_as(addr, "/api/lease", r#"{"client":"bob"}"#, None);
        assert_eq!(
            (code, b["error"]["code"].as_str()),
            (409, Some("lease_held")),
            "{b}"
        );
        assert_eq!(b["error"]["lease"]["holder"], "alice", "{b}");
        let goal = r#"{"x_m":0.1,"y_m":0.5}"#;
        let (code, v) = post_as(addr, "/api/goal", goal, None);
        assert_eq!(
            (code, v["error"]["code"].as_str()),
            (409, Some("lease_required"))
        );
        // Bob's WebSocket goals and resets are refused as well.
        let mut bob_ws = connect(&format!("ws://{addr}/ws")).await;
        send(
            &mut bob_ws,
            serde_json::json!({"type":"lease_acquire","client":"bob","id":1}),
        )
        .await;
        let e = next_of(&mut bob_ws, "error", t).await;
        assert_eq!(
            (e["code"].as_str(), e["id"].as_u64()),
            (Some("lease_held"), Some(1))
        );
        send(
            &mut bob_ws,
            serde_json::json!({"type":"teleop_goal","x_m":0.1,"y_m":0.5,"id":2}),
        )
        .await;
        assert_eq!(
            next_of(&mut bob_ws, "error", t).await["code"],
            "lease_required"
        );
        assert!(state(addr)["goal_m"].is_null(), "bob moved the arm");
        // Alice commands.
        let (code, v) = post_as(addr, "/api/goal", goal, Some(&alice));
        assert_eq!(code, 202, "{v}");

        // Bob takes it over his WebSocket: the event names both; alice's id is dead.
        take_lease(&mut bob_ws, "bob", 3).await;
        let ev = next_lease(&mut watcher, t).await;
        assert_eq!(
            lease_event(&ev),
            (s("bob"), s("alice"), "taken".into()),
            "{ev}"
        );
        let (code, v) = post_as(addr, "/api/goal", goal, Some(&alice));
        assert_eq!(
            (code, v["error"]["code"].as_str()),
            (409, Some("lease_required")),
            "{v}"
        );
        assert_eq!(state(addr)["lease_holder"], "bob");

        // Bob streams teleop, then goes quiet: the arm holds, then the lease goes stale.
        let (ok, st) = wait_state(addr, 20.0, |s| s["mode"] == "holding");
        assert!(ok, "alice's goal ends: {st}");
        for k in 0..20 {
            let x = 0.1 + 0.001 * f64::from(k);
            send(
                &mut bob_ws,
                serde_json::json!({"type":"teleop_goal","x_m":x,"y_m":0.5}),
            )
            .await;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert_eq!(state(addr)["mode"], "teleop");
        let quiet = Instant::now();
        let ev = next_lease(&mut watcher, t).await;
        assert_eq!(lease_event(&ev), (None, s("bob"), "expired".into()), "{ev}");
        assert!(
            quiet.elapsed() >= Duration::from_millis(1500),
            "{:?}",
            quiet.elapsed()
        );
        let st = state(addr);
        assert_eq!(
            (st["mode"].as_str(), &st["lease_holder"]),
            (Some("holding"), &Value::Null),
            "{st}"
        );
        send(
            &mut bob_ws,
            serde_json::json!({"type":"teleop_goal","x_m":0.1,"y_m":0.5,"id":4}),
        )
        .await;
        assert_eq!(
            next_of(&mut bob_ws, "error", t).await["code"],
            "lease_required"
        );

        // A planned move outlives its lease: it runs to its end.
        let (code, c) = post_as(addr, "/api/lease", r#"{"client":"carol"}"#, None);
        assert_eq!(code, 200, "{c}");
        let carol = c["lease_id"].as_str().unwrap().to_owned();
        let (code, v) = post_as(
            addr,
            "/api/joints",
            r#"{"q_rad":[0.2,0.2,0.2,0.2,0.2,0.2],"duration_s":4}"#,
            Some(&carol),
        );
        assert_eq!(code, 202, "{v}");
        let ev = next_lease(&mut watcher, t).await;
        assert_eq!(ev["reason"], "acquired");
        let ev = next_lease(&mut watcher, t).await;
        assert_eq!(
            lease_event(&ev),
            (None, s("carol"), "expired".into()),
            "{ev}"
        );
        assert_eq!(
            state(addr)["mode"],
            "moving",
            "the move goes on without its lease"
        );
        let (ok, st) = wait_state(addr, 10.0, |s| s["mode"] == "holding");
        assert!(ok, "{st}");
        for (q, want) in st["q_ref_rad"].as_array().unwrap().iter().zip([0.2; 6]) {
            assert!((q.as_f64().unwrap() - want).abs() < 1e-6, "ended at {st}");
        }
    });
}

/// The next `lease` event on `ws`.
async fn next_lease(ws: &mut pneumarm_tests::ws::TcpWs, within: Duration) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let ev = pneumarm_tests::ws::next_of(ws, "event", left).await;
        if ev["kind"] == "lease" {
            return ev;
        }
    }
}

/// The WebSocket message `v` refused with `code` for message id `id`: the one error shape.
fn assert_ws_refusal(v: &Value, code: &str, id: u64) {
    assert_eq!(v["type"], "error", "{v}");
    assert_eq!(v["code"], code, "{v}");
    assert_eq!(v["id"], id, "{v}");
    assert!(v["message"].as_str().is_some_and(|m| !m.is_empty()), "{v}");
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys.len(), 4, "only type, code, message and id: {v}");
}

#[test]
fn a_token_in_the_url_authorizes_nothing_and_only_the_auth_message_does() {
    use pneumarm_tests::ws::{connect, next_of, send, take_lease};
    const TOKEN: &str = "9f3c2a7be1d04c58a6b7e2f190d3c4aa";
    let (srv, addr) = serve_capturing(&["--plant", "ideal", "--token", TOKEN]);
    // Where to open the console: the token in the fragment, which never reaches the server.
    let console_url = srv
        .lines
        .recv_timeout(Duration::from_secs(5))
        .expect("the console's URL after the address");
    assert_eq!(
        console_url,
        format!("the console: http://{addr}/#token={TOKEN}")
    );
    let t = Duration::from_secs(5);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        // The upgrade is accepted, as a watcher: the query is ignored.
        let mut ws = connect(&format!("ws://{addr}/ws?token={TOKEN}")).await;
        assert_eq!(next_of(&mut ws, "hello", t).await["token_required"], true);
        send(&mut ws, serde_json::json!({"type":"reset","id":1})).await;
        assert_ws_refusal(&next_of(&mut ws, "error", t).await, "unauthorized", 1);
        send(
            &mut ws,
            serde_json::json!({"type":"lease_take","client":"url","id":2}),
        )
        .await;
        assert_ws_refusal(&next_of(&mut ws, "error", t).await, "unauthorized", 2);
        // A wrong token: the one error shape, and the connection stays a watcher.
        let wrong = format!("{}0", &TOKEN[..31]);
        send(
            &mut ws,
            serde_json::json!({"type":"auth","token":wrong,"id":3}),
        )
        .await;
        assert_ws_refusal(&next_of(&mut ws, "error", t).await, "unauthorized", 3);
        send(&mut ws, serde_json::json!({"type":"estop","id":4})).await;
        assert_ws_refusal(&next_of(&mut ws, "error", t).await, "unauthorized", 4);
        // The right one: acked, and commands count from then on.
        send(
            &mut ws,
            serde_json::json!({"type":"auth","token":TOKEN,"id":5}),
        )
        .await;
        let ack = next_of(&mut ws, "ack", t).await;
        assert_eq!(ack["id"], 5, "{ack}");
        take_lease(&mut ws, "operator", 6).await;
        send(&mut ws, serde_json::json!({"type":"estop","id":7})).await;
        assert_eq!(next_of(&mut ws, "ack", t).await["id"], 7);
        send(&mut ws, serde_json::json!({"type":"reset","id":8})).await;
        assert_eq!(next_of(&mut ws, "ack", t).await["id"], 8);
    });
    // REST takes the header only: a token in the query is not one.
    let (code, body) = http_with(addr, "POST", &format!("/api/stop?token={TOKEN}"), None, "");
    assert_eq!(
        (code, code_of(&body)),
        (401, "unauthorized".into()),
        "{body}"
    );
    let bearer = format!("Authorization: Bearer {TOKEN}\r\n");
    assert_eq!(http_with(addr, "POST", "/api/stop", None, &bearer).0, 200);
    // Nothing the server logged holds the token.
    let log = srv.stderr.as_ref().unwrap().lock().unwrap().clone();
    assert!(log.contains("serving"), "the info log was captured: {log}");
    assert!(!log.contains(TOKEN), "the token is in the log: {log}");
}

#[test]
fn a_foreign_origin_cannot_open_the_websocket() {
    let (_srv, addr) = serve_capturing(&["--plant", "ideal"]);
    let upgrade = |origin: &str| {
        let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let req = format!(
            "GET /ws HTTP/1.1\r\nHost: {addr}\r\n{origin}Connection: Upgrade\r\n\
             Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
        );
        s.write_all(req.as_bytes()).unwrap();
        let mut buf = [0u8; 512];
        let n = s.read(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    for origin in ["Origin: http://evil.example\r\n", "Origin: null\r\n"] {
        let head = upgrade(origin);
        assert!(head.starts_with("HTTP/1.1 403"), "{origin}: {head}");
        assert!(head.contains("forbidden_origin"), "{head}");
    }
    // The console's own origin, and a script without one, are let in.
    for origin in [format!("Origin: http://{addr}\r\n"), String::new()] {
        let head = upgrade(&origin);
        assert!(head.starts_with("HTTP/1.1 101"), "{origin}: {head}");
    }
}

#[test]
fn a_rebinding_host_is_refused_on_every_route() {
    let (_srv, addr) = serve_capturing(&["--plant", "ideal"]);
    for path in [
        "/",
        "/api/state",
        "/api/health",
        "/api/openapi.json",
        "/ws",
        "/foxglove",
    ] {
        let (code, body) = raw(
            addr,
            &format!(
                "GET {path} HTTP/1.1\r\nHost: attacker.example:{}\r\n",
                addr.port()
            ),
            "",
        );
        assert_eq!(
            (code, code_of(&body).as_str()),
            (421, "forbidden_host"),
            "{path}: {body}"
        );
    }
    let (code, body) = raw(
        addr,
        "POST /api/estop HTTP/1.1\r\nHost: attacker.example\r\n",
        "",
    );
    assert_eq!(code, 421, "{body}");
    assert_ne!(state(addr)["mode"], "estop");
}

/// Opens a connection and sends the start of a request head, never its end.
fn slow_header(addr: SocketAddr) -> TcpStream {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
    s.write_all(b"POST /api/goal HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        .unwrap();
    s
}

#[test]
fn slow_header_connections_neither_keep_the_e_stop_out_nor_stay_open() {
    const MAX: usize = 40;
    let cfg = config_with_max_connections(MAX);
    let (_srv, addr) = serve_capturing(&["--plant", "ideal", "--config", cfg.to_str().unwrap()]);
    let t0 = Instant::now();
    let mut slow: Vec<TcpStream> = (0..MAX).map(|_| slow_header(addr)).collect();
    // Accepted in order: the next connection is beyond the cap and answers only stop/e-stop.
    let (code, body) = http(addr, "GET", "/api/state", None);
    assert_eq!(
        (code, code_of(&body).as_str()),
        (503, "too_many_connections"),
        "{body}"
    );
    let sent = Instant::now();
    let (code, body) = http(addr, "POST", "/api/estop", None);
    let estop_ms = sent.elapsed().as_secs_f64() * 1e3;
    assert_eq!(code, 200, "{body}");
    eprintln!(
        "e-stop answered {estop_ms:.1} ms after {MAX} slow-header connections filled the cap"
    );
    // Every slow connection is closed by the server's header timeout (5 s).
    for s in &mut slow {
        s.set_read_timeout(Some(Duration::from_secs(15))).unwrap();
        let mut buf = [0u8; 256];
        let n = s.read(&mut buf).unwrap_or(0);
        assert_eq!(
            n,
            0,
            "a slow connection got {:?}",
            String::from_utf8_lossy(&buf[..n])
        );
    }
    let closed_s = t0.elapsed().as_secs_f64();
    assert!(
        closed_s >= 4.0,
        "closed after {closed_s:.1} s, before the 5 s header timeout"
    );
    eprintln!("{MAX} slow-header connections closed by {closed_s:.1} s");
    // The cap is free again.
    assert_eq!(state(addr)["mode"], "estop");
    let _ = std::fs::remove_file(cfg);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_websocket_message_is_refused_from_its_header() {
    use futures_util::StreamExt;
    use tokio::io::AsyncWriteExt;
    use tokio_tungstenite::tungstenite::Message;
    let (srv, addr) = serve_capturing(&["--plant", "ideal"]);
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let rss0 = rss_kib(&srv);
    // A masked text frame that claims 60 MB, then its first KiB: what a 60 MB message starts as.
    let claimed: u64 = 60_000_000;
    let mut frame = vec![0x81, 0x80 | 127];
    frame.extend_from_slice(&claimed.to_be_bytes());
    frame.extend_from_slice(&[1, 2, 3, 4]);
    frame.extend_from_slice(&[b'x'; 1024]);
    let tcp = match ws.get_mut() {
        tokio_tungstenite::MaybeTlsStream::Plain(t) => t,
        _ => unreachable!("a ws:// connection is plain TCP"),
    };
    tcp.write_all(&frame).await.unwrap();
    tcp.flush().await.unwrap();
    let close = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(msg) = ws.next().await {
            match msg {
                Ok(Message::Close(c)) => return c.map(|c| u16::from(c.code)),
                Ok(_) => continue,
                Err(_) => return None,
            }
        }
        None
    })
    .await
    .expect("the server closed the connection");
    assert_eq!(close, Some(1009), "close code");
    let grown_kib = rss_kib(&srv).saturating_sub(rss0);
    eprintln!("server memory after a 60 MB frame header: +{grown_kib} KiB");
    assert!(grown_kib < 8 * 1024, "the server grew {grown_kib} KiB");
    // Others are unaffected.
    assert_eq!(http(addr, "GET", "/api/health", None).0, 200);
}

#[test]
fn parallel_history_queries_are_bounded() {
    let (srv, addr) = serve_capturing(&["--plant", "ideal"]);
    let (ok, _) = wait_state(addr, 10.0, |s| s["time_s"].as_f64().unwrap_or(0.0) > 1.0);
    assert!(ok);
    // 60 s at the loop rate: refused before anything is built.
    let cfg: Value = serde_json::from_str(&http(addr, "GET", "/api/config", None).1).unwrap();
    let rate = cfg["control"]["rate_hz"].as_f64().unwrap();
    let (code, body) = http(
        addr,
        "GET",
        &format!("/api/history?seconds=60&rate_hz={rate}"),
        None,
    );
    assert_eq!((code, code_of(&body).as_str()), (422, "invalid"), "{body}");
    // 20 at once of a whole minute: each is 200 or 503 `history_busy` (at most 4 are built at a
    // time), and the server's memory stays put.
    let rss0 = rss_kib(&srv);
    let answers: Vec<(u16, String)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..20)
            .map(|_| s.spawn(|| http(addr, "GET", "/api/history?seconds=60&rate_hz=50", None)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let grown_kib = rss_kib(&srv).saturating_sub(rss0);
    for (code, body) in &answers {
        assert!(
            *code == 200 || (*code == 503 && code_of(body) == "history_busy"),
            "{code}: {body}"
        );
    }
    assert!(answers.iter().any(|(c, _)| *c == 200));
    eprintln!("20 parallel history queries: server memory +{grown_kib} KiB");
    assert!(grown_kib < 64 * 1024, "grew {grown_kib} KiB");
}

#[test]
fn sigterm_makes_the_valves_safe_first_while_a_client_holds_a_half_sent_request() {
    let mut cmd = pneumarm(&["serve", "--addr", "127.0.0.1:0"]);
    cmd.env("RUST_LOG", "info");
    let mut srv = spawn_capturing(cmd);
    let addr = pneumarm_tests::listening_addr(&srv);
    let (ok, _) = wait_state(addr, 20.0, |s| s["mode"] == "idle");
    assert!(ok);
    // Moving, with a client that has sent half a request and waits.
    let (code, body) = http(
        addr,
        "POST",
        "/api/joints",
        Some(r#"{"q_rad":[0.3,0.3,0.3,0.3,0.3,0.3],"duration_s":5}"#),
    );
    assert_eq!(code, 202, "{body}");
    let mut half = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
    half.write_all(b"POST /api/goal HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"x_m\":")
        .unwrap();
    let (ok, _) = wait_state(addr, 5.0, |s| s["mode"] == "moving");
    assert!(ok);
    let pid = rustix::process::Pid::from_raw(i32::try_from(srv.child.id()).unwrap()).unwrap();
    let signalled = seconds_of_day(std::time::SystemTime::now());
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let status = pneumarm_tests::wait_exit(&mut srv, Duration::from_secs(6));
    assert!(status.success(), "{status}");
    // The half-open client is still connected: the server left without waiting for it.
    drop(half);
    std::thread::sleep(Duration::from_millis(100));
    let log = srv.stderr.as_ref().unwrap().lock().unwrap().clone();
    let at = |what: &str| {
        log.find(what)
            .unwrap_or_else(|| panic!("no `{what}` in {log}"))
    };
    let (signal, safe, drain) = (
        at("SIGTERM: valves to the safe state"),
        at("SIGTERM: valves in the safe state"),
        at("SIGTERM: draining connections"),
    );
    assert!(signal < safe && safe < drain, "{log}");
    // How long after the signal the valves were safe, by the log's own UTC timestamps (the
    // target is 50 ms; a figure, not a timed assertion: docs/results.md).
    let since = |what: &str| {
        let t = logged_seconds_of_day(&log, what);
        (t - signalled).rem_euclid(86_400.0) * 1e3
    };
    let (heard_ms, after_ms) = (
        since("SIGTERM: valves to the safe state"),
        since("SIGTERM: valves in the safe state"),
    );
    eprintln!(
        "figure: valves in the safe state {after_ms:.1} ms after SIGTERM was sent (the signal \
         handled at {heard_ms:.1} ms)"
    );
    assert!(after_ms < 2_000.0, "{after_ms} ms: {log}");
}

/// Seconds since midnight UTC of `t`.
fn seconds_of_day(t: std::time::SystemTime) -> f64 {
    let unix = t.duration_since(std::time::UNIX_EPOCH).unwrap();
    (unix.as_secs() % 86_400) as f64 + f64::from(unix.subsec_nanos()) * 1e-9
}

/// Seconds since midnight UTC of the log line holding `what` (its RFC 3339 timestamp, with
/// or without colour codes around it).
fn logged_seconds_of_day(log: &str, what: &str) -> f64 {
    let line = log
        .lines()
        .find(|l| l.contains(what))
        .unwrap_or_else(|| panic!("no `{what}` in {log}"));
    let at = line
        .find('T')
        .unwrap_or_else(|| panic!("no timestamp in {line}"));
    let hms: Vec<f64> = line[at + 1..]
        .split(['Z', ' ', '\u{1b}'])
        .next()
        .unwrap_or_default()
        .split(':')
        .map(|x| x.parse().unwrap_or_else(|e| panic!("{x} in {line}: {e}")))
        .collect();
    assert_eq!(hms.len(), 3, "{line}");
    hms[0] * 3600.0 + hms[1] * 60.0 + hms[2]
}
