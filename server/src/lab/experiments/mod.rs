//! Closed-loop experiments on the simulated arm: step suites (`pneumarm step-test`), tuning
//! (`pneumarm tune`) and the data of the Fig. 11-style plot. Pure computation on the simulator;
//! the CLI adds files and printing.

pub mod plants;
pub mod tune;

use pneumarm::config::ArmConfig;
use pneumarm::config::gains::{BaselineGains, PaperGains, ProposedGains};
use pneumarm::config::sim::ValvePreset;
use pneumarm::control::baseline::BaselineController;
use pneumarm::control::metrics::{StepMetrics, step_metrics};
use pneumarm::control::paper::PaperController;
use pneumarm::control::proposed::{Features, ProposedController};
use pneumarm::control::{Controller, Reference};
use pneumarm::nominal::NominalModel;
use pneumarm::protocol::ControllerKind;
use pneumarm::sim::uncertainty::PlantDraw;
use pneumarm::sim::{SimOptions, Simulator};
use serde::{Deserialize, Serialize};

/// The default suite, `assets/step_suite.json`, compiled in.
pub const DEFAULT_SUITE_JSON: &str = include_str!("../../../../assets/step_suite.json");
/// The tuning set, `assets/tuning_steps.json`: other steps than the suite's.
pub const TUNING_SUITE_JSON: &str = include_str!("../../../../assets/tuning_steps.json");

/// Time the loop holds the start before the step, so every step starts settled, s.
pub const SETTLE_S: f64 = 1.5;

/// One step of a suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// Joint that steps, 1-based.
    pub joint: usize,
    /// Start angle, degrees.
    pub from_deg: f64,
    /// Target angle, degrees.
    pub to_deg: f64,
    /// Every joint's angle, degrees (the stepped joint's entry is replaced by `from_deg`/`to_deg`).
    pub pose_deg: Vec<f64>,
    /// How long the target is held after the step, s.
    pub hold_s: f64,
}

/// A list of steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// The steps, run one after the other, each from a settled start.
    pub steps: Vec<StepSpec>,
}

impl Suite {
    /// Parses and checks a suite against an arm of `n` joints.
    pub fn from_json(text: &str, n: usize) -> Result<Self, String> {
        let suite: Suite = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if suite.steps.is_empty() {
            return Err("the suite has no steps".into());
        }
        for (k, s) in suite.steps.iter().enumerate() {
            let at = format!("steps[{k}]");
            if !(1..=n).contains(&s.joint) {
                return Err(format!("{at}.joint = {}: must be in 1..={n}", s.joint));
            }
            if s.pose_deg.len() != n {
                return Err(format!(
                    "{at}.pose_deg has {} angles: give one per joint ({n})",
                    s.pose_deg.len()
                ));
            }
            let finite = [s.from_deg, s.to_deg, s.hold_s]
                .iter()
                .chain(&s.pose_deg)
                .all(|v| v.is_finite());
            if !finite {
                return Err(format!("{at}: every number must be finite"));
            }
            if s.from_deg == s.to_deg {
                return Err(format!("{at}: from_deg equals to_deg, not a step"));
            }
            if !(0.2..=60.0).contains(&s.hold_s) {
                return Err(format!(
                    "{at}.hold_s = {}: must be in [0.2, 60] s",
                    s.hold_s
                ));
            }
        }
        Ok(suite)
    }

    /// The pose at the start and at the target, rad.
    pub fn poses_rad(step: &StepSpec) -> (Vec<f64>, Vec<f64>) {
        let mut from: Vec<f64> = step.pose_deg.iter().map(|d| d.to_radians()).collect();
        let mut to = from.clone();
        from[step.joint - 1] = step.from_deg.to_radians();
        to[step.joint - 1] = step.to_deg.to_radians();
        (from, to)
    }
}

