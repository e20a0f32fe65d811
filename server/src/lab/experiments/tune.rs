//! The tuning procedure, applied identically to the three controllers (docs/control.md): the
//! same cost on the same training steps (`assets/tuning_steps.json`, none of them in the test
//! suite), minimised by the same Nelder-Mead search in log-gain space with the same seed-free
//! start rule and the same budget of cost evaluations. The baseline has gains per joint: it is
//! searched joint by joint, each joint's three gains on the training steps of that joint, each
//! search with the whole budget; the steps of one joint are about a sixth of the set, so it
//! gets about the same simulated time as the others.
//!
//! Cost per step, in seconds: IAE/|step| + settling time (the hold if it never settles) / 2 +
//! overshoot/100; summed over the training steps and over the plants tuned on (`pneumarm tune
//! --structure`: the truth plant, the plant of the nominal model's own structure, or both; each
//! plant's steps on a thread of their own).

use pneumarm::config::ArmConfig;
use pneumarm::config::gains::{BaselineGains, MIN_LAG_SHARE, PaperGains, ProposedGains};
use pneumarm::protocol::ControllerKind;

use pneumarm::sim::uncertainty::PlantDraw;

use super::{ExperimentError, Gains, RunOptions, StepOutcome, Suite, run_suite};

/// One plant of the training set: an arm config (its `[sim.truth]` gives the structure) and,
/// for a plant drawn from its `[sim.uncertainty]`, the draw.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingPlant {
    /// The arm and its truth plant.
    pub cfg: ArmConfig,
    /// The drawn factors, or `None` for the configured plant itself.
    pub draw: Option<PlantDraw>,
}

impl TrainingPlant {
    /// The configured plant of `cfg`.
    pub fn configured(cfg: ArmConfig) -> Self {
        Self { cfg, draw: None }
    }

    /// `count` plants drawn around `cfg`'s, seeds `seed0`, `seed0 + 1`, … (the figures' draws
    /// start at 1000: a training set must use other seeds).
    pub fn drawn(cfg: &ArmConfig, count: usize, seed0: u64) -> Vec<Self> {
        (0..count as u64)
            .map(|i| Self {
                draw: Some(cfg.sim.uncertainty.draw(cfg.n(), seed0.wrapping_add(i))),
                cfg: cfg.clone(),
            })
            .collect()
    }
}

/// Smallest rate gain the log-space search starts from (a zero has no logarithm), Pa·s/rad.
const KD_FLOOR_PA: f64 = 1.0;
/// The same for the proposed controller's dimensionless gains.
const KD_FLOOR_S: f64 = 1e-6;

/// Largest loop bandwidth the search may choose, rad/s: a delay the design does not know (a CAN
/// bus's, ≈ 15 ms) then costs at most 0.33 rad of phase at the crossover. On the fast valves
/// (26.5 ms of dead time and lag) that is a bandwidth gain of 0.58; on the slow rig (137 ms)
/// the same margin allows 3.
pub const MAX_OMEGA_RAD_S: f64 = 22.0;

/// The largest dimensionless bandwidth gain (ω × the valves' mean dead time + mean lag) for the
/// valves of `opts`.
pub fn max_bandwidth(cfg: &ArmConfig, opts: &RunOptions) -> f64 {
    let t = cfg.sim.timing(opts.valves);
    MAX_OMEGA_RAD_S * (t.mean_delay_s() + t.mean_lag_s())
}

/// Cost evaluations each controller gets.
pub const DEFAULT_BUDGET: usize = 60;

/// The training cost of one set of gains on one plant.
fn cost_on(
    cfg: &ArmConfig,
    kind: ControllerKind,
    gains: Gains,
    training: &Suite,
    opts: &RunOptions,
) -> Result<f64, ExperimentError> {
    let outcomes = run_suite(cfg, kind, Some(gains), training, opts)?;
    let mut j = 0.0;
    for (spec, o) in training.steps.iter().zip(&outcomes) {
        if let StepOutcome::Ran { metrics, .. } = o {
            let size = (spec.to_deg - spec.from_deg).abs().to_radians();
            j += metrics.iae_rad_s / size
                + 0.5 * metrics.settling_time_s.unwrap_or(spec.hold_s)
                + metrics.overshoot_pct / 100.0;
        }
    }
    Ok(j)
}

