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

use common::{Proc, http, listening_addr, pneumarm, recording_peer, run_ok, spawn, wait_state};
use serde_json::{Value, json};

/// What check_recording.py says about `file`.
fn check(file: &Path) -> Value {
    let out = run_ok(recording_peer("check_recording.py").arg(file));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A fresh, empty directory for one test.
fn fresh_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("recording_{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `pneumarm serve` on a free loopback port and the ideal plant.
const SERVE_IDEAL: [&str; 5] = ["serve", "--addr", "127.0.0.1:0", "--plant", "ideal"];

/// `pneumarm serve --plant ideal` with `args`, its working directory `dir` (so the default
/// `[recording] dir`, `recordings`, lies inside it).
fn serve_in(dir: &Path, args: &[&str]) -> (Proc, SocketAddr) {
    let mut all = SERVE_IDEAL.to_vec();
    all.extend_from_slice(args);
    let mut cmd = pneumarm(&all);
    cmd.current_dir(dir);
    started(cmd)
}

/// `cmd` (a server) started, with the address it listens on.
fn started(cmd: Command) -> (Proc, SocketAddr) {
    let p = spawn(cmd);
    let addr = listening_addr(&p);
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

/// One piece: one scripted run against one server (start a recording, move, stop, read the file
/// back), each step on the state the one before left.
#[test]
fn a_scripted_run_is_recorded_whole_and_reads_back_valid() {
    let dir = fresh_dir("scripted");
    let utc_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64
    };
    let (_p, addr) = serve_in(&dir, &[]);
    let recording_from_ns = utc_ns();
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
        common::ws::take_lease(&mut ws, "tests", 6).await;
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
    let recording_to_ns = utc_ns();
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
    // Log times are UTC ns: within the wall-clock time the recording ran.
    let (first_ns, last_ns) = (
        r["log_time_ns"][0].as_u64().unwrap(),
        r["log_time_ns"][1].as_u64().unwrap(),
    );
    assert!(
        recording_from_ns <= first_ns && last_ns <= recording_to_ns,
        "log times {first_ns}..{last_ns} outside {recording_from_ns}..{recording_to_ns}"
    );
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
    // Each REST motion or mode command is preceded by the test helper's lease take.
    let take = ("re", "POST /api/lease/take", true, Value::Null);
    let want = [
        take.clone(),
        (
            "re",
            "POST /api/recording",
            false,
            json!("recording_active"),
        ),
        take.clone(),
        ("re", "POST /api/goal", true, Value::Null),
        take.clone(),
        ("re", "POST /api/joints", false, json!("invalid")),
        ("ws", "lease_take", true, Value::Null),
        ("ws", "stop", true, Value::Null),
        ("ws", "goal", false, json!("latched")),
        take.clone(),
        ("re", "POST /api/reset", true, Value::Null),
        take,
    ]
    .map(|(s, c, a, code)| (s.to_owned(), c.to_owned(), a, code));
    // The DELETE that stops the recording is answered after its last message (its lease take
    // before it is recorded).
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
        let out = pneumarm(&SERVE_IDEAL)
            .arg("--record")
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
    started(cmd)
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
    // Paused at a recorded state's time, the server shows exactly that state, and already when
    // the seek answers: the first `GET /api/state` after it is the state sought.
    let t0 = rec.states[0].1.time_s;
    let (code, st) = post(addr, "/api/replay", json!({"action": "pause"}));
    assert_eq!(code, 200, "{st}");
    let n = rec.states.len();
    for k in [0, n / 2, n - 1]
        .into_iter()
        .chain((0..40).map(|j| (j * 7919) % n))
    {
        let want = &rec.states[k].1;
        let (code, st) = post(
            addr,
            "/api/replay",
            json!({"action": "seek", "t_s": want.time_s - t0}),
        );
        assert_eq!((code, st["playing"].clone()), (200, json!(false)), "{st}");
        let (_, body) = http(addr, "GET", "/api/state", None);
        let got = json_of(&body);
        assert_eq!(
            got["cycle"], want.cycle,
            "the state right after a seek to state {k}"
        );
        // The recorded state, but for who holds this server's lease now.
        let mut want = serde_json::to_value(want).unwrap();
        want["lease_holder"] = json!("tests");
        assert_eq!(got, want);
    }
    // A pause while playing: the first state after it is the one due where the replay stands.
    for _ in 0..10 {
        let (code, st) = post(addr, "/api/replay", json!({"action": "play", "speed": 4.0}));
        assert_eq!(code, 200, "{st}");
        let (code, st) = post(addr, "/api/replay", json!({"action": "pause"}));
        assert_eq!((code, st["playing"].clone()), (200, json!(false)), "{st}");
        let at_s = st["t_s"].as_f64().unwrap();
        let due = rec.states.partition_point(|(_, s)| s.time_s - t0 <= at_s) - 1;
        let (_, body) = http(addr, "GET", "/api/state", None);
        assert_eq!(
            json_of(&body)["cycle"],
            rec.states[due].1.cycle,
            "the state right after a pause at {at_s} s"
        );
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
    run_ok(pneumarm(&["export"]).arg(&file).arg("--csv").arg(&csv));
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

/// A copy of the built-in config, written into `dir`, whose recordings rotate soon: chunks
/// uncompressed (about 0.75 MB a second) and `max_file_mb = 1`.
fn rotating_config(dir: &Path) -> PathBuf {
    let arm = include_str!("../../assets/arm.toml");
    let start = arm.find("[recording]").unwrap();
    let end = start + arm[start..].find("\n\n").unwrap();
    let section = "[recording]\ndir = \"recordings\"\ncompression = \"none\"\nmax_file_mb = 1";
    let path = dir.join("arm.toml");
    std::fs::write(&path, format!("{}{section}{}", &arm[..start], &arm[end..])).unwrap();
    path
}

/// The next `recording_stopped` event on `/ws` of `addr`, within 60 s, while `meanwhile` runs.
fn recording_stopped_event(addr: SocketAddr, meanwhile: impl FnOnce()) -> Value {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut ws = rt.block_on(common::ws::connect(&format!("ws://{addr}/ws")));
    meanwhile();
    rt.block_on(async {
        loop {
            let ev = common::ws::next_of(&mut ws, "event", Duration::from_secs(60)).await;
            if ev["kind"] == "recording_stopped" {
                return ev;
            }
        }
    })
}

/// Waits, while `meanwhile` runs, for the recording of `addr` to stop with an error that names
/// `file` and says `says`, in the event and in `GET /api/recording`; then checks the arm runs on.
fn stopped_by_error(addr: SocketAddr, meanwhile: impl FnOnce(), file: &Path, says: &str) {
    let ev = recording_stopped_event(addr, meanwhile);
    let error = ev["error"]
        .as_str()
        .unwrap_or_else(|| panic!("no error: {ev}"));
    assert!(
        error.contains(&file.display().to_string()) && error.contains(says),
        "{ev}"
    );
    let (_, b) = http(addr, "GET", "/api/recording", None);
    let status = json_of(&b);
    assert_eq!(status["active"], false, "{status}");
    assert_eq!(status["error"].as_str(), Some(error), "{status}");
    arm_keeps_running(addr);
}

/// After a recording ended on its own: the arm still runs (cycles go on, a goal is planned and
/// accepted) and no fault was raised.
fn arm_keeps_running(addr: SocketAddr) {
    run_cycles(addr, 500);
    let (code, b) = post(addr, "/api/goal", json!({"x_m": 0.1, "y_m": 0.5}));
    assert_eq!(code, 202, "{b}");
    let (_, b) = http(addr, "GET", "/api/state", None);
    let st = json_of(&b);
    assert_eq!(st["faults"], json!([]), "{st}");
    run_cycles(addr, 100);
}

#[test]
fn a_recording_past_max_file_mb_continues_in_numbered_files_without_a_gap() {
    let dir = fresh_dir("rotate");
    let config = rotating_config(&dir);
    let (_p, addr) = serve_in(&dir, &["--config", config.to_str().unwrap()]);
    assert_eq!(post(addr, "/api/recording", json!({"name": "rot"})).0, 200);
    // About 0.75 MB a second uncompressed: wait for the third file, then a while more.
    let third = dir.join("recordings/rot.2.mcap");
    let (ok, st) = wait_state(addr, 60.0, |_| third.exists());
    assert!(ok, "no {} after 60 s: {st}", third.display());
    run_cycles(addr, 100);
    let (code, b) = http(addr, "DELETE", "/api/recording", None);
    let done = json_of(&b);
    assert_eq!((code, done["dropped"].clone()), (200, json!(0)), "{done}");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort_by_key(|p| {
        // rot.mcap, rot.1.mcap, rot.2.mcap, ...: by the number, the first has none.
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        name.split('.')
            .nth(1)
            .and_then(|n| n.parse::<u32>().ok())
            .unwrap_or(0)
    });
    assert!(files.len() >= 3, "{files:?}");
    assert!(
        done["path"]
            .as_str()
            .unwrap()
            .ends_with(&*files.last().unwrap().file_name().unwrap().to_string_lossy()),
        "the status names the last file: {done}"
    );
    let mut next_cycle = None;
    let mut bytes = 0;
    for f in &files {
        let size = std::fs::metadata(f).unwrap().len();
        bytes += size;
        let r = check(f);
        // Each file whole and on its own: summary, config first, valid messages.
        assert_eq!(
            (r["footer"].clone(), r["truncated"].clone()),
            (json!(true), json!(false)),
            "{}: {r}",
            f.display()
        );
        assert_eq!(r["counts"]["/pneumarm/config"], 1, "{}: {r}", f.display());
        assert_eq!(r["schema_error_count"], 0, "{}: {r}", f.display());
        assert_eq!(r["cycle_gaps"], 0, "{}: {r}", f.display());
        // Rotated once past 1 MB, at the next chunk close (every 250 ms, ~0.2 MB; more when the
        // recorder thread ran late on a loaded machine, so the upper bound is loose).
        if f != files.last().unwrap() {
            assert!(
                (1_000_000..3_000_000).contains(&size),
                "{}: {size} bytes",
                f.display()
            );
        }
        // The next file starts at the cycle after the last one of the one before.
        let first = r["first_cycle"].as_u64().unwrap();
        if let Some(want) = next_cycle {
            assert_eq!(first, want, "{}: {r}", f.display());
        }
        next_cycle = Some(r["last_cycle"].as_u64().unwrap() + 1);
    }
    assert_eq!(done["bytes"].as_u64(), Some(bytes), "{done}");
}

#[test]
fn a_full_disk_stops_the_recording_with_an_event_and_the_arm_keeps_running() {
    // A real ENOSPC: the server runs in a user and mount namespace of its own (no root needed)
    // over a 128 KiB tmpfs, which a recording fills in seconds.
    let dir = fresh_dir("full");
    let file = dir.join("full.mcap");
    let mut cmd = Command::new("unshare");
    cmd.args(["--user", "--map-root-user", "--mount", "sh", "-c"])
        .arg(r#"mount -t tmpfs -o size=128k pneumarm-full "$0" && exec "$@""#)
        .arg(&dir)
        .arg(env!("CARGO_BIN_EXE_pneumarm"))
        .args(SERVE_IDEAL)
        .arg("--record")
        .arg(&file);
    let (p, addr) = started(cmd);
    stopped_by_error(addr, || {}, &file, "No space left on device");
    // What reached the disk reads back up to its last whole chunk (the file, seen through the
    // server's own mount namespace).
    let inside =
        PathBuf::from(format!("/proc/{}/root", p.child.id())).join(file.strip_prefix("/").unwrap());
    let r = check(&inside);
    assert_eq!(r["cycle_gaps"], 0, "{r}");
    assert_eq!(r["schema_error_count"], 0, "{r}");
    assert!(r["counts"]["/pneumarm/state"].as_u64() > Some(100), "{r}");
}

#[test]
fn a_vanished_directory_stops_the_recording_at_the_next_file_and_the_arm_keeps_running() {
    let dir = fresh_dir("vanished");
    let config = rotating_config(&dir);
    let sub = dir.join("sub");
    std::fs::create_dir_all(&sub).unwrap();
    let file = sub.join("v.mcap");
    let (_p, addr) = serve_in(
        &dir,
        &[
            "--config",
            config.to_str().unwrap(),
            "--record",
            file.to_str().unwrap(),
        ],
    );
    run_cycles(addr, 10);
    // The open file stays writable; the next one (past 1 MB) cannot be created.
    let next = sub.join("v.1.mcap");
    stopped_by_error(
        addr,
        || std::fs::remove_dir_all(&sub).unwrap(),
        &next,
        "does not exist",
    );
}
