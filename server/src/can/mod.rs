//! CAN (docs/design.md §5): our own frame type ([`frame`]), the message codec checked against
//! `assets/arm.dbc` ([`codec`]), transports behind [`transport::CanTransport`] (in-memory,
//! cannelloni over loopback UDP, SocketCAN on Linux), the CANopen master and node state machines
//! ([`canopen`]), the bus-load arithmetic ([`busload`]) and the node set that the `can-nodes`
//! simulator runs ([`nodeset`]).

pub mod busload;
pub mod cannelloni;
pub mod canopen;
pub mod codec;
pub mod frame;
pub mod nodeset;
#[cfg(target_os = "linux")]
pub mod socketcan;
pub mod transport;
pub mod udp;

/// The arm's CAN database, compiled in (the source of truth for [`codec`]).
pub const ARM_DBC: &str = include_str!("../../../assets/arm.dbc");

/// Bit rate of the segment bus, bit/s.
pub const BITRATE: f64 = 1e6;
/// Default control (= SYNC) rate with a CAN plant, Hz.
pub const DEFAULT_RATE_HZ: f64 = 200.0;

/// µs on a runtime clock (the time base of the CAN state machines).
pub fn now_us(clock: &dyn crate::runtime::clock::Clock) -> u64 {
    clock.now().as_micros() as u64
}
