//! The control figures of docs/results.md ("The three controllers") guarded: `pneumarm step-test`
//! on the default truth plant with the gains of `assets/arm.toml`, the proposed controller with
//! each of its parts switched off (`--disable`), and the three controllers on plants drawn from
//! `[sim.uncertainty]` with seeds that neither the tuning (which sees only the nominal truth
//! plant) nor the figures (seeds 1000-1029) use.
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

    // Measured 0.337 rad·s, 1.15 s mean settling, 1 unsettled step, no fall.
    assert!(proposed.iae_rad_s <= 0.39, "{proposed:?}");
    assert!(proposed.settling_time_s <= 1.33, "{proposed:?}");
    assert!(proposed.unsettled <= 1, "{proposed:?}");
    assert_eq!(proposed.falls, 0, "{proposed:?}");
    // The paper's Fig. 10 design: measured 1.659 rad·s, 11 unsettled, 1 fall.
    assert!(paper.iae_rad_s <= 1.91, "{paper:?}");
    assert!(paper.falls <= 1, "{paper:?}");
    // The per-joint baseline: measured 1.228 rad·s, 9 unsettled, no fall.
    assert!(baseline.iae_rad_s <= 1.41, "{baseline:?}");
    assert_eq!(baseline.falls, 0, "{baseline:?}");
    // The headline: the proposed design at under half the per-joint baseline's IAE (0.27 measured).
    assert!(
        proposed.iae_rad_s <= 0.5 * baseline.iae_rad_s,
        "{proposed:?} vs {baseline:?}"
    );
    assert!(proposed.iae_rad_s < paper.iae_rad_s);
}

/// Every part of the proposed design earns its place on the truth plant: switched off, the IAE
/// rises (feed-forward: about 8x; schedule, delay compensation, hysteresis inverse: 8-10 %).
#[test]
fn each_part_of_the_proposed_controller_matters() {
    let whole = nominal(&step_test(&["--controller", "proposed"]), "proposed");
    let feedforward = proposed_without("feedforward");
    let schedule = proposed_without("schedule");
    let delay = proposed_without("delay");
    let hysteresis = proposed_without("hysteresis");
    eprintln!(
        "# figure: whole {whole:?}\n# figure: -feedforward {feedforward:?}\n# figure: -schedule {schedule:?}\n\
         # figure: -delay {delay:?}\n# figure: -hysteresis {hysteresis:?}"
    );

    assert!(
        feedforward.iae_rad_s >= 3.0 * whole.iae_rad_s,
        "{feedforward:?}"
    );
    assert!(feedforward.unsettled >= 5, "{feedforward:?}");
    for (part, without) in [
        ("schedule", schedule),
        ("delay", delay),
        ("hysteresis", hysteresis),
    ] {
        assert!(
            without.iae_rad_s >= 1.04 * whole.iae_rad_s,
            "without {part}: {without:?} against {whole:?}"
        );
    }
    // Without delay compensation or the schedule the steps also settle later.
    assert!(
        delay.settling_time_s >= 1.2 * whole.settling_time_s,
        "{delay:?}"
    );
    assert!(
        schedule.settling_time_s >= 1.1 * whole.settling_time_s,
        "{schedule:?}"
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
    // Measured: worst plant 0.375 against 1.432 rad·s.
    let (wp, wb) = (worst("proposed"), worst("baseline"));
    assert!(wp.iae_rad_s <= 0.5 * wb.iae_rad_s, "{wp:?} vs {wb:?}");
    assert!(wp.iae_rad_s <= 0.43, "{wp:?}");
}
