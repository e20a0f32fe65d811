//! Plant simulation (docs/design.md §2.8): the planar chain's rigid-body dynamics under gravity, joint
//! friction, muscle torques with hysteresis and damping, valve dead time and lag, and noisy,
//! quantised sensors. Seeded and stepped by a given `dt`: no clock, no I/O.
//!
//! The plant differs from the controllers' nominal model by its structure ([`truth`]: Tondu-Lopez
//! muscles, Maxwell-slip hysteresis, ISO 6358 flow, Stribeck friction by default), by
//! [`crate::config::sim::Mismatch`] (scaled masses and forces) and, for a drawn plant, by the per-joint
//! factors of an [`uncertainty::PlantDraw`]. Only the simulator builds these; the controllers and
//! the planner see the nominal model alone.

// Index loops over joints and muscles read like the equations they implement.
#![allow(clippy::needless_range_loop)]

mod pneumatics;
pub mod sensors;
pub mod truth;
pub mod uncertainty;
pub mod valves;

use thiserror::Error;

use crate::config::ArmConfig;
use crate::config::sim::{HysteresisModel, MuscleModel, SimConfig, TruthConfig, ValvePreset};
use crate::dynamics::{self, Bodies};
use crate::muscle::hysteresis::PlayStack;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::{JointVec, PressureVec};
use pneumatics::Pneumatics;
use sensors::{Noise, quantise};
use truth::friction::Stribeck;
use truth::maxwell::MaxwellSlip;
use truth::tondu::TonduMuscle;
use uncertainty::PlantDraw;

/// Stiffness of the mechanical stops beyond `limits.mechanical_deg`, N·m/rad.
const STOP_STIFFNESS_NM_RAD: f64 = 50.0;
/// Damping of the mechanical stops, N·m·s/rad.
const STOP_DAMPING_NM_S_RAD: f64 = 0.5;
/// Velocity that smooths the Coulomb friction's sign, rad/s.
const COULOMB_SMOOTHING_RAD_S: f64 = 0.01;
/// Time constant of the velocity estimate from measured angles, s.
const RATE_FILTER_S: f64 = 0.01;
/// Below this speed a joint with Stribeck friction counts as stuck: the implicit friction step
/// then damps it with τ_S / this, so a torque under the static friction creeps at most this fast.
const STICK_RAD_S: f64 = 1e-5;
/// Why the simulator refused a call.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The arm model could not be built.
    #[error(transparent)]
    Model(#[from] crate::nominal::ModelError),
    /// The `[sim]` section is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A command or state of the wrong size or with non-finite values.
    #[error("bad input: {0}")]
    BadInput(String),
    /// The integration failed (singular mass matrix, non-finite state).
    #[error("integration failed at t = {time_s} s")]
    Diverged {
        /// Simulated time of the failure, s.
        time_s: f64,
    },
}

/// Choices made when a simulator is built, beyond the config.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Valve preset (default: the config's).
    pub valves: ValvePreset,
    /// `false` switches muscle actuation off (for energy tests: the chain then only falls).
    pub actuation: bool,
    /// `false` switches joint friction, muscle damping and the stop dampers off.
    pub dissipation: bool,
    /// `false` gives exact sensors.
    pub sensor_noise: bool,
}

impl SimOptions {
    /// The defaults of `cfg`.
    pub fn from_config(cfg: &SimConfig) -> Self {
        Self {
            valves: cfg.valves,
            actuation: true,
            dissipation: true,
            sensor_noise: true,
        }
    }
}

/// The true (unmeasured) state of the plant.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueState {
    /// Joint angles, rad.
    pub q_rad: JointVec,
    /// Joint rates, rad/s.
    pub qd_rad_s: JointVec,
    /// Muscle pressures, Pa gauge.
    pub pressure_pa: PressureVec,
}

/// The simulated arm.
#[derive(Debug)]
pub struct Simulator {
    model: NominalModel,
    cfg: SimConfig,
    opts: SimOptions,
    bodies: Bodies,
    /// The plant's mass factor on a payload (mismatch and draw of the last segment).
    payload_scale: f64,
    truth: TruthConfig,
    draw: PlantDraw,
    tondu: TonduMuscle,
    force_scale: JointVec,
    hyst_pa: JointVec,
    maxwell_scale: JointVec,
    friction: Vec<Stribeck>,
    mech_rad: JointVec,
    q: JointVec,
    qd: JointVec,
    pneumatics: Pneumatics,
    hyst: Vec<[PlayStack; 2]>,
    maxwell: Vec<[MaxwellSlip; 2]>,
    maxwell_force_n: PressureVec,
    effective_pa: PressureVec,
    noise: Noise,
    meas: Measurement,
    time_s: f64,
    pending_s: f64,
}

