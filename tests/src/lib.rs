//! The system tests' client side: they start the real `pneumarm` binary and talk to it as a user's
//! script would. Free loopback ports, child processes that die with the test, the server's address
//! from its first stdout line, a tiny HTTP/1.1 client (std only), waiting for a state or a mode,
//! WebSocket clients ([`ws`]) and the pinned Python peers of the test venv. The server crate's
//! in-process tests use the same helpers.
//!
//! The binary is `target/<profile>/pneumarm` beside the test binary (`cargo test --workspace`
//! builds it first) or `$PNEUMARM_BIN`.
#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers: a panic is the failure

pub mod ws;

use std::future::Future;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

/// A free loopback UDP port (bound and released; the OS does not hand it out again at once).
pub fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child process killed when dropped, with its stdout lines on a channel.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// Its stdout, line by line.
    pub lines: mpsc::Receiver<String>,
    /// Its stderr so far, when captured ([`spawn_capturing`]); else it goes to the test's.
    pub stderr: Option<Arc<Mutex<String>>>,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `cmd` with stdout piped into [`Proc::lines`] and stderr inherited.
pub fn spawn(cmd: Command) -> Proc {
    start(cmd, false)
}

/// Starts `cmd` with stdout piped into [`Proc::lines`] and stderr collected in [`Proc::stderr`].
pub fn spawn_capturing(cmd: Command) -> Proc {
    start(cmd, true)
}

fn start(mut cmd: Command, capture: bool) -> Proc {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(if capture {
            Stdio::piped()
        } else {
            Stdio::inherit()
        })
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().map(|mut err| {
        let log = Arc::new(Mutex::new(String::new()));
        let sink = log.clone();
        std::thread::Builder::new()
            .name("child-stderr".into())
            .spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = err.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    sink.lock()
                        .unwrap()
                        .push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            })
            .unwrap();
        log
    });
    let out = child.stdout.take().unwrap();
    let (tx, lines) = mpsc::channel();
    std::thread::Builder::new()
        .name("child-stdout".into())
        .spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        })
        .unwrap();
    Proc {
        child,
        lines,
        stderr,
    }
}

/// The Python of the venv scripts/setup.sh makes (or `PNEUMARM_PYTHON`), with the pinned test
/// peers (mcap, jsonschema, websockets); a missing venv fails the test, saying how to make it.
pub fn venv_python() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("PNEUMARM_PYTHON") {
        return p.into();
    }
    let venv =
        std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python"));
    assert!(
        venv.exists(),
        "no {} (run scripts/setup.sh)",
        venv.display()
    );
    venv
}

/// The venv's Python ([`venv_python`]) running the peer `name` in tests/recording/ (the MCAP reader
/// and the Foxglove client).
pub fn recording_peer(name: &str) -> Command {
    let mut c = Command::new(venv_python());
    c.arg(
        std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/recording")).join(name),
    );
    c
}

/// Path of the `pneumarm` binary: `$PNEUMARM_BIN` if set, else `target/<profile>/pneumarm` next to
/// this test binary.
pub fn pneumarm_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("PNEUMARM_BIN") {
        return PathBuf::from(p);
    }
    // target/<profile>/deps/<test-binary> → target/<profile>/pneumarm
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .map(PathBuf::from)
        .unwrap_or_default();
    dir.join("pneumarm")
}

/// The `pneumarm` binary with `args`.
pub fn pneumarm(args: &[&str]) -> Command {
    let bin = pneumarm_bin();
    assert!(
        bin.exists(),
        "no {} (build it: cargo build -p pneumarm-server, or set PNEUMARM_BIN)",
        bin.display()
    );
    let mut c = Command::new(bin);
    c.args(args);
    c
}

/// Starts `pneumarm serve` with `args` on 127.0.0.1:0 and returns it with its address.
pub fn serve(args: &[&str]) -> (Proc, SocketAddr) {
    serve_cmd(args, spawn)
}

/// [`serve`] with the server's info log captured in [`Proc::stderr`].
pub fn serve_capturing(args: &[&str]) -> (Proc, SocketAddr) {
    serve_cmd(args, |mut c| {
        c.env("RUST_LOG", "info");
        spawn_capturing(c)
    })
}

fn serve_cmd(args: &[&str], spawn: impl FnOnce(Command) -> Proc) -> (Proc, SocketAddr) {
    let mut all = vec!["serve", "--addr", "127.0.0.1:0"];
    all.extend_from_slice(args);
    let p = spawn(pneumarm(&all));
    let addr = listening_addr(&p);
    (p, addr)
}

