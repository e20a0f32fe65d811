//! `pneumarm bench hold` end to end, briefly: one goal, a 1 s window, one run on each path
//! (structure only, no figure asserted: the figures are the bench's job, docs/results.md), and
//! its bad arguments.
#![allow(clippy::unwrap_used)]

use std::process::Output;

fn hold(args: &[&str]) -> Output {
    pneumarm_tests::pneumarm(&["bench", "hold"])
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

fn goals_file(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("bench-hold-{}-{name}.csv", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn one_short_hold_on_each_path_prints_every_figure() {
    let goals = goals_file("one", "x_m,y_m\n# a comment\n-0.0005,0.5540\n");
    let out = hold(&[
        "--runs",
        "1",
        "--hold-s",
        "1",
        "--goals",
        goals.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for line in [
        "in-process run 1/1: load average",
        "can-udp run 1/1: load average",
        "true tool mean",
        "feedback stale when the window closed in",
        "in-process per goal over 1 runs",
        "in-process: median of the mean",
        "can-udp: median of the mean",
    ] {
        assert!(stdout.contains(line), "no `{line}` in {stdout}");
    }
    // At loop rate: about 500 samples in 1 s in-process, 200 over CAN. Over CAN they count the
    // arm's time behind the nodes, which catches up after a late wake-up (up to 50 ms at once):
    // a window that opens while the arm is behind holds more.
    let samples: Vec<u64> = stdout
        .lines()
        .filter(|l| l.starts_with("  goal 1 ") && l.contains("goal_reached"))
        .filter_map(|l| l.split(" samples").next()?.rsplit(' ').next()?.parse().ok())
        .collect();
    assert_eq!(samples.len(), 2, "{stdout}");
    assert!((400..=510).contains(&samples[0]), "{samples:?}");
    assert!((160..=260).contains(&samples[1]), "{samples:?}");
}

#[test]
fn bad_arguments_are_usage_errors() {
    let bad_line = goals_file("bad", "x_m,y_m\n0.1;0.5\n");
    let empty = goals_file("empty", "x_m,y_m\n# none\n");
    for args in [
        vec!["--runs", "0"],
        vec!["--runs", "x"],
        vec!["--hold-s", "0"],
        vec!["--hold-s", "nan"],
        vec!["--rate-hz", "10"],
        vec!["--path", "nowhere"],
        vec!["--goals", "/nonexistent/goals.csv"],
        vec!["--goals", bad_line.to_str().unwrap()],
        vec!["--goals", empty.to_str().unwrap()],
    ] {
        let out = hold(&args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
