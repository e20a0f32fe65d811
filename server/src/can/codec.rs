//! The arm's CAN messages (CANopen CiA 301 subset) ↔ frames. The layouts follow
//! `assets/arm.dbc`, the single source of truth; `server/tests/can_dbc.rs` checks every message
//! and signal here against that file. SI units on this side (Pa, rad), DBC units on the wire
//! (0.1 kPa, 0.01°), little-endian.

use super::frame::{CanFrame, FrameKind};

/// Master node id (CiA 301 allows 1..=127; 0x7F is the conventional master).
pub const MASTER_NODE_ID: u8 = 0x7F;
/// NMT module control id.
pub const NMT_ID: u16 = 0x000;
/// SYNC id.
pub const SYNC_ID: u16 = 0x080;
/// EMCY base id (+ node id).
pub const EMCY_BASE: u16 = 0x080;
/// TPDO1 base id (+ node id): node → master feedback.
pub const TPDO1_BASE: u16 = 0x180;
/// RPDO1 base id (+ node id): master → node set-points.
pub const RPDO1_BASE: u16 = 0x200;
/// Heartbeat base id (+ node id).
pub const HEARTBEAT_BASE: u16 = 0x700;
/// Largest segment node id this bus uses (ids 1..=MAX_NODE_ID).
pub const MAX_NODE_ID: u8 = 12;
/// Data length of TPDO1.
pub const TPDO1_LEN: usize = 8;
/// Data length of RPDO1.
pub const RPDO1_LEN: usize = 6;
/// Pressure resolution on the wire, Pa per bit (0.1 kPa).
pub const PRESSURE_PA_PER_BIT: f64 = 100.0;
/// Angle resolution on the wire, rad per bit (0.01°).
pub const ANGLE_RAD_PER_BIT: f64 = 0.01 * std::f64::consts::PI / 180.0;

/// Why a frame is not one of ours.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// An id this bus does not use.
    #[error("unknown CAN id {0:#05x}")]
    UnknownId(u32),
    /// A known id with the wrong data length.
    #[error("CAN id {id:#05x}: {got} data bytes, expected {want}")]
    BadLength {
        /// The id.
        id: u32,
        /// Bytes received.
        got: usize,
        /// Bytes the DBC defines.
        want: usize,
    },
    /// A field with a value the protocol does not define.
    #[error("CAN id {id:#05x}: {what}")]
    BadValue {
        /// The id.
        id: u32,
        /// What was wrong.
        what: &'static str,
    },
}

/// NMT commands (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// Enter operational.
    Start = 1,
    /// Enter stopped.
    Stop = 2,
    /// Enter pre-operational.
    EnterPreOperational = 0x80,
    /// Reset the application.
    ResetNode = 0x81,
    /// Reset communication.
    ResetCommunication = 0x82,
}

/// NMT states as a heartbeat reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// Boot-up message (sent once after a reset).
    BootUp = 0,
    /// Stopped: no PDOs, valves in the safe state.
    Stopped = 4,
    /// Operational: PDOs active.
    Operational = 5,
    /// Pre-operational: no PDOs, valves in the safe state.
    PreOperational = 0x7F,
}

/// What the valves of a node do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ValveMode {
    /// Track the pressure set-points.
    #[default]
    Track = 0,
    /// Close the valves, keep the enclosed air.
    Hold = 1,
    /// Exhaust both muscles.
    Vent = 2,
}

impl ValveMode {
    fn from_bits(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Track),
            1 => Some(Self::Hold),
            2 => Some(Self::Vent),
            _ => None,
        }
    }
}

/// TPDO1: a segment's feedback, sent on every SYNC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback {
    /// Measured pressures `[muscle 1, muscle 2]`, Pa gauge.
    pub pressure_pa: [f64; 2],
    /// Joint angle, rad.
    pub angle_rad: f64,
    /// What the valves are doing.
    pub valve: ValveMode,
    /// A sensor of the node reports a fault.
    pub sensor_fault: bool,
    /// The node went to its safe state because SYNC or the master heartbeat stopped (latched).
    pub master_timeout: bool,
    /// +1 per TPDO, wraps at 256.
    pub counter: u8,
}

/// RPDO1: a segment's set-points, applied at the next SYNC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Pressure set-points `[muscle 1, muscle 2]`, Pa gauge.
    pub pressure_pa: [f64; 2],
    /// Valve mode.
    pub mode: ValveMode,
    /// +1 per RPDO, wraps at 256.
    pub counter: u8,
}

