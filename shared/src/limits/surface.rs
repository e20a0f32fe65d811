//! The characteristic surface Φ(θ, P) of one joint and what follows from it exactly (docs/design.md
//! §2.5): the torque span at an angle, the minimal-pressure pair for a required torque, the
//! feasible angle interval for a required torque, and the pressure slopes for gain scheduling.

use super::LimitError;
use crate::joint::JointModel;

/// Grid points over the angle range used to find the feasible interval before bisecting.
const GRID_POINTS: usize = 241;
/// Bisection steps on a boundary (the grid cell is < 1°: 2⁻⁴⁰ of it is far below 1e-9 rad).
const BISECTION_STEPS: usize = 40;

/// One joint's torque surface inside its angle range [−half_range, half_range]. Each muscle's
/// pressure lies between its floor and p_max; the floor is the larger of a fixed pressure and the
/// pressure at which the muscle pulls with the pretension force (a taut antagonist).
#[derive(Debug, Clone, PartialEq)]
pub struct TorqueSurface {
    joint: JointModel,
    floor_pa: f64,
    pretension_n: f64,
    half_range_rad: f64,
    /// Torque span (τ_min, τ_max) on an even grid over the range: independent of the load, so the
    /// interval search only bisects where the grid brackets a boundary.
    grid_rad: Vec<f64>,
    grid_span_nm: Vec<(f64, f64)>,
    /// Over all angles: the most negative τ_min and the largest τ_max.
    reach_nm: (f64, f64),
}

/// Pressure sensitivities at a working point, for the controller's gain schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureSlopes {
    /// The working point's pressures `[P_1, P_2]`, Pa.
    pub pressure_pa: [f64; 2],
    /// ∂τ/∂P_i at the working point, N·m/Pa (positive for muscle 1, negative for muscle 2).
    pub dtau_dp_nm_per_pa: [f64; 2],
    /// ∂τ/∂θ at constant pressures (the joint's pneumatic stiffness, usually negative), N·m/rad.
    pub dtau_dtheta_nm_per_rad: f64,
    /// ∂P_i/∂θ along the constant-torque line with the other muscle's pressure held, Pa/rad:
    /// how much muscle i's pressure must change to hold the torque one radian further on.
    pub dp_dtheta_pa_per_rad: [f64; 2],
    /// dP_i/dθ of the feed-forward (minimal) pair itself at constant torque, Pa/rad.
    pub feedforward_dp_dtheta_pa_per_rad: [f64; 2],
    /// Index (0 or 1) of the contracting muscle: 0 (muscle 1) for θ ≥ 0.
    pub contracting: usize,
}

