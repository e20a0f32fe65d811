//! MCAP recordings end to end: the real binary records a scripted run (REST and WebSocket
//! commands, accepted and refused), and the mcap library's Python stream reader
//! (tests/recording/check_recording.py, venv of scripts/setup.sh) reads it independently: every
//! cycle once, events without a gap in `seq`, every message valid against its channel's JSON
//! Schema, the commands with their outcomes, the summary. A recording cut by SIGKILL reads up to
//! its last whole chunk. Bad input: a missing directory, an existing file, a second start.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Proc, http, pneumarm, spawn, wait_state};
use serde_json::{Value, json};

fn script(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/recording")).join(name)
}

/// What check_recording.py says about `file`.
fn check(file: &Path) -> Value {
    let out = Command::new(common::venv_python())
        .arg(script("check_recording.py"))
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_recording.py {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A fresh, empty directory for one test.
fn fresh_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("recording_{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `pneumarm serve --plant ideal` with `args`, its working directory `dir` (so the default
/// `[recording] dir`, `recordings`, lies inside it).
fn serve_in(dir: &Path, args: &[&str]) -> (Proc, SocketAddr) {
    let mut all = vec!["serve", "--addr", "127.0.0.1:0", "--plant", "ideal"];
    all.extend_from_slice(args);
    let mut cmd = pneumarm(&all);
    cmd.current_dir(dir);
    let p = spawn(cmd);
    let addr = common::listening_addr(&p);
    (p, addr)
}

fn json_of(body: &str) -> Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"))
}

fn post(addr: SocketAddr, path: &str, body: Value) -> (u16, Value) {
    let (code, b) = http(addr, "POST", path, Some(&body.to_string()));
    (code, json_of(&b))
}

fn cycle(addr: SocketAddr) -> u64 {
    let (_, b) = http(addr, "GET", "/api/state", None);
    json_of(&b)["cycle"].as_u64().unwrap()
}

/// Waits until the loop has run `n` more cycles.
fn run_cycles(addr: SocketAddr, n: u64) {
    let from = cycle(addr);
    let (ok, st) = wait_state(addr, 30.0, |s| s["cycle"].as_u64() >= Some(from + n));
    assert!(ok, "the loop did not run {n} cycles: {st}");
}

#[test]
fn a_scripted_run_is_recorded_whole_and_reads_back_valid() {
    let dir = fresh_dir("scripted");
    let (_p, addr) = serve_in(&dir, &[]);
    let (code, st) = post(addr, "/api/recording", json!({"name": "run"}));
    assert_eq!(code, 200, "{st}");
    assert_eq!(st["active"], true);
    assert!(
        st["path"]
            .as_str()
            .unwrap()
            .ends_with("recordings/run.mcap"),
        "{st}"
    );
    let (code, again) = post(addr, "/api/recording", json!({}));
    assert_eq!(
        (code, again["error"]["code"].as_str()),
        (409, Some("recording_active"))
    );

    // The script: accepted and refused commands over REST and the WebSocket.
    let (code, _) = post(addr, "/api/goal", json!({"x_m": 0.1, "y_m": 0.5}));
    assert_eq!(code, 202);
    let (code, _) = post(addr, "/api/joints", json!({"q_rad": [0.0]}));
    assert_eq!(code, 422);
    run_cycles(addr, 200);
    tokio::runtime::Runtime::new().unwrap().block_on(async {
        let mut ws = common::ws::connect(&format!("ws://{addr}/ws")).await;
        common::ws::send(&mut ws, json!({"type": "stop", "id": 7})).await;
        let ack = common::ws::next_of(&mut ws, "ack", Duration::from_secs(10)).await;
        assert_eq!(ack["id"], 7);
        common::ws::send(
            &mut ws,
            json!({"type": "goal", "x_m": 0.1, "y_m": 0.5, "id": 8}),
        )
        .await;
        let refused = common::ws::next_of(&mut ws, "error", Duration::from_secs(10)).await;
        assert_eq!(refused["code"], "latched");
    });
    let (code, _) = post(addr, "/api/reset", json!(null));
    assert_eq!(code, 200);
    run_cycles(addr, 200);

    let (code, b) = http(addr, "DELETE", "/api/recording", None);
    let done = json_of(&b);
    assert_eq!(code, 200, "{done}");
    assert_eq!(done["active"], false);
    assert_eq!(done["dropped"], 0);
    let (code, b) = http(addr, "DELETE", "/api/recording", None);
    assert_eq!(
        (code, json_of(&b)["error"]["code"].clone()),
        (409, json!("not_recording"))
    );
    // Never overwriting, names only inside the directory.
    let (code, b) = post(addr, "/api/recording", json!({"name": "run.mcap"}));
    assert_eq!(
        (code, b["error"]["code"].clone()),
        (409, json!("file_exists"))
    );
    let (code, b) = post(addr, "/api/recording", json!({"name": "../escape"}));
    assert_eq!((code, b["error"]["code"].clone()), (422, json!("invalid")));

    let r = check(&dir.join("recordings/run.mcap"));
    let states = r["counts"]["/pneumarm/state"].as_u64().unwrap();
    let (first, last) = (
        r["first_cycle"].as_u64().unwrap(),
        r["last_cycle"].as_u64().unwrap(),
    );
    assert_eq!(states, last - first + 1, "every cycle once: {r}");
    assert!(states >= 400, "{r}");
    assert_eq!(r["cycle_gaps"], 0, "{r}");
    assert_eq!(r["event_gaps"], 0, "{r}");
    assert_eq!(r["schema_error_count"], 0, "{r}");
    assert_eq!(r["counts"]["/pneumarm/config"], 1, "{r}");
    assert_eq!(
        (r["footer"].clone(), r["truncated"].clone()),
        (json!(true), json!(false))
    );
    assert_eq!(r["metadata"]["dropped"], "0");
    assert_eq!(
        done["messages"].as_u64(),
        Some(
            r["counts"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_u64().unwrap())
                .sum()
        ),
        "the status counts what the file holds: {r}"
    );
    let commands: Vec<(String, String, bool, Value)> = r["commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["source"].as_str().unwrap().chars().take(2).collect(),
                c["command"].as_str().unwrap().to_owned(),
                c["accepted"].as_bool().unwrap(),
                c["code"].clone(),
            )
        })
        .collect();
    let want = [
        (
            "re",
            "POST /api/recording",
            false,
            json!("recording_active"),
        ),
        ("re", "POST /api/goal", true, Value::Null),
        ("re", "POST /api/joints", false, json!("invalid")),
        ("ws", "stop", true, Value::Null),
        ("ws", "goal", false, json!("latched")),
        ("re", "POST /api/reset", true, Value::Null),
    ]
    .map(|(s, c, a, code)| (s.to_owned(), c.to_owned(), a, code));
    // The DELETE that stops the recording is answered after its last message.
    assert_eq!(commands, want, "{r}");
}

