//! `/foxglove` end to end: a Python client of the Foxglove WebSocket protocol in plain
//! `websockets` (tests/recording/foxglove_client.py, venv of scripts/setup.sh) connects with each
//! subprotocol, subscribes to every channel, decodes the binary frames and validates them against
//! the advertised JSON Schemas, while the test sends commands (so events and commands flow).
//! Refused: a foreign web origin (403), a client asking for no Foxglove subprotocol (400).
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use pneumarm_tests::{http, serve};
use serde_json::Value;

fn client() -> Command {
    pneumarm_tests::recording_peer("foxglove_client.py")
}

#[test]
fn a_foxglove_client_decodes_every_channel_with_each_subprotocol() {
    let (_p, addr) = serve(&["--plant", "ideal"]);
    let url = format!("ws://{addr}/foxglove");
    for sub in ["foxglove.sdk.v1", "foxglove.websocket.v1"] {
        let mut py = client()
            .args([&url, sub, "1.5"])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(py.stdout.take().unwrap()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "subscribed");
        // Commands while it watches: an event and a command record each (the reset's lease
        // take a command record and a `lease` event too).
        assert_eq!(http(addr, "POST", "/api/stop", None).0, 200);
        assert_eq!(http(addr, "POST", "/api/reset", None).0, 200);
        let r: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
        assert!(py.wait().unwrap().success());
        assert_eq!(r["subprotocol"], sub, "{r}");
        assert_eq!(r["server_info"]["op"], "serverInfo");
        let topics: Vec<&str> = r["topics"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        assert_eq!(
            topics,
            [
                "/pneumarm/commands",
                "/pneumarm/config",
                "/pneumarm/events",
                "/pneumarm/limits",
                "/pneumarm/state"
            ]
        );
        assert_eq!(r["bad"].as_array().unwrap().len(), 0, "{r}");
        assert_eq!(r["log_times_increase"], true, "{r}");
        let n = |t: &str| r["frames"][t].as_u64().unwrap_or(0);
        // Decimated to [server] foxglove_rate_hz (60) over 1.5 s, but flowing.
        assert!((20..=95).contains(&n("/pneumarm/state")), "{r}");
        assert!(n("/pneumarm/limits") >= 20, "{r}");
        assert_eq!(n("/pneumarm/config"), 1, "{r}");
        assert!(
            n("/pneumarm/events") >= 2,
            "stop and reset change the mode: {r}"
        );
        // Stop, the helper's lease take before the reset, and the reset.
        assert_eq!(n("/pneumarm/commands"), 3, "{r}");
        assert_eq!(r["state_frames_after_unsubscribe"], 0, "{r}");
    }
}

#[test]
fn foreign_origins_and_other_subprotocols_are_refused() {
    let (_p, addr) = serve(&["--plant", "ideal"]);
    let url = format!("ws://{addr}/foxglove");
    let out = client()
        .args([
            &url,
            "foxglove.sdk.v1",
            "0",
            "--origin",
            "http://elsewhere.example",
        ])
        .output()
        .unwrap();
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (r["refused"].clone(), r["status"].clone()),
        (Value::Bool(true), 403.into())
    );
    tokio::runtime::Runtime::new().unwrap().block_on(async {
        match tokio_tungstenite::connect_async(url.as_str()).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                assert_eq!(resp.status(), 400)
            }
            other => panic!(
                "connected without a Foxglove subprotocol: {:?}",
                other.map(|_| ())
            ),
        }
    });
}
