//! Tests of the load-dependent limits against the exact surface and the "done when".

use super::*;
use crate::config::Mounting;
use proptest::prelude::*;
use std::sync::OnceLock;

fn cfg() -> ArmConfig {
    ArmConfig::builtin().unwrap()
}

/// The fit takes a moment in debug builds: build it once for all tests.
pub(super) fn limits() -> &'static LoadLimits {
    static L: OnceLock<LoadLimits> = OnceLock::new();
    L.get_or_init(|| LoadLimits::from_config(&cfg()).unwrap())
}

fn deg(v: f64) -> f64 {
    v.to_radians()
}

#[test]
fn unloaded_range_is_about_thirty_degrees() {
    let l = limits();
    let [lo, hi] = l.limit_for_torque_rad(0, 0.0).unwrap();
    assert!((lo + hi).abs() < 1e-9, "symmetric: {lo} {hi}");
    assert!(
        (deg(28.0)..=deg(32.0)).contains(&hi),
        "{}°",
        hi.to_degrees()
    );
    assert!((l.qmax_for_torque_rad(0, 0.0).unwrap() - hi).abs() < deg(0.05));
}

#[test]
fn fit_error_is_within_a_twentieth_of_a_degree() {
    let l = limits();
    assert!(
        l.fit_error_rad() <= deg(0.05),
        "{}°",
        l.fit_error_rad().to_degrees()
    );
    assert!(l.fit_error_rad() > 0.0, "measured, not assumed");
}

#[test]
fn unreachable_torque_is_a_typed_error() {
    let l = limits();
    for tau in [100.0, -100.0] {
        match l.limit_for_torque_rad(0, tau) {
            Err(LimitError::Unreachable {
                joint: Some(1),
                min_nm,
                max_nm,
                ..
            }) => {
                assert!(min_nm < 0.0 && max_nm > 0.0 && max_nm < 100.0);
            }
            other => panic!("{other:?}"),
        }
        assert!(l.qmax_for_torque_rad(0, tau).is_err());
    }
    assert!(matches!(
        l.limit_for_torque_rad(0, f64::NAN),
        Err(LimitError::NotFinite { .. })
    ));
    let s = l.surface(0);
    assert!(matches!(
        s.pressures_for_torque(0.0, 100.0),
        Err(LimitError::TorqueOutOfRange { .. })
    ));
    assert!(matches!(
        s.pressures_for_torque(deg(60.0), 0.0),
        Err(LimitError::AngleOutOfRange { .. })
    ));
}

#[test]
fn torques_just_beyond_the_centred_domain_fall_back_to_exact() {
    let l = limits();
    let (_, t) = l.fit(0).domain();
    // Slightly more torque than θ = 0 can hold: the interval exists but excludes 0.
    let tau = t + 0.05;
    let [lo, hi] = l.limit_for_torque_rad(0, tau).unwrap();
    assert!(lo < hi && hi < 0.0, "{lo} {hi}");
    assert!(matches!(
        l.qmax_for_torque_rad(0, tau),
        Err(LimitError::NotCentred { joint: Some(1), .. })
    ));
}

/// The "done when": leaning further (joint 1 growing) shrinks joint 1's limit.
#[test]
fn joint_1_limit_shrinks_as_the_arm_leans() {
    let l = limits();
    let chain = cfg().chain().unwrap();
    for shape in [
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, 0.5, 0.5, 0.5, 0.5, 0.5],
    ] {
        let mut previous = f64::INFINITY;
        for k in 0..=40 {
            let a = deg(0.5 * k as f64);
            let q: Vec<f64> = shape.iter().map(|s| s * a).collect();
            let qmax = l.qmax_rad(&chain, &q).unwrap()[0];
            assert!(
                qmax < previous,
                "at {}°: {qmax} ≥ {previous}",
                a.to_degrees()
            );
            previous = qmax;
        }
        assert!(
            previous < deg(25.0),
            "the lean must cost range: {}°",
            previous.to_degrees()
        );
    }
}

/// The "done when": with no gravity torque every joint has the unloaded limit.
#[test]
fn horizontal_mounting_gives_every_joint_the_unloaded_limit() {
    let mut c = cfg();
    c.chain.mounting = Mounting::Horizontal;
    let l = LoadLimits::from_config(&c).unwrap();
    let chain = c.chain().unwrap();
    let unloaded = l.qmax_for_torque_rad(0, 0.0).unwrap();
    for q in [[0.0; 6], [0.3, -0.2, 0.4, 0.1, -0.4, 0.2]] {
        let qmax = l.qmax_rad(&chain, &q).unwrap();
        assert!(
            qmax.iter().all(|v| (v - unloaded).abs() < 1e-12),
            "{qmax:?}"
        );
    }
    // Upright, the same pose costs joint 1 range.
    let up = limits()
        .qmax_rad(&chain, &[0.3, -0.2, 0.4, 0.1, -0.4, 0.2])
        .unwrap();
    assert!(up[0] < unloaded - deg(1.0));
}

