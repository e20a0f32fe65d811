//! `pneumarm ik` end to end: the real binary, good and bad input.
// Test helpers outside #[test] fns: clippy's allow-unwrap-in-tests does not reach them.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

use pneumarm::kinematics::Chain;

fn bin() -> Command {
    Command::new(pneumarm_tests::pneumarm_bin())
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data")).join(name)
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("cli_ik_{name}"));
    std::fs::write(&p, text).unwrap();
    p
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

/// Output rows as (ok, residual, q).
fn rows(out: &Output) -> Vec<(bool, f64, Vec<f64>)> {
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..7],
        [
            "x",
            "y",
            "ok",
            "iterations",
            "cost",
            "residual_m",
            "time_us"
        ]
    );
    let n = header.len() - 7;
    assert_eq!(
        header[7..],
        (1..=n).map(|i| format!("q{i}")).collect::<Vec<_>>()
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 7 + n, "{l}");
            (
                f[2].parse().unwrap(),
                f[5].parse().unwrap(),
                f[7..].iter().map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect()
}

fn first_lines(name: &str, k: usize) -> String {
    let text = std::fs::read_to_string(data(name)).unwrap();
    text.lines().take(k + 1).collect::<Vec<_>>().join("\n") + "\n"
}

/// Exit code 2 and a one-line message that contains every `needle`.
fn assert_usage_error(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(out.stdout.is_empty(), "nothing solved or written");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

#[test]
fn default_chain_solves_random_targets() {
    let f = temp_file("random.csv", &first_lines("targets_random.csv", 20));
    let out = run(&["ik", "--targets", f.to_str().unwrap()]);
    assert!(out.status.success());
    let r = rows(&out);
    assert_eq!(r.len(), 20);
    let chain = Chain::new(&[0.1; 6], 0.0).unwrap();
    let text = std::fs::read_to_string(&f).unwrap();
    for ((ok, res, q), line) in r.iter().zip(text.lines().skip(1)) {
        assert!(*ok && *res <= 1e-9);
        let xy: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        let p = chain.forward(q);
        assert!((p.x - xy[0]).hypot(p.y - xy[1]) <= 1e-9);
        assert!(q.iter().all(|v| v.abs() < 30f64.to_radians()));
    }
}

#[test]
fn path_barrier_inside_unweighted_outside_and_out_file() {
    let targets = data("path.csv");
    let out_file = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_ik_path_out.csv");
    let out = run(&[
        "ik",
        "--targets",
        targets.to_str().unwrap(),
        "--path",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert!(out.status.success() && out.stdout.is_empty());
    let written = Output {
        stdout: std::fs::read(&out_file).unwrap(),
        ..out
    };
    let barrier = rows(&written);
    assert_eq!(barrier.len(), 200);
    assert!(barrier.iter().all(|(ok, _, _)| *ok));
    let out = run(&[
        "ik",
        "--targets",
        targets.to_str().unwrap(),
        "--path",
        "--method",
        "unweighted",
    ]);
    let unweighted = rows(&out);
    let qmax = 30f64.to_radians();
    let exceeding = unweighted
        .iter()
        .filter(|(_, _, q)| q.iter().any(|v| v.abs() > qmax))
        .count();
    assert_eq!(exceeding, 92);
    assert!(
        unweighted.iter().all(|(ok, _, _)| *ok),
        "unweighted ok ignores limits"
    );
}

#[test]
fn unreachable_target_is_a_row_not_an_error() {
    let f = temp_file("unreachable.csv", "x,y\n0.55,0.1\n2.0,0.0\n0.5,-0.1\n");
    let out = run(&["ik", "--targets", f.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0));
    let r = rows(&out);
    assert_eq!(
        r.iter().map(|x| x.0).collect::<Vec<_>>(),
        [true, false, true]
    );
}

#[test]
fn short_and_long_chains_with_per_joint_values() {
    // N = 2 with per-joint lengths and limits, comma-separated.
    let c2 = Chain::new(&[0.3, 0.2], 15f64.to_radians()).unwrap();
    let q2_deg = [50.0f64, 80.0];
    let mut text = String::from("x,y\n");
    for k in 0..5 {
        let u = k as f64 / 4.0 - 0.5;
        let p = c2.forward(&[
            u * 1.2 * q2_deg[0].to_radians(),
            -u * 1.2 * q2_deg[1].to_radians(),
        ]);
        text += &format!("{},{}\n", p.x, p.y);
    }
    let f = temp_file("n2.csv", &text);
    let out = run(&[
        "ik",
        "--targets",
        f.to_str().unwrap(),
        "--segments",
        "2",
        "--link-m",
        "0.3,0.2",
        "--qmax-deg",
        "50,80",
        "--base-deg",
        "15",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = rows(&out);
    assert_eq!(r.len(), 5);
    for (ok, _, q) in &r {
        assert!(*ok);
        assert!(q[0].abs() < 50f64.to_radians() && q[1].abs() < 80f64.to_radians());
    }
    // N = 12, space-separated per-joint lengths, one limit for all.
    let l: Vec<f64> = (0..12).map(|i| 0.04 + 0.005 * i as f64).collect();
    let c12 = Chain::new(&l, 0.0).unwrap();
    let mut text = String::from("x,y\n");
    for k in 0..5 {
        let q: Vec<f64> = (0..12)
            .map(|i| 0.3 * ((i + k) as f64 * 0.9).sin())
            .collect();
        let p = c12.forward(&q);
        text += &format!("{},{}\n", p.x, p.y);
    }
    let f = temp_file("n12.csv", &text);
    let mut args = vec![
        "ik".to_string(),
        "--targets".into(),
        f.to_str().unwrap().into(),
    ];
    args.extend(["--segments".into(), "12".into(), "--link-m".into()]);
    args.extend(l.iter().map(|v| v.to_string()));
    args.extend(["--qmax-deg".into(), "25".into()]);
    let out = bin().args(&args).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = rows(&out);
    for ((ok, _, q), line) in r.iter().zip(text.lines().skip(1)) {
        assert!(*ok);
        let xy: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        let p = c12.forward(q);
        assert!((p.x - xy[0]).hypot(p.y - xy[1]) <= 1e-9);
    }
}

#[test]
fn config_file_chain() {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/arm.toml");
    // The default arm stands upright: targets above the base.
    let f = temp_file("cfg.csv", "x,y\n0.1,0.55\n-0.2,0.5\n");
    let out = run(&["ik", "--targets", f.to_str().unwrap(), "--config", cfg]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(rows(&out).iter().all(|r| r.0));
}

#[test]
fn bad_input_is_exit_2_with_file_and_line() {
    let t = |name: &str, text: &str| temp_file(name, text).to_str().unwrap().to_string();
    let missing = "/nonexistent/targets.csv";
    assert_usage_error(&run(&["ik", "--targets", missing]), &[missing]);

    let f = t("header.csv", "a,b\n0.1,0.2\n");
    assert_usage_error(&run(&["ik", "--targets", &f]), &[&f, "line 1", "header"]);

    let f = t("nonnum.csv", "x,y\n0.5,0.1\n0.5,abc\n");
    assert_usage_error(&run(&["ik", "--targets", &f]), &[&f, "line 3", "abc"]);

    let f = t("nan.csv", "x,y\n0.5,0.1\n0.4,0.1\nNaN,0.1\n");
    assert_usage_error(
        &run(&["ik", "--targets", &f]),
        &[&f, "line 4", "not finite"],
    );

    let f = t("fields.csv", "x,y\n0.5,0.1\n0.5\n");
    assert_usage_error(&run(&["ik", "--targets", &f]), &[&f, "line 3"]);

    let f = t("ok.csv", "x,y\n0.5,0.1\n");
    assert_usage_error(
        &run(&[
            "ik",
            "--targets",
            &f,
            "--segments",
            "3",
            "--link-m",
            "0.1,0.2",
        ]),
        &["--link-m", "2 values for 3 joints"],
    );
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--qmax-deg", "30", "30"]),
        &["--qmax-deg", "2 values for 6 joints"],
    );
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--segments", "1"]),
        &["--segments 1"],
    );
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--segments", "13"]),
        &["--segments 13"],
    );
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--qmax-deg", "0"]),
        &["--qmax-deg", "> 0"],
    );
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--qmax-deg", "-5"]),
        &["--qmax-deg"],
    );
    assert_usage_error(
        &run(&[
            "ik",
            "--targets",
            &f,
            "--link-m",
            "0.1,-0.1,0.1,0.1,0.1,0.1",
        ]),
        &["--link-m", "joint 2"],
    );
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/arm.toml");
    let both = run(&["ik", "--targets", &f, "--config", cfg, "--segments", "4"]);
    assert_eq!(both.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&both.stderr).contains("cannot be used with"));
    let bad_cfg = t("bad.toml", "[chain]\nsegments = 1\n");
    assert_usage_error(
        &run(&["ik", "--targets", &f, "--config", &bad_cfg]),
        &[&bad_cfg],
    );
}

