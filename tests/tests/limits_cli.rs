//! `pneumarm limits` run as the real binary: output shapes, values against the library, and the
//! exit-2 errors for bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::process::{Command, Output};

use pneumarm::config::{ArmConfig, BUILTIN_ARM_TOML};
use pneumarm::limits::LoadLimits;

fn run(args: &[&str]) -> Output {
    Command::new(pneumarm_tests::pneumarm_bin())
        .arg("limits")
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn json_has_one_row_per_joint_matching_the_library() {
    let q_deg: [f64; 6] = [15.0, -5.0, 10.0, 0.0, 5.0, -10.0];
    let arg = q_deg.map(|v| v.to_string()).join(",");
    let out = run(&["--q-deg", &arg, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let joints = v["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 6);

    let cfg = ArmConfig::builtin().unwrap();
    let limits = LoadLimits::from_config(&cfg).unwrap();
    let q: Vec<f64> = q_deg.iter().map(|d| d.to_radians()).collect();
    let chain = cfg.chain().unwrap();
    let tau = limits.torques_nm(&chain, &q).unwrap();
    let lim = limits.limits_rad(&chain, &q).unwrap();
    for (i, j) in joints.iter().enumerate() {
        assert_eq!(j["joint"], i + 1);
        assert!((j["torque_nm"].as_f64().unwrap() - tau[i]).abs() < 1e-12);
        let l = j["limit_rad"].as_array().unwrap();
        assert!((l[0].as_f64().unwrap() - lim[i][0]).abs() < 1e-12);
        assert!((l[1].as_f64().unwrap() - lim[i][1]).abs() < 1e-12);
        let p = j["pressure_pa"].as_array().unwrap();
        assert_eq!(p.len(), 2);
        let qmax = j["qmax_rad"].as_f64().unwrap();
        assert!(qmax > 0.0 && qmax < 0.6);
        let m = j["margin"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&m), "{m}");
    }
    // Leaning by +15° at the base needs a negative torque there.
    assert!(joints[0]["torque_nm"].as_f64().unwrap() < 0.0);
}

#[test]
fn table_is_readable() {
    let out = run(&["--q-deg", "0,0,0,0,0,0"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("joint"), "{text}");
    assert!(text.contains("q_max (°)") && text.contains("margin"));
    assert_eq!(text.lines().count(), 7, "{text}");
    // Upright and straight: no load, every margin is 1.
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.trim_end().ends_with("1.000")),
        "{text}"
    );
}

#[test]
fn wrong_angle_count_is_exit_2() {
    let out = run(&["--q-deg", "0,0,0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("the arm has 6 joints, got 3 angles"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn angle_beyond_the_mechanical_stop_is_exit_2() {
    let out = run(&["--q-deg", "0,0,-45,0,0,0"]);
    assert_eq!(out.status.code(), Some(2));
    let e = stderr(&out);
    assert!(
        e.contains("joint 3") && e.contains("mechanical range ±40°"),
        "{e}"
    );
}

#[test]
fn not_a_number_is_exit_2() {
    let out = run(&["--q-deg", "0,0,x,0,0,0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("`x` is not a number"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn arm_too_heavy_for_its_muscles_is_refused_at_load() {
    let dir = std::env::temp_dir().join(format!("pneumarm-limits-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("heavy.toml");
    let text = BUILTIN_ARM_TOML.replace("segment_kg = [0.23]", "segment_kg = [1.0]");
    assert_ne!(text, BUILTIN_ARM_TOML);
    std::fs::write(&path, text).unwrap();
    let out = run(&["--config", path.to_str().unwrap(), "--q-deg", "0,0,0,0,0,0"]);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = stderr(&out);
    assert!(e.contains("joint 1") && e.contains("needs up to"), "{e}");
}

#[test]
fn horizontal_mounting_gives_the_unloaded_limit_everywhere() {
    let dir = std::env::temp_dir().join(format!("pneumarm-limits-h-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flat.toml");
    let text = BUILTIN_ARM_TOML.replace("mounting = \"upright\"", "mounting = \"horizontal\"");
    assert_ne!(text, BUILTIN_ARM_TOML);
    std::fs::write(&path, text).unwrap();
    let out = run(&[
        "--config",
        path.to_str().unwrap(),
        "--q-deg",
        "20,-10,15,5,-20,10",
        "--json",
    ]);
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let qmax: Vec<f64> = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["qmax_rad"].as_f64().unwrap())
        .collect();
    assert!(qmax.iter().all(|q| (q - qmax[0]).abs() < 1e-12), "{qmax:?}");
}

#[test]
fn figures_6_7_8_9_are_drawn() {
    let dir = std::env::temp_dir().join(format!("pneumarm-limits-fig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, needle) in [
        ("fig6", "6.0 bar"),
        ("fig7", "least pressure: P_1 = "),
        ("fig8", "q_max = "),
        ("fig9", "q_max,1(q) at the solution"),
    ] {
        let path = dir.join(format!("{name}.svg"));
        let out = Command::new(pneumarm_tests::pneumarm_bin())
            .args(["figure", name, "--out", path.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}: {}", stderr(&out));
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains(needle), "{name}");
    }
    let bad = Command::new(pneumarm_tests::pneumarm_bin())
        .args(["figure", "fig8", "--config", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bench_limits_prints_its_figures() {
    let out = Command::new(pneumarm_tests::pneumarm_bin())
        .args(["bench", "limits", "--poses", "5", "--batch", "2"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "fit error of ξ",
        "qmax_rad (6 joints",
        "pressures_for_torque",
        "slopes at θ = 10°, τ = 1 N·m",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
}
