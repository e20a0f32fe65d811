//! Many drawn plants at once (`pneumarm step-test --plants N --plant-seed S`): plant i draws its
//! per-joint factors from `[sim.uncertainty]` with seed S + i, every controller runs the suite on
//! it, and the batch spreads the plants over the machine's cores (std scoped threads, one
//! worker per core, the plants handed out one at a time).

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use pneumarm::config::ArmConfig;
use pneumarm::protocol::ControllerKind;
use serde::Serialize;

use super::{ExperimentError, RunOptions, Suite, Summary, run_suite, summarise};

/// One controller's suite summary on one drawn plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantSummary {
    /// Seed the plant was drawn with.
    pub seed: u64,
    /// IAE summed over the steps, rad·s.
    pub iae_rad_s: f64,
    /// Mean settling time (a step that never settles counts as its hold), s.
    pub settling_time_s: f64,
    /// Mean overshoot, %.
    pub overshoot_pct: f64,
    /// Steps that never settled.
    pub unsettled: usize,
    /// Steps in which a joint reached its mechanical stop.
    pub falls: usize,
}

impl PlantSummary {
    fn new(seed: u64, s: &Summary) -> Self {
        Self {
            seed,
            iae_rad_s: s.iae_rad_s,
            settling_time_s: s.settling_time_s,
            overshoot_pct: s.overshoot_pct,
            unsettled: s.failures,
            falls: s.falls,
        }
    }
}

/// The distribution of one controller over the plants.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Distribution {
    /// Per plant, in seed order.
    pub plants: Vec<PlantSummary>,
    /// Median of the plants' total IAE, rad·s.
    pub median_iae_rad_s: f64,
    /// The worst plant of each figure: the largest total IAE, mean settling time, mean
    /// overshoot, unsettled steps and falls over the plants (each its own plant's).
    pub worst: PlantSummary,
    /// The seed of the plant with the largest total IAE.
    pub worst_iae_seed: u64,
    /// Unsettled steps over all plants.
    pub unsettled_total: usize,
    /// Falls over all plants.
    pub falls_total: usize,
}

impl Distribution {
    /// Summarises per-plant summaries (at least one).
    pub fn of(plants: Vec<PlantSummary>) -> Self {
        let mut iae: Vec<f64> = plants.iter().map(|p| p.iae_rad_s).collect();
        iae.sort_by(f64::total_cmp);
        let n = iae.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            iae[n / 2]
        } else {
            0.5 * (iae[n / 2 - 1] + iae[n / 2])
        };
        let by_iae = plants
            .iter()
            .max_by(|a, b| a.iae_rad_s.total_cmp(&b.iae_rad_s))
            .copied();
        let fold = |f: fn(&PlantSummary) -> f64| plants.iter().map(f).fold(f64::NAN, f64::max);
        let worst = PlantSummary {
            seed: by_iae.map_or(0, |p| p.seed),
            iae_rad_s: fold(|p| p.iae_rad_s),
            settling_time_s: fold(|p| p.settling_time_s),
            overshoot_pct: fold(|p| p.overshoot_pct),
            unsettled: plants.iter().map(|p| p.unsettled).max().unwrap_or(0),
            falls: plants.iter().map(|p| p.falls).max().unwrap_or(0),
        };
        Self {
            median_iae_rad_s: median,
            worst_iae_seed: worst.seed,
            unsettled_total: plants.iter().map(|p| p.unsettled).sum(),
            falls_total: plants.iter().map(|p| p.falls).sum(),
            worst,
            plants,
        }
    }
}

/// Which plants a batch draws and how many threads run them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Batch {
    /// Number of plants.
    pub plants: usize,
    /// Seed of the first: plant i uses `seed0 + i`.
    pub seed0: u64,
    /// Worker threads.
    pub workers: usize,
}

/// One plant's summaries, one per controller.
type PlantResult = Result<Vec<PlantSummary>, ExperimentError>;

/// Runs every controller of `kinds` on the plants of `batch`; `progress(done, total)` after
/// each plant. Returns one distribution per controller, in the order of `kinds`.
pub fn run_plants(
    cfg: &ArmConfig,
    kinds: &[ControllerKind],
    suite: &Suite,
    opts: &RunOptions,
    batch: Batch,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<Distribution>, ExperimentError> {
    let Batch {
        plants,
        seed0,
        workers,
    } = batch;
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<PlantResult>>> = Mutex::new((0..plants).map(|_| None).collect());
    let n = cfg.n();
    std::thread::scope(|scope| {
        for w in 0..workers.clamp(1, plants.max(1)) {
            let (next, done, results) = (&next, &done, &results);
            let spawned = std::thread::Builder::new()
                .name(format!("plants-{w}"))
                .spawn_scoped(scope, move || {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= plants {
                            break;
                        }
                        let seed = seed0.wrapping_add(i as u64);
                        let plant_opts = RunOptions {
                            plant: Some(cfg.sim.uncertainty.draw(n, seed)),
                            ..opts.clone()
                        };
                        let one: PlantResult = kinds
                            .iter()
                            .map(|&kind| {
                                let outcomes = run_suite(cfg, kind, None, suite, &plant_opts)?;
                                Ok(PlantSummary::new(seed, &summarise(suite, &outcomes)))
                            })
                            .collect();
                        if let Ok(mut r) = results.lock() {
                            r[i] = Some(one);
                        }
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, plants);
                    }
                });
            if spawned.is_err() {
                // Fewer workers than asked: the others share the plants.
                break;
            }
        }
    });
    let results = results.into_inner().unwrap_or_default();
    let mut per_kind: Vec<Vec<PlantSummary>> = kinds.iter().map(|_| Vec::new()).collect();
    for r in results {
        let Some(r) = r else {
            return Err(ExperimentError::Sim(pneumarm::sim::SimError::BadInput(
                "a plant of the batch was not run (no worker thread)".into(),
            )));
        };
        for (k, s) in r?.into_iter().enumerate() {
            per_kind[k].push(s);
        }
    }
    Ok(per_kind.into_iter().map(Distribution::of).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(seed: u64, iae: f64, settle: f64, unsettled: usize) -> PlantSummary {
        PlantSummary {
            seed,
            iae_rad_s: iae,
            settling_time_s: settle,
            overshoot_pct: 1.0,
            unsettled,
            falls: 0,
        }
    }

    #[test]
    fn the_distribution_names_the_worst_plant_and_the_median() {
        let d = Distribution::of(vec![
            p(5, 1.0, 0.3, 0),
            p(6, 3.0, 0.2, 1),
            p(7, 2.0, 0.9, 2),
        ]);
        assert_eq!(d.median_iae_rad_s, 2.0);
        assert_eq!(d.worst_iae_seed, 6);
        assert_eq!(d.worst.iae_rad_s, 3.0);
        assert_eq!(d.worst.settling_time_s, 0.9);
        assert_eq!(d.worst.unsettled, 2);
        assert_eq!(d.unsettled_total, 3);
    }
}
