//! CAN (DESIGN.md §5): our own frame type ([`frame`]), the message codec checked against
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

/// A monotonic clock in µs, injected so that state machines and plants run on fake time in tests.
pub trait Clock: Send {
    /// Microseconds since an arbitrary fixed origin; never decreases.
    fn now_us(&self) -> u64;
}

/// The real monotonic clock, counting from its creation.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock(std::time::Instant);

impl MonotonicClock {
    /// Starts at 0 now.
    pub fn new() -> Self {
        Self(std::time::Instant::now())
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// A clock tests move by hand (shared between clones).
#[derive(Debug, Clone, Default)]
pub struct ManualClock(std::sync::Arc<std::sync::atomic::AtomicU64>);

impl ManualClock {
    /// Moves the clock forward by `dt_us`.
    pub fn advance_us(&self, dt_us: u64) {
        self.0.fetch_add(dt_us, std::sync::atomic::Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_us(&self) -> u64 {
        self.0.load(std::sync::atomic::Ordering::SeqCst)
    }
}
