//! Master and nodes wired together in memory on a fake clock: start-up, supervision, faults.

use pneumarm::config::SafeState;
use pneumarm::plant::Measurement;

use super::master::{Master, MasterConfig, Phase};
use super::node::{NodeConfig, NodeEmu};
use crate::can::codec::{Message, NmtState, ValveMode};
use crate::can::frame::{CanFrame, err_class};
use pneumarm::protocol::ErrorCode;

/// A bus with one master and `n` nodes; frames arrive at once, in order. Time in µs.
struct Bench {
    now: u64,
    master: Master,
    nodes: Vec<NodeEmu>,
    to_nodes: Vec<CanFrame>,
    to_master: Vec<CanFrame>,
    /// Drop TPDO1 of this node (emulates lost feedback).
    mute_tpdo: Option<u8>,
    /// Every frame the master sent.
    sent: Vec<(u64, CanFrame)>,
}

const PERIOD_US: u64 = 5_000;

impl Bench {
    fn new(n: u8) -> Self {
        Self {
            now: 0,
            master: Master::new(MasterConfig::new(n, 200.0)),
            nodes: (1..=n)
                .map(|id| NodeEmu::new(NodeConfig::new(id)))
                .collect(),
            to_nodes: Vec::new(),
            to_master: Vec::new(),
            mute_tpdo: None,
            sent: Vec::new(),
        }
    }

    fn deliver(&mut self) {
        for _ in 0..4 {
            let frames: Vec<CanFrame> = std::mem::take(&mut self.to_nodes);
            for f in &frames {
                self.sent.push((self.now, *f));
                for node in &mut self.nodes {
                    let mut out = Vec::new();
                    node.on_frame(self.now, f, &mut out);
                    self.to_master.extend(out);
                }
            }
            let frames: Vec<CanFrame> = std::mem::take(&mut self.to_master);
            for f in &frames {
                if let (Some(m), Ok(Message::Feedback { node, .. })) =
                    (self.mute_tpdo, Message::decode(f))
                    && m == node
                {
                    continue;
                }
                self.master.on_frame(self.now, f, &mut self.to_nodes);
            }
        }
    }

    /// One control cycle: nodes' timers each ms, the master's poll and a write each period.
    fn cycle(&mut self, setpoint_pa: Option<[f64; 2]>) {
        for _ in 0..(PERIOD_US / 1000) {
            self.now += 1000;
            for node in &mut self.nodes {
                node.poll(self.now, &mut self.to_master);
            }
            self.deliver();
        }
        self.master.poll(self.now, &mut self.to_nodes);
        self.deliver();
        if let Some(p) = setpoint_pa {
            let sp = vec![p; self.nodes.len()];
            self.master.write_setpoints(&sp, &mut self.to_nodes);
            self.deliver();
        }
    }

    fn run_ms(&mut self, ms: u64, sp: Option<[f64; 2]>) {
        for _ in 0..(ms * 1000 / PERIOD_US) {
            self.cycle(sp);
        }
    }

    fn codes(&self) -> Vec<ErrorCode> {
        self.master.faults().iter().map(|f| f.code).collect()
    }
}

#[test]
fn start_up_reaches_operational_with_feedback() {
    let mut b = Bench::new(6);
    b.cycle(None);
    // The first poll resets communication on every node.
    assert_eq!(format!("{:?}", b.sent[0].1), "000#8200");
    b.run_ms(100, Some([100e3, 200e3]));
    assert_eq!(
        b.master.phase(),
        Phase::Operational,
        "{:?}",
        b.master.faults()
    );
    assert!(
        b.nodes
            .iter()
            .all(|n| n.nmt_state() == NmtState::Operational)
    );
    let mut m = Measurement::default();
    assert!(b.master.measurement(&mut m));
    assert_eq!(m.q_rad.len(), 6);
    assert!(b.nodes.iter().all(|n| n.valve() == ValveMode::Track));
    // SYNC went out once per period since start-up, the master heartbeat every 20 ms.
    let syncs: Vec<u64> = b
        .sent
        .iter()
        .filter(|(_, f)| f.id() == 0x80)
        .map(|(t, _)| *t)
        .collect();
    assert!(
        syncs.len() >= 10 && syncs.windows(2).all(|w| w[1] - w[0] == PERIOD_US),
        "{syncs:?}"
    );
    let hbs: Vec<u64> = b
        .sent
        .iter()
        .filter(|(_, f)| f.id() == 0x77F)
        .map(|(t, _)| *t)
        .collect();
    assert!(hbs.windows(2).all(|w| w[1] - w[0] == 20_000), "{hbs:?}");
    assert!(b.codes().is_empty());
}

