//! One emulated segment node, the behaviour a hardware vendor implements (docs/can.md): NMT
//! states, heartbeat, RPDO1 set-points latched and applied at the next SYNC, TPDO1 sent on every
//! SYNC with a wrapping counter, and its own safe state when SYNC or the master heartbeat stops
//! (latched until an NMT reset).

use pneumarm::config::SafeState;

use super::{HEARTBEAT_PERIOD_US, HEARTBEAT_TIMEOUT_PERIODS};
use crate::can::codec::{
    Feedback, MASTER_NODE_ID, Message, NmtCommand, NmtState, Setpoint, ValveMode,
};
use crate::can::frame::CanFrame;

/// Settings of one node.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig {
    /// Node id (= segment number), 1..=12.
    pub id: u8,
    /// Own heartbeat period, µs.
    pub heartbeat_period_us: u64,
    /// Safe state after this long without the master heartbeat, µs.
    pub master_timeout_us: u64,
    /// Safe state after this long without SYNC while operational, µs.
    pub sync_timeout_us: u64,
    /// What "safe" means for this node's valves.
    pub safe_state: SafeState,
    /// Set-points above this are clamped (the node's own limit), Pa.
    pub p_max_pa: f64,
}

impl NodeConfig {
    /// Defaults: 20 ms heartbeat, 60 ms master timeout, 100 ms SYNC timeout, hold, 600 kPa.
    pub fn new(id: u8) -> Self {
        Self {
            id,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            master_timeout_us: HEARTBEAT_TIMEOUT_PERIODS * HEARTBEAT_PERIOD_US,
            sync_timeout_us: 100_000,
            safe_state: SafeState::Hold,
            p_max_pa: 600e3,
        }
    }
}

/// What the node's sensors read now (the simulator writes these before each frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensors {
    /// Muscle pressures, Pa gauge.
    pub pressure_pa: [f64; 2],
    /// Joint angle, rad.
    pub angle_rad: f64,
    /// A sensor is broken.
    pub sensor_fault: bool,
}

/// The node state machine.
#[derive(Debug, Clone)]
pub struct NodeEmu {
    cfg: NodeConfig,
    nmt: NmtState,
    boot_pending: bool,
    next_hb_us: u64,
    /// Heartbeats are sent (switch off to emulate a dead node's heartbeat).
    pub heartbeat_enabled: bool,
    pending: Option<Setpoint>,
    applied: Setpoint,
    tx_counter: u8,
    last_sync_us: Option<u64>,
    last_master_hb_us: Option<u64>,
    operational_since_us: u64,
    master_timeout: bool,
    /// Sensor values used for the next TPDO1.
    pub sensors: Sensors,
}

impl NodeEmu {
    /// A node just powered on: it sends its boot-up message at the first poll.
    pub fn new(cfg: NodeConfig) -> Self {
        Self {
            cfg,
            nmt: NmtState::PreOperational,
            boot_pending: true,
            next_hb_us: 0,
            heartbeat_enabled: true,
            pending: None,
            applied: hold(),
            tx_counter: 0,
            last_sync_us: None,
            last_master_hb_us: None,
            operational_since_us: 0,
            master_timeout: false,
            sensors: Sensors::default(),
        }
    }

    /// Node id.
    pub fn id(&self) -> u8 {
        self.cfg.id
    }

    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }

    /// True once the node has latched its own safe state (SYNC or master heartbeat stopped).
    pub fn master_timed_out(&self) -> bool {
        self.master_timeout
    }

    /// What the valves do now: tracking only when operational, not timed out, and commanded so.
    pub fn valve(&self) -> ValveMode {
        if self.nmt != NmtState::Operational || self.master_timeout {
            return match self.cfg.safe_state {
                SafeState::Hold => ValveMode::Hold,
                SafeState::Vent => ValveMode::Vent,
            };
        }
        self.applied.mode
    }

    /// The pressure set-points in force (meaningful while [`NodeEmu::valve`] is `Track`), Pa.
    pub fn setpoint_pa(&self) -> [f64; 2] {
        self.applied
            .pressure_pa
            .map(|p| p.clamp(0.0, self.cfg.p_max_pa))
    }

    fn reset(&mut self) {
        self.nmt = NmtState::PreOperational;
        self.boot_pending = true;
        self.pending = None;
        self.applied = hold();
        self.last_sync_us = None;
        self.master_timeout = false;
        self.tx_counter = 0;
    }

    /// Handles one received frame; answers go to `out`.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        let Ok(msg) = Message::decode(frame) else {
            return;
        };
        match msg {
            Message::Nmt { command, node } if node == 0 || node == self.cfg.id => match command {
                NmtCommand::Start => {
                    if self.nmt != NmtState::Operational {
                        self.operational_since_us = now_us;
                    }
                    self.nmt = NmtState::Operational;
                }
                NmtCommand::Stop => self.nmt = NmtState::Stopped,
                NmtCommand::EnterPreOperational => self.nmt = NmtState::PreOperational,
                NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                    self.reset();
                    self.poll(now_us, out);
                }
            },
            Message::Heartbeat {
                node: MASTER_NODE_ID,
                ..
            } => self.last_master_hb_us = Some(now_us),
            Message::Setpoint { node, sp }
                if node == self.cfg.id && self.nmt == NmtState::Operational =>
            {
                self.pending = Some(sp);
            }
            Message::Sync if self.nmt == NmtState::Operational => {
                self.last_sync_us = Some(now_us);
                if let Some(sp) = self.pending.take() {
                    self.applied = sp;
                }
                let fb = Feedback {
                    pressure_pa: self.sensors.pressure_pa,
                    angle_rad: self.sensors.angle_rad,
                    valve: self.valve(),
                    sensor_fault: self.sensors.sensor_fault,
                    master_timeout: self.master_timeout,
                    counter: self.tx_counter,
                };
                self.tx_counter = self.tx_counter.wrapping_add(1);
                out.push(
                    Message::Feedback {
                        node: self.cfg.id,
                        fb,
                    }
                    .encode(0.0),
                );
            }
            _ => {}
        }
    }

    /// Runs the node's timers: boot-up message, heartbeat, timeouts.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.boot_pending {
            self.boot_pending = false;
            out.push(self.heartbeat(NmtState::BootUp));
            self.next_hb_us = now_us + self.cfg.heartbeat_period_us;
        }
        if now_us >= self.next_hb_us {
            if self.heartbeat_enabled {
                out.push(self.heartbeat(self.nmt));
            }
            self.next_hb_us += self.cfg.heartbeat_period_us;
            if self.next_hb_us <= now_us {
                self.next_hb_us = now_us + self.cfg.heartbeat_period_us;
            }
        }
        if self.nmt == NmtState::Operational && !self.master_timeout {
            let since = self.operational_since_us;
            let hb_age = now_us.saturating_sub(self.last_master_hb_us.unwrap_or(since).max(since));
            let sync_age = now_us.saturating_sub(self.last_sync_us.unwrap_or(since).max(since));
            if hb_age > self.cfg.master_timeout_us || sync_age > self.cfg.sync_timeout_us {
                self.master_timeout = true;
            }
        }
    }

    fn heartbeat(&self, state: NmtState) -> CanFrame {
        Message::Heartbeat {
            node: self.cfg.id,
            state,
        }
        .encode(0.0)
    }
}

fn hold() -> Setpoint {
    Setpoint {
        pressure_pa: [0.0, 0.0],
        mode: ValveMode::Hold,
        counter: 0,
    }
}