#[test]
fn a_recording_cut_by_sigkill_reads_up_to_its_last_chunk() {
    let dir = fresh_dir("sigkill");
    let (mut p, addr) = serve_in(&dir, &["--record", "cut.mcap"]);
    run_cycles(addr, 1500);
    let at_kill = cycle(addr);
    let rate_hz = 500;
    p.child.kill().unwrap(); // SIGKILL
    p.child.wait().unwrap();
    let r = check(&dir.join("cut.mcap"));
    assert_eq!(r["footer"], false, "{r}");
    assert_eq!(r["cycle_gaps"], 0, "{r}");
    assert_eq!(r["schema_error_count"], 0, "{r}");
    let last = r["last_cycle"].as_u64().unwrap();
    assert!(
        last + rate_hz >= at_kill,
        "at most 1 s lost: last recorded cycle {last}, {at_kill} when killed: {r}"
    );
}

#[test]
fn bad_recording_paths_are_refused_with_exit_2_naming_the_file() {
    let dir = fresh_dir("bad");
    std::fs::write(dir.join("taken.mcap"), b"not mine").unwrap();
    for (path, says) in [
        (dir.join("missing/x.mcap"), "does not exist"),
        (dir.join("taken.mcap"), "exists"),
    ] {
        let t0 = Instant::now();
        let out = pneumarm(&[
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--plant",
            "ideal",
            "--record",
        ])
        .arg(&path)
        .output()
        .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&path.display().to_string()) && err.contains(says),
            "{err}"
        );
        assert!(t0.elapsed() < Duration::from_secs(30));
    }
    assert_eq!(std::fs::read(dir.join("taken.mcap")).unwrap(), b"not mine");
}

/// Records about `cycles` cycles through the REST API into `dir/recordings/NAME.mcap`.
fn record_some(dir: &Path, name: &str, cycles: u64) -> PathBuf {
    let (_p, addr) = serve_in(dir, &[]);
    assert_eq!(post(addr, "/api/recording", json!({"name": name})).0, 200);
    assert_eq!(
        post(addr, "/api/goal", json!({"x_m": 0.1, "y_m": 0.5})).0,
        202
    );
    run_cycles(addr, cycles);
    assert_eq!(http(addr, "DELETE", "/api/recording", None).0, 200);
    dir.join(format!("recordings/{name}.mcap"))
}