/// The training cost of one set of gains: the sum over `plants`, each plant's steps on a thread
/// of their own.
pub fn cost(
    plants: &[TrainingPlant],
    kind: ControllerKind,
    gains: Gains,
    training: &Suite,
    opts: &RunOptions,
) -> Result<f64, ExperimentError> {
    std::thread::scope(|scope| {
        let runs: Vec<_> = plants
            .iter()
            .map(|p| {
                scope.spawn(move || {
                    let opts = RunOptions {
                        plant: p.draw.clone(),
                        ..opts.clone()
                    };
                    cost_on(&p.cfg, kind, gains, training, &opts)
                })
            })
            .collect();
        let mut total = 0.0;
        for run in runs {
            total += run
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p))?;
        }
        Ok(total)
    })
}

/// The gain vector a controller is tuned in: logarithms of its gains; the proposed
/// controller's hysteresis share as it is (a share in [0, 1], which may be 0) and its lag share
/// as −ln (it starts at its upper bound 1, and the search's first steps are towards larger
/// coordinates); the baseline's for joint `joint`.
fn to_log(g: Gains, joint: usize) -> Vec<f64> {
    match g {
        Gains::Baseline(b) => {
            let [kp, ki, kd] = b.joint(joint);
            vec![
                kp.max(KD_FLOOR_PA).ln(),
                ki.max(KD_FLOOR_PA).ln(),
                kd.max(KD_FLOOR_PA).ln(),
            ]
        }
        Gains::Paper(p) => vec![p.kp.max(KD_FLOOR_S).ln(), p.ki_per_s.max(KD_FLOOR_S).ln()],
        Gains::Proposed(p) => vec![
            p.bandwidth.ln(),
            p.damping.max(KD_FLOOR_S).ln(),
            p.integral.max(KD_FLOOR_S).ln(),
            p.hysteresis_share,
            -p.lag_share.max(MIN_LAG_SHARE).ln(),
        ],
    }
}

/// The gains at `x`; the baseline's `start` with joint `joint`'s replaced, for an arm of `n`
/// joints.
fn from_log(start: Gains, n: usize, joint: usize, x: &[f64], max_bandwidth: f64) -> Gains {
    match start {
        Gains::Baseline(b) => Gains::Baseline(BaselineGains::with_joint(
            &b,
            n,
            joint,
            [
                x[0].exp().min(1e9),
                x[1].exp().min(1e10),
                x[2].exp().min(1e8),
            ],
        )),
        Gains::Paper(_) => Gains::Paper(PaperGains {
            kp: x[0].exp().min(100.0),
            ki_per_s: x[1].exp().min(1e4),
        }),
        Gains::Proposed(_) => Gains::Proposed(ProposedGains {
            bandwidth: x[0].exp().clamp(1e-3, max_bandwidth),
            damping: x[1].exp().min(10.0),
            integral: x[2].exp().min(10.0),
            hysteresis_share: x[3].clamp(0.0, 1.0),
            lag_share: (-x[4]).exp().clamp(MIN_LAG_SHARE, 1.0),
        }),
    }
}

/// Result of a tuning run.
#[derive(Debug, Clone, PartialEq)]
pub struct Tuned {
    /// The best gains found.
    pub gains: Gains,
    /// Their training cost.
    pub cost: f64,
    /// The starting gains' training cost.
    pub start_cost: f64,
    /// Cost evaluations used.
    pub evaluations: usize,
}

