//! References for the loop: a minimum-jerk move between two joint vectors (planned off the loop,
//! evaluated on it without allocating) and a rate-limited tracker for teleop streams. Until
//! `pneumarm::control` brings its trajectory generator, the limits are the constants below.

use pneumarm::JointVec;

/// Joint speed limit for planning and teleop, rad/s.
pub const V_MAX_RAD_S: f64 = 1.0;
/// Joint acceleration limit for planning, rad/s².
pub const A_MAX_RAD_S2: f64 = 5.0;
/// Shortest move, s.
pub const MIN_DURATION_S: f64 = 0.2;
/// Longest move accepted, s.
pub const MAX_DURATION_S: f64 = 60.0;

/// Shortest minimum-jerk duration that keeps every joint inside the speed and acceleration limits:
/// peak speed 1.875 Δ/T, peak acceleration 5.774 Δ/T².
pub fn min_duration_s(from: &[f64], to: &[f64]) -> f64 {
    let d = from
        .iter()
        .zip(to)
        .map(|(a, b)| (b - a).abs())
        .fold(0.0, f64::max);
    (1.875 * d / V_MAX_RAD_S)
        .max((5.774 * d / A_MAX_RAD_S2).sqrt())
        .max(MIN_DURATION_S)
}

/// What the reference does this cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// Stay where it is.
    Hold,
    /// Minimum-jerk move from `from` to `to`, starting at `t0_s`.
    Move {
        /// Start vector, rad.
        from: JointVec,
        /// Goal vector, rad.
        to: JointVec,
        /// Start time, s.
        t0_s: f64,
        /// Duration, s.
        duration_s: f64,
    },
    /// Approach `target` at no more than [`V_MAX_RAD_S`] per joint.
    Track {
        /// Latest teleop target, rad.
        target: JointVec,
    },
}

impl Reference {
    /// Writes this cycle's reference into `q_ref`; true once a move has ended (or for `Hold`).
    pub fn sample(&self, now_s: f64, dt_s: f64, q_ref: &mut JointVec) -> bool {
        match self {
            Reference::Hold => true,
            Reference::Move {
                from,
                to,
                t0_s,
                duration_s,
            } => {
                let tau = ((now_s - t0_s) / duration_s).clamp(0.0, 1.0);
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                for ((r, a), b) in q_ref.iter_mut().zip(from).zip(to) {
                    *r = a + (b - a) * s;
                }
                tau >= 1.0
            }
            Reference::Track { target } => {
                let step = V_MAX_RAD_S * dt_s;
                for (r, t) in q_ref.iter_mut().zip(target) {
                    *r += (t - *r).clamp(-step, step);
                }
                false
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_starts_and_ends_at_rest_within_limits() {
        let from: JointVec = [0.0, 0.0].into_iter().collect();
        let to: JointVec = [0.5, -0.2].into_iter().collect();
        let t = min_duration_s(&from, &to);
        let r = Reference::Move {
            from: from.clone(),
            to: to.clone(),
            t0_s: 1.0,
            duration_s: t,
        };
        let mut q = from.clone();
        let dt = 0.002;
        let mut prev = q.clone();
        let mut done = false;
        let mut k = 0;
        while !done {
            let now = 1.0 + f64::from(k) * dt;
            done = r.sample(now, dt, &mut q);
            let v = (q[0] - prev[0]).abs() / dt;
            assert!(v <= V_MAX_RAD_S * 1.01, "speed {v}");
            prev = q.clone();
            k += 1;
        }
        assert_eq!(q, to);
        assert!(f64::from(k) * dt >= t - dt);
    }

    #[test]
    fn tracker_is_rate_limited() {
        let target: JointVec = [1.0].into_iter().collect();
        let mut q: JointVec = [0.0].into_iter().collect();
        let r = Reference::Track { target };
        r.sample(0.0, 0.1, &mut q);
        assert!((q[0] - 0.1).abs() < 1e-12);
    }
}
