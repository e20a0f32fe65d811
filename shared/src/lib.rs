//! `pneumarm`: the model of a planar arm driven by antagonistic pneumatic muscles, shared by the
//! server and the browser console.
//!
//! Everything here is pure: functions of their inputs, time passed in as `dt`, no I/O, no clock,
//! no threads, so the same code runs in the control loop, in tests and in wasm32.

pub mod config;
pub mod control;
pub mod dynamics;
pub mod ik;
pub mod joint;
pub mod kinematics;
pub mod limits;
pub mod masses;
pub mod muscle;
pub mod nominal;
pub mod plant;
pub mod protocol;
pub mod sim;
pub mod workspace;

/// Largest number of joints any chain may have; sizes every fixed-capacity vector.
pub const MAX_JOINTS: usize = 12;
/// Smallest number of joints a chain may have.
pub const MIN_JOINTS: usize = 2;

/// A joint-space vector (angles, rates, limits) of up to [`MAX_JOINTS`] values, on the stack.
pub type JointVec = arrayvec::ArrayVec<f64, MAX_JOINTS>;
/// One pressure pair per joint, `[muscle 1, muscle 2]` in Pa (gauge), on the stack.
pub type PressureVec = arrayvec::ArrayVec<[f64; 2], MAX_JOINTS>;