/// How a suite is run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Valve preset of the plant (the proposed controller's predictor assumes the same).
    pub valves: ValvePreset,
    /// Parts of the proposed controller that are on.
    pub features: Features,
    /// Base seed; step k uses `seed + k`.
    pub seed: u64,
    /// Record the time series.
    pub record: bool,
    /// A drawn plant (`[sim.uncertainty]`) instead of the configured one.
    pub plant: Option<PlantDraw>,
}

/// Gains to use instead of the config's (the tuner's candidates).
#[derive(Debug, Clone, Copy, PartialEq)]
// Built once per cost evaluation: the baseline's per-joint gains need no box.
#[allow(clippy::large_enum_variant)]
pub enum Gains {
    /// Baseline gains.
    Baseline(BaselineGains),
    /// Paper gains.
    Paper(PaperGains),
    /// Proposed gains.
    Proposed(ProposedGains),
}

impl Gains {
    /// The controller these gains are for.
    pub fn kind(&self) -> ControllerKind {
        match self {
            Gains::Baseline(_) => ControllerKind::Baseline,
            Gains::Paper(_) => ControllerKind::Paper,
            Gains::Proposed(_) => ControllerKind::Proposed,
        }
    }

    /// The gains `cfg` holds for `kind` on the valves of `opts`.
    pub fn configured(cfg: &ArmConfig, kind: ControllerKind, opts: &RunOptions) -> Self {
        let set = cfg.control.gains(opts.valves);
        match kind {
            ControllerKind::Baseline => Gains::Baseline(set.baseline),
            ControllerKind::Paper => Gains::Paper(set.paper),
            ControllerKind::Proposed => Gains::Proposed(set.proposed),
        }
    }
}

/// One sample of a recorded step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the step, s (negative while settling).
    pub t_s: f64,
    /// Reference of the stepped joint, rad.
    pub q_ref_rad: f64,
    /// Measured angle of the stepped joint, rad.
    pub q_rad: f64,
    /// Measured pressures of the stepped joint, Pa.
    pub pressure_pa: [f64; 2],
}

/// What happened to one step.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// The target (or the start) lies outside the current limits: not run.
    Refused {
        /// Why.
        reason: String,
    },
    /// Run; metrics and, if recorded, the time series.
    Ran {
        /// The metrics.
        metrics: StepMetrics,
        /// A joint reached its mechanical stop during the step (the arm fell).
        fell: bool,
        /// The time series (empty unless recorded).
        trace: Vec<Sample>,
    },
}