/// The address a server prints on its first stdout line (`pneumarm listening on http://ADDR`).
pub fn listening_addr(p: &Proc) -> SocketAddr {
    let first = p
        .lines
        .recv_timeout(Duration::from_secs(20))
        .expect("the server printed its address");
    first
        .rsplit("http://")
        .next()
        .and_then(|a| a.trim().parse().ok())
        .unwrap_or_else(|| panic!("no address in `{first}`"))
}

/// Runs `cmd` to its end and returns its output; fails the test, with its stderr, if it failed.
pub fn run_ok(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// One HTTP/1.1 request; returns the status and the body. A motion or mode command
/// ([`needs_lease`]) carries the operator lease, taken for it by force as client `tests`
/// ([`take_lease`]) when the server grants it (else it goes without, and is refused as the
/// server refuses it).
pub fn http(addr: SocketAddr, method: &str, path: &str, body: Option<&str>) -> (u16, String) {
    let lease = needs_lease(method, path)
        .then(|| take_lease(addr, "tests"))
        .flatten();
    let header = lease.map_or_else(String::new, |id| format!("X-Pneumarm-Lease: {id}\r\n"));
    http_with(addr, method, path, body, &header)
}

/// [`http`] with `headers` (each line ending in `\r\n`) as they are, and no lease of its own.
pub fn http_with(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&str>,
    headers: &str,
) -> (u16, String) {
    let body = body.unwrap_or("");
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n{headers}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    raw_http(addr, &req)
}

/// Whether `method path` is a motion or mode command, which needs the operator lease
/// (docs/api.md, "The operator lease").
pub fn needs_lease(method: &str, path: &str) -> bool {
    let path = path.split('?').next().unwrap_or(path);
    matches!(
        (method, path),
        (
            "POST",
            "/api/goal" | "/api/joints" | "/api/reset" | "/api/replay"
        ) | ("PUT", "/api/controller" | "/api/payload")
            | ("POST" | "DELETE", "/api/recording")
    )
}

/// Takes the operator lease by force (`POST /api/lease/take`) as `client`: its id, or `None`
/// when the server refuses (no token, say).
pub fn take_lease(addr: SocketAddr, client: &str) -> Option<String> {
    let (status, body) = http_with(
        addr,
        "POST",
        "/api/lease/take",
        Some(&format!(r#"{{"client":"{client}"}}"#)),
        "",
    );
    if status != 200 {
        return None;
    }
    let v: serde_json::Value = serde_json::from_str(&body).ok()?;
    v["lease_id"].as_str().map(str::to_owned)
}

/// Sends `request` as it is on a new connection and reads the answer to the end (the request
/// should say `Connection: close`); returns the status (0 if none) and the body.
pub fn raw_http(addr: SocketAddr, request: &str) -> (u16, String) {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let status = resp
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = resp
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, dechunk(&body))
}

/// Waits for `p` to exit; panics if it runs longer than `within`.
pub fn wait_exit(p: &mut Proc, within: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = p.child.try_wait().unwrap() {
            return st;
        }
        assert!(t0.elapsed() < within, "still running after {within:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn dechunk(body: &str) -> String {
    // axum answers with Content-Length; handle chunked too, to be safe.
    if !body.contains("\r\n") {
        return body.to_string();
    }
    let mut out = String::new();
    let mut rest = body;
    while let Some((size, tail)) = rest.split_once("\r\n") {
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            return body.to_string();
        };
        if n == 0 || tail.len() < n {
            break;
        }
        out.push_str(&tail[..n]);
        rest = tail[n..].trim_start_matches("\r\n");
    }
    out
}

/// Polls `GET /api/state` until `ok` holds for the JSON, or `secs` pass; returns the last state.
pub fn wait_state(
    addr: SocketAddr,
    secs: f64,
    ok: impl Fn(&serde_json::Value) -> bool,
) -> (bool, serde_json::Value) {
    let t0 = Instant::now();
    let mut last = serde_json::Value::Null;
    while t0.elapsed().as_secs_f64() < secs {
        let (code, body) = http(addr, "GET", "/api/state", None);
        if code == 200
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&body)
        {
            if ok(&v) {
                return (true, v);
            }
            last = v;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (false, last)
}

/// Polls `state()` until its `mode` is `mode` and returns that state; panics after `within`.
pub async fn wait_mode<F, Fut>(mut state: F, mode: &str, within: Duration) -> serde_json::Value
where
    F: FnMut() -> Fut,
    Fut: Future<Output = serde_json::Value>,
{
    let t0 = Instant::now();
    loop {
        let st = state().await;
        if st["mode"] == mode {
            return st;
        }
        assert!(
            t0.elapsed() < within,
            "mode {} after {within:?}, wanted {mode}",
            st["mode"]
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
