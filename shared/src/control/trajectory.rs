//! Trajectory generation (docs/design.md §2.7): time-parametrised joint references with velocity and
//! acceleration limits, in joint space (synchronised trapezoid), checked against the current
//! load-dependent limits before they start.

use thiserror::Error;

use crate::JointVec;
use crate::config::MotionLimits;
use crate::nominal::NominalModel;

/// Why a trajectory was not made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// A joint vector of the wrong length or with non-finite values, or bad limits.
    #[error("bad input: {0}")]
    BadInput(String),
    /// Somewhere along the way a joint leaves its current limits.
    #[error(
        "at {at:.0} % of the way joint {joint} = {angle_deg:.2}° leaves its limits [{lo_deg:.2}°, {hi_deg:.2}°]"
    )]
    OutsideLimits {
        /// Fraction of the path, %.
        at: f64,
        /// 1-based joint.
        joint: usize,
        /// The angle, deg.
        angle_deg: f64,
        /// Lower limit there, deg.
        lo_deg: f64,
        /// Upper limit there, deg.
        hi_deg: f64,
    },
    /// Somewhere along the way the limits cannot be given (the muscles cannot hold the pose).
    #[error("at {at:.0} % of the way the pose cannot be held: {reason}")]
    Unreachable {
        /// Fraction of the path, %.
        at: f64,
        /// The solver's error.
        reason: String,
    },
}

/// A time-parametrised path through joint waypoints, traversed with one trapezoidal profile of
/// the path parameter measured in the max-norm of the joint steps (so no joint moves faster, or
/// accelerates more on a straight segment, than the limits allow).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    waypoints: Vec<JointVec>,
    /// Cumulative max-norm length at each waypoint, rad.
    arc_rad: Vec<f64>,
    limits: MotionLimits,
    duration_s: f64,
}

/// Position along a trapezoidal profile of length `d`, at time `t`.
fn trapezoid(d: f64, lim: &MotionLimits, t: f64) -> f64 {
    let (v, a) = (lim.max_velocity_rad_s, lim.max_acceleration_rad_s2);
    if d <= 0.0 {
        return 0.0;
    }
    let t_acc = (v / a).min((d / a).sqrt());
    let v_peak = a * t_acc;
    let d_acc = 0.5 * a * t_acc * t_acc;
    let t_flat = (d - 2.0 * d_acc).max(0.0) / v_peak;
    let total = 2.0 * t_acc + t_flat;
    let t = t.clamp(0.0, total);
    if t < t_acc {
        0.5 * a * t * t
    } else if t < t_acc + t_flat {
        d_acc + v_peak * (t - t_acc)
    } else {
        let r = total - t;
        d - 0.5 * a * r * r
    }
}

fn duration(d: f64, lim: &MotionLimits) -> f64 {
    let (v, a) = (lim.max_velocity_rad_s, lim.max_acceleration_rad_s2);
    if d <= 0.0 {
        return 0.0;
    }
    let t_acc = (v / a).min((d / a).sqrt());
    let d_acc = a * t_acc * t_acc;
    2.0 * t_acc + (d - d_acc).max(0.0) / (a * t_acc)
}

impl Trajectory {
    fn new(waypoints: Vec<JointVec>, limits: MotionLimits) -> Self {
        let mut arc_rad = vec![0.0];
        for w in waypoints.windows(2) {
            let step = w[0]
                .iter()
                .zip(&w[1])
                .map(|(a, b)| (b - a).abs())
                .fold(0.0, f64::max);
            let last = arc_rad.last().copied().unwrap_or(0.0);
            arc_rad.push(last + step);
        }
        let total = arc_rad.last().copied().unwrap_or(0.0);
        Self {
            duration_s: duration(total, &limits),
            waypoints,
            arc_rad,
            limits,
        }
    }

