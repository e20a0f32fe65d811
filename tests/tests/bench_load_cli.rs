//! `pneumarm bench load` end to end, briefly: the real binary with its clients in a child
//! process and in a thread (structure only, no timing asserted: timing is the bench's job).
// Test helpers outside #[test] fns: clippy's allow-unwrap-in-tests does not reach them.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Output};

fn bench(args: &[&str]) -> Output {
    Command::new(pneumarm_tests::pneumarm_bin())
        .args(["bench", "load", "--plant", "ideal", "--seconds", "0.5"])
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

/// The value of column `name` in the first data row.
fn cell(out: &Output, name: &str) -> String {
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    let mut lines = text
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("mode"));
    let header: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
    let row: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
    let i = header.iter().position(|h| *h == name).unwrap();
    row[i].to_string()
}

#[test]
fn clients_in_a_child_process_and_in_a_thread_all_get_states() {
    for place in ["process", "thread"] {
        let out = bench(&["--clients", "3", "--clients-in", place]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{place}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!stdout.contains("clients failed"), "{place}: {stdout}");
        assert_eq!(cell(&out, "clients"), "3");
        // 3 clients at 50 Hz for 0.5 s: 75 states; at least half arrive even on a busy machine.
        let states: usize = cell(&out, "states").parse().unwrap();
        assert!(states >= 37, "{place}: {states} states\n{stdout}");
        let lat: f64 = cell(&out, "lat99_ms").parse().unwrap();
        assert!(lat.is_finite() && lat > 0.0, "{place}: latency {lat}");
        // The client process reports its own CPU; in-thread clients have none of their own.
        let cli = cell(&out, "cli_cpu");
        assert_eq!(cli == "NaN%", place == "thread", "{place}: cli_cpu {cli}");
    }
}

#[test]
fn foxglove_subscribers_receive_states_and_the_summary_compares_values() {
    let out = bench(&["--clients", "0", "--foxglove", "0,2"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!stdout.contains("failed"), "{stdout}");
    let rows: Vec<Vec<&str>> = stdout
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("mode"))
        .skip(1)
        .take(2)
        .map(|l| l.split_whitespace().collect())
        .collect();
    let header: Vec<&str> = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("mode"))
        .unwrap()
        .split_whitespace()
        .collect();
    let col =
        |row: &[&str], name: &str| row[header.iter().position(|h| *h == name).unwrap()].to_string();
    assert_eq!(
        (col(&rows[0], "fox"), col(&rows[0], "fox_hz")),
        ("0".into(), "-".into())
    );
    assert_eq!(col(&rows[1], "fox"), "2");
    // Decimated to [server] foxglove_rate_hz (60): flowing, and not above it.
    let hz: f64 = col(&rows[1], "fox_hz").parse().unwrap();
    assert!((10.0..=70.0).contains(&hz), "{hz} state frames/s\n{stdout}");
    assert!(
        stdout.contains("median err_p99_us, 0 clients: record off, foxglove 0:")
            && stdout.contains("record off, foxglove 2:"),
        "{stdout}"
    );
}

#[test]
fn the_qos_setting_is_a_column_and_bad_values_are_usage_errors() {
    let out = bench(&["--clients", "0", "--cpu-latency-qos-us", "off"]);
    assert!(out.status.success());
    assert_eq!(cell(&out, "qos_us"), "off");
    let bad = bench(&["--clients", "0", "--cpu-latency-qos-us", "soon"]);
    assert_eq!(bad.status.code(), Some(2));
    // The client process refuses anything but loopback.
    let far = Command::new(pneumarm_tests::pneumarm_bin())
        .args(["bench", "load-clients", "--url", "ws://192.0.2.1:80/ws"])
        .args(["--clients", "1", "--rate-hz", "50", "--epoch-ns", "0"])
        .output()
        .unwrap();
    assert_eq!(far.status.code(), Some(2));
}
