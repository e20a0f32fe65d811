//! cannelloni version-2 datagrams (docs/design.md §5), the framing the `cannelloni` tool uses to tunnel
//! SocketCAN over UDP: header `u8 version = 2, u8 op = 0 (data), u8 sequence, u16 BE frame count`,
//! then per frame `u32 BE id word (with EFF/RTR/ERR flags), u8 length (0x80 = CAN FD, then one
//! flags byte), data`. Pure encode/decode; the socket is in `udp.rs`.

use super::frame::{CanFrame, FrameError, FrameKind};

/// Protocol version in the header.
pub const VERSION: u8 = 2;
/// Op code of a data datagram.
pub const OP_DATA: u8 = 0;
/// Header bytes.
pub const HEADER_LEN: usize = 5;
/// Length-byte flag marking a CAN FD frame (followed by one flags byte).
pub const FD_FLAG: u8 = 0x80;
/// Largest datagram we build: stays under a 1500-byte Ethernet MTU like cannelloni's default.
pub const MAX_DATAGRAM: usize = 1400;
/// Bytes one classic frame takes at most in a datagram.
pub const MAX_FRAME_BYTES: usize = 4 + 1 + 8;

/// Why a datagram was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CannelloniError {
    /// Shorter than its header or its frames claim.
    #[error("datagram truncated: {0}")]
    Truncated(&'static str),
    /// A version other than 2.
    #[error("cannelloni version {0}, expected 2")]
    Version(u8),
    /// An op code other than data (cannelloni's ACK/NACK are not used over UDP).
    #[error("cannelloni op {0}, expected 0 (data)")]
    Op(u8),
    /// A CAN FD frame: this bus is classic CAN.
    #[error("CAN FD frame in datagram: this bus is classic CAN")]
    CanFd,
    /// A frame that does not fit classic CAN.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// More bytes than the header's frame count accounts for.
    #[error("{0} trailing bytes after the last frame")]
    Trailing(usize),
}

/// Builds one datagram from `frames` into `out` (cleared first). The caller splits batches so
/// that `HEADER_LEN + frames.len() * MAX_FRAME_BYTES ≤ MAX_DATAGRAM`.
pub fn encode(sequence: u8, frames: &[CanFrame], out: &mut Vec<u8>) {
    out.clear();
    out.push(VERSION);
    out.push(OP_DATA);
    out.push(sequence);
    out.extend_from_slice(&(frames.len().min(usize::from(u16::MAX)) as u16).to_be_bytes());
    for f in frames.iter().take(usize::from(u16::MAX)) {
        out.extend_from_slice(&f.id_word().to_be_bytes());
        out.push(f.len() as u8);
        // A remote frame has a length but carries no bytes on the wire.
        if f.kind() != FrameKind::Remote {
            out.extend_from_slice(f.data());
        }
    }
}

/// Decodes a datagram: its sequence number and frames (appended to `frames`).
pub fn decode(datagram: &[u8], frames: &mut Vec<CanFrame>) -> Result<u8, CannelloniError> {
    if datagram.len() < HEADER_LEN {
        return Err(CannelloniError::Truncated("header"));
    }
    if datagram[0] != VERSION {
        return Err(CannelloniError::Version(datagram[0]));
    }
    if datagram[1] != OP_DATA {
        return Err(CannelloniError::Op(datagram[1]));
    }
    let sequence = datagram[2];
    let count = u16::from_be_bytes([datagram[3], datagram[4]]);
    let mut rest = &datagram[HEADER_LEN..];
    for _ in 0..count {
        if rest.len() < 5 {
            return Err(CannelloniError::Truncated("frame header"));
        }
        let word = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
        let len_byte = rest[4];
        if len_byte & FD_FLAG != 0 {
            return Err(CannelloniError::CanFd);
        }
        let len = usize::from(len_byte);
        if len > 8 {
            return Err(FrameError::TooLong(len).into());
        }
        rest = &rest[5..];
        let remote = word & super::frame::RTR_FLAG != 0 && word & super::frame::ERR_FLAG == 0;
        let carried = if remote { 0 } else { len };
        if rest.len() < carried {
            return Err(CannelloniError::Truncated("frame data"));
        }
        let frame = if remote {
            // The length is the requested DLC; pass a dummy slice of that length.
            CanFrame::from_id_word(word, &[0u8; 8][..len])?
        } else {
            CanFrame::from_id_word(word, &rest[..len])?
        };
        frames.push(frame);
        rest = &rest[carried..];
    }
    if !rest.is_empty() {
        return Err(CannelloniError::Trailing(rest.len()));
    }
    Ok(sequence)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_datagram() {
        let frames = [
            CanFrame::new(0x080, &[]).unwrap(),
            CanFrame::new(0x201, &[0x10, 0x27, 0, 0, 0, 5]).unwrap(),
            CanFrame::new_extended(0x18DA_F110, &[0xAA]).unwrap(),
        ];
        let mut buf = Vec::new();
        encode(7, &frames, &mut buf);
        let want: Vec<u8> = vec![
            2, 0, 7, 0, 3, // header
            0, 0, 0, 0x80, 0, // SYNC
            0, 0, 0x02, 0x01, 6, 0x10, 0x27, 0, 0, 0, 5, // RPDO1 node 1
            0x98, 0xDA, 0xF1, 0x10, 1, 0xAA, // extended id with the EFF flag
        ];
        assert_eq!(buf, want);
        let mut back = Vec::new();
        assert_eq!(decode(&buf, &mut back).unwrap(), 7);
        assert_eq!(back, frames);
    }

    #[test]
    fn refuses_bad_datagrams() {
        let mut out = Vec::new();
        assert_eq!(
            decode(&[2, 0], &mut out),
            Err(CannelloniError::Truncated("header"))
        );
        assert_eq!(
            decode(&[1, 0, 0, 0, 0], &mut out),
            Err(CannelloniError::Version(1))
        );
        assert_eq!(
            decode(&[2, 1, 0, 0, 0], &mut out),
            Err(CannelloniError::Op(1))
        );
        assert!(decode(&[2, 0, 0, 0, 1, 0, 0, 1, 0x81, 4, 1], &mut out).is_err());
        assert_eq!(
            decode(&[2, 0, 0, 0, 1, 0, 0, 1, 0x81, 0x88, 0], &mut out),
            Err(CannelloniError::CanFd)
        );
        assert_eq!(
            decode(&[2, 0, 0, 0, 0, 9], &mut out),
            Err(CannelloniError::Trailing(1))
        );
        assert!(
            decode(
                &[2, 0, 0, 0, 1, 0, 0, 1, 0x81, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0],
                &mut out
            )
            .is_err()
        );
        let rtr = [2, 0, 0, 0, 1, 0x40, 0, 0x07, 0x01, 1];
        out.clear();
        decode(&rtr, &mut out).unwrap();
        assert_eq!(out[0].kind(), FrameKind::Remote);
        let mut buf = Vec::new();
        encode(0, &out, &mut buf);
        assert_eq!(buf, rtr);
    }
}