    /// How long the motion takes, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The reference at time `t_s` from the start (held at the ends).
    pub fn sample(&self, t_s: f64) -> JointVec {
        let total = self.arc_rad.last().copied().unwrap_or(0.0);
        let s = trapezoid(total, &self.limits, t_s);
        let k = self
            .arc_rad
            .partition_point(|&a| a <= s)
            .clamp(1, self.waypoints.len().max(2) - 1);
        if self.waypoints.len() < 2 {
            return self.waypoints.first().cloned().unwrap_or_default();
        }
        let (a0, a1) = (self.arc_rad[k - 1], self.arc_rad[k]);
        let f = if a1 > a0 {
            ((s - a0) / (a1 - a0)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.waypoints[k - 1]
            .iter()
            .zip(&self.waypoints[k])
            .map(|(p, q)| p + f * (q - p))
            .collect()
    }
}

fn check_input(model: &NominalModel, q: &[f64], lim: &MotionLimits) -> Result<(), TrajectoryError> {
    if q.len() != model.n() || q.iter().any(|x| !x.is_finite()) {
        return Err(TrajectoryError::BadInput(format!(
            "{} finite angles needed, got {q:?}",
            model.n()
        )));
    }
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if !(positive(lim.max_velocity_rad_s) && positive(lim.max_acceleration_rad_s2)) {
        return Err(TrajectoryError::BadInput(format!("motion limits {lim:?}")));
    }
    Ok(())
}

/// Checks every pose of `path` (fraction along it, pose) against the current limits less
/// `margin_rad`.
fn check_limits(
    model: &NominalModel,
    margin_rad: f64,
    path: impl Iterator<Item = (f64, JointVec)>,
) -> Result<(), TrajectoryError> {
    for (at, q) in path {
        let limits = model
            .current_limits_rad(&q)
            .map_err(|e| TrajectoryError::Unreachable {
                at: 100.0 * at,
                reason: e.to_string(),
            })?;
        for (i, (&qi, &[lo, hi])) in q.iter().zip(&limits).enumerate() {
            if qi < lo + margin_rad || qi > hi - margin_rad {
                return Err(TrajectoryError::OutsideLimits {
                    at: 100.0 * at,
                    joint: i + 1,
                    angle_deg: qi.to_degrees(),
                    lo_deg: lo.to_degrees(),
                    hi_deg: hi.to_degrees(),
                });
            }
        }
    }
    Ok(())
}

/// Poses checked along a joint-space move.
const CHECK_SAMPLES: usize = 50;

/// A joint-space move from `from` to `to`, every joint on the same synchronised trapezoid,
/// refused if any pose along it leaves the current limits less `margin_rad`.
pub fn joint_move(
    model: &NominalModel,
    from: &[f64],
    to: &[f64],
    limits: MotionLimits,
    margin_rad: f64,
) -> Result<Trajectory, TrajectoryError> {
    check_input(model, from, &limits)?;
    check_input(model, to, &limits)?;
    let a: JointVec = from.iter().copied().collect();
    let b: JointVec = to.iter().copied().collect();
    check_limits(
        model,
        margin_rad,
        (0..=CHECK_SAMPLES).map(|k| {
            let f = k as f64 / CHECK_SAMPLES as f64;
            (f, a.iter().zip(&b).map(|(x, y)| x + f * (y - x)).collect())
        }),
    )?;
    Ok(Trajectory::new(vec![a, b], limits))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ArmConfig;

    fn model() -> NominalModel {
        NominalModel::from_config(&ArmConfig::builtin().unwrap()).unwrap()
    }

    fn max_rates(t: &Trajectory, dt: f64) -> (f64, f64) {
        let steps = (t.duration_s() / dt).ceil() as usize + 2;
        let q: Vec<JointVec> = (0..=steps).map(|k| t.sample(k as f64 * dt)).collect();
        let (mut v, mut a) = (0.0f64, 0.0f64);
        for k in 1..q.len() {
            for i in 0..q[k].len() {
                v = v.max((q[k][i] - q[k - 1][i]).abs() / dt);
                if k >= 2 {
                    a = a.max((q[k][i] - 2.0 * q[k - 1][i] + q[k - 2][i]).abs() / (dt * dt));
                }
            }
        }
        (v, a)
    }

    #[test]
    fn joint_move_respects_speed_limits_and_ends_at_the_goal() {
        let m = model();
        let lim = MotionLimits {
            max_velocity_rad_s: 0.4,
            max_acceleration_rad_s2: 1.5,
        };
        let from = [0.0, 0.1, 0.0, -0.1, 0.0, 0.0];
        let to = [0.3, -0.1, 0.2, 0.1, -0.2, 0.1];
        let t = joint_move(&m, &from, &to, lim, 0.01).unwrap();
        let (v, a) = max_rates(&t, 1e-3);
        assert!(v <= 0.4 * 1.001 && v > 0.35, "v {v}");
        assert!(a <= 1.5 * 1.01, "a {a}");
        let end = t.sample(t.duration_s() + 1.0);
        assert!(end.iter().zip(&to).all(|(x, y)| (x - y).abs() < 1e-12));
        assert!(
            t.sample(0.0)
                .iter()
                .zip(&from)
                .all(|(x, y)| (x - y).abs() < 1e-12)
        );
    }

    #[test]
    fn moves_outside_the_limits_are_refused() {
        let m = model();
        let e = joint_move(
            &m,
            &[0.0; 6],
            &[0.9, 0.0, 0.0, 0.0, 0.0, 0.0],
            MotionLimits::default(),
            0.01,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::OutsideLimits { joint: 1, .. }
                    | TrajectoryError::Unreachable { .. }
            ),
            "{e}"
        );
        assert!(joint_move(&m, &[0.0; 5], &[0.0; 6], MotionLimits::default(), 0.0).is_err());
    }
}
