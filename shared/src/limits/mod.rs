//! Load-dependent joint limits (docs/design.md §2.5, paper section III): a joint can only go where its
//! muscles can still hold the torque the arm needs there.
//!
//! - [`TorqueSurface`]: the exact computations of one joint (Φ, torque span, minimal-pressure
//!   pair, feasible interval for a torque, pressure slopes).
//! - [`LoadLimits`]: the whole arm. Because all joints use identical muscles, the interval is a
//!   function of the required torque alone: θ_hi = h(τ) is fitted once at start-up (piecewise
//!   Chebyshev, eq. 17's ξ) and θ_lo(τ) = −h(−τ) by symmetry, so q ↦ limits costs one gravity
//!   torque pass plus one polynomial per joint.

pub mod figure_data;
mod fit;
mod surface;

use arrayvec::ArrayVec;
use thiserror::Error;

pub use fit::PiecewiseChebyshev;
pub use surface::{PressureSlopes, TorqueSurface};

use crate::config::{ArmConfig, ConfigError};
use crate::joint::JointModel;
use crate::kinematics::{Chain, JointMatrix};
use crate::masses::MassModel;
use crate::{JointVec, MAX_JOINTS};

/// Fit tolerance of h(τ), rad (docs/design.md §2.5: pieces are split at 0.02°).
const FIT_TOLERANCE_RAD: f64 = 0.02 * std::f64::consts::PI / 180.0;
/// Independent points on which the fit error is measured.
const FIT_VERIFY_POINTS: usize = 2001;

/// Why a limit or a pressure pair could not be given. `joint` is 1-based where known.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LimitError {
    /// The muscles cannot hold this torque at any angle.
    #[error("{}the muscles cannot hold {torque_nm:.3} N·m (± {reserve_nm:.3} N·m reserve) at any angle: they reach {min_nm:.3} .. {max_nm:.3} N·m", prefix(*joint))]
    Unreachable {
        /// Joint (1-based).
        joint: Option<usize>,
        /// The required torque.
        torque_nm: f64,
        /// The reserve asked for.
        reserve_nm: f64,
        /// Most negative torque holdable with that reserve.
        min_nm: f64,
        /// Most positive torque holdable with that reserve.
        max_nm: f64,
    },
    /// At this angle no pressure pair in [floor, p_max] gives the torque.
    #[error("{}at {:.2}° the muscles give {min_nm:.3} .. {max_nm:.3} N·m, not {torque_nm:.3} N·m", prefix(*joint), angle_rad.to_degrees())]
    TorqueOutOfRange {
        /// Joint (1-based).
        joint: Option<usize>,
        /// The angle.
        angle_rad: f64,
        /// The required torque.
        torque_nm: f64,
        /// Smallest torque at this angle.
        min_nm: f64,
        /// Largest torque at this angle.
        max_nm: f64,
    },
    /// An angle outside the joint's range (mechanical stop ∩ the muscles' working range).
    #[error("{}angle {:.2}° is outside the joint's range ±{:.2}°", prefix(*joint), angle_rad.to_degrees(), half_range_rad.to_degrees())]
    AngleOutOfRange {
        /// Joint (1-based).
        joint: Option<usize>,
        /// The angle.
        angle_rad: f64,
        /// Half-width of the range.
        half_range_rad: f64,
    },
    /// The feasible interval does not contain 0, so there is no symmetric q_max.
    #[error("{}holding {torque_nm:.3} N·m is only possible in [{:.2}°, {:.2}°], which excludes 0: no symmetric limit", prefix(*joint), lo_rad.to_degrees(), hi_rad.to_degrees())]
    NotCentred {
        /// Joint (1-based).
        joint: Option<usize>,
        /// The required torque.
        torque_nm: f64,
        /// Lower end of the feasible interval.
        lo_rad: f64,
        /// Upper end of the feasible interval.
        hi_rad: f64,
    },
    /// A NaN or infinite input.
    #[error("{}input is not finite", prefix(*joint))]
    NotFinite {
        /// Joint (1-based).
        joint: Option<usize>,
    },
    /// The joint vector's length does not match the arm.
    #[error("expected {expected} joint angles, got {got}")]
    JointCount {
        /// Joints of the arm.
        expected: usize,
        /// Angles given.
        got: usize,
    },
}