/// Tunes one controller from `start` (its kind is `start`'s) with `budget` cost evaluations
/// on `plants` (at least one; the first's valve timing sets the bandwidth cap); the baseline
/// joint by joint, `budget` for each joint's search. The costs reported are those of the whole
/// training set.
pub fn tune(
    plants: &[TrainingPlant],
    start: Gains,
    training: &Suite,
    opts: &RunOptions,
    budget: usize,
) -> Result<Tuned, ExperimentError> {
    let kind = start.kind();
    let Some(TrainingPlant { cfg, .. }) = plants.first() else {
        return Err(ExperimentError::Sim(pneumarm::sim::SimError::BadInput(
            "no plant to tune on".into(),
        )));
    };
    let cap = max_bandwidth(cfg, opts);
    let n = cfg.n();
    let start_cost = cost(plants, kind, start, training, opts)?;
    let mut evals = 1usize;
    // Each search: (the joint whose gains it moves, the steps it is scored on).
    let searches: Vec<(usize, Suite)> = match start {
        Gains::Baseline(_) => (0..n)
            .map(|j| {
                let steps = training
                    .steps
                    .iter()
                    .filter(|s| s.joint == j + 1)
                    .cloned()
                    .collect();
                (j, Suite { steps })
            })
            .filter(|(_, s)| !s.steps.is_empty())
            .collect(),
        _ => vec![(0, training.clone())],
    };
    let mut best_gains = start;
    for (joint, steps) in &searches {
        let from = best_gains;
        let mut f = |x: &[f64]| -> Result<f64, ExperimentError> {
            evals += 1;
            let c = cost(plants, kind, from_log(from, n, *joint, x, cap), steps, opts)?;
            Ok(if c.is_finite() { c } else { f64::MAX })
        };
        let x0 = to_log(from, *joint);
        let (best, _, _) = nelder_mead(&mut f, &x0, 0.7, budget)?;
        best_gains = from_log(from, n, *joint, &best, cap);
    }
    let best_cost = cost(plants, kind, best_gains, training, opts)?;
    evals += 1;
    Ok(Tuned {
        gains: best_gains,
        cost: best_cost,
        start_cost,
        evaluations: evals,
    })
}

