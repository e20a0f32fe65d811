//! The control figures of docs/results.md ("The three controllers") guarded: `pneumarm step-test`
//! on the default truth plant with the gains of `assets/arm.toml`, the proposed controller with
//! each of its parts switched off (`--disable`), and the three controllers on plants drawn from
//! `[sim.uncertainty]` with seeds that neither the tuning (seeds 2000-2002) nor the figures
//! (seeds 1000-1029) use.
//!
//! The step test runs in simulated time with seeded draws, so these figures are the same on every
//! machine and at any load. The bounds sit about 15 % above the measured figures: a change that
//! makes a controller markedly worse fails here, and a change that makes one better should
//! tighten the bound and update docs/results.md.

// Helpers outside #[test] functions unwrap too: a failing set-up should fail the test.
#![allow(clippy::unwrap_used)]

use serde_json::Value;

/// One controller's summary over the suite (the `summary` object of `step-test --json`).
#[derive(Debug, Clone, Copy)]
struct Figures {
    iae_rad_s: f64,
    settling_time_s: f64,
    unsettled: u64,
    falls: u64,
}

impl Figures {
    fn of(summary: &Value) -> Self {
        Self {
            iae_rad_s: summary["iae_rad_s"].as_f64().unwrap(),
            settling_time_s: summary["settling_time_s"].as_f64().unwrap(),
            unsettled: summary["unsettled"].as_u64().unwrap(),
            falls: summary["falls"].as_u64().unwrap(),
        }
    }
}

/// Runs `pneumarm step-test --json` with `args`; the report.
fn step_test(args: &[&str]) -> Value {
    let mut cmd = pneumarm_tests::pneumarm(&["step-test", "--json"]);
    cmd.args(args);
    let out = pneumarm_tests::run_ok(&mut cmd);
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The nominal-plant summary of controller `name` in a report.
fn nominal(report: &Value, name: &str) -> Figures {
    let c = controller(report, name);
    Figures::of(&c["summary"])
}

fn controller<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no controller {name} in the report"))
}

/// The proposed controller alone with one part switched off.
fn proposed_without(part: &str) -> Figures {
    let report = step_test(&["--controller", "proposed", "--disable", part]);
    nominal(&report, "proposed")
}

#[test]
fn the_three_controllers_on_the_truth_plant() {
    let report = step_test(&[]);
    let proposed = nominal(&report, "proposed");
    let paper = nominal(&report, "paper");
    let baseline = nominal(&report, "baseline");
    eprintln!(
        "# figure: proposed {proposed:?}\n# figure: paper {paper:?}\n# figure: baseline {baseline:?}"
    );

    // Measured 0.365 rad·s, 0.504 s mean settling, every step settled, no fall.
    assert!(proposed.iae_rad_s <= 0.42, "{proposed:?}");
    assert!(proposed.settling_time_s <= 0.58, "{proposed:?}");
    assert_eq!(proposed.unsettled, 0, "{proposed:?}");
    assert_eq!(proposed.falls, 0, "{proposed:?}");
    // The paper's Fig. 10 design: measured 2.010 rad·s, 11 unsettled, 1 fall.
    assert!(paper.iae_rad_s <= 2.31, "{paper:?}");
    assert!(paper.falls <= 1, "{paper:?}");
    // The per-joint baseline: measured 1.355 rad·s, 1 unsettled, no fall.
    assert!(baseline.iae_rad_s <= 1.56, "{baseline:?}");
    assert_eq!(baseline.falls, 0, "{baseline:?}");
    // The headline: the proposed design at under half the per-joint baseline's IAE (0.27 measured).
    assert!(
        proposed.iae_rad_s <= 0.5 * baseline.iae_rad_s,
        "{proposed:?} vs {baseline:?}"
    );
    assert!(proposed.iae_rad_s < paper.iae_rad_s);
}

