//! The reachable workspace against the IK and against random poses (docs/limits.md, "The
//! reachable workspace"): of 1,000 points spread evenly along the boundary and moved 3 mm along
//! its normal, ≥ 98 % of the inner ones solve with the adaptive IK and ≥ 98 % of the outer ones
//! do not (where the region is narrower than 6 mm the moved point is skipped); the tool points of
//! 10,000 random poses inside their own limits lie inside the region or within 3 mm of it for
//! ≥ 99 %.
#![allow(clippy::unwrap_used)] // test helpers panic on purpose

use pneumarm::config::ArmConfig;
use pneumarm::ik::adaptive::{AdaptiveOptions, solve_adaptive_attempt};
use pneumarm::ik::limit_fn::LimitFn;
use pneumarm::limits::max_payload_kg;
use pneumarm::nominal::NominalModel;
use pneumarm::workspace::{Region, WorkspaceOptions, compute};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const OFFSET_M: f64 = 3e-3;

/// The arm of `cfg` (its current limits: the nominal model) and its region.
struct Arm {
    model: NominalModel,
    region: Region,
}

impl Arm {
    fn new(cfg: &ArmConfig) -> Self {
        let model = NominalModel::from_config(cfg).unwrap();
        let region = compute(model.chain(), &model, &WorkspaceOptions::default()).unwrap();
        Self { model, region }
    }
}

/// (inner solved, inner tried, outer refused, outer tried).
fn against_ik(cfg: &ArmConfig) -> (usize, usize, usize, usize) {
    let arm = Arm::new(cfg);
    let (region, chain, lf) = (&arm.region, arm.model.chain(), &arm.model);
    assert!(region.area_m2 > 0.0);
    let opts = AdaptiveOptions::default();
    let mut counts = (0, 0, 0, 0);
    let samples = region.boundary_samples(1000);
    assert_eq!(samples.len(), 1000);
    for (p, n) in samples {
        let inner = [p[0] - OFFSET_M * n[0], p[1] - OFFSET_M * n[1]];
        let outer = [p[0] + OFFSET_M * n[0], p[1] + OFFSET_M * n[1]];
        // A moved point nearer another stretch of boundary than 3 mm lies where the region (or
        // the gap between two of its parts) is narrower than 6 mm: skipped.
        let clear = |x: [f64; 2]| region.boundary_distance_m(x) > 0.97 * OFFSET_M;
        if clear(inner) && region.contains(inner) {
            counts.1 += 1;
            counts.0 += usize::from(solve_adaptive_attempt(chain, lf, inner, &opts).is_ok());
        }
        if clear(outer) && !region.contains(outer) {
            counts.3 += 1;
            counts.2 += usize::from(solve_adaptive_attempt(chain, lf, outer, &opts).is_err());
        }
    }
    counts
}

fn assert_agrees(name: &str, cfg: &ArmConfig) {
    let (ok_in, n_in, ok_out, n_out) = against_ik(cfg);
    eprintln!("{name}: inner {ok_in}/{n_in} solve, outer {ok_out}/{n_out} unreachable");
    // Most samples must be testable, or the check says nothing.
    assert!(
        n_in >= 900 && n_out >= 900,
        "{name}: {n_in} inner, {n_out} outer"
    );
    assert!(ok_in * 100 >= 98 * n_in, "{name}: inner {ok_in}/{n_in}");
    assert!(ok_out * 100 >= 98 * n_out, "{name}: outer {ok_out}/{n_out}");
}

#[test]
fn the_default_arm_agrees_with_the_ik() {
    assert_agrees("default", &ArmConfig::builtin().unwrap());
}

#[test]
fn the_default_arm_at_its_largest_payload_agrees_with_the_ik() {
    let mut cfg = ArmConfig::builtin().unwrap();
    cfg.masses.payload_kg = max_payload_kg(&cfg, 20.0);
    assert!(cfg.masses.payload_kg > 0.1, "{}", cfg.masses.payload_kg);
    assert_agrees("max payload", &cfg);
}

#[test]
fn another_arm_agrees_with_the_ik() {
    // Four longer, heavier segments with a wider design range, mounted at 60°.
    let text = include_str!("../../assets/arm.toml")
        .replace("segments = 6", "segments = 4")
        .replace("pitch_m = [0.1]", "pitch_m = [0.12]")
        .replace("base_deg = 90.0", "base_deg = 60.0")
        .replace("qmax_deg = [30.0]", "qmax_deg = [35.0]")
        .replace("segment_kg = [0.23]", "segment_kg = [0.3]");
    // Per-joint lists (the tuned baseline gains) keep their first four entries.
    let text: String = text
        .lines()
        .map(|l| match l.split_once(" = [") {
            Some((key, list)) if list.matches(',').count() >= 4 => {
                let four: Vec<&str> = list.trim_end_matches(']').split(',').take(4).collect();
                format!("{key} = [{}]\n", four.join(","))
            }
            _ => format!("{l}\n"),
        })
        .collect();
    let cfg = ArmConfig::from_toml_str(&text).unwrap();
    assert_eq!(cfg.n(), 4);
    assert_agrees("four segments", &cfg);
}

#[test]
fn random_poses_inside_their_limits_land_in_the_region() {
    let cfg = ArmConfig::builtin().unwrap();
    let arm = Arm::new(&cfg);
    let (region, chain, lf) = (&arm.region, arm.model.chain(), &arm.model);
    let cap = cfg.qmax_rad();
    let mut rng = StdRng::seed_from_u64(15);
    let mut unit = || ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let (mut poses, mut near, mut drawn) = (0usize, 0usize, 0usize);
    while poses < 10_000 {
        drawn += 1;
        assert!(drawn < 2_000_000, "too few poses inside their limits");
        // Uniform in the fixed box, kept when inside the limits at the pose itself.
        let q: Vec<f64> = cap.iter().map(|c| (2.0 * unit() - 1.0) * c).collect();
        let Some(m) = lf.qmax_rad(&q) else { continue };
        if q.iter().zip(&m).any(|(q, m)| q.abs() > *m) {
            continue;
        }
        poses += 1;
        let p = chain.forward(&q);
        let p = [p.x, p.y];
        if region.contains(p) || region.boundary_distance_m(p) <= OFFSET_M {
            near += 1;
        }
    }
    eprintln!("{near}/{poses} random poses in the region or within 3 mm ({drawn} drawn)");
    assert!(near * 100 >= 99 * poses, "{near}/{poses}");
}