/// Why an experiment failed.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The model or simulator could not be built or diverged.
    #[error(transparent)]
    Sim(#[from] pneumarm::sim::SimError),
    /// The arm model could not be built.
    #[error(transparent)]
    Model(#[from] pneumarm::nominal::ModelError),
}

fn build_controller(
    cfg: &ArmConfig,
    model: NominalModel,
    kind: ControllerKind,
    gains: Option<Gains>,
    opts: &RunOptions,
) -> Result<Box<dyn Controller>, ExperimentError> {
    let preset = cfg.control.gains(opts.valves);
    Ok(match kind {
        ControllerKind::Baseline => {
            let mut c = BaselineController::new(model, &cfg.control);
            c.set_gains(preset.baseline);
            if let Some(Gains::Baseline(g)) = gains {
                c.set_gains(g);
            }
            Box::new(c)
        }
        ControllerKind::Paper => {
            let mut c = PaperController::new(model, &cfg.control, cfg.sim.timing(opts.valves));
            c.set_gains(preset.paper);
            if let Some(Gains::Paper(g)) = gains {
                c.set_gains(g);
            }
            Box::new(c)
        }
        ControllerKind::Proposed => {
            let mut c = ProposedController::new(model, &cfg.control, cfg.sim.timing(opts.valves));
            c.set_gains(preset.proposed);
            if let Some(Gains::Proposed(g)) = gains {
                c.set_gains(g);
            }
            c.set_features(opts.features);
            Box::new(c)
        }
    })
}

/// Why a step cannot be run: its start or target lies outside the current limits (which keep
/// the reference margin), or no pressure pair holds it.
pub fn refusal(model: &NominalModel, step: &StepSpec) -> Option<String> {
    let (from, to) = Suite::poses_rad(step);
    let j = step.joint - 1;
    for (name, pose) in [("start", &from), ("target", &to)] {
        let [lo, hi] = match model.current_limits_rad(pose) {
            Ok(l) => l[j],
            Err(e) => return Some(format!("{name} pose cannot be held: {e}")),
        };
        let q = pose[j];
        if q < lo || q > hi {
            return Some(format!(
                "{name} {:.2}° of joint {} lies outside its current limits [{:.2}°, {:.2}°]",
                q.to_degrees(),
                step.joint,
                lo.to_degrees(),
                hi.to_degrees(),
            ));
        }
    }
    None
}

/// Runs one step: reset to the start pose, hold it for [`SETTLE_S`], step, hold the target.
pub fn run_step(
    cfg: &ArmConfig,
    model: &NominalModel,
    kind: ControllerKind,
    gains: Option<Gains>,
    step: &StepSpec,
    seed: u64,
    opts: &RunOptions,
) -> Result<StepOutcome, ExperimentError> {
    if let Some(reason) = refusal(model, step) {
        return Ok(StepOutcome::Refused { reason });
    }
    let sim_opts = SimOptions {
        valves: opts.valves,
        ..SimOptions::from_config(&cfg.sim)
    };
    let mut sim = match &opts.plant {
        Some(draw) => Simulator::with_draw(cfg, model.clone(), seed, sim_opts, draw.clone())?,
        None => Simulator::with_model(cfg, model.clone(), seed, sim_opts)?,
    };
    // A joint this close to its mechanical stop has fallen against it.
    let stops_rad: Vec<f64> = cfg
        .mechanical_rad()
        .iter()
        .map(|m| m - 0.5f64.to_radians())
        .collect();
    let mut fell = false;
    let mut ctrl = build_controller(cfg, model.clone(), kind, gains, opts)?;
    let (from, to) = Suite::poses_rad(step);
    let j = step.joint - 1;
    let cmd0 = sim.reset_to(&from)?;
    let dt = 1.0 / cfg.control.rate_hz;
    let start = Reference {
        q_rad: from.iter().copied().collect(),
    };
    let target = Reference {
        q_rad: to.iter().copied().collect(),
    };
    ctrl.take_over(&sim.measurement(), &start, &cmd0);
    let settle_steps = (SETTLE_S / dt).round() as usize;
    let hold_steps = (step.hold_s / dt).round() as usize;
    let mut trace = Vec::new();
    if opts.record {
        trace.reserve(settle_steps + hold_steps);
    }
    let mut response = Vec::with_capacity(hold_steps);
    for k in 0..settle_steps + hold_steps {
        let stepped = k >= settle_steps;
        let reference = if stepped { &target } else { &start };
        let meas = sim.measurement();
        let cmd = ctrl.step(dt, &meas, reference);
        sim.step(dt, &cmd)?;
        fell |= sim
            .true_angles_rad()
            .iter()
            .zip(&stops_rad)
            .any(|(q, stop)| q.abs() >= *stop);
        let after = sim.measurement();
        if stepped {
            response.push(after.q_rad[j]);
        }
        if opts.record {
            trace.push(Sample {
                t_s: (k + 1) as f64 * dt - SETTLE_S,
                q_ref_rad: reference.q_rad[j],
                q_rad: after.q_rad[j],
                pressure_pa: after.pressure_pa[j],
            });
        }
    }
    let metrics = step_metrics(dt, from[j], to[j], &response).ok_or_else(|| {
        pneumarm::sim::SimError::BadInput("a step needs a hold and a non-zero size".into())
    })?;
    Ok(StepOutcome::Ran {
        metrics,
        fell,
        trace,
    })
}

/// Summary of a suite for one controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// IAE summed over the steps run, rad·s.
    pub iae_rad_s: f64,
    /// Mean settling time over the steps run; a step that never settles counts as its hold, s.
    pub settling_time_s: f64,
    /// Mean overshoot over the steps run, %.
    pub overshoot_pct: f64,
    /// Steps that never settled.
    pub failures: usize,
    /// Steps in which a joint reached its mechanical stop.
    pub falls: usize,
    /// Steps refused (outside the limits).
    pub refused: usize,
}

