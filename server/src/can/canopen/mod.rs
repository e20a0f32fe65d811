//! The CANopen (CiA 301) subset of this bus as pure state machines: the [`master::Master`] the
//! server runs and the [`node::NodeEmu`] the simulator runs for each segment. Time comes in as
//! `now_us` from an injected clock; frames go out into a caller's buffer; no I/O here.

pub mod master;
pub mod node;

/// Heartbeat period both ways, µs (docs/design.md §5: 20 ms).
pub const HEARTBEAT_PERIOD_US: u64 = 20_000;
/// A heartbeat is lost after this many periods without one.
pub const HEARTBEAT_TIMEOUT_PERIODS: u64 = 3;

#[cfg(test)]
mod tests;
