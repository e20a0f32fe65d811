//! `pneumarm workspace` and `pneumarm limits --payload-kg` run as the real binary: the JSON is the
//! library's region, a heavier payload shrinks it, an SVG is written, and bad payloads exit 2
//! naming the bound.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(pneumarm_tests::pneumarm_bin())
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn area(payload: &str) -> f64 {
    let out = run(&["workspace", "--payload-kg", payload, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["payload_kg"].as_f64().unwrap(),
        payload.parse::<f64>().unwrap()
    );
    assert!(v["polygons"][0].as_array().unwrap().len() > 100, "{v}");
    v["area_m2"].as_f64().unwrap()
}

#[test]
fn the_json_is_the_region_and_a_heavier_payload_shrinks_it() {
    let (light, heavy) = (area("0"), area("0.4"));
    assert!(light > 0.1 && heavy < 0.8 * light, "{light} {heavy}");
}

#[test]
fn an_svg_of_the_region_is_written() {
    let dir = std::env::temp_dir().join(format!("pneumarm-ws-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("ws.svg");
    let out = run(&["workspace", "--svg", file.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("<path d=\"M"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_payloads_exit_2() {
    for bad in ["abc", "-1", "NaN", "1000"] {
        for cmd in [
            vec!["workspace", "--payload-kg", bad],
            vec!["limits", "--q-deg", "0,0,0,0,0,0", "--payload-kg", bad],
        ] {
            let out = run(&cmd);
            assert_eq!(out.status.code(), Some(2), "{cmd:?}: {}", stderr(&out));
            assert!(out.stdout.is_empty(), "{cmd:?}");
            if bad != "abc" {
                assert!(stderr(&out).contains("max_kg"), "{cmd:?}: {}", stderr(&out));
            }
        }
    }
}

#[test]
fn figure_workspace_draws_three_payloads_and_the_bench_prints_its_lines() {
    let dir = std::env::temp_dir().join(format!("pneumarm-ws-fig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("workspace.svg");
    let out = run(&["figure", "workspace", "--out", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(&path).unwrap();
    for needle in ["payload 0 g", "payload 431 g", "full reach 0.60 m"] {
        assert!(svg.contains(needle), "{needle}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
    let out = run(&["bench", "workspace", "--runs", "1", "--requests", "3"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "workspace at 0.000 kg",
        "workspace at 0.431 kg",
        "GET /api/workspace from the cache",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
}
