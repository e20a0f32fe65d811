//! `pneumarm bench estop` end to end, at a tiny size: the real binary, its niced load generator
//! in a child process, every e-stop accepted (structure only, no timing asserted: timing is the
//! bench's job).
// Test helpers outside #[test] fns: clippy's allow-unwrap-in-tests does not reach them.
#![allow(clippy::unwrap_used)]

use std::process::Command;

/// The number after `label` in `text` (`"p99 1.23 ms"` → 1.23 for `"p99"`).
fn number_after(line: &str, label: &str) -> f64 {
    let rest = &line[line.find(label).unwrap() + label.len()..];
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn every_estop_of_a_small_run_is_accepted_and_timed() {
    let out = Command::new(pneumarm_tests::pneumarm_bin())
        .args(["bench", "estop", "--plant", "ideal"])
        .args(["--rest", "4", "--ws", "3", "--pairs", "20"])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("nice 10"),
        "the output says how the load runs: {stdout}"
    );
    assert!(stdout.contains("e-stops: 20/20 accepted"), "{stdout}");
    let line = |start: &str| stdout.lines().find(|l| l.starts_with(start)).unwrap();
    for start in ["arrival -> applied", "send -> applied"] {
        let l = line(start);
        let (p99, max) = (number_after(l, "p99"), number_after(l, "max"));
        assert!(p99.is_finite() && p99 >= 0.0 && max >= p99, "{l}");
    }
    assert!(line("load:").contains("3 connected"), "{stdout}");
}