impl Simulator {
    /// The default simulated arm of `cfg` (its `[sim]` section), at rest at q = 0, settled.
    pub fn new(cfg: &ArmConfig, seed: u64) -> Result<Self, SimError> {
        Self::with_options(cfg, seed, SimOptions::from_config(&cfg.sim))
    }

    /// A simulated arm with explicit options.
    pub fn with_options(cfg: &ArmConfig, seed: u64, opts: SimOptions) -> Result<Self, SimError> {
        let model = NominalModel::from_config(cfg)?;
        Self::with_model(cfg, model, seed, opts)
    }

    /// A simulated arm around an already built nominal model of `cfg` (building one fits the
    /// limit polynomials, a few ms: experiments that run many short simulations share one).
    pub fn with_model(
        cfg: &ArmConfig,
        model: NominalModel,
        seed: u64,
        opts: SimOptions,
    ) -> Result<Self, SimError> {
        let draw = PlantDraw::nominal(model.n());
        Self::with_draw(cfg, model, seed, opts, draw)
    }

    /// A drawn plant: the configured one with the per-joint factors of `draw`.
    pub fn with_draw(
        cfg: &ArmConfig,
        model: NominalModel,
        seed: u64,
        opts: SimOptions,
        draw: PlantDraw,
    ) -> Result<Self, SimError> {
        cfg.sim.validate()?;
        let n = model.n();
        if draw.mass_scale.len() != n {
            return Err(SimError::BadInput(format!(
                "a plant draw for {} joints, the arm has {n}",
                draw.mass_scale.len()
            )));
        }
        let mm = cfg.sim.mismatch;
        let (mass_scale, force_scale, hyst_scale) = match (mm.enabled, mm.hysteresis) {
            (true, true) => (mm.mass_scale, mm.force_scale, mm.hysteresis_scale),
            (true, false) => (mm.mass_scale, mm.force_scale, 0.0),
            (false, _) => (1.0, 1.0, 0.0),
        };
        let truth = cfg.sim.truth;
        let bodies = drawn_bodies(&model, mass_scale, &draw);
        let play = truth.hysteresis == HysteresisModel::Play;
        let base_offset = model.joint().muscle().hysteresis_pa();
        let (hyst_pa, maxwell_scale) = hysteresis_scales(play, hyst_scale, &draw, base_offset, n);
        let pneumatics = Pneumatics::new(
            &cfg.sim,
            opts.valves,
            &draw,
            model.joint().muscle().nominal_length_m(),
            n,
        );
        let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
        let lengths = model.joint().muscle_lengths_m(0.0);
        let mut sim = Self {
            cfg: cfg.sim.clone(),
            bodies,
            payload_scale: mass_scale * draw.mass_scale[n - 1],
            truth,
            tondu: TonduMuscle::new(truth.tondu),
            force_scale: (0..n).map(|i| force_scale * draw.force_scale[i]).collect(),
            friction: (0..n)
                .map(|i| Stribeck::new(truth.friction, draw.friction_scale[i]))
                .collect(),
            hyst: (0..n)
                .map(|i| [PlayStack::new(hyst_pa[i], 0.0); 2])
                .collect(),
            maxwell: (0..n)
                .map(|_| {
                    [
                        MaxwellSlip::new(truth.maxwell, lengths[0]),
                        MaxwellSlip::new(truth.maxwell, lengths[1]),
                    ]
                })
                .collect(),
            maxwell_force_n: std::iter::repeat_n([0.0, 0.0], n).collect(),
            hyst_pa,
            maxwell_scale,
            draw,
            mech_rad: cfg.mechanical_rad(),
            q: zeros.clone(),
            qd: zeros.clone(),
            pneumatics,
            effective_pa: std::iter::repeat_n([0.0, 0.0], n).collect(),
            noise: Noise::new(seed),
            meas: Measurement::default(),
            time_s: 0.0,
            pending_s: 0.0,
            model,
            opts,
        };
        sim.reset_to(&zeros)?;
        Ok(sim)
    }

    /// Changes the payload the simulated arm carries at its tool, kg (with the plant's own mass
    /// mismatch applied, as to every other mass); takes effect from the next step.
    pub fn set_payload_kg(&mut self, payload_kg: f64) {
        self.bodies.payload_kg = payload_kg * self.payload_scale;
    }

