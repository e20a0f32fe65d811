//! The muscle against the measured figures of docs/design.md §2.3.

use super::hysteresis::PressureHysteresis;
use super::*;
use crate::config::ArmConfig;
use proptest::prelude::*;

fn cfg() -> MuscleConfig {
    ArmConfig::builtin().unwrap().muscle
}

fn muscle() -> Muscle {
    Muscle::from_config(&cfg()).unwrap()
}

/// The fit reproduces the measured DMSP-10-250 map of Martens & Boblan at 6.2 bar within 3 N
/// (their fit's RMSE is ≈ 1 N).
#[test]
fn fit_matches_the_measured_250_mm_map() {
    let mut c = cfg();
    c.force_scale = 1.0;
    c.contraction_scale = 1.0;
    c.nominal_length_m = 0.25;
    c.p_max_pa = 6.2e5;
    let m = Muscle::from_config(&c).unwrap();
    for (kappa_pct, measured_n) in [
        (0.0, 516.0),
        (6.4, 261.0),
        (12.4, 143.0),
        (18.4, 35.0),
        (20.8, 0.0),
    ] {
        let f = m.force_n(6.2e5, kappa_pct / 100.0);
        assert!(
            (f - measured_n).abs() < 3.0,
            "κ {kappa_pct} %: {f} vs {measured_n}"
        );
    }
}

/// κ_max of the 150 mm muscle: ≈ 15 % at 6 bar, ≈ 6.6 % at 3 bar (docs/design.md §2.3), within
/// 0.3 points; Hunt's 153 mm muscle reaches 14.9 % at 620 kPa (within 0.6 points).
#[test]
fn short_muscle_contracts_less() {
    let m = muscle();
    let k6 = 100.0 * m.kappa_max(6e5);
    let k3 = 100.0 * m.kappa_max(3e5);
    assert!((k6 - 14.9).abs() < 0.3, "{k6}");
    assert!((k3 - 6.6).abs() < 0.3, "{k3}");
    assert!((100.0 * m.kappa_max(6.2e5) - 14.9).abs() < 0.6);
    assert!((k6 / 100.0 - m.kappa_max_at_p_max()).abs() < 1e-12);
    assert!(m.force_n(6e5, k6 / 100.0 + 1e-4) == 0.0);
    assert!(m.force_n(6e5, k6 / 100.0 - 1e-3) > 0.0);
    // Unpressurised, the contracted muscle is slack.
    assert_eq!(m.force_n(0.0, 0.02), 0.0);
}

/// Festo's stretch figures: 539 / 629 N at 6 bar and −1 / −2 % (within 1 N: two points, exact
/// fit); 54 / 128 / 232 N of passive force unpressurised (least squares, within 5 N).
#[test]
fn stretch_matches_festo_figures() {
    let m = muscle();
    for (p_pa, s_pct, festo_n, tol) in [
        (6e5, 1.0, 539.0, 1.0),
        (6e5, 2.0, 629.0, 1.0),
        (0.0, 1.0, 54.0, 5.0),
        (0.0, 2.0, 128.0, 5.0),
        (0.0, 3.0, 232.0, 5.0),
    ] {
        let f = m.force_n(p_pa, -s_pct / 100.0);
        assert!(
            (f - festo_n).abs() < tol,
            "{p_pa} Pa, −{s_pct} %: {f} vs {festo_n}"
        );
    }
    // Far below the fit's own extrapolation into stretch (≈ 1,100 N at 6 bar, −3 %).
    assert!(m.force_n(6e5, -0.03) < 800.0);
}

#[test]
fn working_area() {
    let m = muscle();
    assert!(m.in_working_area(3e5, 0.04));
    assert!(!m.in_working_area(3e5, 0.10), "past κ_max(3 bar)");
    assert!(!m.in_working_area(6e5, -0.031), "over-stretched");
    assert!(!m.in_working_area(7e5, 0.0), "above p_max");
    assert!(!m.in_working_area(-1.0, 0.0));
}

/// Hunt's ±15.6 kPa gives a force band of 10-25 N at 6 bar over the useful contractions.
#[test]
fn hysteresis_follows_direction() {
    let m = muscle();
    let mut h = PressureHysteresis::new(m.hysteresis_pa(), 0.0);
    for i in 0..=60 {
        h.update(1e4 * i as f64);
    }
    assert!((h.effective_pressure_pa() - (6e5 - 15_600.0)).abs() < 1e-9);
    let rising = m.force_n(h.effective_pressure_pa(), 0.06);
    h.update(6e5 + 5e4);
    h.update(6e5);
    assert!((h.effective_pressure_pa() - (6e5 + 15_600.0)).abs() < 1e-9);
    let falling = m.force_n(h.effective_pressure_pa(), 0.06);
    let band = falling - rising;
    assert!((10.0..=25.0).contains(&band), "{band} N");
    // A small reversal inside the band does not move the effective pressure.
    let before = h.effective_pressure_pa();
    h.update(6e5 + 1e4);
    assert_eq!(h.effective_pressure_pa(), before);
}

#[test]
fn bad_muscles_are_refused() {
    let mut c = cfg();
    c.p_max_pa = 9e5;
    assert!(
        Muscle::from_config(&c)
            .unwrap_err()
            .to_string()
            .contains("muscle.p_max_pa")
    );
    let mut c = cfg();
    c.stretch.truncate(1);
    assert!(
        Muscle::from_config(&c)
            .unwrap_err()
            .to_string()
            .contains("muscle.stretch")
    );
    let mut c = cfg();
    c.stretch[1].force_n.pop();
    assert!(
        Muscle::from_config(&c)
            .unwrap_err()
            .to_string()
            .contains("muscle.stretch[2]")
    );
    let mut c = cfg();
    c.fit.e = -91.0;
    assert!(Muscle::from_config(&c).is_err());
}

proptest! {
    #[test]
    fn force_grows_with_pressure_and_falls_with_contraction(
        p in 0.0f64..6e5, dp in 1.0f64..1e5, k in -0.03f64..0.15, dk in 1e-4f64..0.02,
    ) {
        let m = muscle();
        prop_assert!(m.force_n(p + dp, k) >= m.force_n(p, k));
        prop_assert!(m.force_n(p, k + dk) <= m.force_n(p, k) + 1e-9);
    }

    #[test]
    fn pressure_for_force_inverts_force(p in 0.0f64..6e5, k in -0.03f64..0.14) {
        let m = muscle();
        let f = m.force_n(p, k);
        if f > 1.0 {
            let back = m.pressure_for_force_pa(f, k).unwrap();
            prop_assert!((back - p).abs() < 1e-3, "{back} vs {p} at κ {k}, F {f}");
        } else {
            // Slack: the lowest pressure giving that force is at most p.
            prop_assert!(m.pressure_for_force_pa(f, k).unwrap() <= p + 1e-6);
        }
    }
}
