//! `pneumarm step-test` end to end: JSON shape, refusal of steps outside the limits, CSV, and
//! bad input giving exit code 2.

// Helpers outside #[test] functions unwrap too: a failing set-up should fail the test.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn bin() -> Command {
    pneumarm_tests::pneumarm(&[])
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
    let out = pneumarm_tests::run_ok(
        bin()
            .args(["step-test", "--json", "--suite"])
            .arg(&suite)
            .arg("--out")
            .arg(&csv),
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ctrls = doc["controllers"].as_array().unwrap();
    assert_eq!(ctrls.len(), 3);
    assert_eq!(ctrls[0]["name"], "proposed");
    assert_eq!(ctrls[1]["name"], "paper");
    assert_eq!(ctrls[2]["name"], "baseline");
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
    assert_eq!(lines.count(), 3 * 1000);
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

/// `--plants N`: one summary per drawn plant with its seed, the worst-plant summary, and the
/// batch's wall and CPU time on stderr; `--plants 0`, a non-number, an inverted range or an
/// unknown `[sim.truth]` model exit 2 naming what is wrong.
#[test]
fn drawn_plants_report_and_bad_batches() {
    let suite = temp(
        "one.json",
        r#"{"steps":[{"joint":5,"from_deg":0,"to_deg":5,"pose_deg":[0,0,0,0,0,0],"hold_s":0.5}]}"#,
    );
    let out = bin()
        .args([
            "step-test",
            "--json",
            "--plants",
            "2",
            "--plant-seed",
            "40",
            "--suite",
        ])
        .arg(&suite)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("wall") && err.contains("CPU") && err.contains("load average"),
        "{err}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for c in doc["controllers"].as_array().unwrap() {
        let plants = c["plants"].as_array().unwrap();
        assert_eq!(plants.len(), 2);
        assert_eq!(plants[0]["seed"], 40);
        assert_eq!(plants[1]["seed"], 41);
        let worst = &c["summary_worst"];
        for key in [
            "iae_rad_s",
            "settling_time_s",
            "overshoot_pct",
            "unsettled",
            "falls",
        ] {
            assert!(
                plants[0]["summary"].get(key).is_some(),
                "plant summary lacks {key}"
            );
            assert!(worst.get(key).is_some(), "summary_worst lacks {key}");
        }
        let most = plants
            .iter()
            .map(|p| p["summary"]["iae_rad_s"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(worst["iae_rad_s"].as_f64().unwrap(), most);
        // The nominal plant's fields stay.
        assert!(c["summary"]["iae_rad_s"].as_f64().unwrap() > 0.0);
    }
    for bad in ["0", "many"] {
        let out = bin().args(["step-test", "--plants", bad]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "--plants {bad}");
    }
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/arm.toml"))
        .unwrap();
    for (from, to, named) in [
        (
            "hysteresis_scale = [0.5, 2.0]",
            "hysteresis_scale = [2.0, 0.5]",
            "sim.uncertainty.hysteresis_scale",
        ),
        ("muscle = \"tondu\"", "muscle = \"hill\"", "hill"),
    ] {
        assert!(text.contains(from), "{from}");
        let cfg = temp("bad_arm.toml", &text.replacen(from, to, 1));
        let out = bin()
            .args(["step-test", "--config"])
            .arg(&cfg)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(named), "{err}");
    }
}