#[test]
fn bench_ik_prints_figures() {
    let dir = data("");
    let out = run(&[
        "bench",
        "ik",
        "--repeat",
        "1",
        "--data",
        dir.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("reached 100.0 %"), "{text}");
    assert!(text.contains("beyond ±q_max on 92 points"), "{text}");
    assert!(text.contains("median") && text.contains("p99"));
    assert!(text.contains("self-consistent 100.0 %"), "{text}");
    let missing = run(&["bench", "ik", "--data", "/nonexistent"]);
    assert_eq!(missing.status.code(), Some(2));
}

#[test]
fn figure_fig4_writes_svg() {
    let out_file = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_fig4.svg");
    let dir = data("");
    let out = run(&[
        "figure",
        "fig4",
        "--out",
        out_file.to_str().unwrap(),
        "--data",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = std::fs::read_to_string(&out_file).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("±q_max") && svg.contains("\nq6\n"));
    let bad = run(&["figure", "fig4", "--data", "/nonexistent"]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn adaptive_method_writes_limits_at_the_solution() {
    let f = temp_file("adaptive.csv", "x,y\n0.1,0.55\n-0.2,0.5\n0.3,0.4\n5,5\n");
    let out = run(&[
        "ik",
        "--targets",
        f.to_str().unwrap(),
        "--method",
        "adaptive",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(
        header.ends_with("q6,qmax1,qmax2,qmax3,qmax4,qmax5,qmax6"),
        "{header}"
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 4);
    for row in &rows[..3] {
        assert_eq!(row[2], "true");
        let v: Vec<f64> = row[7..].iter().map(|s| s.parse().unwrap()).collect();
        let (q, qmax) = v.split_at(6);
        assert!(
            q.iter().zip(qmax).all(|(a, m)| a.abs() < *m && *m < 0.53),
            "{row:?}"
        );
    }
    assert_eq!(rows[3][2], "false", "unreachable row is written, not fatal");
    // As a path (each warm-started from the previous solution) the same rows come out the same.
    let path = run(&[
        "ik",
        "--targets",
        f.to_str().unwrap(),
        "--method",
        "adaptive",
        "--path",
    ]);
    let text = String::from_utf8(path.stdout).unwrap();
    let oks: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap())
        .collect();
    assert_eq!(oks, ["true", "true", "true", "false"]);
    let flags = run(&[
        "ik",
        "--targets",
        f.to_str().unwrap(),
        "--method",
        "adaptive",
        "--segments",
        "4",
    ]);
    assert_usage_error(&flags, &["--method adaptive"]);
}
