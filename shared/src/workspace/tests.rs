use super::*;

fn square(x0: f64, y0: f64, side: f64) -> Vec<[f64; 2]> {
    vec![
        [x0, y0],
        [x0 + side, y0],
        [x0 + side, y0 + side],
        [x0, y0 + side],
    ]
}

/// A 1 m square with a 0.2 m square hole (clockwise) in its middle.
fn frame() -> Region {
    let mut hole = square(0.4, 0.4, 0.2);
    hole.reverse();
    // Given hole first: from_rings puts the outer boundary first.
    Region::from_rings(vec![hole, square(0.0, 0.0, 1.0)])
}

#[test]
fn rings_are_ordered_and_the_area_excludes_holes() {
    let r = frame();
    assert_eq!(r.polygons.len(), 2);
    assert!(twice_signed_area(&r.polygons[0]) > 0.0);
    assert!(twice_signed_area(&r.polygons[1]) < 0.0);
    assert!((r.area_m2 - 0.96).abs() < 1e-12, "{}", r.area_m2);
    assert!((r.perimeter_m() - 4.8).abs() < 1e-12);
}

#[test]
fn inside_outside_and_distance() {
    let r = frame();
    assert!(r.contains([0.1, 0.1]));
    assert!(!r.contains([0.5, 0.5]), "in the hole");
    assert!(!r.contains([1.5, 0.5]));
    assert!((r.boundary_distance_m([0.1, 0.2]) - 0.1).abs() < 1e-12);
    assert!((r.boundary_distance_m([0.5, 0.5]) - 0.1).abs() < 1e-12);
    assert!(
        Region::default()
            .boundary_distance_m([0.0, 0.0])
            .is_infinite()
    );
    assert!(!Region::default().contains([0.0, 0.0]));
}

#[test]
fn boundary_samples_are_even_and_their_normals_point_out() {
    let r = frame();
    let s = r.boundary_samples(480);
    assert_eq!(s.len(), 480);
    for (p, n) in &s {
        assert!(r.boundary_distance_m(*p) < 1e-12);
        assert!((n[0].hypot(n[1]) - 1.0).abs() < 1e-12);
        assert!(
            r.contains([p[0] - 1e-3 * n[0], p[1] - 1e-3 * n[1]]),
            "{p:?}"
        );
        assert!(
            !r.contains([p[0] + 1e-3 * n[0], p[1] + 1e-3 * n[1]]),
            "{p:?}"
        );
    }
    // 4.8 m in 480 samples: one every 10 mm.
    let d = ((s[1].0[0] - s[0].0[0]).hypot(s[1].0[1] - s[0].0[1]) - 0.01).abs();
    assert!(d < 1e-9);
}

#[test]
fn clamp_goes_to_the_nearest_point_at_the_inset() {
    let r = frame();
    let inset = GOAL_INSET_M;
    // Deep inside: unchanged.
    assert_eq!(r.clamp([0.2, 0.2], inset), Some([0.2, 0.2]));
    // Beyond the right edge: straight in, to 3 mm inside.
    let c = r.clamp([1.5, 0.25], inset).unwrap();
    assert!(
        (c[0] - (1.0 - inset)).abs() < 1e-9 && (c[1] - 0.25).abs() < 1e-9,
        "{c:?}"
    );
    // Beyond a corner: the inset corner.
    let c = r.clamp([-1.0, -1.0], inset).unwrap();
    assert!(
        (c[0] - inset).abs() < 1e-9 && (c[1] - inset).abs() < 1e-9,
        "{c:?}"
    );
    // In the hole, nearer its left side: out through it.
    let c = r.clamp([0.45, 0.5], inset).unwrap();
    assert!(
        (c[0] - (0.4 - inset)).abs() < 1e-9 && (c[1] - 0.5).abs() < 1e-9,
        "{c:?}"
    );
    // Just inside but nearer the edge than the inset: moved in.
    let c = r.clamp([0.999, 0.5], inset).unwrap();
    assert!((c[0] - (1.0 - inset)).abs() < 1e-9, "{c:?}");
    for c in [[1.5, 0.25], [-1.0, -1.0], [0.45, 0.5], [0.999, 0.5]] {
        let p = r.clamp(c, inset).unwrap();
        assert!(r.contains(p) && r.boundary_distance_m(p) >= inset - 1e-9);
    }
}

#[test]
fn clamp_refuses_what_it_cannot_answer() {
    // 4 mm wide: nowhere 3 mm from both sides.
    let thin = Region::from_rings(vec![vec![
        [0.0, 0.0],
        [1.0, 0.0],
        [1.0, 0.004],
        [0.0, 0.004],
    ]]);
    assert_eq!(thin.clamp([0.5, 1.0], GOAL_INSET_M), None);
    assert_eq!(Region::default().clamp([0.0, 0.0], GOAL_INSET_M), None);
    assert_eq!(frame().clamp([f64::NAN, 0.0], GOAL_INSET_M), None);
    assert_eq!(frame().clamp([0.2, 0.2], -1.0), None);
}

#[test]
fn bad_options_are_refused() {
    let cfg = crate::config::ArmConfig::builtin().unwrap();
    let chain = cfg.chain().unwrap();
    let fixed = cfg.qmax_rad();
    let lf = |_: &[f64]| Some(fixed.clone());
    for o in [
        WorkspaceOptions {
            cells_across: 2,
            ..WorkspaceOptions::default()
        },
        WorkspaceOptions {
            tolerance_m: f64::NAN,
            ..WorkspaceOptions::default()
        },
    ] {
        assert!(matches!(
            compute(&chain, &lf, &o),
            Err(WorkspaceError::Options(_))
        ));
    }
    let none = |_: &[f64]| None;
    assert_eq!(
        compute(&chain, &none, &WorkspaceOptions::default()),
        Err(WorkspaceError::NoFeasiblePose)
    );
}