#[test]
fn bad_joint_vectors_are_errors() {
    let l = limits();
    let chain = cfg().chain().unwrap();
    assert_eq!(
        l.limits_rad(&chain, &[0.0; 5]),
        Err(LimitError::JointCount {
            expected: 6,
            got: 5
        })
    );
    assert!(matches!(
        l.qmax_rad(&chain, &[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]),
        Err(LimitError::NotFinite { joint: Some(3) })
    ));
}

#[test]
fn arm_too_heavy_for_its_muscles_is_refused_naming_the_joint() {
    let mut c = cfg();
    c.masses.segment_kg = vec![0.8];
    // The data alone is fine; the model check refuses it.
    c.validate().unwrap();
    let e = check_config(&c).unwrap_err().to_string();
    assert!(e.contains("joint 1") && e.contains("needs up to"), "{e}");
    // The unloaded joint is fine with a light arm.
    let mut c = cfg();
    c.masses.segment_kg = vec![0.05];
    check_config(&c).unwrap();
}

#[test]
fn margin_is_one_centred_and_zero_at_the_limit() {
    let lim = [-0.4, 0.5];
    assert_eq!(margin(0.0, lim), 1.0);
    assert!((margin(0.5, lim)).abs() < 1e-15);
    assert!((margin(-0.2, lim) - 0.5).abs() < 1e-15);
    assert!(margin(0.6, lim) < 0.0);
    assert_eq!(margin(0.1, [-0.4, -0.1]), -1.0);
}

