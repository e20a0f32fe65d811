//! Tests of the IK solver: properties on random chains and the `tests/data` sets.

use super::*;
use crate::ik::path::PathSolver;
use proptest::prelude::*;

pub(crate) fn data_chain() -> Chain {
    Chain::new(&[0.1; 6], 0.0).unwrap()
}

pub(crate) fn read_csv(name: &str) -> Vec<Vec<f64>> {
    let path = format!("{}/../tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect()
}

fn kkt_residual_small(chain: &Chain, qmax: &[f64], method: Method, s: &Solution) -> bool {
    let opts = Options {
        method,
        ..Options::default()
    };
    let cost = cost_of(method, qmax);
    let target = chain.forward(&s.q_rad);
    let problem = Problem {
        chain,
        target_m: target,
        cost,
        offset: None,
    };
    let newton = Newton::new(&s.q_rad, s.lambda);
    newton.residuals(&problem).stationarity < opts.tol_stationarity * 10.0
}

#[test]
fn straight_line_target_bends_and_converges() {
    let c = data_chain();
    let qmax = [30f64.to_radians(); 6];
    let s = solve(&c, &qmax, [0.55, 0.0], &[0.0; 6], &Options::default()).unwrap();
    assert!((c.forward(&s.q_rad) - Point2::new(0.55, 0.0)).norm() < 1e-9);
    assert!(s.q_rad.iter().any(|q| q.abs() > 1e-3));
}

#[test]
fn unreachable_reports_closest_point() {
    let c = data_chain();
    let qmax = [30f64.to_radians(); 6];
    match solve(&c, &qmax, [0.0, 0.9], &[0.0; 6], &Options::default()) {
        Err(IkError::Unreachable {
            closest_m,
            distance_m,
        }) => {
            assert!(distance_m > 0.3, "{distance_m}");
            assert!(Point2::from(closest_m).coords.norm() <= 0.6 + 1e-9);
        }
        other => panic!("{other:?}"),
    }
    // Within reach of the free chain but not inside ±30°: folded back behind the base.
    match solve(&c, &qmax, [-0.05, 0.0], &[0.0; 6], &Options::default()) {
        Err(IkError::Unreachable { distance_m, .. }) => assert!(distance_m > 0.01),
        other => panic!("{other:?}"),
    }
}

#[test]
fn invalid_input_is_typed() {
    let c = data_chain();
    let qmax = [0.5; 6];
    let o = Options::default();
    assert!(matches!(
        solve(&c, &qmax, [f64::NAN, 0.0], &[0.0; 6], &o),
        Err(IkError::InvalidInput(InvalidInput::Target(..)))
    ));
    assert!(matches!(
        solve(&c, &qmax[..5], [0.3, 0.0], &[0.0; 6], &o),
        Err(IkError::InvalidInput(InvalidInput::LimitCount {
            got: 5,
            n: 6
        }))
    ));
    assert!(matches!(
        solve(
            &c,
            &[0.5, 0.5, 0.5, -0.1, 0.5, 0.5],
            [0.3, 0.0],
            &[0.0; 6],
            &o
        ),
        Err(IkError::InvalidInput(InvalidInput::Limit { joint: 4, .. }))
    ));
    assert!(matches!(
        solve(&c, &qmax, [0.3, 0.0], &[0.0, 0.6, 0.0, 0.0, 0.0, 0.0], &o),
        Err(IkError::InvalidInput(InvalidInput::Seed { joint: 2, .. }))
    ));
}

#[test]
fn random_targets_reached_at_best_optimum() {
    let c = data_chain();
    let qmax = [30f64.to_radians(); 6];
    let opts = Options::default();
    let rows = read_csv("optimum_random.csv");
    let (mut total, mut at_best) = (0, 0);
    for row in &rows {
        let s = solve(&c, &qmax, [row[0], row[1]], &[0.0; 6], &opts)
            .unwrap_or_else(|e| panic!("target ({}, {}): {e}", row[0], row[1]));
        assert!(s.residual_m <= 1e-9);
        assert!((c.forward(&s.q_rad) - Point2::new(row[0], row[1])).norm() <= 1e-9);
        assert!(cost::limit_ratio(&s.q_rad, &qmax) < 1.0);
        let gap = (s.cost - row[2]) / row[2].abs().max(1e-12);
        assert!(gap > -1e-6, "better than the answer key by {gap}");
        total += 1;
        if gap <= 1e-9 {
            at_best += 1;
        }
    }
    assert!(
        at_best * 100 >= total * 99,
        "{at_best} of {total} at the best optimum"
    );
}

#[test]
fn path_stays_inside_limits_where_unweighted_exceeds_them() {
    let c = data_chain();
    let qmax = [30f64.to_radians(); 6];
    let barrier = Options::default();
    let unweighted = Options {
        method: Method::Unweighted,
        ..Options::default()
    };
    let optimum = read_csv("optimum_path.csv");
    let mut pb = PathSolver::new(&c, &qmax, &[0.0; 6], &barrier);
    let mut pu = PathSolver::new(&c, &qmax, &[0.0; 6], &unweighted);
    let mut exceed = 0;
    let mut worst_barrier: f64 = 0.0;
    for row in &optimum {
        let b = pb.next_point([row[0], row[1]]);
        let u = pu.next_point([row[0], row[1]]);
        assert!(b.attempt.error.is_none() && u.attempt.error.is_none());
        assert!(!b.branch_jump && !u.branch_jump);
        let sb = &b.attempt.solution;
        worst_barrier = worst_barrier.max(cost::limit_ratio(&sb.q_rad, &qmax));
        assert!(
            (sb.cost - row[2]).abs() <= 1e-9 * row[2],
            "{} vs {}",
            sb.cost,
            row[2]
        );
        if cost::limit_ratio(&u.attempt.solution.q_rad, &qmax) > 1.0 {
            exceed += 1;
        }
    }
    assert_eq!(exceed, 92);
    assert!(worst_barrier < 0.931, "{worst_barrier}");
}

#[test]
fn short_and_long_chains_with_per_joint_limits() {
    let opts = Options::default();
    let c2 = Chain::new(&[0.3, 0.2], 0.4).unwrap();
    let q2 = [1.2, 2.0];
    let t = c2.forward(&[0.5, -1.0]);
    let s = solve(&c2, &q2, [t.x, t.y], &[0.0; 2], &opts).unwrap();
    assert!((c2.forward(&s.q_rad) - t).norm() < 1e-9);
    let l: Vec<f64> = (0..12).map(|i| 0.05 + 0.005 * i as f64).collect();
    let c12 = Chain::new(&l, 1.0).unwrap();
    let q12: Vec<f64> = (0..12).map(|i| 0.3 + 0.02 * i as f64).collect();
    let qt: Vec<f64> = (0..12).map(|i| 0.2 * (i as f64 * 0.7).sin()).collect();
    let t = c12.forward(&qt);
    let s = solve(&c12, &q12, [t.x, t.y], &[0.0; 12], &opts).unwrap();
    assert!((c12.forward(&s.q_rad) - t).norm() < 1e-9);
    assert!(cost::limit_ratio(&s.q_rad, &q12) < 1.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn solution_reaches_target_inside_limits(
        n in 2usize..=12,
        u in proptest::collection::vec(-0.7f64..0.7, 12),
        lens in proptest::collection::vec(0.05f64..0.2, 12),
        lims in proptest::collection::vec(0.3f64..0.8, 12),
        base in -3.0f64..3.0,
        unweighted in proptest::bool::ANY,
    ) {
        let c = Chain::new(&lens[..n], base).unwrap();
        let qmax = &lims[..n];
        let qt: Vec<f64> = (0..n).map(|i| u[i] * qmax[i]).collect();
        let t = c.forward(&qt);
        let method = if unweighted { Method::Unweighted } else { Method::Barrier };
        let opts = Options { method, ..Options::default() };
        let s = solve(&c, qmax, [t.x, t.y], &vec![0.0; n], &opts);
        let s = s.map_err(|e| TestCaseError::fail(format!("{e}")))?;
        prop_assert!((c.forward(&s.q_rad) - t).norm() <= 1e-9);
        if !unweighted {
            prop_assert!(cost::limit_ratio(&s.q_rad, qmax) < 1.0);
        }
        prop_assert!(kkt_residual_small(&c, qmax, method, &s));
    }
}

/// Two-joint targets proptest found where the Newton iteration from the stretched chain stalled;
/// the feasibility restoration must recover them.
#[test]
fn stalled_two_joint_cases_recover() {
    let c = Chain::new(&[0.05, 0.05], 0.0).unwrap();
    for (u, lim) in [
        (
            [-0.589_143_919_655_392_8, -0.691_101_127_151_442_6],
            0.749_548_516_348_578_8,
        ),
        (
            [-0.689_999_668_749_621_7, -0.601_987_783_520_135_3],
            0.766_418_274_890_497_4,
        ),
    ] {
        let qmax = [lim, 0.3];
        let qt = [u[0] * qmax[0], u[1] * qmax[1]];
        let t = c.forward(&qt);
        let s = solve(&c, &qmax, [t.x, t.y], &[0.0; 2], &Options::default()).unwrap();
        assert!((c.forward(&s.q_rad) - t).norm() <= 1e-9);
        assert!(cost::limit_ratio(&s.q_rad, &qmax) < 1.0);
    }
}