#[test]
fn setpoints_are_clamped_and_applied_at_the_next_sync() {
    let mut b = Bench::new(2);
    b.run_ms(100, Some([0.0, 0.0]));
    assert_eq!(b.master.phase(), Phase::Operational);
    b.master
        .write_setpoints(&[[700e3, 123.4e3], [50e3, 60e3]], &mut b.to_nodes);
    b.deliver();
    // Received but not yet applied.
    assert_eq!(b.nodes[0].setpoint_pa(), [0.0, 0.0]);
    b.cycle(None);
    assert_eq!(
        b.nodes[0].setpoint_pa(),
        [600e3, 123.4e3],
        "clamped to p_max at 0.1 kPa"
    );
    assert_eq!(b.nodes[1].setpoint_pa(), [50e3, 60e3]);
}

#[test]
fn lost_heartbeat_faults_within_three_periods_and_one_cycle() {
    let mut b = Bench::new(6);
    b.run_ms(200, Some([150e3, 150e3]));
    assert_eq!(b.master.phase(), Phase::Operational);
    b.nodes[2].heartbeat_enabled = false;
    let killed_at = b.now;
    let mut safe_at = None;
    for _ in 0..40 {
        b.cycle(Some([150e3, 150e3]));
        if safe_at.is_none() && b.nodes.iter().all(|n| n.valve() == ValveMode::Hold) {
            safe_at = Some(b.now);
        }
    }
    assert_eq!(b.master.phase(), Phase::Fault);
    assert_eq!(b.codes(), vec![ErrorCode::CanHeartbeatLost]);
    assert!(b.master.faults()[0].message.contains("node 3"));
    let fault_at = b.master.fault_at_us().unwrap();
    let safe_at = safe_at.expect("valves went to the safe state");
    // The last heartbeat went out at most one heartbeat period before the kill.
    assert!(
        fault_at - killed_at <= 60_000 + PERIOD_US,
        "{}",
        fault_at - killed_at
    );
    assert!(
        safe_at - killed_at <= 60_000 + PERIOD_US,
        "{}",
        safe_at - killed_at
    );
    // Writes during the fault do not reach the valves; the nodes stay operational but held.
    assert!(
        b.nodes
            .iter()
            .all(|n| n.valve() == ValveMode::Hold && !n.master_timed_out())
    );
}

#[test]
fn counters_wrap_without_a_fault_and_a_repeat_is_out_of_order() {
    let mut b = Bench::new(3);
    // 2 s at 200 Hz: 400 TPDO1 per node, so every counter wraps past 255.
    b.run_ms(2000, Some([100e3, 100e3]));
    assert!(b.codes().is_empty(), "{:?}", b.master.faults());
    assert_eq!(b.master.lost_frames(), vec![0, 0, 0]);
    let last = b.sent.len();
    assert!(last > 400);
    // Replay a TPDO1 with the counter the master has just seen.
    let m = b.master.clone();
    let mut meas = Measurement::default();
    assert!(m.measurement(&mut meas));
    let dup = Message::Feedback {
        node: 2,
        fb: crate::can::codec::Feedback {
            pressure_pa: [100e3, 100e3],
            angle_rad: 0.0,
            valve: ValveMode::Track,
            sensor_fault: false,
            master_timeout: false,
            counter: 0,
        },
    };
    // Counter 0 is far from the current one after 400 frames (400 mod 256 = 144).
    b.master.on_frame(b.now, &dup.encode(0.0), &mut b.to_nodes);
    assert_eq!(b.codes(), vec![ErrorCode::CanFeedbackOutOfOrder]);
    b.deliver();
    b.cycle(None);
    assert!(b.nodes.iter().all(|n| n.valve() == ValveMode::Hold));
}