/// Nelder-Mead with the standard coefficients (reflection 1, expansion 2, contraction ½,
/// shrink ½), an axis-aligned start simplex of size `step`, stopped after `budget` evaluations.
/// Returns the best point, its value and the value at `x0`.
pub fn nelder_mead<E>(
    f: &mut dyn FnMut(&[f64]) -> Result<f64, E>,
    x0: &[f64],
    step: f64,
    budget: usize,
) -> Result<(Vec<f64>, f64, f64), E> {
    let n = x0.len();
    let mut used = 0usize;
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    let f0 = f(x0)?;
    used += 1;
    simplex.push((x0.to_vec(), f0));
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += step;
        let v = f(&x)?;
        used += 1;
        simplex.push((x, v));
    }
    let lerp = |a: &[f64], b: &[f64], t: f64| -> Vec<f64> {
        a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect()
    };
    while used < budget {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let centroid: Vec<f64> = (0..n)
            .map(|d| simplex[..n].iter().map(|p| p.0[d]).sum::<f64>() / n as f64)
            .collect();
        let worst = simplex[n].clone();
        let reflected = lerp(&centroid, &worst.0, -1.0);
        let fr = f(&reflected)?;
        used += 1;
        if fr < simplex[0].1 {
            let expanded = lerp(&centroid, &worst.0, -2.0);
            let fe = f(&expanded)?;
            used += 1;
            simplex[n] = if fe < fr {
                (expanded, fe)
            } else {
                (reflected, fr)
            };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (reflected, fr);
        } else {
            let (towards, fw) = if fr < worst.1 {
                (reflected.clone(), fr)
            } else {
                (worst.0.clone(), worst.1)
            };
            let contracted = lerp(&centroid, &towards, 0.5);
            let fc = f(&contracted)?;
            used += 1;
            if fc < fw {
                simplex[n] = (contracted, fc);
            } else {
                let best = simplex[0].0.clone();
                for p in simplex.iter_mut().skip(1) {
                    if used >= budget {
                        break;
                    }
                    p.0 = lerp(&best, &p.0, 0.5);
                    p.1 = f(&p.0)?;
                    used += 1;
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, v) = simplex.swap_remove(0);
    Ok((x, v, f0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bandwidth_cap_keeps_the_same_margin_for_an_unknown_delay_on_both_rigs() {
        let cfg = ArmConfig::builtin().unwrap();
        let opts = |valves| RunOptions {
            valves,
            features: Default::default(),
            seed: 0,
            record: false,
            plant: None,
        };
        let fast = max_bandwidth(&cfg, &opts(pneumarm::config::sim::ValvePreset::Fast));
        let slow = max_bandwidth(&cfg, &opts(pneumarm::config::sim::ValvePreset::Slow));
        // The slow rig, 5× slower, may go 5× further in delay phase for the same phase cost of
        // 15 ms more delay.
        assert!((fast - 0.583).abs() < 0.001, "fast {fast}");
        assert!(slow > 4.5 * fast && slow < 5.5 * fast, "slow {slow}");
        assert!((fast / 0.0265 - MAX_OMEGA_RAD_S).abs() < 1e-9);
    }

    #[test]
    fn the_cost_over_several_plants_is_the_sum_of_their_costs() {
        let cfg = ArmConfig::builtin().unwrap();
        let mut other = cfg.clone();
        other.sim.truth = other.sim.truth.nominal_structure();
        let suite = Suite::from_json(
            r#"{"steps": [{"joint": 1, "from_deg": 0, "to_deg": 6, "pose_deg": [0, 0, 0, 0, 0, 0], "hold_s": 0.6}]}"#,
            cfg.n(),
        )
        .unwrap();
        let opts = RunOptions {
            valves: pneumarm::config::sim::ValvePreset::Fast,
            features: Default::default(),
            seed: 3,
            record: false,
            plant: None,
        };
        let kind = ControllerKind::Proposed;
        let gains = Gains::configured(&cfg, kind, &opts);
        let drawn = TrainingPlant::drawn(&cfg, 1, 2000).remove(0);
        let plants = [
            TrainingPlant::configured(cfg),
            TrainingPlant::configured(other),
            drawn,
        ];
        let one =
            |p: &TrainingPlant| cost(std::slice::from_ref(p), kind, gains, &suite, &opts).unwrap();
        let each: Vec<f64> = plants.iter().map(one).collect();
        let all = cost(&plants, kind, gains, &suite, &opts).unwrap();
        assert!(each.iter().all(|&c| c > 0.0), "{each:?}");
        // Three different plants: three different costs (the drawn one is not the configured).
        assert!(each[0] != each[1] && each[0] != each[2], "{each:?}");
        let sum: f64 = each.iter().sum();
        assert!((all - sum).abs() < 1e-12, "{all} vs {each:?}");
    }

    #[test]
    fn tuning_on_no_plant_is_an_error() {
        let cfg = ArmConfig::builtin().unwrap();
        let opts = RunOptions {
            valves: pneumarm::config::sim::ValvePreset::Fast,
            features: Default::default(),
            seed: 0,
            record: false,
            plant: None,
        };
        let start = Gains::configured(&cfg, ControllerKind::Proposed, &opts);
        let suite = Suite { steps: Vec::new() };
        assert!(tune(&[], start, &suite, &opts, 10).is_err());
    }

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let mut f = |x: &[f64]| -> Result<f64, ()> {
            Ok((x[0] - 1.0).powi(2) + 3.0 * (x[1] + 2.0).powi(2) + 0.5)
        };
        let (x, v, f0) = nelder_mead(&mut f, &[0.0, 0.0], 0.5, 200).unwrap();
        assert!(
            (x[0] - 1.0).abs() < 1e-3 && (x[1] + 2.0).abs() < 1e-3,
            "{x:?}"
        );
        assert!((v - 0.5).abs() < 1e-5 && f0 > v);
    }
}
