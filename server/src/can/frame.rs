//! Our own CAN frame type at the transport boundary: classic CAN (≤ 8 bytes), standard or
//! extended id, data, remote or error frames. Backends convert to and from it, so the protocol
//! code never sees a `socketcan` or datagram type.

/// SocketCAN id-word flag: extended (29-bit) frame.
pub const EFF_FLAG: u32 = 0x8000_0000;
/// SocketCAN id-word flag: remote transmission request.
pub const RTR_FLAG: u32 = 0x4000_0000;
/// SocketCAN id-word flag: error frame (the id bits carry the error class).
pub const ERR_FLAG: u32 = 0x2000_0000;
/// Mask of a standard id.
pub const SFF_MASK: u32 = 0x0000_07FF;
/// Mask of an extended id (also of an error frame's class bits).
pub const EFF_MASK: u32 = 0x1FFF_FFFF;

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// More than 8 data bytes (CAN FD is not supported on this bus).
    #[error("{0} data bytes: classic CAN carries at most 8")]
    TooLong(usize),
    /// An id that does not fit its format.
    #[error("CAN id {0:#x} does not fit an {1} id")]
    BadId(u32, &'static str),
}

/// What kind of frame it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// A data frame.
    Data,
    /// A remote (RTR) frame: a length but no data.
    Remote,
    /// An error frame reported by the controller (never on the wire; SocketCAN synthesises it).
    Error,
}

