//! The CANopen master: NMT start-up, SYNC at the control rate, RPDO1 set-points (clamped to
//! p_max, applied by the nodes at the next SYNC), TPDO1 feedback checked for staleness, order
//! and plausibility, heartbeats both ways, EMCY and bus errors. Any fault latches: the master
//! commands every node into the safe state and stays there until [`Master::reset`].

use pneumarm::config::SafeState;
use pneumarm::plant::Measurement;
use pneumarm::protocol::{ErrorCode, Fault};

use super::{HEARTBEAT_PERIOD_US, HEARTBEAT_TIMEOUT_PERIODS};
use crate::can::codec::{
    Feedback, MASTER_NODE_ID, MAX_NODE_ID, Message, NmtCommand, NmtState, Setpoint, ValveMode,
};
use crate::can::frame::CanFrame;

/// Settings of the master.
#[derive(Debug, Clone, PartialEq)]
pub struct MasterConfig {
    /// Nodes 1..=nodes are on the bus (one per joint).
    pub nodes: u8,
    /// SYNC period = control period, µs.
    pub sync_period_us: u64,
    /// Heartbeat period both ways, µs.
    pub heartbeat_period_us: u64,
    /// Boot plus start must finish within this, µs.
    pub startup_timeout_us: u64,
    /// Feedback older than this many SYNC periods is stale.
    pub stale_after_syncs: u64,
    /// Largest TPDO1 counter step accepted (1 = no frame lost; more tolerates lost frames).
    pub max_counter_step: u8,
    /// Set-points are clamped to `0..=p_max_pa`.
    pub p_max_pa: f64,
    /// A measured pressure above this is implausible, Pa.
    pub plausible_pressure_max_pa: f64,
    /// A measured |angle| above this is implausible, rad.
    pub plausible_angle_max_rad: f64,
    /// What the nodes do on a fault.
    pub safe_state: SafeState,
}

impl MasterConfig {
    /// Defaults for `nodes` joints at `rate_hz`: 20 ms heartbeats, 2 s start-up, stale after 10
    /// SYNCs, p_max 600 kPa, plausible up to 1 MPa and ±60°.
    pub fn new(nodes: u8, rate_hz: f64) -> Self {
        Self {
            nodes: nodes.min(MAX_NODE_ID),
            sync_period_us: (1e6 / rate_hz.max(1.0)).round() as u64,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            startup_timeout_us: 2_000_000,
            stale_after_syncs: 10,
            max_counter_step: 3,
            p_max_pa: 600e3,
            plausible_pressure_max_pa: 1e6,
            plausible_angle_max_rad: 60f64.to_radians(),
            safe_state: SafeState::Hold,
        }
    }
}

/// Where the master is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Not yet begun: the first poll sends NMT reset-communication.
    Init,
    /// Waiting for every node's boot-up (or pre-operational heartbeat).
    Booting {
        /// When the reset went out, µs.
        since_us: u64,
    },
    /// NMT start sent; waiting for every node to report operational.
    Starting {
        /// When the reset went out, µs.
        since_us: u64,
    },
    /// Running: SYNC, PDOs, supervision.
    Operational,
    /// A fault latched: nodes commanded to the safe state until reset.
    Fault,
}

#[derive(Debug, Clone, Default)]
struct NodeView {
    booted: bool,
    state: Option<NmtState>,
    last_hb_us: Option<u64>,
    last_fb_us: u64,
    fb: Option<Feedback>,
    /// False until the first TPDO1 after (re)start: its counter is then the reference.
    counter_known: bool,
    rate_rad_s: f64,
    rpdo_counter: u8,
    lost_frames: u64,
    /// The SYNC (by [`Master::syncs_sent`]) after which the last TPDO1 arrived.
    fb_after_sync: u64,
}

/// The master state machine.
#[derive(Debug, Clone)]
pub struct Master {
    cfg: MasterConfig,
    phase: Phase,
    nodes: Vec<NodeView>,
    setpoint_pa: Vec<[f64; 2]>,
    mode: ValveMode,
    next_sync_us: u64,
    next_hb_us: u64,
    syncs_sent: u64,
    faults: Vec<Fault>,
    fault_keys: Vec<(ErrorCode, u8)>,
    fault_at_us: Option<u64>,
    /// Frames received that this protocol does not know (counted, ignored).
    pub unknown_frames: u64,
}

impl Master {
    /// A master for `cfg`; nothing is sent until the first [`Master::poll`].
    pub fn new(cfg: MasterConfig) -> Self {
        let n = usize::from(cfg.nodes);
        Self {
            nodes: vec![NodeView::default(); n],
            setpoint_pa: vec![[0.0, 0.0]; n],
            mode: ValveMode::Hold,
            phase: Phase::Init,
            next_sync_us: 0,
            next_hb_us: 0,
            syncs_sent: 0,
            faults: Vec::new(),
            fault_keys: Vec::new(),
            fault_at_us: None,
            unknown_frames: 0,
            cfg,
        }
    }