fn prefix(joint: Option<usize>) -> String {
    joint.map_or_else(String::new, |j| format!("joint {j}: "))
}

impl LimitError {
    /// The same error, attributed to joint `joint` (1-based).
    pub fn at_joint(mut self, joint: usize) -> Self {
        match &mut self {
            Self::Unreachable { joint: j, .. }
            | Self::TorqueOutOfRange { joint: j, .. }
            | Self::AngleOutOfRange { joint: j, .. }
            | Self::NotCentred { joint: j, .. }
            | Self::NotFinite { joint: j } => *j = Some(joint),
            Self::JointCount { .. } => {}
        }
        self
    }
}

/// The symmetric limit min(−θ_lo, θ_hi) of joint `i`'s (0-based) feasible interval for
/// `torque_nm`, `NotCentred` where the interval excludes 0.
pub fn symmetric_limit_rad(
    i: usize,
    torque_nm: f64,
    [lo, hi]: [f64; 2],
) -> Result<f64, LimitError> {
    if lo < 0.0 && hi > 0.0 {
        Ok((-lo).min(hi))
    } else {
        Err(LimitError::NotCentred {
            joint: Some(i + 1),
            torque_nm,
            lo_rad: lo,
            hi_rad: hi,
        })
    }
}

/// Per-joint asymmetric limits `[θ_lo, θ_hi]`, rad.
pub type LimitPairs = ArrayVec<[f64; 2], MAX_JOINTS>;

/// How much of the way to the limit in the direction of travel is left (docs/design.md §2.5):
/// 1 − q/θ_hi for q ≥ 0, 1 − q/θ_lo for q < 0. 1 = centred, 0 = at the limit, negative = beyond
/// it (also when the limit lies on the other side of 0).
pub fn margin(q_rad: f64, limit_rad: [f64; 2]) -> f64 {
    let [lo, hi] = limit_rad;
    // A limit on the other side of 0 than q means q is already beyond it.
    if q_rad >= 0.0 {
        if hi > 0.0 { 1.0 - q_rad / hi } else { -1.0 }
    } else if lo < 0.0 {
        1.0 - q_rad / lo
    } else {
        -1.0
    }
}

/// The arm's load-dependent limits, built once from the config (holds the fit of h).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadLimits {
    masses: MassModel,
    reserve_nm: f64,
    /// One surface and fits per distinct mechanical stop (joints with the same stop share).
    surfaces: Vec<(TorqueSurface, Fits)>,
    /// Index into `surfaces` per joint.
    surface_of_joint: ArrayVec<usize, MAX_JOINTS>,
}

/// The fits of one surface: θ_hi = h(τ) on [−T, T], and the symmetric q_max = g(|τ|) on [0, T]
/// (fitted on its own because min(h(τ), h(−τ)) has a kink at τ = 0 in τ but not in |τ|).
#[derive(Debug, Clone, PartialEq)]
struct Fits {
    upper: PiecewiseChebyshev,
    symmetric: PiecewiseChebyshev,
}

/// Reads and checks `[load_limits]` against the muscle.
fn checked_settings(cfg: &ArmConfig, joint: &JointModel) -> Result<(f64, f64, f64), ConfigError> {
    let l = &cfg.load_limits;
    let p_max = joint.muscle().p_max_pa();
    if !(l.pretension_floor_pa.is_finite() && (0.0..0.5 * p_max).contains(&l.pretension_floor_pa)) {
        return Err(ConfigError::invalid(
            "load_limits.pretension_floor_pa",
            l.pretension_floor_pa,
            format!("must be in [0, p_max/2 = {:.0}) Pa", 0.5 * p_max),
        ));
    }
    if !(l.torque_reserve_nm.is_finite() && l.torque_reserve_nm >= 0.0) {
        return Err(ConfigError::invalid(
            "load_limits.torque_reserve_nm",
            l.torque_reserve_nm,
            "must be ≥ 0",
        ));
    }
    if !(l.pretension_n.is_finite() && l.pretension_n >= 0.0) {
        return Err(ConfigError::invalid(
            "load_limits.pretension_n",
            l.pretension_n,
            "must be ≥ 0",
        ));
    }
    Ok((l.pretension_floor_pa, l.pretension_n, l.torque_reserve_nm))
}