    /// The payload the simulated arm carries, kg (mismatch included).
    pub fn payload_kg(&self) -> f64 {
        self.bodies.payload_kg
    }

    /// The per-joint factors this plant was drawn with.
    pub fn draw(&self) -> &PlantDraw {
        &self.draw
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.q.len()
    }

    /// Simulated time since construction, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The nominal model the plant was derived from.
    pub fn model(&self) -> &NominalModel {
        &self.model
    }

    /// Puts the arm at rest at `q_rad`, with both muscles of each joint at the nominal
    /// feed-forward pair for that pose (as if it had been held there for long), and every past
    /// set-point equal to it.
    pub fn reset_to(&mut self, q_rad: &[f64]) -> Result<PressureCommand, SimError> {
        let n = self.joints();
        if q_rad.len() != n || q_rad.iter().any(|q| !q.is_finite()) {
            return Err(SimError::BadInput(format!(
                "reset to {} finite angles needed, got {:?}",
                n, q_rad
            )));
        }
        self.q = q_rad.iter().copied().collect();
        self.qd = std::iter::repeat_n(0.0, n).collect();
        let tau = self.model.gravity_torque_nm(q_rad);
        let mut cmd = PressureCommand::default();
        for i in 0..n {
            let half = 0.5 * self.model.p_max_pa();
            let pair = self
                .model
                .pressures_for_torque(i, q_rad[i], tau[i])
                .unwrap_or([half, half]);
            let lengths = self.model.joint().muscle_lengths_m(q_rad[i]);
            for m in 0..2 {
                self.pneumatics.reset(i, m, pair[m]);
                self.hyst[i][m] = PlayStack::new(self.hyst_pa[i], pair[m]);
                self.maxwell[i][m] = MaxwellSlip::new(self.truth.maxwell, lengths[m]);
                self.maxwell_force_n[i][m] = 0.0;
                self.effective_pa[i][m] = pair[m];
            }
            cmd.pressure_pa.push(pair);
        }
        self.pneumatics.reset_supply(self.cfg.supply_pa);
        self.pending_s = 0.0;
        self.meas = Measurement {
            q_rad: self.q.clone(),
            qd_rad_s: self.qd.clone(),
            pressure_pa: cmd.pressure_pa.clone(),
        };
        self.sample_sensors(0.0);
        Ok(cmd)
    }

    /// The true joint angles, rad (no copy: experiments check them every step).
    pub fn true_angles_rad(&self) -> &[f64] {
        &self.q
    }

    /// The true state (for tests and logs; a controller reads [`Simulator::measurement`]).
    pub fn true_state(&self) -> TrueState {
        TrueState {
            q_rad: self.q.clone(),
            qd_rad_s: self.qd.clone(),
            pressure_pa: (0..self.joints())
                .map(|i| {
                    [
                        self.pneumatics.pressure_pa(i, 0),
                        self.pneumatics.pressure_pa(i, 1),
                    ]
                })
                .collect(),
        }
    }

    /// The latest sensor sample.
    pub fn measurement(&self) -> Measurement {
        self.meas.clone()
    }