impl TorqueSurface {
    /// A surface for `joint` with the range limited to `mechanical_rad` (and to the muscles'
    /// working range), pressures ≥ `floor_pa` and forces ≥ `pretension_n`.
    pub fn new(joint: JointModel, floor_pa: f64, pretension_n: f64, mechanical_rad: f64) -> Self {
        let half_range_rad = mechanical_rad.min(joint.working_half_range_rad());
        let mut surface = Self {
            joint,
            floor_pa,
            pretension_n,
            half_range_rad,
            grid_rad: Vec::new(),
            grid_span_nm: Vec::new(),
            reach_nm: (0.0, 0.0),
        };
        surface.grid_rad = (0..GRID_POINTS)
            .map(|k| half_range_rad * (2.0 * k as f64 / (GRID_POINTS - 1) as f64 - 1.0))
            .collect();
        surface.grid_span_nm = surface
            .grid_rad
            .iter()
            .map(|t| surface.torque_span_nm(*t))
            .collect();
        surface.reach_nm = surface
            .grid_span_nm
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
                (lo.min(*a), hi.max(*b))
            });
        surface
    }

    /// The joint model.
    pub fn joint(&self) -> &JointModel {
        &self.joint
    }

    /// The least pressure either muscle is ever given, Pa.
    pub fn floor_pa(&self) -> f64 {
        self.floor_pa
    }

    /// The least force either muscle is kept at, N.
    pub fn pretension_n(&self) -> f64 {
        self.pretension_n
    }

    /// Each muscle's floor at θ, `[P_1, P_2]` in Pa: the least pressure that keeps it at or above
    /// the pretension. `None` where a muscle cannot be kept taut within p_max.
    pub fn floor_pressures_pa(&self, theta_rad: f64) -> Option<[f64; 2]> {
        let muscle = self.joint.muscle();
        let kappa = self.joint.contractions(theta_rad);
        let mut out = [self.floor_pa; 2];
        for (p, k) in out.iter_mut().zip(kappa) {
            let taut = muscle.pressure_for_force_pa(self.pretension_n, k)?;
            *p = p.max(taut);
            if *p > muscle.p_max_pa() {
                return None;
            }
        }
        Some(out)
    }

    /// The angle range is [−half_range, half_range], rad: mechanical stop ∩ working range.
    pub fn half_range_rad(&self) -> f64 {
        self.half_range_rad
    }

    /// The largest torque magnitudes the joint can hold at any angle with zero reserve:
    /// (most negative, most positive), N·m (grid resolution).
    pub fn reach_nm(&self) -> (f64, f64) {
        self.reach_nm
    }

    /// Φ(θ, P) = F(P, κ_1(θ))·d(θ): the torque muscle 1 gives, N·m; `None` outside its working
    /// area (muscle 2 gives Φ(−θ, P)).
    pub fn phi_nm(&self, theta_rad: f64, pressure_pa: f64) -> Option<f64> {
        let kappa = self.joint.contractions(theta_rad)[0];
        let muscle = self.joint.muscle();
        if !muscle.in_working_area(pressure_pa, kappa) {
            return None;
        }
        Some(muscle.force_n(pressure_pa, kappa) * self.joint.lever_arms_m(theta_rad)[0])
    }

    fn check_angle(&self, theta_rad: f64) -> Result<(), LimitError> {
        if theta_rad.is_finite() && theta_rad.abs() <= self.half_range_rad * (1.0 + 1e-12) {
            Ok(())
        } else {
            Err(LimitError::AngleOutOfRange {
                joint: None,
                angle_rad: theta_rad,
                half_range_rad: self.half_range_rad,
            })
        }
    }

    /// (τ_min, τ_max) the pair can give at θ with pressures in [floor, p_max], N·m; an empty
    /// span (τ_min > τ_max) where a muscle cannot be kept taut.
    #[inline]
    pub fn torque_span_nm(&self, theta_rad: f64) -> (f64, f64) {
        let Some(floor) = self.floor_pressures_pa(theta_rad) else {
            return (f64::INFINITY, f64::NEG_INFINITY);
        };
        let p_max = self.joint.muscle().p_max_pa();
        let [lo1, lo2] = self.joint.muscle_torques_nm(theta_rad, floor);
        let [hi1, hi2] = self.joint.muscle_torques_nm(theta_rad, [p_max; 2]);
        (lo1 - hi2, hi1 - lo2)
    }

    /// The minimal-pressure pair `[P_1, P_2]` (Pa) that holds `torque_nm` at θ: the antagonist
    /// stays at its floor (taut at the pretension force) and the agonist gets the least pressure
    /// that gives the torque. These are the feed-forward pressures.
    pub fn pressures_for_torque(
        &self,
        theta_rad: f64,
        torque_nm: f64,
    ) -> Result<[f64; 2], LimitError> {
        self.check_angle(theta_rad)?;
        if !torque_nm.is_finite() {
            return Err(LimitError::NotFinite { joint: None });
        }
        let muscle = self.joint.muscle();
        let p_max = muscle.p_max_pa();
        let [k1, k2] = self.joint.contractions(theta_rad);
        let [d1, d2] = self.joint.lever_arms_m(theta_rad);
        let out_of_range = || {
            let (min_nm, max_nm) = self.torque_span_nm(theta_rad);
            LimitError::TorqueOutOfRange {
                joint: None,
                angle_rad: theta_rad,
                torque_nm,
                min_nm,
                max_nm,
            }
        };
        let floor = self
            .floor_pressures_pa(theta_rad)
            .ok_or_else(out_of_range)?;
        let [floor1, floor2] = self.joint.muscle_torques_nm(theta_rad, floor);
        let pair = if torque_nm >= floor1 - floor2 {
            let p1 = muscle
                .pressure_for_force_pa((torque_nm + floor2) / d1, k1)
                .ok_or_else(out_of_range)?;
            [p1.max(floor[0]), floor[1]]
        } else {
            let p2 = muscle
                .pressure_for_force_pa((floor1 - torque_nm) / d2, k2)
                .ok_or_else(out_of_range)?;
            [floor[0], p2.max(floor[1])]
        };
        // A hair above p_max is rounding in the inverse; beyond that the pair does not exist.
        if pair[0] > p_max * (1.0 + 1e-9) || pair[1] > p_max * (1.0 + 1e-9) {
            return Err(out_of_range());
        }
        Ok([pair[0].min(p_max), pair[1].min(p_max)])
    }

    /// How far inside the span the torque (± reserve) is at θ: ≥ 0 iff feasible.
    #[inline]
    fn slack_nm(span: (f64, f64), torque_nm: f64, reserve_nm: f64) -> f64 {
        (span.1 - torque_nm - reserve_nm).min(torque_nm - reserve_nm - span.0)
    }

    /// The feasible angle interval (θ_lo, θ_hi) for a required torque: every θ at which a
    /// pressure pair gives τ ± reserve. Exact to ≈ 1e-9 rad. If the feasible set had several
    /// parts, this is the one around the angle with the most slack.
    pub fn feasible_interval_rad(
        &self,
        torque_nm: f64,
        reserve_nm: f64,
    ) -> Result<(f64, f64), LimitError> {
        if !(torque_nm.is_finite() && reserve_nm.is_finite()) {
            return Err(LimitError::NotFinite { joint: None });
        }
        let slack = |t: f64| Self::slack_nm(self.torque_span_nm(t), torque_nm, reserve_nm);
        let grid_slack = |k: usize| Self::slack_nm(self.grid_span_nm[k], torque_nm, reserve_nm);
        let (mut best, mut best_slack) = (0, f64::NEG_INFINITY);
        for k in 0..GRID_POINTS {
            let s = grid_slack(k);
            if s > best_slack {
                best = k;
                best_slack = s;
            }
        }
        let mut centre = self.grid_rad[best];
        if best_slack < 0.0 {
            // The feasible sliver may fall between two grid points: golden-section search of the
            // slack over the neighbouring cells before giving up.
            let lo = self.grid_rad[best.saturating_sub(1)];
            let hi = self.grid_rad[(best + 1).min(GRID_POINTS - 1)];
            let (t, s) = golden_max(lo, hi, slack);
            if s < 0.0 {
                return Err(LimitError::Unreachable {
                    joint: None,
                    torque_nm,
                    reserve_nm,
                    min_nm: self.reach_nm.0 + reserve_nm,
                    max_nm: self.reach_nm.1 - reserve_nm,
                });
            }
            centre = t;
        }
        let bisect = |mut inside: f64, mut outside: f64| {
            for _ in 0..BISECTION_STEPS {
                let mid = 0.5 * (inside + outside);
                if slack(mid) >= 0.0 {
                    inside = mid;
                } else {
                    outside = mid;
                }
            }
            inside
        };
        // Every grid point strictly between the centre and the first infeasible one is feasible,
        // so the bracket for the bisection is [max(centre, previous grid point), that point].
        let above = self.grid_rad.partition_point(|t| *t <= centre);
        let hi = match (above..GRID_POINTS).find(|k| grid_slack(*k) < 0.0) {
            Some(k) => bisect(self.grid_rad[k - 1].max(centre), self.grid_rad[k]),
            None => self.half_range_rad,
        };
        let below = self.grid_rad.partition_point(|t| *t < centre);
        let lo = match (0..below).rev().find(|k| grid_slack(*k) < 0.0) {
            Some(k) => bisect(self.grid_rad[k + 1].min(centre), self.grid_rad[k]),
            None => -self.half_range_rad,
        };
        Ok((lo.min(centre), hi.max(centre)))
    }

    /// Pressure slopes at the working point (θ, τ) for the gain schedule.
    pub fn pressure_slopes(
        &self,
        theta_rad: f64,
        torque_nm: f64,
    ) -> Result<PressureSlopes, LimitError> {
        let p = self.pressures_for_torque(theta_rad, torque_nm)?;
        let dp = 100.0;
        let tau0 = self.joint.torque_nm(theta_rad, p);
        // One-sided in pressure: the antagonist sits at the floor, where lower is not allowed.
        let dtau_dp1 = (self.joint.torque_nm(theta_rad, [p[0] + dp, p[1]]) - tau0) / dp;
        let dtau_dp2 = (self.joint.torque_nm(theta_rad, [p[0], p[1] + dp]) - tau0) / dp;
        let h = 1e-6;
        let dtau_dtheta = (self.joint.torque_nm(theta_rad + h, p)
            - self.joint.torque_nm(theta_rad - h, p))
            / (2.0 * h);
        let ratio = |dtau_dp: f64| {
            if dtau_dp.abs() > 1e-12 {
                -dtau_dtheta / dtau_dp
            } else {
                0.0
            }
        };
        let ff = match (
            self.pressures_for_torque(theta_rad + h, torque_nm),
            self.pressures_for_torque(theta_rad - h, torque_nm),
        ) {
            (Ok(a), Ok(b)) => [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)],
            // At the edge of the range: one-sided.
            (Ok(a), Err(_)) => [(a[0] - p[0]) / h, (a[1] - p[1]) / h],
            (Err(_), Ok(b)) => [(p[0] - b[0]) / h, (p[1] - b[1]) / h],
            (Err(_), Err(_)) => [0.0; 2],
        };
        Ok(PressureSlopes {
            pressure_pa: p,
            feedforward_dp_dtheta_pa_per_rad: ff,
            dtau_dp_nm_per_pa: [dtau_dp1, dtau_dp2],
            dtau_dtheta_nm_per_rad: dtau_dtheta,
            dp_dtheta_pa_per_rad: [ratio(dtau_dp1), ratio(dtau_dp2)],
            contracting: usize::from(theta_rad < 0.0),
        })
    }
}

/// Maximum of `f` on [lo, hi] by golden-section search: (argmax, max).
fn golden_max(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let mut a = hi - r * (hi - lo);
    let mut b = lo + r * (hi - lo);
    let (mut fa, mut fb) = (f(a), f(b));
    for _ in 0..60 {
        if fa < fb {
            lo = a;
            a = b;
            fa = fb;
            b = lo + r * (hi - lo);
            fb = f(b);
        } else {
            hi = b;
            b = a;
            fb = fa;
            a = hi - r * (hi - lo);
            fa = f(a);
        }
    }
    if fa > fb { (a, fa) } else { (b, fb) }
}