/// Refuses an arm whose muscles cannot hold it: for each joint, the largest torque the arm can
/// need inside its design range (`limits.qmax_deg`) must be holdable (with the reserve) at some
/// angle. Cheap: no fit.
pub fn check_config(cfg: &ArmConfig) -> Result<(), ConfigError> {
    let joint = JointModel::from_config(cfg)?;
    let (floor, pretension, reserve) = checked_settings(cfg, &joint)?;
    let masses = MassModel::from_config(cfg)?;
    let chain = cfg.chain()?;
    let design = cfg.qmax_rad();
    let bounds = masses.torque_bounds_nm(&chain, &design);
    let mech = cfg.mechanical_rad();
    let mut surfaces: Vec<(f64, TorqueSurface)> = Vec::new();
    for (i, (&(need_lo, need_hi), &stop)) in bounds.iter().zip(&mech).enumerate() {
        let k = match surfaces.iter().position(|(m, _)| *m == stop) {
            Some(k) => k,
            None => {
                surfaces.push((
                    stop,
                    TorqueSurface::new(joint.clone(), floor, pretension, stop),
                ));
                surfaces.len() - 1
            }
        };
        let surface = &surfaces[k].1;
        for need in [need_lo, need_hi] {
            if surface.feasible_interval_rad(need, reserve).is_err() {
                let (reach_lo, reach_hi) = surface.reach_nm();
                return Err(ConfigError::invalid(
                    "masses",
                    format!("{need:.3} N·m at joint {}", i + 1),
                    format!(
                        "holding the arm inside its design range (limits.qmax_deg) needs up to {need:.3} N·m at joint {}, but its muscles hold only {:.3} .. {:.3} N·m at any angle (with the {reserve} N·m reserve, p_max {:.0} Pa): lighten the arm or strengthen the joint",
                        i + 1,
                        reach_lo + reserve,
                        reach_hi - reserve,
                        joint.muscle().p_max_pa()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The largest payload at the tool, kg, that [`check_config`] accepts on this arm: the heaviest
/// load whose torques the muscles can still hold, for every pose of the design range, at some
/// angle (to 1 g; 0 if even the bare arm fails, `max_search_kg` if that much still passes).
pub fn max_payload_kg(cfg: &ArmConfig, max_search_kg: f64) -> f64 {
    let passes = |kg: f64| {
        let mut c = cfg.clone();
        c.masses.payload_kg = kg;
        check_config(&c).is_ok()
    };
    if !passes(0.0) {
        return 0.0;
    }
    if passes(max_search_kg) {
        return max_search_kg;
    }
    let (mut lo, mut hi) = (0.0, max_search_kg);
    while hi - lo > 1e-3 {
        let mid = 0.5 * (lo + hi);
        if passes(mid) { lo = mid } else { hi = mid }
    }
    // Whole grams, rounded down: the bound reported is one that passes.
    (lo * 1e3).floor() / 1e3
}

impl LoadLimits {
    /// Builds the surfaces and fits h(τ) for every distinct mechanical stop. Takes a few ms in
    /// release builds.
    pub fn from_config(cfg: &ArmConfig) -> Result<Self, ConfigError> {
        let joint = JointModel::from_config(cfg)?;
        let (floor, pretension, reserve) = checked_settings(cfg, &joint)?;
        let masses = MassModel::from_config(cfg)?;
        let mech = cfg.mechanical_rad();
        let mut stops: Vec<f64> = Vec::new();
        let mut surfaces = Vec::new();
        let mut surface_of_joint = ArrayVec::new();
        for (i, &stop) in mech.iter().enumerate() {
            let k = match stops.iter().position(|m| *m == stop) {
                Some(k) => k,
                None => {
                    let surface = TorqueSurface::new(joint.clone(), floor, pretension, stop);
                    let fit = fit_limits(&surface, reserve).map_err(|e| {
                        ConfigError::invalid(
                            format!("joint {}", i + 1),
                            "",
                            format!("the muscles cannot hold even the unloaded joint: {e}"),
                        )
                    })?;
                    stops.push(stop);
                    surfaces.push((surface, fit));
                    stops.len() - 1
                }
            };
            surface_of_joint.push(k);
        }
        Ok(Self {
            masses,
            reserve_nm: reserve,
            surfaces,
            surface_of_joint,
        })
    }

    /// Number of joints.
    pub fn n(&self) -> usize {
        self.surface_of_joint.len()
    }

    /// The mass model the required torques come from.
    pub fn masses(&self) -> &MassModel {
        &self.masses
    }

    /// The torque reserve the limits keep, N·m.
    pub fn reserve_nm(&self) -> f64 {
        self.reserve_nm
    }

    /// Joint `i`'s (0-based) exact torque surface: pressures, slopes, exact intervals.
    pub fn surface(&self, i: usize) -> &TorqueSurface {
        &self.surfaces[self.surface_of_joint[i]].0
    }

    /// Joint `i`'s fit of θ_hi = h(τ) (θ_lo(τ) = −h(−τ)).
    pub fn fit(&self, i: usize) -> &PiecewiseChebyshev {
        &self.surfaces[self.surface_of_joint[i]].1.upper
    }

    /// Joint `i`'s fit of the symmetric q_max as a function of |τ|.
    pub fn symmetric_fit(&self, i: usize) -> &PiecewiseChebyshev {
        &self.surfaces[self.surface_of_joint[i]].1.symmetric
    }

    /// Largest fit error over all joints and both fits, rad (measured on points the fit never
    /// saw against the exact interval).
    pub fn fit_error_rad(&self) -> f64 {
        self.surfaces
            .iter()
            .map(|(_, f)| f.upper.max_error().max(f.symmetric.max_error()))
            .fold(0.0, f64::max)
    }

    /// τ_req(q) per joint, N·m.
    pub fn torques_nm(&self, chain: &Chain, q_rad: &[f64]) -> Result<JointVec, LimitError> {
        self.check_q(q_rad)?;
        Ok(self.masses.gravity_torque_nm(chain, q_rad))
    }

    fn check_q(&self, q_rad: &[f64]) -> Result<(), LimitError> {
        if q_rad.len() != self.n() {
            return Err(LimitError::JointCount {
                expected: self.n(),
                got: q_rad.len(),
            });
        }
        if let Some(i) = q_rad.iter().position(|q| !q.is_finite()) {
            return Err(LimitError::NotFinite { joint: None }.at_joint(i + 1));
        }
        Ok(())
    }

    /// Joint `i`'s (0-based) feasible interval for a required torque, from the fit where 0 is
    /// feasible and exactly elsewhere.
    pub fn limit_for_torque_rad(&self, i: usize, torque_nm: f64) -> Result<[f64; 2], LimitError> {
        let (surface, fits) = &self.surfaces[self.surface_of_joint[i]];
        let fit = &fits.upper;
        let (lo, hi) = fit.domain();
        if torque_nm.is_finite()
            && (lo..=hi).contains(&torque_nm)
            && (lo..=hi).contains(&-torque_nm)
        {
            Ok([-fit.eval(-torque_nm), fit.eval(torque_nm)])
        } else {
            let (a, b) = surface
                .feasible_interval_rad(torque_nm, self.reserve_nm)
                .map_err(|e| e.at_joint(i + 1))?;
            Ok([a, b])
        }
    }

    /// The symmetric limit q_max = min(−θ_lo, θ_hi) of joint `i` for a required torque.
    pub fn qmax_for_torque_rad(&self, i: usize, torque_nm: f64) -> Result<f64, LimitError> {
        let sym = &self.surfaces[self.surface_of_joint[i]].1.symmetric;
        if torque_nm.abs() <= sym.domain().1 {
            return Ok(sym.eval(torque_nm.abs()));
        }
        symmetric_limit_rad(i, torque_nm, self.limit_for_torque_rad(i, torque_nm)?)
    }

    /// Per joint `[θ_lo, θ_hi]` for the torques the arm needs at q (rad). Cheap: one gravity
    /// pass and one polynomial per joint.
    pub fn limits_rad(&self, chain: &Chain, q_rad: &[f64]) -> Result<LimitPairs, LimitError> {
        let tau = self.torques_nm(chain, q_rad)?;
        tau.iter()
            .enumerate()
            .map(|(i, t)| self.limit_for_torque_rad(i, *t))
            .collect()
    }

    /// Per joint the symmetric q_max(q) = ξ(q) of eq. 17 (rad).
    pub fn qmax_rad(&self, chain: &Chain, q_rad: &[f64]) -> Result<JointVec, LimitError> {
        let tau = self.torques_nm(chain, q_rad)?;
        tau.iter()
            .enumerate()
            .map(|(i, t)| self.qmax_for_torque_rad(i, *t))
            .collect()
    }

    /// q_max(q) and its Jacobian ∂q_max,i/∂q_j = g'(|τ_i|)·sign(τ_i)·∂τ_i/∂q_j (top-left n × n
    /// block), for solvers that put ξ into their derivatives. At τ_i = 0, where q_max has a kink,
    /// the row is 0 (a subgradient).
    pub fn qmax_with_jacobian(
        &self,
        chain: &Chain,
        q_rad: &[f64],
    ) -> Result<(JointVec, JointMatrix), LimitError> {
        let tau = self.torques_nm(chain, q_rad)?;
        let dtau = self.masses.gravity_torque_jacobian(chain, q_rad);
        let mut qmax = JointVec::new();
        let mut jac = JointMatrix::zeros();
        for (i, &t) in tau.iter().enumerate() {
            let sym = &self.surfaces[self.surface_of_joint[i]].1.symmetric;
            if t.abs() > sym.domain().1 {
                // Outside the centred domain there is no symmetric limit: the same error as
                // `qmax_for_torque_rad`.
                self.qmax_for_torque_rad(i, t)?;
            }
            let (v, dv) = sym.eval_with_derivative(t.abs());
            qmax.push(v);
            let s = if t > 0.0 {
                dv
            } else if t < 0.0 {
                -dv
            } else {
                0.0
            };
            for j in 0..self.n() {
                jac[(i, j)] = s * dtau[(i, j)];
            }
        }
        Ok((qmax, jac))
    }

    /// The feed-forward pressure pair of joint `i` at angle θ holding `torque_nm`.
    pub fn pressures_for_torque(
        &self,
        i: usize,
        theta_rad: f64,
        torque_nm: f64,
    ) -> Result<[f64; 2], LimitError> {
        self.surface(i)
            .pressures_for_torque(theta_rad, torque_nm)
            .map_err(|e| e.at_joint(i + 1))
    }
}

/// Fits θ_hi = h(τ) over the torques at which θ = 0 is feasible, [−T, T] with
/// T = τ_max(0) − reserve (symmetric: τ_min(0) = −τ_max(0)), and the symmetric limit on [0, T].
fn fit_limits(surface: &TorqueSurface, reserve_nm: f64) -> Result<Fits, LimitError> {
    let (span_lo, span_hi) = surface.torque_span_nm(0.0);
    let t = (span_hi - reserve_nm).min(-span_lo - reserve_nm);
    if t.is_nan() || t <= 0.0 {
        return Err(LimitError::Unreachable {
            joint: None,
            torque_nm: 0.0,
            reserve_nm,
            min_nm: span_lo + reserve_nm,
            max_nm: span_hi - reserve_nm,
        });
    }
    // Just inside, so that the interval at the ends still contains 0.
    let t = t * (1.0 - 1e-9);
    // Probe the ends once so an unexpected failure inside the domain is an error, not a 0.
    surface.feasible_interval_rad(t, reserve_nm)?;
    surface.feasible_interval_rad(-t, reserve_nm)?;
    let interval = |tau: f64| {
        surface
            .feasible_interval_rad(tau, reserve_nm)
            .unwrap_or((0.0, 0.0))
    };
    let upper = PiecewiseChebyshev::fit(-t, t, FIT_TOLERANCE_RAD, FIT_VERIFY_POINTS, |tau| {
        interval(tau).1
    });
    let symmetric = PiecewiseChebyshev::fit(0.0, t, FIT_TOLERANCE_RAD, FIT_VERIFY_POINTS, |tau| {
        // Even in τ because muscle 2 mirrors muscle 1 (θ_lo(τ) = −θ_hi(−τ)).
        let (lo, hi) = interval(tau);
        (-lo).min(hi)
    });
    Ok(Fits { upper, symmetric })
}

#[cfg(test)]
mod tests;