#[test]
fn bus_off_and_error_passive_fault_and_command_the_safe_state() {
    let mut b = Bench::new(2);
    b.master = Master::new(MasterConfig {
        safe_state: SafeState::Vent,
        ..MasterConfig::new(2, 200.0)
    });
    b.run_ms(100, Some([200e3, 200e3]));
    let warn = CanFrame::error(
        err_class::CRTL,
        &[0, err_class::CRTL_TX_WARNING, 0, 0, 0, 0, 0, 0],
    )
    .unwrap();
    b.master.on_frame(b.now, &warn, &mut b.to_nodes);
    assert!(b.codes().is_empty(), "a warning alone is no fault");
    let off = CanFrame::error(err_class::BUSOFF, &[0; 8]).unwrap();
    b.master.on_frame(b.now, &off, &mut b.to_nodes);
    assert_eq!(b.codes(), vec![ErrorCode::CanBusOff]);
    b.deliver();
    b.cycle(Some([300e3, 300e3]));
    assert!(b.nodes.iter().all(|n| n.valve() == ValveMode::Vent));
    let passive = CanFrame::error(
        err_class::CRTL,
        &[0, err_class::CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0],
    )
    .unwrap();
    b.master.on_frame(b.now, &passive, &mut b.to_nodes);
    assert_eq!(b.codes().len(), 2);
    // Recovery only by reset: start-up runs again and the faults clear.
    b.master.reset();
    b.run_ms(100, Some([0.0, 0.0]));
    assert_eq!(b.master.phase(), Phase::Operational);
    assert!(b.codes().is_empty());
    assert!(b.nodes.iter().all(|n| n.valve() == ValveMode::Track));
}

#[test]
fn a_missing_node_fails_start_up_by_name() {
    let mut b = Bench::new(3);
    b.nodes.pop();
    b.master = Master::new(MasterConfig::new(3, 200.0));
    b.run_ms(2100, None);
    assert_eq!(b.master.phase(), Phase::Fault);
    let f = &b.master.faults()[0];
    assert_eq!(f.code, ErrorCode::CanStartupTimeout);
    assert!(
        f.message.contains("node(s) 3 did not boot"),
        "{}",
        f.message
    );
}

#[test]
fn stale_feedback_implausible_values_and_emcy_fault() {
    let mut b = Bench::new(2);
    b.run_ms(100, Some([0.0, 0.0]));
    b.mute_tpdo = Some(1);
    b.run_ms(45, Some([0.0, 0.0]));
    assert!(b.codes().is_empty(), "9 silent cycles are tolerated");
    b.run_ms(15, Some([0.0, 0.0]));
    assert_eq!(b.codes(), vec![ErrorCode::CanFeedbackStale]);

    let mut b = Bench::new(2);
    b.run_ms(100, Some([0.0, 0.0]));
    b.nodes[1].sensors.angle_rad = 1.5;
    b.run_ms(10, None);
    assert_eq!(b.codes(), vec![ErrorCode::CanImplausibleValue]);
    assert!(
        b.master.faults()[0].message.contains("node 2 angle"),
        "{:?}",
        b.master.faults()
    );

    let mut b = Bench::new(2);
    b.run_ms(100, Some([0.0, 0.0]));
    let emcy = CanFrame::new(0x82, &[0x10, 0x42, 0x08, 0, 0, 0, 0, 0]).unwrap();
    b.master.on_frame(b.now, &emcy, &mut b.to_nodes);
    let f = &b.master.faults()[0];
    assert_eq!(f.code, ErrorCode::CanEmcy);
    assert!(
        f.message.contains("node 2 EMCY 0x4210 (temperature)"),
        "{}",
        f.message
    );
}

#[test]
fn nodes_go_safe_by_themselves_when_the_master_stops() {
    let mut b = Bench::new(2);
    b.run_ms(100, Some([200e3, 100e3]));
    assert!(b.nodes.iter().all(|n| n.valve() == ValveMode::Track));
    // The master goes silent: no SYNC, no heartbeat. Nodes time out on their own.
    for _ in 0..70 {
        b.now += 1000;
        for n in &mut b.nodes {
            let mut out = Vec::new();
            n.poll(b.now, &mut out);
        }
    }
    assert!(
        b.nodes
            .iter()
            .all(|n| n.master_timed_out() && n.valve() == ValveMode::Hold)
    );
}

#[test]
fn feedback_is_fresh_only_once_every_node_answered_the_last_sync() {
    let mut b = Bench::new(3);
    assert!(!b.master.feedback_fresh(), "nothing before the first SYNC");
    b.run_ms(100, Some([100e3, 200e3]));
    assert_eq!(b.master.phase(), Phase::Operational);
    // The bench delivers at once: every node answered the SYNC of the last cycle.
    assert!(b.master.feedback_fresh());
    // A node whose TPDO1 is lost leaves the cycle's feedback incomplete.
    b.mute_tpdo = Some(2);
    b.cycle(None);
    assert!(!b.master.feedback_fresh());
    b.mute_tpdo = None;
    b.cycle(None);
    assert!(b.master.feedback_fresh());
}