/// Runs every step of `suite` for one controller.
pub fn run_suite(
    cfg: &ArmConfig,
    kind: ControllerKind,
    gains: Option<Gains>,
    suite: &Suite,
    opts: &RunOptions,
) -> Result<Vec<StepOutcome>, ExperimentError> {
    let model = NominalModel::from_config(cfg)?;
    suite
        .steps
        .iter()
        .enumerate()
        .map(|(k, s)| {
            run_step(
                cfg,
                &model,
                kind,
                gains,
                s,
                opts.seed.wrapping_add(k as u64),
                opts,
            )
        })
        .collect()
}

/// The summary of a suite's outcomes.
pub fn summarise(suite: &Suite, outcomes: &[StepOutcome]) -> Summary {
    let mut s = Summary {
        iae_rad_s: 0.0,
        settling_time_s: 0.0,
        overshoot_pct: 0.0,
        failures: 0,
        falls: 0,
        refused: 0,
    };
    let mut ran = 0usize;
    for (spec, o) in suite.steps.iter().zip(outcomes) {
        match o {
            StepOutcome::Refused { .. } => s.refused += 1,
            StepOutcome::Ran { metrics, fell, .. } => {
                ran += 1;
                s.falls += usize::from(*fell);
                s.iae_rad_s += metrics.iae_rad_s;
                s.overshoot_pct += metrics.overshoot_pct;
                s.settling_time_s += metrics.settling_time_s.unwrap_or_else(|| {
                    s.failures += 1;
                    spec.hold_s
                });
            }
        }
    }
    if ran > 0 {
        s.settling_time_s /= ran as f64;
        s.overshoot_pct /= ran as f64;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default arm with the plant built like the nominal model (`fit`/`play`/`lag`, no
    /// Stribeck friction), only mismatched in mass, force and hysteresis scale: the structure
    /// the controller's own parts are designed against.
    fn nominal_structure() -> ArmConfig {
        let mut cfg = ArmConfig::builtin().unwrap();
        cfg.sim.truth = cfg.sim.truth.nominal_structure();
        cfg
    }

    /// A mid-size joint-1 step on the mismatched plant settles inside its hold with the tuned
    /// proposed controller (the whole-arm mode and the hysteresis could keep it ringing).
    #[test]
    fn proposed_settles_a_joint_1_step_on_the_mismatched_plant() {
        let cfg = nominal_structure();
        assert!(
            cfg.sim.mismatch.enabled,
            "the test is about the default mismatch"
        );
        let model = NominalModel::from_config(&cfg).unwrap();
        let step = StepSpec {
            joint: 1,
            from_deg: 0.0,
            to_deg: 12.0,
            pose_deg: vec![0.0; 6],
            hold_s: 3.0,
        };
        let opts = RunOptions {
            valves: ValvePreset::Fast,
            features: Features::default(),
            seed: 7,
            record: false,
            plant: None,
        };
        let run = |kind| run_step(&cfg, &model, kind, None, &step, 7, &opts).unwrap();
        let StepOutcome::Ran { metrics: m, .. } = run(ControllerKind::Proposed) else {
            panic!("a 12° step at rest is inside the limits");
        };
        let settle = m.settling_time_s.expect("settles within the hold");
        assert!(settle < 2.5, "settling {settle} s");
        assert!(m.overshoot_pct < 40.0, "overshoot {} %", m.overshoot_pct);
        // And with the predictor off it settles later and overshoots more: the part is doing
        // something (its IAE is about the same either way: the early part of the response, where
        // IAE accrues, is torque-limited).
        let off = RunOptions {
            features: Features {
                delay: false,
                ..Features::default()
            },
            ..opts.clone()
        };
        let StepOutcome::Ran { metrics: m_off, .. } =
            run_step(&cfg, &model, ControllerKind::Proposed, None, &step, 7, &off).unwrap()
        else {
            panic!("not refused");
        };
        let settle_off = m_off.settling_time_s.unwrap_or(step.hold_s);
        assert!(
            settle_off > settle && m_off.overshoot_pct > m.overshoot_pct,
            "{m_off:?} vs {m:?}"
        );
    }

    /// The two hardest joint-1 steps (20° → 0° at rest, 15° → 5° leaning) settle on
    /// the mismatched plant and then stay inside their 2 % band for the rest of a longer hold:
    /// no limit cycle through the muscles' hysteresis and no slow creep of a wound-up integral.
    #[test]
    fn held_joint_1_steps_settle_and_stay_settled() {
        let cfg = nominal_structure();
        let model = NominalModel::from_config(&cfg).unwrap();
        let opts = RunOptions {
            valves: ValvePreset::Fast,
            features: Features::default(),
            seed: 11,
            record: true,
            plant: None,
        };
        for (from, to, lean) in [(20.0, 0.0, 0.0), (15.0, 5.0, 5.0)] {
            let step = StepSpec {
                joint: 1,
                from_deg: from,
                to_deg: to,
                pose_deg: vec![0.0, lean, lean, lean, 0.0, 0.0],
                hold_s: 5.0,
            };
            let outcome = run_step(
                &cfg,
                &model,
                ControllerKind::Proposed,
                None,
                &step,
                11,
                &opts,
            )
            .unwrap();
            let StepOutcome::Ran { metrics, trace, .. } = outcome else {
                panic!("{from}° → {to}° is inside the limits");
            };
            let settle = metrics.settling_time_s.expect("settles within the hold");
            assert!(settle < 3.0, "{from}° → {to}°: settling {settle} s");
            let band = 0.02 * (to - from).abs().to_radians();
            let target = f64::to_radians(to);
            let worst = trace
                .iter()
                .filter(|s| s.t_s >= 3.0)
                .map(|s| (s.q_rad - target).abs())
                .fold(0.0, f64::max);
            assert!(
                worst < band,
                "{from}° → {to}°: {worst} rad off in the last 2 s (band {band})"
            );
        }
    }

    /// On two plants drawn around the default truth plant (Tondu muscle, Maxwell-slip
    /// hysteresis, ISO 6358 flow, Stribeck friction), the proposed controller's IAE on three
    /// suite steps is well below the baseline's on each plant, and it never lets a joint fall to
    /// its stop (docs/control.md, "Truth plant").
    #[test]
    fn proposed_beats_the_baseline_on_drawn_truth_plants() {
        let cfg = ArmConfig::builtin().unwrap();
        let all = Suite::from_json(DEFAULT_SUITE_JSON, cfg.n()).unwrap();
        // Joint 1 at rest, joint 1 leaning, joint 5 at rest: the heavy and a light joint.
        let suite = Suite {
            steps: [2, 7, 11].iter().map(|&k| all.steps[k].clone()).collect(),
        };
        for seed in [1, 2] {
            let opts = RunOptions {
                valves: ValvePreset::Fast,
                features: Features::default(),
                seed,
                record: false,
                plant: Some(cfg.sim.uncertainty.draw(cfg.n(), seed)),
            };
            let run =
                |kind| summarise(&suite, &run_suite(&cfg, kind, None, &suite, &opts).unwrap());
            let (p, b) = (run(ControllerKind::Proposed), run(ControllerKind::Baseline));
            assert_eq!(p.falls, 0, "plant {seed}: {p:?}");
            assert!(
                p.iae_rad_s < 0.5 * b.iae_rad_s,
                "plant {seed}: proposed {p:?} vs baseline {b:?}"
            );
        }
    }
}