#[test]
fn slopes_match_the_pressure_pair() {
    let s = limits().surface(0);
    // Muscle 1 works (positive torque), muscle 2 is at its floor.
    let (theta, tau) = (deg(10.0), 1.0);
    let slopes = s.pressure_slopes(theta, tau).unwrap();
    let floor = s.floor_pressures_pa(theta).unwrap();
    assert_eq!(slopes.pressure_pa[1], floor[1]);
    assert_eq!(slopes.contracting, 0);
    assert!(slopes.dtau_dp_nm_per_pa[0] > 0.0 && slopes.dtau_dp_nm_per_pa[1] < 0.0);
    let j = s.joint();
    // Along either isotorque slope (the other muscle held) the torque stays put.
    let h = 1e-4;
    for (i, slope) in slopes.dp_dtheta_pa_per_rad.iter().enumerate() {
        let mut p = slopes.pressure_pa;
        p[i] += slope * h;
        let drift = j.torque_nm(theta + h, p) - tau;
        assert!(drift.abs() < 1e-5, "muscle {}: {drift}", i + 1);
    }
    // Holding muscle 1 further contracted needs more pressure in it; the stretching muscle 2
    // gets stronger and would need less. The two slopes differ in size.
    let [c, e] = slopes.dp_dtheta_pa_per_rad;
    assert!(c > 0.0 && e < 0.0, "{c} {e}");
    assert!((c + e).abs() > 0.05 * c, "{c} vs {e}");
    // The feed-forward slope is the derivative of the minimal pair.
    let a = s.pressures_for_torque(theta + h, tau).unwrap();
    let b = s.pressures_for_torque(theta - h, tau).unwrap();
    for i in 0..2 {
        let fd = (a[i] - b[i]) / (2.0 * h);
        let ff = slopes.feedforward_dp_dtheta_pa_per_rad[i];
        assert!(
            (fd - ff).abs() <= 1e-3 * fd.abs().max(1.0),
            "{i}: {fd} vs {ff}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The q_max Jacobian matches finite differences of q_max(q) away from τ = 0.
    #[test]
    fn qmax_jacobian_matches_finite_differences(q in proptest::collection::vec(-0.4f64..0.4, 6)) {
        let l = limits();
        let chain = cfg().chain().unwrap();
        let (qmax, jac) = l.qmax_with_jacobian(&chain, &q).unwrap();
        let tau = l.torques_nm(&chain, &q).unwrap();
        prop_assert_eq!(&qmax, &l.qmax_rad(&chain, &q).unwrap());
        let h = 1e-6;
        for j in 0..6 {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[j] += h;
            qm[j] -= h;
            let a = l.qmax_rad(&chain, &qp).unwrap();
            let b = l.qmax_rad(&chain, &qm).unwrap();
            for i in 0..6 {
                if tau[i].abs() > 1e-3 {
                    let fd = (a[i] - b[i]) / (2.0 * h);
                    prop_assert!((fd - jac[(i, j)]).abs() < 1e-5, "({i},{j}): fd {fd} vs {}", jac[(i, j)]);
                }
            }
        }
    }

    /// The pair holds the torque, stays in [floor, p_max], and is minimal: one muscle sits at
    /// the floor and the other cannot be lowered.
    #[test]
    fn pressure_pair_is_minimal(theta_deg in -29.0f64..29.0, frac in 0.0f64..1.0) {
        let s = limits().surface(0);
        let theta = deg(theta_deg);
        let (lo, hi) = s.torque_span_nm(theta);
        let tau = lo + frac * (hi - lo);
        prop_assume!(lo < hi);
        let p = s.pressures_for_torque(theta, tau).unwrap();
        let j = s.joint();
        prop_assert!((j.torque_nm(theta, p) - tau).abs() < 1e-6, "{:?} gives {} not {tau}", p, j.torque_nm(theta, p));
        let p_max = j.muscle().p_max_pa();
        let floor = s.floor_pressures_pa(theta).unwrap();
        prop_assert!(p.iter().zip(floor).all(|(v, f)| (f..=p_max).contains(v)));
        prop_assert!(p[0] == floor[0] || p[1] == floor[1]);
        let agonist = usize::from(p[0] == floor[0]);
        if p[agonist] > floor[agonist] + 10.0 {
            // 10 Pa less in the agonist no longer reaches the torque.
            let mut lower = p;
            lower[agonist] -= 10.0;
            let short = j.torque_nm(theta, lower);
            prop_assert!(if agonist == 0 { short < tau } else { short > tau }, "{short} vs {tau}");
        }
    }

    /// At the interval's ends the torque (± reserve) is just holdable inside and not outside.
    #[test]
    fn interval_ends_are_the_feasibility_boundary(tau in -4.5f64..4.5) {
        let l = limits();
        let s = l.surface(0);
        let r = l.reserve_nm();
        let (lo, hi) = s.feasible_interval_rad(tau, r).unwrap();
        let holds = |t: f64| {
            let (a, b) = s.torque_span_nm(t);
            a <= tau - r && tau + r <= b
        };
        let eps = 1e-6;
        prop_assert!(holds(lo + eps) && holds(hi - eps) && holds(0.5 * (lo + hi)));
        let edge = s.half_range_rad();
        prop_assert!(hi >= edge - 1e-12 || !holds(hi + eps));
        prop_assert!(lo <= -edge + 1e-12 || !holds(lo - eps));
        // Every pair inside the interval exists.
        let p = s.pressures_for_torque(0.5 * (lo + hi), tau);
        prop_assert!(p.is_ok());
    }

    /// The fit agrees with the exact interval.
    #[test]
    fn fit_matches_exact(tau in -5.0f64..5.0) {
        let l = limits();
        let (a, b) = l.fit(0).domain();
        prop_assume!(a <= tau && tau <= b);
        let [lo, hi] = l.limit_for_torque_rad(0, tau).unwrap();
        let (elo, ehi) = l.surface(0).feasible_interval_rad(tau, l.reserve_nm()).unwrap();
        prop_assert!((lo - elo).abs() <= deg(0.05) && (hi - ehi).abs() <= deg(0.05),
            "τ {tau}: fit [{lo}, {hi}] exact [{elo}, {ehi}]");
        let qmax = l.qmax_for_torque_rad(0, tau).unwrap();
        prop_assert!((qmax - (-elo).min(ehi)).abs() <= deg(0.05), "τ {tau}: {qmax}");
        // θ_lo(τ) = −θ_hi(−τ): the mirror symmetry the fit relies on.
        let (mlo, mhi) = l.surface(0).feasible_interval_rad(-tau, l.reserve_nm()).unwrap();
        prop_assert!((elo + mhi).abs() < 1e-9 && (ehi + mlo).abs() < 1e-9);
    }
}

/// Joints with different mechanical stops get their own surface and fit; the stop caps the
/// unloaded limit.
#[test]
fn mechanical_stops_cap_the_limits() {
    let mut c = cfg();
    c.limits.qmax_deg = vec![20.0];
    c.limits.mechanical_deg = vec![40.0, 40.0, 25.0, 25.0, 25.0, 25.0];
    let l = LoadLimits::from_config(&c).unwrap();
    let chain = c.chain().unwrap();
    let qmax = l.qmax_rad(&chain, &[0.0; 6]).unwrap();
    assert!((qmax[0] - limits().qmax_rad(&chain, &[0.0; 6]).unwrap()[0]).abs() < 1e-12);
    for q in &qmax[2..] {
        assert!((q - deg(25.0)).abs() < deg(0.05), "{}°", q.to_degrees());
    }
    assert!(l.fit_error_rad() <= deg(0.05));
    assert!(matches!(
        l.surface(3).pressures_for_torque(deg(26.0), 0.0),
        Err(LimitError::AngleOutOfRange { .. })
    ));
}