    /// The settings.
    pub fn config(&self) -> &MasterConfig {
        &self.cfg
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Active (latched) faults.
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// When the first active fault was raised, µs.
    pub fn fault_at_us(&self) -> Option<u64> {
        self.fault_at_us
    }

    /// TPDO1 frames lost (counter gaps within the tolerated step), per node.
    pub fn lost_frames(&self) -> Vec<u64> {
        self.nodes.iter().map(|n| n.lost_frames).collect()
    }

    /// Clears every fault and starts over with NMT reset-communication at the next poll: the
    /// only way out of [`Phase::Fault`]. The last feedback stays readable meanwhile.
    pub fn reset(&mut self) {
        for n in &mut self.nodes {
            *n = NodeView {
                fb: n.fb,
                ..NodeView::default()
            };
        }
        self.faults.clear();
        self.fault_keys.clear();
        self.fault_at_us = None;
        self.mode = ValveMode::Hold;
        self.phase = Phase::Init;
    }

    /// Raises a fault (once per code and node), latches the fault phase and queues the safe
    /// set-points so that the nodes apply them at the very next SYNC.
    pub fn raise(
        &mut self,
        now_us: u64,
        code: ErrorCode,
        node: u8,
        message: String,
        out: &mut Vec<CanFrame>,
    ) {
        if self.fault_keys.contains(&(code, node)) {
            return;
        }
        self.fault_keys.push((code, node));
        self.faults.push(Fault { code, message });
        self.fault_at_us.get_or_insert(now_us);
        if self.phase != Phase::Fault {
            self.phase = Phase::Fault;
            self.mode = safe_mode(self.cfg.safe_state);
            self.emit_setpoints(out);
        }
    }

    /// Handles one received frame.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        if let Some(err) = frame.bus_error() {
            if err.bus_off {
                self.raise(
                    now_us,
                    ErrorCode::CanBusOff,
                    0,
                    "CAN controller is bus-off".into(),
                    out,
                );
            } else if err.error_passive {
                self.raise(
                    now_us,
                    ErrorCode::CanErrorPassive,
                    0,
                    "CAN controller is error-passive (error counter ≥ 128)".into(),
                    out,
                );
            }
            return;
        }
        let Ok(msg) = Message::decode(frame) else {
            self.unknown_frames += 1;
            return;
        };
        match msg {
            Message::Heartbeat { node, state } if self.is_ours(node) => {
                self.on_heartbeat(now_us, node, state, out)
            }
            Message::Feedback { node, fb } if self.is_ours(node) => {
                self.on_feedback(now_us, node, fb, out)
            }
            Message::Emcy { node, emcy } if self.is_ours(node) && emcy.code != 0 => {
                let msg = format!(
                    "node {node} EMCY {:#06x} ({}), error register {:#04x}",
                    emcy.code,
                    emcy.describe(),
                    emcy.register
                );
                self.raise(now_us, ErrorCode::CanEmcy, node, msg, out);
            }
            // Our own traffic (seen on some interfaces), EMCY resets, other ids: nothing to do.
            _ => {}
        }
    }

    fn is_ours(&self, node: u8) -> bool {
        (1..=self.cfg.nodes).contains(&node)
    }

    fn on_heartbeat(&mut self, now_us: u64, node: u8, state: NmtState, out: &mut Vec<CanFrame>) {
        let i = usize::from(node - 1);
        let v = &mut self.nodes[i];
        v.last_hb_us = Some(now_us);
        v.state = Some(state);
        match self.phase {
            Phase::Booting { .. } => {
                if matches!(state, NmtState::BootUp | NmtState::PreOperational) {
                    v.booted = true;
                }
            }
            Phase::Operational if state != NmtState::Operational => {
                let msg = format!("node {node} left operational: heartbeat reports {state:?}");
                self.raise(now_us, ErrorCode::CanNodeState, node, msg, out);
            }
            _ => {}
        }
    }

    fn on_feedback(&mut self, now_us: u64, node: u8, fb: Feedback, out: &mut Vec<CanFrame>) {
        if !matches!(self.phase, Phase::Operational | Phase::Fault) {
            return;
        }
        let i = usize::from(node - 1);
        let period_s = self.cfg.sync_period_us as f64 * 1e-6;
        let mut problem = None;
        if let Some(prev) = self.nodes[i].fb.filter(|_| self.nodes[i].counter_known) {
            let step = fb.counter.wrapping_sub(prev.counter);
            if step == 0 || step > self.cfg.max_counter_step {
                problem = Some((
                    ErrorCode::CanFeedbackOutOfOrder,
                    format!(
                        "node {node} TPDO1 counter {} after {} (step {step}, at most {} accepted)",
                        fb.counter, prev.counter, self.cfg.max_counter_step
                    ),
                ));
            } else {
                let v = &mut self.nodes[i];
                v.lost_frames += u64::from(step - 1);
                v.rate_rad_s = (fb.angle_rad - prev.angle_rad) / (f64::from(step) * period_s);
            }
        }
        let pmax = self.cfg.plausible_pressure_max_pa;
        if fb.pressure_pa.iter().any(|p| !(0.0..=pmax).contains(p)) {
            problem = Some((
                ErrorCode::CanImplausibleValue,
                format!(
                    "node {node} pressures {:.1}/{:.1} kPa outside 0..{:.0} kPa",
                    fb.pressure_pa[0] / 1e3,
                    fb.pressure_pa[1] / 1e3,
                    pmax / 1e3
                ),
            ));
        } else if fb.angle_rad.abs() > self.cfg.plausible_angle_max_rad {
            problem = Some((
                ErrorCode::CanImplausibleValue,
                format!(
                    "node {node} angle {:.2}° beyond ±{:.1}°",
                    fb.angle_rad.to_degrees(),
                    self.cfg.plausible_angle_max_rad.to_degrees()
                ),
            ));
        } else if fb.sensor_fault || fb.master_timeout {
            let what = if fb.sensor_fault {
                "a sensor fault"
            } else {
                "that SYNC or the master heartbeat timed out"
            };
            problem = Some((
                ErrorCode::CanNodeFault,
                format!("node {node} reports {what}"),
            ));
        }
        if let Some((code, msg)) = problem {
            // Out-of-order or implausible data is not used; the previous sample stays.
            self.raise(now_us, code, node, msg, out);
            if code != ErrorCode::CanNodeFault {
                return;
            }
        }
        let v = &mut self.nodes[i];
        v.fb = Some(fb);
        v.counter_known = true;
        v.last_fb_us = now_us;
        v.fb_after_sync = self.syncs_sent;
    }

    /// Runs the timers: start-up steps, SYNC when due, the master heartbeat, supervision.
    /// Call at least once per control cycle.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        match self.phase {
            Phase::Init => {
                out.push(nmt(NmtCommand::ResetCommunication));
                self.phase = Phase::Booting { since_us: now_us };
                self.next_hb_us = now_us;
            }
            Phase::Booting { since_us } => {
                if self.nodes.iter().all(|n| n.booted) {
                    out.push(nmt(NmtCommand::Start));
                    self.phase = Phase::Starting { since_us };
                } else {
                    self.check_startup(now_us, since_us, "boot", out);
                }
            }
            Phase::Starting { since_us } => {
                if self
                    .nodes
                    .iter()
                    .all(|n| n.state == Some(NmtState::Operational))
                {
                    self.phase = Phase::Operational;
                    self.mode = ValveMode::Hold;
                    self.next_sync_us = now_us;
                    for n in &mut self.nodes {
                        n.last_fb_us = now_us;
                    }
                } else {
                    self.check_startup(now_us, since_us, "start", out);
                }
            }
            Phase::Operational => self.supervise(now_us, out),
            // Keep watching: every further problem joins the list a person reads.
            Phase::Fault => self.supervise(now_us, out),
        }
        if now_us >= self.next_hb_us {
            let state = match self.phase {
                Phase::Operational | Phase::Fault => NmtState::Operational,
                _ => NmtState::PreOperational,
            };
            out.push(
                Message::Heartbeat {
                    node: MASTER_NODE_ID,
                    state,
                }
                .encode(0.0),
            );
            self.next_hb_us =
                advance_deadline(self.next_hb_us, self.cfg.heartbeat_period_us, now_us);
        }
        // A quarter-period of slack: the loop polls once per period, with jitter.
        let slack = self.cfg.sync_period_us / 4;
        if matches!(self.phase, Phase::Operational | Phase::Fault)
            && now_us + slack >= self.next_sync_us
        {
            if self.phase == Phase::Fault {
                // Re-sent each cycle so a lost frame cannot leave a valve tracking.
                self.emit_setpoints(out);
            }
            out.push(Message::Sync.encode(0.0));
            self.syncs_sent += 1;
            self.next_sync_us =
                advance_deadline(self.next_sync_us, self.cfg.sync_period_us, now_us);
        }
    }

    fn check_startup(&mut self, now_us: u64, since_us: u64, what: &str, out: &mut Vec<CanFrame>) {
        if now_us.saturating_sub(since_us) > self.cfg.startup_timeout_us {
            let missing: Vec<String> = self
                .nodes
                .iter()
                .enumerate()
                .filter(|(_, n)| {
                    if what == "boot" {
                        !n.booted
                    } else {
                        n.state != Some(NmtState::Operational)
                    }
                })
                .map(|(i, _)| (i + 1).to_string())
                .collect();
            let msg = format!(
                "node(s) {} did not {what} within {} ms",
                missing.join(", "),
                self.cfg.startup_timeout_us / 1000
            );
            self.raise(now_us, ErrorCode::CanStartupTimeout, 0, msg, out);
        }
    }

    fn supervise(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let hb_timeout = HEARTBEAT_TIMEOUT_PERIODS * self.cfg.heartbeat_period_us;
        let stale = self.cfg.stale_after_syncs * self.cfg.sync_period_us;
        for i in 0..self.nodes.len() {
            let node = (i + 1) as u8;
            let v = &self.nodes[i];
            let hb_age = now_us.saturating_sub(v.last_hb_us.unwrap_or(0));
            let fb_age = now_us.saturating_sub(v.last_fb_us);
            if hb_age >= hb_timeout {
                let msg = format!(
                    "node {node} heartbeat lost: none for {:.1} ms (timeout {} ms)",
                    hb_age as f64 / 1e3,
                    hb_timeout / 1000
                );
                self.raise(now_us, ErrorCode::CanHeartbeatLost, node, msg, out);
            }
            if fb_age > stale {
                let msg = format!(
                    "node {node} feedback stale: no TPDO1 for {:.1} ms ({} SYNC periods)",
                    fb_age as f64 / 1e3,
                    self.cfg.stale_after_syncs
                );
                self.raise(now_us, ErrorCode::CanFeedbackStale, node, msg, out);
            }
        }
    }

    /// New set-points, `[muscle 1, muscle 2]` Pa per node; sent at once as RPDO1 (clamped to
    /// p_max by the codec) and applied by the nodes at the next SYNC. Ignored outside the
    /// operational phase (during a fault the safe state is sent instead).
    pub fn write_setpoints(&mut self, pressure_pa: &[[f64; 2]], out: &mut Vec<CanFrame>) {
        if self.phase != Phase::Operational {
            return;
        }
        for (dst, src) in self.setpoint_pa.iter_mut().zip(pressure_pa) {
            *dst = *src;
        }
        self.mode = ValveMode::Track;
        self.emit_setpoints(out);
    }

    /// Puts every valve into `state` (applied at the next SYNC) without raising a fault; the
    /// next [`Master::write_setpoints`] resumes tracking.
    pub fn command_safe_state(&mut self, state: SafeState, out: &mut Vec<CanFrame>) {
        self.mode = safe_mode(state);
        if matches!(self.phase, Phase::Operational | Phase::Fault) {
            self.emit_setpoints(out);
        }
    }

    fn emit_setpoints(&mut self, out: &mut Vec<CanFrame>) {
        let p_max = self.cfg.p_max_pa;
        for (i, v) in self.nodes.iter_mut().enumerate() {
            v.rpdo_counter = v.rpdo_counter.wrapping_add(1);
            let sp = Setpoint {
                pressure_pa: self.setpoint_pa[i],
                mode: self.mode,
                counter: v.rpdo_counter,
            };
            out.push(
                Message::Setpoint {
                    node: (i + 1) as u8,
                    sp,
                }
                .encode(p_max),
            );
        }
    }

    /// SYNCs sent so far.
    pub fn syncs_sent(&self) -> u64 {
        self.syncs_sent
    }

    /// True when every node's latest TPDO1 arrived after the last SYNC: the feedback of this
    /// cycle is complete (false before the first SYNC).
    pub fn feedback_fresh(&self) -> bool {
        self.syncs_sent > 0
            && self
                .nodes
                .iter()
                .all(|n| n.fb_after_sync == self.syncs_sent)
    }

    /// The latest feedback of every node as one measurement; `None` until every node has sent
    /// a TPDO1.
    pub fn measurement(&self, out: &mut Measurement) -> bool {
        if self.nodes.iter().any(|n| n.fb.is_none()) {
            return false;
        }
        out.q_rad.clear();
        out.qd_rad_s.clear();
        out.pressure_pa.clear();
        for n in &self.nodes {
            if let Some(fb) = n.fb {
                out.q_rad.push(fb.angle_rad);
                out.qd_rad_s.push(n.rate_rad_s);
                out.pressure_pa.push(fb.pressure_pa);
            }
        }
        true
    }
}

fn safe_mode(state: SafeState) -> ValveMode {
    match state {
        SafeState::Hold => ValveMode::Hold,
        SafeState::Vent => ValveMode::Vent,
    }
}

fn nmt(command: NmtCommand) -> CanFrame {
    Message::Nmt { command, node: 0 }.encode(0.0)
}

/// The next deadline after `deadline`; after an overrun it restarts from `now` (no burst).
fn advance_deadline(deadline: u64, period: u64, now: u64) -> u64 {
    let next = deadline + period;
    if next <= now { now + period } else { next }
}
