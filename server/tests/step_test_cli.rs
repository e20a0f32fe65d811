//! `pneumarm step-test` end to end: JSON shape, refusal of steps outside the limits, CSV, and
//! bad input giving exit code 2.

// Helpers outside #[test] functions unwrap too: a failing set-up should fail the test.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneumarm"))
}

fn temp(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("pneumarm-step-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn json_report_and_refusal() {
    let suite = temp(
        "suite.json",
        r#"{"steps":[
            {"joint":5,"from_deg":0,"to_deg":5,"pose_deg":[0,0,0,0,0,0],"hold_s":0.5},
            {"joint":1,"from_deg":0,"to_deg":89,"pose_deg":[0,0,0,0,0,0],"hold_s":0.5}]}"#,
    );
    let csv = suite.with_file_name("trace.csv");
    let out = bin()
        .args(["step-test", "--json", "--suite"])
        .arg(&suite)
        .arg("--out")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ctrls = doc["controllers"].as_array().unwrap();
    assert_eq!(ctrls.len(), 2);
    assert_eq!(ctrls[0]["name"], "proposed");
    assert_eq!(ctrls[1]["name"], "baseline");
    for c in ctrls {
        let steps = c["steps"].as_array().unwrap();
        let ran = &steps[0];
        for key in [
            "rise_time_s",
            "overshoot_pct",
            "settling_time_s",
            "iae_rad_s",
            "steady_state_error_rad",
        ] {
            assert!(ran.get(key).is_some(), "missing {key}");
        }
        assert!(ran["iae_rad_s"].as_f64().unwrap() > 0.0);
        assert!(steps[1]["refused"].as_str().unwrap().contains("outside"));
        assert!(c["summary"]["iae_rad_s"].as_f64().unwrap() > 0.0);
        assert_eq!(c["summary"]["refused"], 1);
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,step,controller,joint,q_ref_rad,q_rad,p1_pa,p2_pa"
    );
    // Settling (1.5 s) plus the hold (0.5 s) at 500 Hz, per controller, for the one step run.
    assert_eq!(lines.count(), 2 * 1000);
}

#[test]
fn bad_input_exits_2() {
    let bad = temp(
        "bad.json",
        r#"{"steps":[{"joint":9,"from_deg":0,"to_deg":5,"pose_deg":[0,0,0,0,0,0],"hold_s":1}]}"#,
    );
    let out = bin()
        .args(["step-test", "--suite"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("joint = 9"));
    let out = bin()
        .args(["step-test", "--disable", "nonsense"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = bin()
        .args(["step-test", "--suite", "/nonexistent.json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