/// What each part of the proposed design is worth, on the nominal plant of each structure. The
/// feed-forward carries both (3.6x / 3.9x the IAE without it). The delay compensation and the
/// hysteresis inverse model the nominal structure (dead time plus lag, the play operator): on a
/// plant of that structure (`[sim.truth]` = fit / play / lag, no Stribeck friction) the IAE
/// without the predictor is 82 % higher with 15 steps unsettled, and without the inverse 12 %
/// higher with 43 % longer settling; the inverse at its full share instead of the tuned 0.23
/// lowers the IAE by 7 % and leaves 3 steps unsettled. On the truth plant the predictor is worth
/// 3 % of IAE and one unsettled step (over the 30 drawn plants of docs/results.md 21 unsettled
/// steps without it, 1 with it). The schedule is worth nothing on this suite at these gains: without it the
/// IAE is 3-4 % lower on both plants.
#[test]
fn each_part_of_the_proposed_controller_matters() {
    let whole = nominal(&step_test(&["--controller", "proposed"]), "proposed");
    let feedforward = proposed_without("feedforward");
    let schedule = proposed_without("schedule");
    let delay = proposed_without("delay");
    eprintln!(
        "# figure: whole {whole:?}\n# figure: -feedforward {feedforward:?}\n# figure: -schedule {schedule:?}\n# figure: -delay {delay:?}"
    );
    assert!(
        feedforward.iae_rad_s >= 3.0 * whole.iae_rad_s,
        "{feedforward:?}"
    );
    assert!(feedforward.unsettled >= 4, "{feedforward:?}");
    assert!(
        (schedule.iae_rad_s - whole.iae_rad_s).abs() <= 0.1 * whole.iae_rad_s,
        "{schedule:?} against {whole:?}: the schedule's worth changed (docs/results.md)"
    );
    assert!(
        delay.iae_rad_s > whole.iae_rad_s,
        "{delay:?} against {whole:?}"
    );
    assert!(
        delay.unsettled > whole.unsettled,
        "{delay:?} against {whole:?}"
    );

    let nominal_structure = [
        ("muscle", "\"fit\""),
        ("hysteresis", "\"play\""),
        ("pneumatics", "\"lag\""),
        ("stribeck", "false"),
    ];
    let config = config_with("structure", &nominal_structure);
    let config = config.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["--config", config, "--controller", "proposed"];
        args.extend_from_slice(extra);
        nominal(&step_test(&args), "proposed")
    };
    let structure = run(&[]);
    let structure_no_delay = run(&["--disable", "delay"]);
    let structure_no_hysteresis = run(&["--disable", "hysteresis"]);
    let mut full_share = nominal_structure.to_vec();
    full_share.push(("control.proposed.hysteresis_share", "1.0"));
    let full_share = config_with("structure-share", &full_share);
    let structure_full_share = nominal(
        &step_test(&[
            "--config",
            full_share.to_str().unwrap(),
            "--controller",
            "proposed",
        ]),
        "proposed",
    );
    eprintln!(
        "# figure: nominal structure {structure:?}\n# figure: -delay {structure_no_delay:?}\n\
         # figure: -hysteresis {structure_no_hysteresis:?}\n\
         # figure: hysteresis share 1 {structure_full_share:?}"
    );
    assert!(
        structure_no_delay.iae_rad_s >= 1.5 * structure.iae_rad_s,
        "{structure_no_delay:?} against {structure:?}"
    );
    assert!(structure_no_delay.unsettled >= 10, "{structure_no_delay:?}");
    assert!(
        structure_no_hysteresis.iae_rad_s >= 1.05 * structure.iae_rad_s,
        "{structure_no_hysteresis:?} against {structure:?}"
    );
    assert!(
        structure_no_hysteresis.settling_time_s >= 1.25 * structure.settling_time_s,
        "{structure_no_hysteresis:?} against {structure:?}"
    );
    assert!(
        structure_full_share.iae_rad_s < structure.iae_rad_s,
        "{structure_full_share:?} against {structure:?}"
    );
    assert!(
        structure_full_share.unsettled > structure.unsettled,
        "{structure_full_share:?} against {structure:?}"
    );
}

