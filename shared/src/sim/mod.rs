//! Plant simulation (docs/design.md §2.8): the planar chain's rigid-body dynamics under gravity, joint
//! friction, muscle torques with hysteresis and damping, valve dead time and lag, and noisy,
//! quantised sensors. Seeded and stepped by a given `dt`: no clock, no I/O.
//!
//! The plant differs from the controllers' nominal model by [`params::Mismatch`] (on by default):
//! its masses and muscle forces are scaled and its muscles show hysteresis.

// Index loops over joints and muscles read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod dynamics;
pub mod hysteresis;
pub mod params;
pub mod sensors;
pub mod valves;

use thiserror::Error;

use crate::config::ArmConfig;
use crate::nominal::NominalModel;
use crate::plant::{Measurement, PressureCommand};
use crate::{JointVec, PressureVec};
use dynamics::Bodies;
use hysteresis::PlayStack;
use params::{SimConfig, ValvePreset};
use sensors::{Noise, quantise};
use valves::Valve;

/// Stiffness of the mechanical stops beyond `limits.mechanical_deg`, N·m/rad.
const STOP_STIFFNESS_NM_RAD: f64 = 50.0;
/// Damping of the mechanical stops, N·m·s/rad.
const STOP_DAMPING_NM_S_RAD: f64 = 0.5;
/// Velocity that smooths the Coulomb friction's sign, rad/s.
const COULOMB_SMOOTHING_RAD_S: f64 = 0.01;
/// Time constant of the velocity estimate from measured angles, s.
const RATE_FILTER_S: f64 = 0.01;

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
    force_scale: f64,
    hyst_pa: f64,
    mech_rad: JointVec,
    q: JointVec,
    qd: JointVec,
    valves: Vec<[Valve; 2]>,
    hyst: Vec<[PlayStack; 2]>,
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
        cfg.sim.validate()?;
        let n = model.n();
        let mm = cfg.sim.mismatch;
        let (mass_scale, force_scale, hyst_scale) = match (mm.enabled, mm.hysteresis) {
            (true, true) => (mm.mass_scale, mm.force_scale, mm.hysteresis_scale),
            (true, false) => (mm.mass_scale, mm.force_scale, 0.0),
            (false, _) => (1.0, 1.0, 0.0),
        };
        let mut bodies = model.bodies();
        for m in bodies.mass_kg.iter_mut() {
            *m *= mass_scale;
        }
        for i in bodies.inertia_kg_m2.iter_mut() {
            *i *= mass_scale;
        }
        bodies.payload_kg *= mass_scale;
        let timing = cfg.sim.timing(opts.valves);
        let h = cfg.sim.substep_s;
        let offset = hyst_scale * model.joint().muscle().hysteresis_pa();
        let zeros: JointVec = std::iter::repeat_n(0.0, n).collect();
        let mut sim = Self {
            cfg: cfg.sim.clone(),
            bodies,
            force_scale,
            hyst_pa: offset,
            mech_rad: cfg.mechanical_rad(),
            q: zeros.clone(),
            qd: zeros.clone(),
            valves: (0..n)
                .map(|_| {
                    [
                        Valve::new(&timing, h, cfg.sim.supply_pa, 0.0),
                        Valve::new(&timing, h, cfg.sim.supply_pa, 0.0),
                    ]
                })
                .collect(),
            hyst: vec![[PlayStack::new(offset, 0.0); 2]; n],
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
            for m in 0..2 {
                self.valves[i][m].reset(pair[m]);
                self.hyst[i][m] = PlayStack::new(self.hyst_pa, pair[m]);
                self.effective_pa[i][m] = pair[m];
            }
            cmd.pressure_pa.push(pair);
        }
        self.pending_s = 0.0;
        self.meas = Measurement {
            q_rad: self.q.clone(),
            qd_rad_s: self.qd.clone(),
            pressure_pa: cmd.pressure_pa.clone(),
        };
        self.sample_sensors(0.0);
        Ok(cmd)
    }

    /// The true state (for tests and logs; a controller reads [`Simulator::measurement`]).
    pub fn true_state(&self) -> TrueState {
        TrueState {
            q_rad: self.q.clone(),
            qd_rad_s: self.qd.clone(),
            pressure_pa: self
                .valves
                .iter()
                .map(|v| [v[0].pressure_pa(), v[1].pressure_pa()])
                .collect(),
        }
    }

    /// The pressures each muscle acts with after its hysteresis (for logs and diagnostics), Pa.
    pub fn effective_pressures_pa(&self) -> &[[f64; 2]] {
        &self.effective_pa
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
        for i in 0..n {
            for m in 0..2 {
                self.valves[i][m].step(cmd.pressure_pa[i][m]);
                let p = self.valves[i][m].pressure_pa();
                self.effective_pa[i][m] = self.hyst[i][m].update(p);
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
            let c = self.cfg.muscle_damping_n_s_m * (d1 * d1 + d2 * d2) + self.cfg.viscous_nm_s_rad;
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
        for i in 0..q.len() {
            let mut t = 0.0;
            if self.opts.actuation {
                t += self.force_scale * self.model.joint_torque_nm(i, q[i], self.effective_pa[i]);
            }
            if self.opts.dissipation {
                // Viscous terms are applied implicitly after the RK4 step (see `damp`).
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
            let qm = if noisy {
                quantise(self.q[i] + sd * z, res)
            } else {
                self.q[i]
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
                let p = self.valves[i][m].pressure_pa();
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

fn axpy(x: &[f64], y: &[f64], s: f64) -> JointVec {
    x.iter().zip(y).map(|(a, b)| a + s * b).collect()
}

#[cfg(test)]
mod tests;