fn replay(file: &Path) -> (Proc, SocketAddr) {
    let mut cmd = pneumarm(&["replay", "--addr", "127.0.0.1:0"]);
    cmd.arg(file);
    let p = spawn(cmd);
    let first = p.lines.recv_timeout(Duration::from_secs(30)).unwrap();
    let addr = first
        .rsplit("http://")
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    (p, addr)
}

#[test]
fn replay_serves_the_recorded_states_and_refuses_arm_commands() {
    let dir = fresh_dir("replay");
    let file = record_some(&dir, "r", 400);
    let rec = pneumarm_server::record::read::Recording::load(&file).unwrap();
    let (_p, addr) = replay(&file);
    // Arm commands are refused; planning still answers.
    let (code, b) = post(addr, "/api/goal", json!({"x_m": 0.1, "y_m": 0.5}));
    assert_eq!((code, b["error"]["code"].clone()), (409, json!("replay")));
    let (code, b) = post(addr, "/api/stop", json!(null));
    assert_eq!((code, b["error"]["code"].clone()), (409, json!("replay")));
    let (code, b) = post(addr, "/api/recording", json!({}));
    assert_eq!((code, b["error"]["code"].clone()), (409, json!("replay")));
    assert_eq!(http(addr, "GET", "/api/ik?x_m=0.1&y_m=0.5", None).0, 200);
    // Paused at a recorded state's time, the server shows exactly that state.
    let t0 = rec.states[0].1.time_s;
    for k in [0, rec.states.len() / 2, rec.states.len() - 1] {
        let want = &rec.states[k].1;
        let (code, st) = post(addr, "/api/replay", json!({"action": "pause"}));
        assert_eq!(code, 200, "{st}");
        let (code, st) = post(
            addr,
            "/api/replay",
            json!({"action": "seek", "t_s": want.time_s - t0}),
        );
        assert_eq!((code, st["playing"].clone()), (200, json!(false)), "{st}");
        let (ok, got) = wait_state(addr, 10.0, |s| s["cycle"] == want.cycle);
        assert!(ok, "replay shows cycle {} not {}", got["cycle"], want.cycle);
        assert_eq!(got, serde_json::to_value(want).unwrap());
    }
    // Playing moves on through the recorded cycles.
    let (_, st) = post(addr, "/api/replay", json!({"action": "seek", "t_s": 0.0}));
    assert_eq!(st["t_s"], 0.0);
    let (code, st) = post(addr, "/api/replay", json!({"action": "play", "speed": 4.0}));
    assert_eq!((code, st["speed"].clone()), (200, json!(4.0)), "{st}");
    let mid = rec.states[rec.states.len() / 2].1.cycle;
    let (ok, got) = wait_state(addr, 20.0, |s| s["cycle"].as_u64() > Some(mid));
    assert!(ok, "{got}");
    let (code, b) = post(addr, "/api/replay", json!({"action": "seek", "t_s": 1e6}));
    assert_eq!((code, b["error"]["code"].clone()), (422, json!("invalid")));
}

#[test]
fn export_writes_every_state_as_a_row_and_bad_files_exit_2_naming_the_file() {
    let dir = fresh_dir("export");
    let file = record_some(&dir, "e", 200);
    let csv = dir.join("e.csv");
    let out = pneumarm(&["export"])
        .arg(&file)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = check(&file);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "log_time_ns",
        "cycle",
        "q_rad.0",
        "pressure_pa.0.1",
        "loop.period_p99_us",
    ] {
        assert!(header.contains(&col), "{col} missing: {header:?}");
    }
    assert_eq!(
        lines.count() as u64,
        r["counts"]["/pneumarm/state"].as_u64().unwrap()
    );

    // Not MCAP; MCAP without our channels.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file").unwrap();
    let other = dir.join("other.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&other).unwrap(),
        ))
        .unwrap();
        let ch = w
            .add_channel(0, "/elsewhere", "json", &Default::default())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 1,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.finish().unwrap();
    }
    for (f, says) in [
        (&junk, "not an MCAP file"),
        (&other, "has no /pneumarm/state"),
    ] {
        for cmd in [
            pneumarm(&["replay", "--addr", "127.0.0.1:0"]),
            pneumarm(&["export", "--csv", "/dev/null"]),
        ] {
            let mut cmd = cmd;
            let out = cmd.arg(f).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{err}");
            assert!(
                err.contains(&f.display().to_string()) && err.contains(says),
                "{err}"
            );
        }
    }
}
