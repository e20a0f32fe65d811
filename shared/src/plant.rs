//! Data at the plant boundary: what the sensors give and what the valves take. The `Plant` trait
//! that moves these across real or simulated hardware lives in the server (`server::plant`);
//! these types are here because controllers and the simulator use them too.

use crate::{JointVec, PressureVec};

/// One sample of every sensor of the arm.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Measurement {
    /// Joint angles, rad.
    pub q_rad: JointVec,
    /// Joint rates, rad/s (estimated where no sensor gives them).
    pub qd_rad_s: JointVec,
    /// Muscle pressures per joint, `[muscle 1, muscle 2]`, Pa gauge.
    pub pressure_pa: PressureVec,
}

/// Valve set-points per joint, `[muscle 1, muscle 2]`, Pa gauge.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PressureCommand {
    /// Set-points.
    pub pressure_pa: PressureVec,
}

/// How healthy the plant is right now.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlantHealth {
    /// Faults the plant reports (empty = healthy).
    pub faults: Vec<crate::protocol::Fault>,
}

impl PlantHealth {
    /// True when no fault is active.
    pub fn is_ok(&self) -> bool {
        self.faults.is_empty()
    }
}