/// One classic CAN frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    kind: FrameKind,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame with a standard 11-bit id.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        if u32::from(id) > SFF_MASK {
            return Err(FrameError::BadId(u32::from(id), "11-bit"));
        }
        Self::build(u32::from(id), false, FrameKind::Data, data)
    }

    /// A data frame with an extended 29-bit id.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > EFF_MASK {
            return Err(FrameError::BadId(id, "29-bit"));
        }
        Self::build(id, true, FrameKind::Data, data)
    }

    /// A standard data frame from a full buffer of which the first `len` bytes count. Total, for
    /// codecs with fixed layouts: the id is masked to 11 bits and `len` capped at 8.
    pub fn from_buffer(id: u16, data: [u8; 8], len: usize) -> Self {
        let len = len.min(8);
        let mut buf = [0u8; 8];
        buf[..len].copy_from_slice(&data[..len]);
        Self {
            id: u32::from(id) & SFF_MASK,
            extended: false,
            kind: FrameKind::Data,
            len: len as u8,
            data: buf,
        }
    }

    /// An error frame with the SocketCAN error class bits and its 8 detail bytes.
    pub fn error(class: u32, data: &[u8]) -> Result<Self, FrameError> {
        Self::build(class & EFF_MASK, false, FrameKind::Error, data)
    }

    /// Builds a frame from a SocketCAN id word (id plus EFF/RTR/ERR flag bits) and its data;
    /// a remote frame takes its length from `data.len()` and keeps no data.
    pub fn from_id_word(word: u32, data: &[u8]) -> Result<Self, FrameError> {
        if word & ERR_FLAG != 0 {
            return Self::error(word, data);
        }
        let extended = word & EFF_FLAG != 0;
        let id = if extended {
            word & EFF_MASK
        } else {
            word & SFF_MASK
        };
        if !extended && word & EFF_MASK & !SFF_MASK != 0 {
            return Err(FrameError::BadId(word & EFF_MASK, "11-bit"));
        }
        if word & RTR_FLAG != 0 {
            let mut f = Self::build(id, extended, FrameKind::Remote, &[])?;
            if data.len() > 8 {
                return Err(FrameError::TooLong(data.len()));
            }
            f.len = data.len() as u8;
            return Ok(f);
        }
        Self::build(id, extended, FrameKind::Data, data)
    }

    fn build(id: u32, extended: bool, kind: FrameKind, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            kind,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The id without flags (for an error frame: the error class bits).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The SocketCAN id word: id plus EFF/RTR/ERR flag bits (also cannelloni's wire form).
    pub fn id_word(&self) -> u32 {
        let mut w = self.id;
        if self.extended {
            w |= EFF_FLAG;
        }
        match self.kind {
            FrameKind::Data => {}
            FrameKind::Remote => w |= RTR_FLAG,
            FrameKind::Error => w |= ERR_FLAG,
        }
        w
    }

    /// True for a 29-bit id.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// Data, remote or error.
    pub fn kind(&self) -> FrameKind {
        self.kind
    }

    /// The data length code (0..=8).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True when the frame carries no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }
}

impl std::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // candump style: 181#0102..., remote as 181#R2, error frames with their class.
        match self.kind {
            FrameKind::Error => write!(f, "ERR{:08X}#", self.id)?,
            _ if self.extended => write!(f, "{:08X}#", self.id)?,
            _ => write!(f, "{:03X}#", self.id)?,
        }
        if self.kind == FrameKind::Remote {
            return write!(f, "R{}", self.len);
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// What an error frame says about the controller (SocketCAN `linux/can/error.h` classes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusErrorReport {
    /// The controller went bus-off: it no longer takes part in traffic.
    pub bus_off: bool,
    /// Receive or transmit error counter ≥ 128: the controller is error-passive.
    pub error_passive: bool,
    /// An error counter ≥ 96.
    pub error_warning: bool,
    /// Nobody acknowledged a transmitted frame (no node on the bus, or a wiring fault).
    pub no_ack: bool,
    /// The controller restarted after bus-off.
    pub restarted: bool,
    /// Any other error class bit (protocol violation, transceiver, lost arbitration, ...).
    pub other: bool,
}

/// Error class bits of the id word (`CAN_ERR_*`).
pub mod err_class {
    /// TX timeout.
    pub const TX_TIMEOUT: u32 = 0x001;
    /// Lost arbitration.
    pub const LOST_ARB: u32 = 0x002;
    /// Controller problem, details in data byte 1.
    pub const CRTL: u32 = 0x004;
    /// Protocol violation.
    pub const PROT: u32 = 0x008;
    /// Transceiver status.
    pub const TRX: u32 = 0x010;
    /// No acknowledgement on transmission.
    pub const ACK: u32 = 0x020;
    /// Bus-off.
    pub const BUSOFF: u32 = 0x040;
    /// Bus error.
    pub const BUSERROR: u32 = 0x080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x100;
    /// Data byte 1 bits for `CRTL`: RX/TX warning and passive.
    pub const CRTL_RX_WARNING: u8 = 0x04;
    /// TX warning.
    pub const CRTL_TX_WARNING: u8 = 0x08;
    /// RX passive.
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    /// TX passive.
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
}

impl CanFrame {
    /// Decodes an error frame; `None` for data and remote frames.
    pub fn bus_error(&self) -> Option<BusErrorReport> {
        use err_class::*;
        if self.kind != FrameKind::Error {
            return None;
        }
        let class = self.id;
        let ctrl = if class & CRTL != 0 { self.data[1] } else { 0 };
        Some(BusErrorReport {
            bus_off: class & BUSOFF != 0,
            error_passive: ctrl & (CRTL_RX_PASSIVE | CRTL_TX_PASSIVE) != 0,
            error_warning: ctrl & (CRTL_RX_WARNING | CRTL_TX_WARNING) != 0,
            no_ack: class & ACK != 0,
            restarted: class & RESTARTED != 0,
            other: class & (TX_TIMEOUT | LOST_ARB | PROT | TRX | BUSERROR) != 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_words_round_trip() {
        let f = CanFrame::new(0x181, &[1, 2, 3]).unwrap();
        assert_eq!(f.id_word(), 0x181);
        assert_eq!(CanFrame::from_id_word(0x181, &[1, 2, 3]).unwrap(), f);
        let e = CanFrame::new_extended(0x1234_5678, &[]).unwrap();
        assert_eq!(e.id_word(), 0x9234_5678);
        assert_eq!(CanFrame::from_id_word(e.id_word(), &[]).unwrap(), e);
        let r = CanFrame::from_id_word(RTR_FLAG | 0x700, &[0]).unwrap();
        assert_eq!(
            (r.kind(), r.len(), r.data()),
            (FrameKind::Remote, 1, &[][..])
        );
        assert_eq!(format!("{r:?}"), "700#R1");
        assert_eq!(format!("{f:?}"), "181#010203");
        assert!(CanFrame::new(0x800, &[]).is_err());
        assert!(CanFrame::new(0x1, &[0; 9]).is_err());
        assert!(
            CanFrame::from_id_word(0x1234, &[]).is_err(),
            "12-bit id without EFF"
        );
    }

    #[test]
    fn error_frames_decode() {
        let f = CanFrame::from_id_word(
            ERR_FLAG | err_class::CRTL,
            &[0, err_class::CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0],
        )
        .unwrap();
        let r = f.bus_error().unwrap();
        assert!(r.error_passive && !r.bus_off && !r.error_warning);
        let b = CanFrame::error(err_class::BUSOFF, &[0; 8]).unwrap();
        assert!(b.bus_error().unwrap().bus_off);
        assert_eq!(b.id_word(), ERR_FLAG | err_class::BUSOFF);
        assert!(CanFrame::new(1, &[]).unwrap().bus_error().is_none());
    }
}
