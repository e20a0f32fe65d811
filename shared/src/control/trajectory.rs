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
        between(&self.waypoints[k - 1], &self.waypoints[k], f)
    }
}

/// The pose a fraction `f` of the way from `a` to `b`, straight in joint space.
fn between(a: &[f64], b: &[f64], f: f64) -> JointVec {
    a.iter().zip(b).map(|(x, y)| x + f * (y - x)).collect()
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

/// Poses checked along a move: at least this many, evenly spread over its length, and every
/// waypoint.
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
    let a: JointVec = from.iter().copied().collect();
    let b: JointVec = to.iter().copied().collect();
    path_move(model, vec![a, b], limits, margin_rad)
}

/// How far inside the limits [`pulled_in_path`] puts a pose it moves, rad (0.1°).
pub const PULL_IN_MARGIN_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// Rounds of clamping a pose into the limits at itself (the limits move with the pose).
const PULL_IN_ROUNDS: usize = 8;

/// Waypoints for a joint move from `from` to `to` that stays inside the current limits where the
/// straight line between them leaves them: the line sampled [`CHECK_SAMPLES`] times and each
/// sample outside clamped into the limits at itself, [`PULL_IN_MARGIN_RAD`] inside (the
/// load-dependent limits are not a box, so the line between two poses inside them can leave them
/// by a little). Refused where a sample cannot be brought inside.
pub fn pulled_in_path(
    model: &NominalModel,
    from: &[f64],
    to: &[f64],
) -> Result<Vec<JointVec>, TrajectoryError> {
    let mut waypoints: Vec<JointVec> = Vec::with_capacity(CHECK_SAMPLES + 1);
    for k in 0..=CHECK_SAMPLES {
        let f = k as f64 / CHECK_SAMPLES as f64;
        let mut q = between(from, to, f);
        if k > 0 && k < CHECK_SAMPLES {
            pull_in(model, &mut q, 100.0 * f)?;
        }
        waypoints.push(q);
    }
    Ok(waypoints)
}

/// Clamps `q` into the limits at itself, [`PULL_IN_MARGIN_RAD`] inside; `at` (% of the way)
/// names it in a refusal.
fn pull_in(model: &NominalModel, q: &mut JointVec, at: f64) -> Result<(), TrajectoryError> {
    let m = PULL_IN_MARGIN_RAD;
    for _ in 0..PULL_IN_ROUNDS {
        let limits = model
            .current_limits_rad(q)
            .map_err(|e| TrajectoryError::Unreachable {
                at,
                reason: e.to_string(),
            })?;
        if q.iter()
            .zip(&limits)
            .all(|(x, [lo, hi])| *x >= lo + 0.5 * m && *x <= hi - 0.5 * m)
        {
            return Ok(());
        }
        for (x, [lo, hi]) in q.iter_mut().zip(&limits) {
            if lo + m < hi - m {
                *x = x.clamp(lo + m, hi - m);
            }
        }
    }
    // Not settled after the rounds: inside the limits is enough, else the first joint out.
    check_limits(model, 0.0, std::iter::once((at / 100.0, q.clone())))
}

/// A move through `waypoints` (straight in joint space between them) on one trapezoid of the
/// path length, refused if any pose along it leaves the current limits less `margin_rad`. The
/// profile is continuous in position and bounded in speed; at a waypoint the direction turns,
/// so waypoints close together (a tool line solved every few mm) keep the turns small.
pub fn path_move(
    model: &NominalModel,
    waypoints: Vec<JointVec>,
    limits: MotionLimits,
    margin_rad: f64,
) -> Result<Trajectory, TrajectoryError> {
    if waypoints.len() < 2 {
        return Err(TrajectoryError::BadInput(format!(
            "a move needs a start and an end; got {} poses",
            waypoints.len()
        )));
    }
    for w in &waypoints {
        check_input(model, w, &limits)?;
    }
    let trajectory = Trajectory::new(waypoints, limits);
    let total = trajectory.arc_rad.last().copied().unwrap_or(0.0);
    let spacing = total / CHECK_SAMPLES as f64;
    let path = trajectory
        .waypoints
        .windows(2)
        .zip(trajectory.arc_rad.windows(2));
    let poses = path.flat_map(|(w, arc)| {
        let pieces = if spacing > 0.0 {
            ((arc[1] - arc[0]) / spacing).ceil().max(1.0) as usize
        } else {
            1
        };
        // The segment's start only for the first segment; every later one starts at the
        // previous end.
        let first = usize::from(arc[0] > 0.0);
        (first..=pieces).map(move |k| {
            let f = k as f64 / pieces as f64;
            let at = if total > 0.0 {
                (arc[0] + f * (arc[1] - arc[0])) / total
            } else {
                1.0
            };
            (at, between(&w[0], &w[1], f))
        })
    });
    check_limits(model, margin_rad, poses)?;
    Ok(trajectory)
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

    #[test]
    fn a_path_passes_its_waypoints_within_the_speed_limit_and_is_checked_all_along() {
        let m = model();
        let lim = MotionLimits {
            max_velocity_rad_s: 0.4,
            max_acceleration_rad_s2: 1.5,
        };
        let w: Vec<JointVec> = [
            [0.0, 0.1, 0.0, -0.1, 0.0, 0.0],
            [0.1, 0.0, 0.1, 0.0, -0.1, 0.05],
            [0.3, -0.1, 0.2, 0.1, -0.2, 0.1],
        ]
        .iter()
        .map(|q| q.iter().copied().collect())
        .collect();
        let t = path_move(&m, w.clone(), lim, 0.01).unwrap();
        let (v, _) = max_rates(&t, 1e-3);
        assert!(v <= 0.4 * 1.001 && v > 0.35, "v {v}");
        // The middle waypoint is on the path: some sample comes within a step of it.
        let dt = 1e-3;
        let closest = (0..=(t.duration_s() / dt) as usize)
            .map(|k| {
                let q = t.sample(k as f64 * dt);
                q.iter()
                    .zip(&w[1])
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(closest < 0.4 * dt * 1.01, "closest {closest}");
        let end = t.sample(t.duration_s() + 1.0);
        assert!(end.iter().zip(&w[2]).all(|(x, y)| (x - y).abs() < 1e-12));
        // A detour through a pose outside the limits is refused, and says where.
        let mut out = w.clone();
        out[1][0] = 0.9;
        let e = path_move(&m, out, lim, 0.01).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::OutsideLimits { joint: 1, .. }
                    | TrajectoryError::Unreachable { .. }
            ),
            "{e}"
        );
        assert!(matches!(
            path_move(&m, w[..1].to_vec(), lim, 0.0),
            Err(TrajectoryError::BadInput(_))
        ));
    }
}