/// EMCY: an emergency message (CiA 301 §7.2.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emergency {
    /// Emergency error code (0 = error reset / no error).
    pub code: u16,
    /// Error register (object 0x1001).
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl Emergency {
    /// The CiA 301 class of the error code, for a person.
    pub fn describe(&self) -> &'static str {
        match self.code {
            0x0000 => "error reset or no error",
            0x8110 => "CAN overrun (objects lost)",
            0x8120 => "CAN in error passive mode",
            0x8130 => "life guard or heartbeat error",
            0x8140 => "recovered from bus off",
            0x8210 => "PDO not processed due to length error",
            c => match c >> 12 {
                0x1 => "generic error",
                0x2 => "current",
                0x3 => "voltage",
                0x4 => "temperature",
                0x5 => "device hardware",
                0x6 => "device software",
                0x7 => "additional modules",
                0x8 => "monitoring",
                0x9 => "external error",
                0xF if c >= 0xFF00 => "device specific",
                0xF => "additional functions",
                _ => "unknown class",
            },
        }
    }
}

/// One message of the bus, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// NMT module control; node 0 = every node.
    Nmt {
        /// The command.
        command: NmtCommand,
        /// Target node, 0 = all.
        node: u8,
    },
    /// SYNC (zero bytes).
    Sync,
    /// EMCY of a node.
    Emcy {
        /// Node id.
        node: u8,
        /// Content.
        emcy: Emergency,
    },
    /// TPDO1 of a node.
    Feedback {
        /// Node id.
        node: u8,
        /// Content.
        fb: Feedback,
    },
    /// RPDO1 to a node.
    Setpoint {
        /// Node id.
        node: u8,
        /// Content.
        sp: Setpoint,
    },
    /// Heartbeat of a node (or of the master, node 0x7F).
    Heartbeat {
        /// Node id.
        node: u8,
        /// Its NMT state.
        state: NmtState,
    },
}

/// A pressure on the wire: Pa → 0.1 kPa, clamped to `0..=p_max_pa` (and the u16 range).
pub fn pressure_to_wire(pressure_pa: f64, p_max_pa: f64) -> u16 {
    let p = if pressure_pa.is_finite() {
        pressure_pa.clamp(0.0, p_max_pa.max(0.0))
    } else {
        0.0
    };
    (p / PRESSURE_PA_PER_BIT)
        .round()
        .clamp(0.0, f64::from(u16::MAX)) as u16
}

