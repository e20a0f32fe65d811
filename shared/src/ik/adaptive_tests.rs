//! Tests of the continuation with load-dependent limits and of the naive approaches it replaces.

use super::adaptive::{AdaptiveOptions, consistent_targets, solve_adaptive};
use super::limit_fn::{ArmLimits, LimitFn};
use super::naive::{naive_composite, naive_refresh};
use super::newton::{Newton, Offset, Problem, Progress};
use super::*;
use crate::config::ArmConfig;
use crate::limits::LoadLimits;

fn self_consistent(chain: &Chain, lf: &dyn LimitFn, q: &[f64], t: [f64; 2]) -> bool {
    let m = lf.qmax_rad(q).unwrap();
    q.iter().zip(&m).all(|(a, b)| a.abs() < *b)
        && (chain.forward(q) - Point2::from(t)).norm() <= 1e-9
}

/// A strongly load-dependent stand-in: like gravity on an upright arm, a joint's limit shrinks
/// with the horizontal reach of the chain beyond it (down to 40 % of 0.6 rad).
fn synthetic(chain: &Chain) -> impl Fn(&[f64]) -> Option<JointVec> + '_ {
    move |q: &[f64]| {
        let pts = chain.joint_positions(q);
        let tool = pts[chain.n()];
        Some(
            (0..chain.n())
                .map(|i| {
                    let lever = (tool.x - pts[i].x).abs() / chain.reach_m();
                    0.6 * (1.0 - 0.6 * lever.min(1.0))
                })
                .collect(),
        )
    }
}

#[test]
fn homotopy_start_is_a_root_at_alpha_zero() {
    let c = Chain::new(&[0.1; 6], 0.3).unwrap();
    let qmax = [0.5; 6];
    let q0 = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2];
    let problem = Problem {
        chain: &c,
        target_m: Point2::new(0.3, 0.2),
        cost: cost::Cost::Barrier { qmax_rad: &qmax },
        offset: None,
    };
    let off = Offset::scaled_kkt(&problem, &q0, [0.7, -0.4], 1.0);
    let with = Problem {
        offset: Some(&off),
        ..problem
    };
    let mut n = Newton::new(&q0, [0.7, -0.4]);
    assert!(matches!(
        n.step(&with, &Options::default()),
        Ok(Progress::Converged(_))
    ));
    // Without the offset the same point is far from a KKT point.
    assert!(n.residuals(&problem).constraint_m > 0.01);
}

#[test]
fn constant_limits_give_the_fixed_solution() {
    let c = Chain::new(&[0.1; 6], 0.0).unwrap();
    let qmax: JointVec = std::iter::repeat_n(0.5, 6).collect();
    let lf = |_: &[f64]| Some(qmax.clone());
    let t = c.forward(&[0.2, -0.1, 0.3, 0.1, -0.2, 0.1]);
    let fixed = solve(&c, &qmax, [t.x, t.y], &[0.0; 6], &Options::default()).unwrap();
    let a = solve_adaptive(&c, &lf, [t.x, t.y], &AdaptiveOptions::default()).unwrap();
    for (x, y) in a.solution.q_rad.iter().zip(&fixed.q_rad) {
        assert!((x - y).abs() < 1e-8);
    }
}

#[test]
fn default_arm_random_targets_are_self_consistent() {
    let cfg = ArmConfig::builtin().unwrap();
    let chain = cfg.chain().unwrap();
    let limits = LoadLimits::from_config(&cfg).unwrap();
    let lf = ArmLimits {
        limits: &limits,
        chain: &chain,
    };
    let targets = consistent_targets(&chain, &lf, 1000, 40f64.to_radians(), 20240607);
    let opts = AdaptiveOptions::default();
    let mut solved = 0;
    for t in &targets {
        match solve_adaptive(&chain, &lf, *t, &opts) {
            Ok(s) => {
                assert!(self_consistent(&chain, &lf, &s.solution.q_rad, *t), "{t:?}");
                for (m, m_again) in s
                    .qmax_rad
                    .iter()
                    .zip(lf.qmax_rad(&s.solution.q_rad).unwrap())
                {
                    assert_eq!(*m, m_again, "reported limits are those at q");
                }
                solved += 1;
            }
            Err(
                IkError::NotConverged { .. }
                | IkError::Unreachable { .. }
                | IkError::LimitsUnavailable,
            ) => {}
            Err(e) => panic!("{t:?}: {e}"),
        }
    }
    assert!(solved >= 990, "{solved} of 1000 solved");
}

#[test]
fn strongly_coupled_limits_continuation_beats_the_naive_ways() {
    let c = Chain::new(&[0.1; 6], std::f64::consts::FRAC_PI_2).unwrap();
    let lf = synthetic(&c);
    let targets = consistent_targets(&c, &lf, 200, 0.6, 7);
    let opts = AdaptiveOptions::default();
    let (mut adaptive, mut refresh, mut composite) = (0, 0, 0);
    for t in &targets {
        if let Ok(s) = solve_adaptive(&c, &lf, *t, &opts) {
            assert!(self_consistent(&c, &lf, &s.solution.q_rad, *t));
            adaptive += 1;
        }
        refresh += usize::from(naive_refresh(&c, &lf, *t, &opts.newton).self_consistent);
        composite += usize::from(naive_composite(&c, &lf, *t, &opts.newton).self_consistent);
    }
    println!(
        "self-consistent of 200: continuation {adaptive}, naive refresh {refresh}, naive composite {composite}"
    );
    assert!(adaptive >= 190, "{adaptive}");
    assert!(adaptive >= refresh && adaptive >= composite);
}

#[test]
fn start_outside_its_own_limits_falls_back_to_the_straight_chain() {
    // Limits that shrink quickly with the pose: the fixed-limit optimum for q_max(0) lies outside
    // the limits at itself, so the homotopy must start from q = 0 and slide the target.
    let c = Chain::new(&[0.1; 6], 0.0).unwrap();
    let lf = |q: &[f64]| -> Option<JointVec> {
        let n = q.len();
        Some(
            (0..n)
                .map(|i| {
                    if i + 1 == n {
                        0.6 - 1.5 * q[0].abs().min(0.3)
                    } else {
                        0.6
                    }
                })
                .collect(),
        )
    };
    let targets = consistent_targets(&c, &lf, 100, 0.4, 11);
    let (mut solved, mut straight) = (0, 0);
    for t in &targets {
        match solve_adaptive(&c, &lf, *t, &AdaptiveOptions::default()) {
            Ok(s) => {
                assert!(self_consistent(&c, &lf, &s.solution.q_rad, *t), "{t:?}");
                solved += 1;
                straight += usize::from(s.from_straight);
            }
            Err(IkError::NotConverged { .. } | IkError::Unreachable { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
    assert!(straight > 0, "the fallback was exercised");
    assert!(solved >= 90, "{solved} of 100");
}
