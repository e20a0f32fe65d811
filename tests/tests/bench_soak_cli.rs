//! `pneumarm bench soak` end to end, briefly: the real binary under its mixed load for 2 s
//! (structure and outcome only, no timing asserted: timing is the bench's job), and its bad
//! arguments.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Output};

fn soak(args: &[&str]) -> Output {
    Command::new(pneumarm_tests::pneumarm_bin())
        .args(["bench", "soak", "--plant", "ideal"])
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

#[test]
fn a_short_soak_exercises_every_client_and_counts_no_error() {
    let out = soak(&["--seconds", "2", "--warm-up-s", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for line in [
        "memory: ",
        "loop: worst sliding p99 period error",
        "errors (other than the expected refusals): 0;",
    ] {
        assert!(stdout.contains(line), "no `{line}` in {stdout}");
    }
    // Every kind of client got answers: watchers came and went, teleop ran and took the lease
    // back, goals and e-stop/reset cycles (each taking the lease first) were answered.
    for kind in [
        "ws watcher visit",
        "ws teleop_goal sent",
        "ws teleop lease_take sent",
        "goal 202",
        "estop 200",
        "reset 200",
    ] {
        let n: u64 = stdout
            .lines()
            .find_map(|l| {
                l.trim()
                    .strip_suffix(kind)
                    .map(|n| n.trim().parse().unwrap())
            })
            .unwrap_or(0);
        assert!(n > 0, "no `{kind}` in {stdout}");
    }
}

#[test]
fn bad_arguments_are_usage_errors() {
    for args in [
        ["--seconds", "0"],
        ["--seconds", "nan"],
        ["--warm-up-s", "-1"],
    ] {
        let out = soak(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}
