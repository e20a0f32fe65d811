//! The loop's latest state ([`Snapshot`]), published every cycle through the lock-free state cell
//! ([`super::publish`]), and its wire form ([`State`]).

use pneumarm::limits::LimitPairs;
use pneumarm::protocol::{ControllerKind, Fault, LoopStats, Mode, State};
use pneumarm::{JointVec, PressureVec};

/// The loop's latest state: fixed-size, so publishing it never allocates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Snapshot {
    /// Seconds since start.
    pub time_s: f64,
    /// Cycles run.
    pub cycle: u64,
    /// Supervisor mode.
    pub mode: Mode,
    /// Active controller.
    pub controller: ControllerKind,
    /// Measured angles, rad.
    pub q_rad: JointVec,
    /// References, rad.
    pub q_ref_rad: JointVec,
    /// Measured rates, rad/s.
    pub qd_rad_s: JointVec,
    /// Current limits, rad.
    pub q_limit_rad: LimitPairs,
    /// Measured pressures, Pa.
    pub pressure_pa: PressureVec,
    /// Commanded pressures, Pa.
    pub pressure_ref_pa: PressureVec,
    /// Tool position, m.
    pub tool_m: [f64; 2],
    /// Active end-effector goal, m.
    pub goal_m: Option<[f64; 2]>,
    /// Payload at the tool the loop carries, kg.
    pub payload_kg: f64,
    /// Loop timing.
    pub loop_stats: LoopStats,
}

impl Snapshot {
    /// The wire form, with the active faults.
    pub fn to_state(&self, faults: &[Fault]) -> State {
        State {
            time_s: self.time_s,
            cycle: self.cycle,
            mode: self.mode,
            controller: self.controller,
            q_rad: self.q_rad.to_vec(),
            q_ref_rad: self.q_ref_rad.to_vec(),
            qd_rad_s: self.qd_rad_s.to_vec(),
            q_limit_rad: self.q_limit_rad.to_vec(),
            pressure_pa: self.pressure_pa.to_vec(),
            pressure_ref_pa: self.pressure_ref_pa.to_vec(),
            tool_m: self.tool_m,
            goal_m: self.goal_m,
            payload_kg: self.payload_kg,
            loop_stats: self.loop_stats,
            faults: faults.to_vec(),
            lease_holder: None,
        }
    }

    /// The snapshot of a wire state (a replayed one); vectors beyond [`pneumarm::MAX_JOINTS`]
    /// are cut.
    pub fn from_state(s: &State) -> Self {
        Self {
            time_s: s.time_s,
            cycle: s.cycle,
            mode: s.mode,
            controller: s.controller,
            q_rad: cut(&s.q_rad),
            q_ref_rad: cut(&s.q_ref_rad),
            qd_rad_s: cut(&s.qd_rad_s),
            q_limit_rad: cut(&s.q_limit_rad),
            pressure_pa: cut(&s.pressure_pa),
            pressure_ref_pa: cut(&s.pressure_ref_pa),
            tool_m: s.tool_m,
            goal_m: s.goal_m,
            payload_kg: s.payload_kg,
            loop_stats: s.loop_stats,
        }
    }
}

/// The first [`pneumarm::MAX_JOINTS`] items of `v`, in a fixed-size vector.
fn cut<T: Copy, V: FromIterator<T>>(v: &[T]) -> V {
    v.iter().copied().take(pneumarm::MAX_JOINTS).collect()
}
