//! The codec against `assets/arm.dbc`, the single source of truth: every message the DBC defines
//! is one the codec knows (same id, same length) and vice versa, and every signal decoded the
//! DBC way (start bit, size, sign, factor, offset, read by `can-dbc`) equals the codec's field;
//! and the simulated arm's sensors step as the DBC's feedback signals do.
#![allow(clippy::expect_used, clippy::unwrap_used)] // a test crate: panics are the failures

use can_dbc::{ByteOrder, Dbc, MessageId, Signal, ValueType};
use pneumarm::config::ArmConfig;
use pneumarm::sim::sensors::quantise;
use pneumarm_server::can::ARM_DBC;
use pneumarm_server::can::codec::{
    DecodeError, Emergency, Feedback, Message, NmtCommand, NmtState, Setpoint, ValveMode,
};
use pneumarm_server::can::frame::CanFrame;

fn dbc() -> Dbc {
    Dbc::try_from(ARM_DBC).expect("assets/arm.dbc parses")
}

fn std_id(id: MessageId) -> u32 {
    match id {
        MessageId::Standard(i) => u32::from(i),
        MessageId::Extended(i) => panic!("extended id {i:#x} on an 11-bit bus"),
    }
}

/// A signal's physical value, decoded from the frame the way the DBC says.
fn dbc_decode(sig: &Signal, data: &[u8]) -> f64 {
    assert_eq!(sig.byte_order, ByteOrder::LittleEndian, "{}", sig.name);
    let mut buf = [0u8; 8];
    buf[..data.len()].copy_from_slice(data);
    let word = u64::from_le_bytes(buf);
    let size = sig.size as u32;
    let raw = (word >> sig.start_bit)
        & if size == 64 {
            u64::MAX
        } else {
            (1u64 << size) - 1
        };
    let value = match sig.value_type {
        ValueType::Signed if raw >> (size - 1) & 1 == 1 => raw as i64 - (1i64 << size),
        _ => raw as i64,
    };
    value as f64 * sig.factor + sig.offset
}

/// The physical values the codec means, named as the DBC's signal suffixes, in DBC units.
fn expected(msg: &Message) -> Vec<(&'static str, f64)> {
    match *msg {
        Message::Nmt { command, node } => {
            vec![("Command", command as u8 as f64), ("Node", node.into())]
        }
        Message::Sync => vec![],
        Message::Emcy { emcy, .. } => {
            let mut m = [0u8; 8];
            m[..5].copy_from_slice(&emcy.manufacturer);
            vec![
                ("ErrorCode", emcy.code.into()),
                ("ErrorRegister", emcy.register.into()),
                ("Manufacturer", u64::from_le_bytes(m) as f64),
            ]
        }
        Message::Feedback { fb, .. } => vec![
            ("Pressure1", fb.pressure_pa[0] / 1e3),
            ("Pressure2", fb.pressure_pa[1] / 1e3),
            ("Angle", fb.angle_rad.to_degrees()),
            ("ValveState", fb.valve as u8 as f64),
            ("SensorFault", u8::from(fb.sensor_fault).into()),
            ("MasterTimeout", u8::from(fb.master_timeout).into()),
            ("Counter", fb.counter.into()),
        ],
        Message::Setpoint { sp, .. } => vec![
            ("Setpoint1", sp.pressure_pa[0] / 1e3),
            ("Setpoint2", sp.pressure_pa[1] / 1e3),
            ("ValveMode", sp.mode as u8 as f64),
            ("Counter", sp.counter.into()),
        ],
        Message::Heartbeat { state, .. } => vec![("State", state as u8 as f64)],
    }
}

fn suffix(name: &str) -> &str {
    name.rsplit('_').next().unwrap_or(name)
}

