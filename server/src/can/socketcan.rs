//! [`CanTransport`] on a Linux SocketCAN interface (`can0`, `vcan0`) through the `socketcan`
//! crate: id filters so the socket sees only this protocol's frames, error frames enabled (bus-off,
//! error-passive reach the master as [`CanFrame::bus_error`]), and ENOBUFS (the interface's tx
//! queue, 10 frames by default, is full) retried with bounded backoff.

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use socketcan::{CanDataFrame, CanSocket, EmbeddedFrame, ExtendedId, Frame, Socket, SocketOptions};

use super::frame::{CanFrame, FrameKind};
use super::transport::{Backoff, CanTransport, TransportError, wait_readable};

/// `ENOBUFS` on Linux.
const ENOBUFS: i32 = 105;
/// Every error class (`CAN_ERR_MASK`).
const ERR_MASK_ALL: u32 = 0x1FFF_FFFF;

/// Id/mask filters the master needs: EMCY (0x080 + n, also SYNC), TPDO1 (0x180 + n) and
/// heartbeats (0x700 + n); a frame passes when `id & mask == filter & mask`.
pub const MASTER_FILTERS: [(u32, u32); 3] = [(0x080, 0x780), (0x180, 0x780), (0x700, 0x780)];
/// Filters a node set needs: NMT, SYNC, RPDO1 and the master heartbeat.
pub const NODE_FILTERS: [(u32, u32); 4] = [
    (0x000, 0x7FF),
    (0x080, 0x7FF),
    (0x200, 0x780),
    (0x77F, 0x7FF),
];

/// A SocketCAN raw socket bound to one interface.
pub struct SocketCanTransport {
    socket: CanSocket,
    iface: String,
    backoff: Backoff,
}

impl SocketCanTransport {
    /// Opens `iface` with the given id filters and every error class enabled.
    pub fn open(iface: &str, filters: &[(u32, u32)]) -> Result<Self, TransportError> {
        let setup = |what: &str| {
            let what = format!("{what} on {iface}");
            move |source| TransportError::Setup { what, source }
        };
        let socket = CanSocket::open(iface).map_err(setup("open SocketCAN"))?;
        socket
            .set_filters(filters)
            .map_err(setup("set CAN filters"))?;
        socket
            .set_error_filter(ERR_MASK_ALL)
            .map_err(setup("enable CAN error frames"))?;
        // Neither reads nor writes block: a full transmit queue is retried in `send`'s backoff,
        // a wait for a frame is `poll` with a nanosecond timeout ([`wait_readable`]; the
        // socket's own timed read rounds a sub-millisecond wait down to none).
        socket
            .set_nonblocking(true)
            .map_err(setup("make the CAN socket non-blocking"))?;
        Ok(Self {
            socket,
            iface: iface.to_string(),
            backoff: Backoff::default(),
        })
    }

    fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, TransportError> {
        let bad = || TransportError::Malformed(format!("cannot send {frame:?}"));
        match frame.kind() {
            FrameKind::Data if frame.is_extended() => {
                let id = ExtendedId::new(frame.id()).ok_or_else(bad)?;
                CanDataFrame::new(id, frame.data())
                    .map(socketcan::CanFrame::Data)
                    .ok_or_else(bad)
            }
            FrameKind::Data => {
                socketcan::CanFrame::from_raw_id(frame.id(), frame.data()).ok_or_else(bad)
            }
            FrameKind::Remote => {
                socketcan::CanFrame::remote_from_raw_id(frame.id(), frame.len()).ok_or_else(bad)
            }
            FrameKind::Error => Err(bad()),
        }
    }

    fn from_socketcan(f: &socketcan::CanFrame) -> Result<CanFrame, TransportError> {
        let zeros = [0u8; 8];
        let data = match f {
            socketcan::CanFrame::Remote(_) => &zeros[..f.dlc().min(8)],
            _ => f.data(),
        };
        CanFrame::from_id_word(f.id_word(), data)
            .map_err(|e| TransportError::Malformed(e.to_string()))
    }
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let f = Self::to_socketcan(frame)?;
        let socket = &self.socket;
        self.backoff.run(|| match socket.write_frame(&f) {
            Ok(()) => Ok(true),
            Err(e) if e.raw_os_error() == Some(ENOBUFS) || e.kind() == ErrorKind::WouldBlock => {
                Ok(false)
            }
            Err(e) => Err(e.into()),
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.socket.read_frame() {
                Ok(f) => return Self::from_socketcan(&f).map(Some),
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) => return Err(e.into()),
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            wait_readable(&self.socket, left)?;
        }
    }

    fn describe(&self) -> String {
        format!("SocketCAN {}", self.iface)
    }
}
