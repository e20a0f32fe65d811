//! What the loop's reference does each cycle: hold, follow a planned [`Trajectory`] (made off the
//! loop by the [`super::planner`], sampled here without allocating), or track a teleop target at
//! no more than the move speed limit.

use pneumarm::JointVec;
use pneumarm::control::trajectory::Trajectory;

/// The reference's source.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceSource {
    /// Stay where it is.
    Hold,
    /// A planned move, started at `t0_s`.
    Move {
        /// The planned path in time.
        trajectory: Trajectory,
        /// Start time, s.
        t0_s: f64,
    },
    /// Approach `target` at no more than `speed_rad_s` per joint.
    Track {
        /// Latest teleop target, rad.
        target: JointVec,
        /// Largest joint speed, rad/s.
        speed_rad_s: f64,
    },
}

impl ReferenceSource {
    /// Writes this cycle's reference into `q_ref`; true once a move has ended (or for `Hold`).
    pub fn sample(&self, now_s: f64, dt_s: f64, q_ref: &mut JointVec) -> bool {
        match self {
            ReferenceSource::Hold => true,
            ReferenceSource::Move { trajectory, t0_s } => {
                let t = now_s - t0_s;
                for (r, q) in q_ref.iter_mut().zip(trajectory.sample(t)) {
                    *r = q;
                }
                t >= trajectory.duration_s()
            }
            ReferenceSource::Track {
                target,
                speed_rad_s,
            } => {
                let step = speed_rad_s * dt_s;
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
    use pneumarm::config::ArmConfig;
    use pneumarm::config::MotionLimits;
    use pneumarm::control::trajectory::joint_move;
    use pneumarm::nominal::NominalModel;

    #[test]
    fn a_move_is_sampled_from_its_start_time_and_ends_at_the_goal() {
        let model = NominalModel::from_config(&ArmConfig::builtin().unwrap()).unwrap();
        let from = [0.0; 6];
        let to = [0.2, -0.1, 0.0, 0.0, 0.0, 0.0];
        let trajectory = joint_move(&model, &from, &to, MotionLimits::default(), 0.0).unwrap();
        let end_s = trajectory.duration_s();
        let r = ReferenceSource::Move {
            trajectory,
            t0_s: 10.0,
        };
        let mut q: JointVec = from.into_iter().collect();
        assert!(!r.sample(10.0, 0.002, &mut q));
        assert_eq!(q.as_slice(), &from);
        assert!(!r.sample(10.0 + 0.5 * end_s, 0.002, &mut q));
        assert!(q[0] > 0.0 && q[0] < 0.2);
        assert!(r.sample(10.0 + end_s, 0.002, &mut q));
        assert!(q.iter().zip(&to).all(|(a, b)| (a - b).abs() < 1e-12));
    }

    #[test]
    fn the_tracker_is_rate_limited() {
        let r = ReferenceSource::Track {
            target: [1.0].into_iter().collect(),
            speed_rad_s: 0.5,
        };
        let mut q: JointVec = [0.0].into_iter().collect();
        assert!(!r.sample(0.0, 0.1, &mut q));
        assert!((q[0] - 0.05).abs() < 1e-12);
    }
}