    /// Advances by `dt_s` with the set-points `cmd` held (zero-order hold), in whole sub-steps;
    /// a remainder is carried to the next call.
    pub fn step(&mut self, dt_s: f64, cmd: &PressureCommand) -> Result<(), SimError> {
        let n = self.joints();
        if cmd.pressure_pa.len() != n {
            return Err(SimError::BadInput(format!(
                "{} pressure pairs for {n} joints",
                cmd.pressure_pa.len()
            )));
        }
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(SimError::BadInput(format!("dt {dt_s} s")));
        }
        if cmd.pressure_pa.iter().flatten().any(|p| !p.is_finite()) {
            return Err(SimError::BadInput("non-finite pressure".into()));
        }
        let h = self.cfg.substep_s;
        self.pending_s += dt_s;
        let mut ran = 0.0;
        while self.pending_s >= h * (1.0 - 1e-9) {
            self.pending_s -= h;
            self.substep(h, cmd)?;
            ran += h;
        }
        if ran > 0.0 {
            self.sample_sensors(ran);
        }
        Ok(())
    }

    fn substep(&mut self, h: f64, cmd: &PressureCommand) -> Result<(), SimError> {
        let n = self.joints();
        let joint = self.model.joint();
        self.pneumatics
            .step(h, cmd, self.cfg.supply_pa, joint, &self.q, &self.qd);
        for i in 0..n {
            let lengths = joint.muscle_lengths_m(self.q[i]);
            for m in 0..2 {
                let p = self.pneumatics.pressure_pa(i, m);
                self.effective_pa[i][m] = self.hyst[i][m].update(p);
                self.maxwell_force_n[i][m] =
                    self.maxwell[i][m].update(lengths[m], p, self.maxwell_scale[i]);
            }
        }
        // RK4 on (q, q̇) with the pressures held over the sub-step.
        let (q0, v0) = (self.q.clone(), self.qd.clone());
        let k1 = self.accel(&q0, &v0)?;
        let (q1, v1) = (axpy(&q0, &v0, h / 2.0), axpy(&v0, &k1, h / 2.0));
        let k2 = self.accel(&q1, &v1)?;
        let (q2, v2) = (axpy(&q0, &v1, h / 2.0), axpy(&v0, &k2, h / 2.0));
        let k3 = self.accel(&q2, &v2)?;
        let (q3, v3) = (axpy(&q0, &v2, h), axpy(&v0, &k3, h));
        let k4 = self.accel(&q3, &v3)?;
        for i in 0..n {
            self.q[i] = q0[i] + h / 6.0 * (v0[i] + 2.0 * v1[i] + 2.0 * v2[i] + v3[i]);
            self.qd[i] = v0[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        if self.opts.dissipation {
            self.damp(h)?;
        }
        self.time_s += h;
        if self.q.iter().chain(&self.qd).any(|x| !x.is_finite()) {
            return Err(SimError::Diverged {
                time_s: self.time_s,
            });
        }
        Ok(())
    }

    /// Viscous damping (muscles and joints) as an implicit Euler split step,
    /// (M + h D) q̇⁺ = M q̇: stable for any damping, so the sub-step is set by the muscles'
    /// stiffness alone, not by the light distal segments' damping rate.
    fn damp(&mut self, h: f64) -> Result<(), SimError> {
        let n = self.joints();
        let chain = self.model.chain();
        let mut t = dynamics::terms(chain, &self.bodies, &self.q, &self.qd);
        let mut rhs = JointVec::new();
        for j in 0..n {
            let mut s = 0.0;
            for l in 0..n {
                s += t.mass[(j, l)] * self.qd[l];
            }
            rhs.push(s);
        }
        for i in 0..n {
            let [d1, d2] = self.model.lever_arms_m(i, self.q[i]);
            let mut c =
                self.cfg.muscle_damping_n_s_m * (d1 * d1 + d2 * d2) + self.cfg.viscous_nm_s_rad;
            if self.truth.stribeck {
                // Stribeck friction as a velocity-dependent damping τ_f(|v|)/|v|, implicit: it
                // brings a joint to rest but never reverses it, and holds it (creeping at most
                // at STICK_RAD_S) while the torque on it is below the static friction.
                let v = self.qd[i].abs();
                c += self.friction[i].magnitude_nm(v) / v.max(STICK_RAD_S);
            }
            t.mass[(i, i)] += h * c;
        }
        if !dynamics::solve_spd(&mut t.mass, &mut rhs) {
            return Err(SimError::Diverged {
                time_s: self.time_s,
            });
        }
        self.qd = rhs;
        Ok(())
    }

    /// Joint torques other than gravity: muscles, damping, friction, stops.
    fn joint_torques(&self, q: &[f64], qd: &[f64]) -> JointVec {
        let mut tau = JointVec::new();
        let joint = self.model.joint();
        for i in 0..q.len() {
            let mut t = 0.0;
            if self.opts.actuation {
                let kappa = joint.contractions(q[i]);
                let [d1, d2] = joint.lever_arms_m(q[i]);
                let force = |m: usize| -> f64 {
                    let p = self.effective_pa[i][m];
                    let f = match self.truth.muscle {
                        MuscleModel::Fit => joint.muscle().force_n(p, kappa[m]),
                        MuscleModel::Tondu => self.tondu.force_n(p, kappa[m]),
                    };
                    (f + self.maxwell_force_n[i][m]).max(0.0)
                };
                t += self.force_scale[i] * (force(0) * d1 - force(1) * d2);
            }
            if self.opts.dissipation && !self.truth.stribeck {
                // Viscous terms (and Stribeck friction) are applied implicitly after the RK4
                // step (see `damp`).
                t -= self.cfg.coulomb_nm * (qd[i] / COULOMB_SMOOTHING_RAD_S).tanh();
            }
            let over = q[i].abs() - self.mech_rad[i];
            if over > 0.0 {
                t -= q[i].signum() * STOP_STIFFNESS_NM_RAD * over;
                if self.opts.dissipation {
                    t -= STOP_DAMPING_NM_S_RAD * qd[i];
                }
            }
            tau.push(t);
        }
        tau
    }

    fn accel(&self, q: &[f64], qd: &[f64]) -> Result<JointVec, SimError> {
        let tau = self.joint_torques(q, qd);
        dynamics::forward_dynamics(self.model.chain(), &self.bodies, q, qd, &tau).ok_or(
            SimError::Diverged {
                time_s: self.time_s,
            },
        )
    }

    fn sample_sensors(&mut self, elapsed_s: f64) {
        let noisy = self.opts.sensor_noise;
        let res = self.cfg.angle_resolution_rad;
        let sd = if noisy { self.cfg.angle_noise_rad } else { 0.0 };
        let n = self.joints();
        let a = if elapsed_s > 0.0 {
            1.0 - (-elapsed_s / RATE_FILTER_S).exp()
        } else {
            1.0
        };
        let mut q_meas = JointVec::new();
        for i in 0..n {
            let z = if sd > 0.0 {
                self.noise.standard_normal()
            } else {
                0.0
            };
            let q_read = self.q[i] + self.draw.angle_offset_rad[i];
            let qm = if noisy {
                quantise(q_read + sd * z, res)
            } else {
                q_read
            };
            q_meas.push(qm);
        }
        let mut qd_meas = JointVec::new();
        for i in 0..n {
            let prev_q = self.meas.q_rad.get(i).copied().unwrap_or(q_meas[i]);
            let prev_v = self.meas.qd_rad_s.get(i).copied().unwrap_or(0.0);
            let raw = if elapsed_s > 0.0 {
                (q_meas[i] - prev_q) / elapsed_s
            } else {
                0.0
            };
            qd_meas.push(prev_v + a * (raw - prev_v));
        }
        let pres = self.cfg.pressure_resolution_pa;
        let psd = if noisy {
            self.cfg.pressure_noise_pa
        } else {
            0.0
        };
        let mut p_meas = PressureVec::new();
        for i in 0..n {
            let mut pair = [0.0; 2];
            for (m, slot) in pair.iter_mut().enumerate() {
                let p = self.pneumatics.pressure_pa(i, m);
                let z = if psd > 0.0 {
                    self.noise.standard_normal()
                } else {
                    0.0
                };
                *slot = if noisy {
                    quantise(p + psd * z, pres).max(0.0)
                } else {
                    p
                };
            }
            p_meas.push(pair);
        }
        self.meas.q_rad = q_meas;
        self.meas.qd_rad_s = qd_meas;
        self.meas.pressure_pa = p_meas;
    }
}

/// The plant's bodies: the nominal ones of `model` with every segment's mass and inertia times
/// the mismatch's `mass_scale` and the segment's draw.
fn drawn_bodies(model: &NominalModel, mass_scale: f64, draw: &PlantDraw) -> Bodies {
    let n = model.n();
    let mut bodies = model.bodies();
    for (k, m) in bodies.mass_kg.iter_mut().enumerate() {
        *m *= mass_scale * draw.mass_scale[k];
    }
    for (k, i) in bodies.inertia_kg_m2.iter_mut().enumerate() {
        *i *= mass_scale * draw.mass_scale[k];
    }
    // The payload sits on the last segment: it takes that segment's draw.
    bodies.payload_kg *= mass_scale * draw.mass_scale[n - 1];
    bodies
}

/// For `n` joints, the play operator's offset (Pa) and the Maxwell-slip model's scale: the model
/// `[sim.truth] hysteresis` picks (`play` or not) gets the mismatch's `hyst_scale` times the
/// joint's draw (the play offset also times the nominal `base_offset` Pa), the other none.
fn hysteresis_scales(
    play: bool,
    hyst_scale: f64,
    draw: &PlantDraw,
    base_offset: f64,
    n: usize,
) -> (JointVec, JointVec) {
    let hyst_pa: JointVec = (0..n)
        .map(|i| {
            if play {
                hyst_scale * draw.hysteresis_scale[i] * base_offset
            } else {
                0.0
            }
        })
        .collect();
    let maxwell_scale: JointVec = (0..n)
        .map(|i| {
            if play {
                0.0
            } else {
                hyst_scale * draw.hysteresis_scale[i]
            }
        })
        .collect();
    (hyst_pa, maxwell_scale)
}

fn axpy(x: &[f64], y: &[f64], s: f64) -> JointVec {
    x.iter().zip(y).map(|(a, b)| a + s * b).collect()
}

#[cfg(test)]
mod tests;
