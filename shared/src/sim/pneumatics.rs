//! The plant's valves and muscle pressures, as `[sim.truth] pneumatics` picks them: dead time and
//! a first-order lag per valve, or dead time and ISO 6358 flow into the muscle's volume from a
//! supply that droops under the flow drawn.

// Index loops over joints and muscles read like the equations they implement.
#![allow(clippy::needless_range_loop)]

use super::truth::flow::{FlowValve, MuscleVolume};
use super::uncertainty::PlantDraw;
use super::valves::Valve;
use crate::config::sim::{PneumaticsModel, SimConfig, ValvePreset};
use crate::joint::JointModel;
use crate::plant::PressureCommand;

/// Time constant of the supply pressure's droop under flow, s: the volume of the supply line and
/// manifold (assumption) keeps the droop from following each valve's flow within a sub-step.
const SUPPLY_LAG_S: f64 = 0.02;

/// The valves and muscle pressures of the plant, as `[sim.truth] pneumatics` picks them.
#[derive(Debug, Clone)]
pub(super) enum Pneumatics {
    /// Dead time + lag.
    Lag(Vec<[Valve; 2]>),
    /// Dead time + ISO 6358 flow into the muscle volume.
    Flow {
        valves: Vec<[FlowValve; 2]>,
        volume: MuscleVolume,
        droop_pa_s_kg: f64,
        /// The supply pressure at the valves now, Pa gauge: it sags towards
        /// `supply_pa − droop · flow` with [`SUPPLY_LAG_S`] (the supply line's own volume).
        supply_now_pa: f64,
    },
}

impl Pneumatics {
    /// The pneumatics of `cfg` for `n` joints with the valves of `preset`, each joint's dead
    /// times scaled by `draw`, for muscles of nominal length `muscle_length_m`; every muscle at
    /// 0 Pa.
    pub(super) fn new(
        cfg: &SimConfig,
        preset: ValvePreset,
        draw: &PlantDraw,
        muscle_length_m: f64,
        n: usize,
    ) -> Self {
        let truth = cfg.truth;
        let timing = cfg.timing(preset);
        let h = cfg.substep_s;
        let delays = |i: usize| {
            let mut t = timing;
            t.inflate_delay_s *= draw.delay_scale[i];
            t.deflate_delay_s *= draw.delay_scale[i];
            t
        };
        match truth.pneumatics {
            PneumaticsModel::Lag => Pneumatics::Lag(
                (0..n)
                    .map(|i| {
                        let t = delays(i);
                        [
                            Valve::new(&t, h, cfg.supply_pa, 0.0),
                            Valve::new(&t, h, cfg.supply_pa, 0.0),
                        ]
                    })
                    .collect(),
            ),
            PneumaticsModel::Flow => {
                let valve = truth.flow.valve(preset);
                Pneumatics::Flow {
                    valves: (0..n)
                        .map(|i| {
                            let t = delays(i);
                            let v = || {
                                FlowValve::new(
                                    &truth.flow,
                                    valve,
                                    t.inflate_delay_s,
                                    t.deflate_delay_s,
                                    h,
                                    0.0,
                                )
                            };
                            [v(), v()]
                        })
                        .collect(),
                    volume: MuscleVolume::new(&truth.flow, muscle_length_m),
                    droop_pa_s_kg: truth.flow.supply_droop_pa_s_kg,
                    supply_now_pa: cfg.supply_pa,
                }
            }
        }
    }

    /// Advances every valve by the sub-step `h` towards its set-point in `cmd`, from a supply of
    /// `supply_pa`, with the joints of `joint`'s geometry at angles `q` and rates `qd`.
    pub(super) fn step(
        &mut self,
        h: f64,
        cmd: &PressureCommand,
        supply_pa: f64,
        joint: &JointModel,
        q: &[f64],
        qd: &[f64],
    ) {
        let n = q.len();
        match self {
            Pneumatics::Lag(valves) => {
                for i in 0..n {
                    for m in 0..2 {
                        valves[i][m].step(cmd.pressure_pa[i][m]);
                    }
                }
            }
            Pneumatics::Flow {
                valves,
                volume,
                droop_pa_s_kg,
                supply_now_pa,
            } => {
                let drawn: f64 = valves.iter().flatten().map(|v| v.fill_flow_kg_s()).sum();
                let sagged = (supply_pa - *droop_pa_s_kg * drawn).max(0.0);
                *supply_now_pa += (1.0 - (-h / SUPPLY_LAG_S).exp()) * (sagged - *supply_now_pa);
                let supply = *supply_now_pa;
                let ln = joint.muscle().nominal_length_m();
                for i in 0..n {
                    let kappa = joint.contractions(q[i]);
                    let [d1, d2] = joint.lever_arms_m(q[i]);
                    let kappa_rate = [d1 / ln * qd[i], -d2 / ln * qd[i]];
                    for m in 0..2 {
                        let (v, dv) = volume.volume_m3(kappa[m]);
                        valves[i][m].step(h, cmd.pressure_pa[i][m], supply, v, dv * kappa_rate[m]);
                    }
                }
            }
        }
    }

    /// The pressure in muscle `m` of joint `i`, Pa gauge.
    pub(super) fn pressure_pa(&self, i: usize, m: usize) -> f64 {
        match self {
            Pneumatics::Lag(v) => v[i][m].pressure_pa(),
            Pneumatics::Flow { valves, .. } => valves[i][m].pressure_pa(),
        }
    }

    /// Muscle `m` of joint `i` at rest at `pressure_pa`, every past set-point equal to it.
    pub(super) fn reset(&mut self, i: usize, m: usize, pressure_pa: f64) {
        match self {
            Pneumatics::Lag(v) => v[i][m].reset(pressure_pa),
            Pneumatics::Flow { valves, .. } => valves[i][m].reset(pressure_pa),
        }
    }

    /// The supply back at `supply_pa`, as after a long rest (no droop).
    pub(super) fn reset_supply(&mut self, supply_pa: f64) {
        if let Pneumatics::Flow { supply_now_pa, .. } = self {
            *supply_now_pa = supply_pa;
        }
    }
}