/// Checks one message both ways against the DBC.
fn check(dbc: &Dbc, msg: &Message) {
    let frame = msg.encode(f64::INFINITY);
    let m = dbc
        .messages
        .iter()
        .find(|m| std_id(m.id) == frame.id())
        .unwrap_or_else(|| panic!("{frame:?} not in the DBC"));
    assert_eq!(m.size as usize, frame.len(), "{}", m.name);
    let want = expected(msg);
    assert_eq!(m.signals.len(), want.len(), "{}: signal count", m.name);
    for sig in &m.signals {
        let (_, v) = want
            .iter()
            .find(|(s, _)| *s == suffix(&sig.name))
            .unwrap_or_else(|| panic!("{}: codec has no field for {}", m.name, sig.name));
        let got = dbc_decode(sig, frame.data());
        // One quantisation step of the signal at most.
        assert!(
            (got - v).abs() <= sig.factor / 2.0 + 1e-9,
            "{} {}: DBC {got} vs codec {v}",
            m.name,
            sig.name
        );
    }
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn every_message_and_signal_matches_the_dbc() {
    let dbc = dbc();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let valves = [ValveMode::Track, ValveMode::Hold, ValveMode::Vent];
    for _ in 0..200 {
        for node in 1..=6u8 {
            let fb = Feedback {
                pressure_pa: [rng.unit() * 800e3, rng.unit() * 800e3],
                angle_rad: (rng.unit() - 0.5) * 2.0,
                valve: valves[(rng.next() % 3) as usize],
                sensor_fault: rng.next().is_multiple_of(2),
                master_timeout: rng.next().is_multiple_of(2),
                counter: rng.next() as u8,
            };
            check(&dbc, &Message::Feedback { node, fb });
            let sp = Setpoint {
                pressure_pa: [rng.unit() * 600e3, rng.unit() * 600e3],
                mode: valves[(rng.next() % 3) as usize],
                counter: rng.next() as u8,
            };
            check(&dbc, &Message::Setpoint { node, sp });
            let b = rng.next().to_le_bytes();
            let emcy = Emergency {
                code: rng.next() as u16,
                register: b[0],
                manufacturer: [b[1], b[2], b[3], b[4], b[5]],
            };
            check(&dbc, &Message::Emcy { node, emcy });
            for state in [
                NmtState::BootUp,
                NmtState::Stopped,
                NmtState::Operational,
                NmtState::PreOperational,
            ] {
                check(&dbc, &Message::Heartbeat { node, state });
            }
        }
    }
    check(
        &dbc,
        &Message::Heartbeat {
            node: 0x7F,
            state: NmtState::Operational,
        },
    );
    check(&dbc, &Message::Sync);
    for command in [
        NmtCommand::Start,
        NmtCommand::Stop,
        NmtCommand::EnterPreOperational,
        NmtCommand::ResetNode,
        NmtCommand::ResetCommunication,
    ] {
        check(&dbc, &Message::Nmt { command, node: 0 });
        check(&dbc, &Message::Nmt { command, node: 5 });
    }
}

#[test]
fn random_payloads_decode_alike() {
    // Bytes → codec and bytes → DBC agree wherever the codec accepts the frame.
    let dbc = dbc();
    let mut rng = Rng(12345);
    let mut accepted = 0;
    for m in &dbc.messages {
        for _ in 0..100 {
            let bytes = rng.next().to_le_bytes();
            let frame = CanFrame::new(std_id(m.id) as u16, &bytes[..m.size as usize]).unwrap();
            let Ok(msg) = Message::decode(&frame) else {
                continue;
            };
            accepted += 1;
            for sig in &m.signals {
                let (_, v) = *expected(&msg)
                    .iter()
                    .find(|(s, _)| *s == suffix(&sig.name))
                    .unwrap();
                let got = dbc_decode(sig, frame.data());
                assert!(
                    (got - v).abs() < 1e-6,
                    "{} {}: DBC {got} vs codec {v}",
                    m.name,
                    sig.name
                );
            }
        }
    }
    assert!(accepted > 1000, "{accepted}");
}

#[test]
fn the_codec_knows_exactly_the_dbc_ids_and_lengths() {
    let dbc = dbc();
    let ids: Vec<u32> = dbc.messages.iter().map(|m| std_id(m.id)).collect();
    assert_eq!(
        ids.len(),
        3 + 6 * 4,
        "NMT, SYNC, master heartbeat + 4 per node"
    );
    for id in 0..0x800u16 {
        let frame = CanFrame::new(id, &[0; 8]).unwrap();
        let known = !matches!(Message::decode(&frame), Err(DecodeError::UnknownId(_)));
        let in_dbc = ids.contains(&u32::from(id));
        // The codec supports up to 12 nodes; the DBC describes the six of the default arm.
        let extra_node =
            matches!(id & 0x780, 0x080 | 0x180 | 0x200 | 0x700) && (7..=12).contains(&(id & 0x7F));
        assert!(
            known == in_dbc || (known && extra_node),
            "id {id:#05x}: codec {known}, DBC {in_dbc}"
        );
    }
    for m in &dbc.messages {
        for len in 0..=8 {
            let frame = CanFrame::new(std_id(m.id) as u16, &[0; 8][..len]).unwrap();
            let bad_len = matches!(Message::decode(&frame), Err(DecodeError::BadLength { .. }));
            assert_eq!(bad_len, len as u64 != m.size, "{} with {len} bytes", m.name);
        }
        // Signals do not overlap and fit the frame.
        let mut used = 0u64;
        for s in &m.signals {
            let mask = if s.size == 64 {
                u64::MAX
            } else {
                ((1u64 << s.size) - 1) << s.start_bit
            };
            assert!(s.start_bit + s.size <= 8 * m.size, "{} {}", m.name, s.name);
            assert_eq!(used & mask, 0, "{} {} overlaps", m.name, s.name);
            used |= mask;
        }
    }
}

/// Every angle and pressure the simulated sensors report (`[sim]` of `assets/arm.toml`) crosses
/// the bus unchanged: their steps are the wire's 0.01° and 0.1 kPa. An encoder step a hair off
/// 0.01° (0.0001745 rad is 190 ppm short of it) has the master read every angle scaled by that
/// much, a whole step off beyond 26°, and the loop holds the scaled angle: a static tool error
/// on the CAN path only, 0.06-0.07 mm of the hold's mean at the outstretched goals of
/// `tests/data/hold_goals.csv` (server/tests/hold.rs).
#[test]
fn the_simulated_sensors_step_as_the_wire_does() {
    let sim = ArmConfig::builtin().unwrap().sim;
    let mut rng = Rng(0x2545_F491_4F6C_DD1D);
    for _ in 0..2000 {
        let angle_rad = quantise((rng.unit() - 0.5) * 2.0, sim.angle_resolution_rad);
        let pressure_pa = quantise(rng.unit() * 700e3, sim.pressure_resolution_pa);
        let fb = Feedback {
            pressure_pa: [pressure_pa, 0.0],
            angle_rad,
            valve: ValveMode::Track,
            sensor_fault: false,
            master_timeout: false,
            counter: 0,
        };
        let Message::Feedback { fb: back, .. } =
            Message::decode(&Message::Feedback { node: 1, fb }.encode(600e3)).unwrap()
        else {
            panic!("not feedback")
        };
        assert!(
            (back.angle_rad - angle_rad).abs() < 1e-12,
            "the simulated encoder reads {angle_rad} rad, the master {} rad",
            back.angle_rad
        );
        assert!(
            (back.pressure_pa[0] - pressure_pa).abs() < 1e-6,
            "the simulated sensor reads {pressure_pa} Pa, the master {} Pa",
            back.pressure_pa[0]
        );
    }
}