/// On plants the tuning never saw, drawn around the truth plant, the proposed controller beats
/// the per-joint baseline on every plant and its worst plant is under half the baseline's worst.
#[test]
fn proposed_beats_the_baseline_on_drawn_plants() {
    let report = step_test(&["--plants", "3", "--plant-seed", "5000"]);
    let plants = |name: &str| -> Vec<Figures> {
        controller(&report, name)["plants"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| Figures::of(&p["summary"]))
            .collect()
    };
    let worst = |name: &str| Figures::of(&controller(&report, name)["summary_worst"]);
    let (proposed, baseline) = (plants("proposed"), plants("baseline"));
    assert_eq!(proposed.len(), 3);
    assert_eq!(baseline.len(), 3);
    eprintln!("# figure: proposed {proposed:?}\n# figure: baseline {baseline:?}");
    for (i, (p, b)) in proposed.iter().zip(&baseline).enumerate() {
        assert!(p.iae_rad_s < b.iae_rad_s, "plant {i}: {p:?} vs {b:?}");
        assert_eq!(p.falls, 0, "plant {i}: {p:?}");
    }
    // Measured: worst plant 0.417 against 1.522 rad·s.
    let (wp, wb) = (worst("proposed"), worst("baseline"));
    assert!(wp.iae_rad_s <= 0.5 * wb.iae_rad_s, "{wp:?} vs {wb:?}");
    assert!(wp.iae_rad_s <= 0.48, "{wp:?}");
}

/// `assets/arm.toml` with the values of `keys` replaced, written to a file of its own named after
/// `tag`; its path. A key is a name set once in the file (`hysteresis` the `[sim.truth]` one) or
/// `section.name` for a name that more sections set (`control.proposed.hysteresis_share`).
fn config_with(tag: &str, keys: &[(&str, &str)]) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/arm.toml"))
        .unwrap();
    let mut replaced = vec![0; keys.len()];
    let mut section = String::new();
    let text: Vec<String> = text
        .lines()
        .map(|l| {
            if let Some(name) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
                section = name.to_owned();
            }
            for (k, (key, value)) in keys.iter().enumerate() {
                let (in_section, name) = match key.rsplit_once('.') {
                    Some((sec, name)) => (sec == section, name),
                    None => (true, *key),
                };
                // `hysteresis = true` is the ablation switch, `hysteresis = "..."` the truth model.
                let prefix = format!("{name} = ");
                if in_section
                    && l.starts_with(&prefix)
                    && !(l.ends_with("true") && name == "hysteresis")
                {
                    replaced[k] += 1;
                    return format!("{name} = {value}");
                }
            }
            l.to_owned()
        })
        .collect();
    for ((key, _), n) in keys.iter().zip(&replaced) {
        assert_eq!(*n, 1, "assets/arm.toml sets {key} once");
    }
    let path = std::env::temp_dir().join(format!("pneumarm-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, text.join("\n")).unwrap();
    path
}

/// Under a heavy payload the upright arm's nominal linear model falls over on its own (the links
/// above each joint lean out with it, and that gravity coupling outweighs the muscles' stiffness
/// at the least pressures that hold the arm). The proposed controller's predictor carries that
/// model; an open-loop Smith predictor let the arm fall here within seconds. Small steps of the
/// heaviest and the lightest joint at 0.431 kg (the browser test's payload) must settle.
#[test]
fn a_heavy_payload_on_the_upright_arm_holds() {
    let config = config_with("heavy", &[("payload_kg", "0.431")]);
    let suite = std::env::temp_dir().join(format!("pneumarm-heavy-{}.json", std::process::id()));
    let steps = r#"{"steps":[
        {"joint":1,"from_deg":0,"to_deg":1,"pose_deg":[0,0,0,0,0,0],"hold_s":5},
        {"joint":5,"from_deg":0,"to_deg":2,"pose_deg":[0,0,0,0,0,0],"hold_s":5}]}"#;
    std::fs::write(&suite, steps).unwrap();
    let report = step_test(&[
        "--config",
        config.to_str().unwrap(),
        "--suite",
        suite.to_str().unwrap(),
    ]);
    for name in ["proposed", "paper", "baseline"] {
        eprintln!("# figure: {name} {:?}", nominal(&report, name));
    }
    let proposed = nominal(&report, "proposed");
    assert_eq!(proposed.falls, 0, "{proposed:?}");
    assert_eq!(proposed.unsettled, 0, "{proposed:?}");
    // Measured: 0.0166 rad·s, the joint-1 step settling at 4.99 s of its 5 s hold (the paper's
    // design 0.091 with both steps unsettled, the baseline 0.030 with one).
    assert!(proposed.iae_rad_s <= 0.019, "{proposed:?}");
    let baseline = nominal(&report, "baseline");
    assert_eq!(baseline.falls, 0, "{baseline:?}");
}