/// An angle on the wire: rad → 0.01°, saturated to the i16 range.
pub fn angle_to_wire(angle_rad: f64) -> i16 {
    let v = if angle_rad.is_finite() {
        (angle_rad / ANGLE_RAD_PER_BIT).round()
    } else {
        0.0
    };
    v.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn u16_at(d: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([d[i], d[i + 1]])
}

fn node_of(id: u16, base: u16) -> Option<u8> {
    let n = id.checked_sub(base)?;
    (1..=u16::from(MAX_NODE_ID)).contains(&n).then_some(n as u8)
}

impl Message {
    /// Encodes to a frame. Set-point pressures are clamped to `0..=p_max_pa`; feedback pressures
    /// only to the wire range (a sensor may read above p_max, and the master must see it).
    pub fn encode(&self, p_max_pa: f64) -> CanFrame {
        let mut d = [0u8; 8];
        let (id, len) = match *self {
            Message::Nmt { command, node } => {
                d[0] = command as u8;
                d[1] = node;
                (NMT_ID, 2)
            }
            Message::Sync => (SYNC_ID, 0),
            Message::Emcy { node, emcy } => {
                d[..2].copy_from_slice(&emcy.code.to_le_bytes());
                d[2] = emcy.register;
                d[3..8].copy_from_slice(&emcy.manufacturer);
                (EMCY_BASE + u16::from(node), 8)
            }
            Message::Feedback { node, fb } => {
                let wire_max = f64::from(u16::MAX) * PRESSURE_PA_PER_BIT;
                d[..2]
                    .copy_from_slice(&pressure_to_wire(fb.pressure_pa[0], wire_max).to_le_bytes());
                d[2..4]
                    .copy_from_slice(&pressure_to_wire(fb.pressure_pa[1], wire_max).to_le_bytes());
                d[4..6].copy_from_slice(&angle_to_wire(fb.angle_rad).to_le_bytes());
                d[6] = (fb.valve as u8)
                    | (u8::from(fb.sensor_fault) << 2)
                    | (u8::from(fb.master_timeout) << 3);
                d[7] = fb.counter;
                (TPDO1_BASE + u16::from(node), TPDO1_LEN)
            }
            Message::Setpoint { node, sp } => {
                d[..2]
                    .copy_from_slice(&pressure_to_wire(sp.pressure_pa[0], p_max_pa).to_le_bytes());
                d[2..4]
                    .copy_from_slice(&pressure_to_wire(sp.pressure_pa[1], p_max_pa).to_le_bytes());
                d[4] = sp.mode as u8;
                d[5] = sp.counter;
                (RPDO1_BASE + u16::from(node), RPDO1_LEN)
            }
            Message::Heartbeat { node, state } => {
                d[0] = state as u8;
                (HEARTBEAT_BASE + u16::from(node), 1)
            }
        };
        CanFrame::from_buffer(id, d, len)
    }

    /// Decodes a data frame of this bus.
    ///
    /// One piece: one match arm per message of `assets/arm.dbc`, each a few lines; the match is the
    /// bus's table.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        let raw = frame.id_word();
        if frame.kind() != FrameKind::Data || frame.is_extended() {
            return Err(DecodeError::UnknownId(raw));
        }
        let id = frame.id() as u16;
        let d = frame.data();
        let want = |want: usize| {
            if d.len() == want {
                Ok(())
            } else {
                Err(DecodeError::BadLength {
                    id: frame.id(),
                    got: d.len(),
                    want,
                })
            }
        };
        let bad = |what| DecodeError::BadValue {
            id: frame.id(),
            what,
        };
        if id == NMT_ID {
            want(2)?;
            let command = match d[0] {
                1 => NmtCommand::Start,
                2 => NmtCommand::Stop,
                0x80 => NmtCommand::EnterPreOperational,
                0x81 => NmtCommand::ResetNode,
                0x82 => NmtCommand::ResetCommunication,
                _ => return Err(bad("unknown NMT command")),
            };
            return Ok(Message::Nmt {
                command,
                node: d[1],
            });
        }
        if id == SYNC_ID {
            want(0)?;
            return Ok(Message::Sync);
        }
        if let Some(node) = node_of(id, EMCY_BASE) {
            want(8)?;
            let mut manufacturer = [0u8; 5];
            manufacturer.copy_from_slice(&d[3..8]);
            return Ok(Message::Emcy {
                node,
                emcy: Emergency {
                    code: u16_at(d, 0),
                    register: d[2],
                    manufacturer,
                },
            });
        }
        if let Some(node) = node_of(id, TPDO1_BASE) {
            want(TPDO1_LEN)?;
            let valve = ValveMode::from_bits(d[6] & 0x03).ok_or_else(|| bad("valve state 3"))?;
            return Ok(Message::Feedback {
                node,
                fb: Feedback {
                    pressure_pa: [
                        f64::from(u16_at(d, 0)) * PRESSURE_PA_PER_BIT,
                        f64::from(u16_at(d, 2)) * PRESSURE_PA_PER_BIT,
                    ],
                    angle_rad: f64::from(i16::from_le_bytes([d[4], d[5]])) * ANGLE_RAD_PER_BIT,
                    valve,
                    sensor_fault: d[6] & 0x04 != 0,
                    master_timeout: d[6] & 0x08 != 0,
                    counter: d[7],
                },
            });
        }
        if let Some(node) = node_of(id, RPDO1_BASE) {
            want(RPDO1_LEN)?;
            let mode = ValveMode::from_bits(d[4]).ok_or_else(|| bad("unknown valve mode"))?;
            return Ok(Message::Setpoint {
                node,
                sp: Setpoint {
                    pressure_pa: [
                        f64::from(u16_at(d, 0)) * PRESSURE_PA_PER_BIT,
                        f64::from(u16_at(d, 2)) * PRESSURE_PA_PER_BIT,
                    ],
                    mode,
                    counter: d[5],
                },
            });
        }
        let hb_node = id.checked_sub(HEARTBEAT_BASE).and_then(|n| {
            (node_of(id, HEARTBEAT_BASE).is_some() || n == u16::from(MASTER_NODE_ID))
                .then_some(n as u8)
        });
        if let Some(node) = hb_node {
            want(1)?;
            let state = match d[0] {
                0 => NmtState::BootUp,
                4 => NmtState::Stopped,
                5 => NmtState::Operational,
                0x7F => NmtState::PreOperational,
                _ => return Err(bad("unknown NMT state")),
            };
            return Ok(Message::Heartbeat { node, state });
        }
        Err(DecodeError::UnknownId(frame.id()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fb(counter: u8) -> Feedback {
        Feedback {
            pressure_pa: [312_300.0, 45_600.0],
            angle_rad: (-12.34f64).to_radians(),
            valve: ValveMode::Hold,
            sensor_fault: false,
            master_timeout: true,
            counter,
        }
    }

    #[test]
    fn golden_vectors() {
        // Hand-computed from the DBC: 3123 = 0x0C33, 456 = 0x01C8, -1234 = 0xFB2E,
        // status = hold (1) | master_timeout (8) = 0x09.
        let f = Message::Feedback {
            node: 3,
            fb: fb(0xFE),
        }
        .encode(600e3);
        assert_eq!(format!("{f:?}"), "183#330CC8012EFB09FE");
        // 600 kPa clamp: 7000 hPa requested → 6000 = 0x1770; vent = 2.
        let s = Message::Setpoint {
            node: 6,
            sp: Setpoint {
                pressure_pa: [700_000.0, -5.0],
                mode: ValveMode::Vent,
                counter: 1,
            },
        }
        .encode(600e3);
        assert_eq!(format!("{s:?}"), "206#701700000201");
        let hb = Message::Heartbeat {
            node: MASTER_NODE_ID,
            state: NmtState::Operational,
        };
        assert_eq!(format!("{:?}", hb.encode(0.0)), "77F#05");
        let nmt = Message::Nmt {
            command: NmtCommand::ResetCommunication,
            node: 0,
        };
        assert_eq!(format!("{:?}", nmt.encode(0.0)), "000#8200");
        assert_eq!(format!("{:?}", Message::Sync.encode(0.0)), "080#");
        let emcy = CanFrame::new(0x081, &[0x30, 0x81, 0x11, 1, 2, 3, 4, 5]).unwrap();
        match Message::decode(&emcy).unwrap() {
            Message::Emcy { node: 1, emcy } => {
                assert_eq!(emcy.code, 0x8130);
                assert_eq!(emcy.describe(), "life guard or heartbeat error");
            }
            m => panic!("{m:?}"),
        }
    }

    #[test]
    fn round_trips() {
        for counter in [0u8, 1, 127, 255] {
            let m = Message::Feedback {
                node: 1,
                fb: fb(counter),
            };
            let back = Message::decode(&m.encode(600e3)).unwrap();
            let Message::Feedback { node: 1, fb: b } = back else {
                panic!("{back:?}")
            };
            assert!((b.pressure_pa[0] - 312_300.0).abs() < 1e-9);
            assert!((b.angle_rad - fb(0).angle_rad).abs() <= ANGLE_RAD_PER_BIT / 2.0);
            assert_eq!(
                (b.valve, b.master_timeout, b.counter),
                (ValveMode::Hold, true, counter)
            );
        }
        let msgs = [
            Message::Sync,
            Message::Heartbeat {
                node: 4,
                state: NmtState::PreOperational,
            },
            Message::Nmt {
                command: NmtCommand::Start,
                node: 0,
            },
            Message::Setpoint {
                node: 2,
                sp: Setpoint {
                    pressure_pa: [100_000.0, 250_000.0],
                    mode: ValveMode::Track,
                    counter: 9,
                },
            },
        ];
        for m in msgs {
            assert_eq!(Message::decode(&m.encode(600e3)).unwrap(), m);
        }
    }

    #[test]
    fn bad_frames_are_errors() {
        let short = CanFrame::new(0x181, &[0; 7]).unwrap();
        assert!(matches!(
            Message::decode(&short),
            Err(DecodeError::BadLength {
                got: 7,
                want: 8,
                ..
            })
        ));
        assert!(Message::decode(&CanFrame::new(0x123, &[]).unwrap()).is_err());
        assert!(
            Message::decode(&CanFrame::new(0x18D, &[0; 8]).unwrap()).is_err(),
            "node 13"
        );
        assert!(Message::decode(&CanFrame::new(0x701, &[3]).unwrap()).is_err());
        assert!(Message::decode(&CanFrame::new(0x201, &[0, 0, 0, 0, 7, 0]).unwrap()).is_err());
        assert_eq!(pressure_to_wire(f64::NAN, 600e3), 0);
        assert_eq!(angle_to_wire(1e9), i16::MAX);
    }
}
