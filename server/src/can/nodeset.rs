//! The segment nodes in front of a simulated arm, as `pneumarm can-nodes` runs them: one
//! [`NodeEmu`] per joint over one [`Plant`]. Each step the nodes' sensors are refreshed from the
//! plant and their valve outputs become the plant's command: tracking passes the set-points on,
//! `hold` keeps the pressures from the moment it began (the enclosed air), `vent` exhausts.

use std::time::Duration;

use pneumarm::plant::{Measurement, PressureCommand};

use super::canopen::node::{NodeConfig, NodeEmu};
use super::codec::ValveMode;
use super::frame::CanFrame;
use super::now_us;
use super::transport::{CanTransport, TransportError};
use crate::plant::{Plant, PlantError};
use crate::runtime::clock::Clock;

/// Something worth reporting that happened in the node set.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeEvent {
    /// A node's valves changed mode.
    Valve {
        /// Node id.
        node: u8,
        /// New mode.
        mode: ValveMode,
        /// When, µs on the node set's clock.
        at_us: u64,
    },
    /// A node's heartbeat was switched off (the last one went out at `last_sent_us`).
    HeartbeatKilled {
        /// Node id.
        node: u8,
        /// When it was switched off, µs.
        at_us: u64,
        /// When its last heartbeat went out, µs (None if it never sent one).
        last_sent_us: Option<u64>,
    },
}

/// The nodes and the arm behind them.
pub struct NodeSet {
    nodes: Vec<NodeEmu>,
    plant: Box<dyn Plant>,
    held_pa: Vec<[f64; 2]>,
    last_mode: Vec<ValveMode>,
    last_hb_sent_us: Vec<Option<u64>>,
    meas: Measurement,
    cmd: PressureCommand,
    /// Events not yet taken by [`NodeSet::take_events`].
    events: Vec<NodeEvent>,
}

impl NodeSet {
    /// One node per joint of `plant`, each configured by `cfg(node_id)`.
    /// Nodes power up holding: the pressures the plant has now stay enclosed until commanded.
    pub fn new(
        mut plant: Box<dyn Plant>,
        cfg: impl Fn(u8) -> NodeConfig,
    ) -> Result<Self, PlantError> {
        let n = plant.joints();
        let nodes: Vec<NodeEmu> = (1..=n as u8).map(|id| NodeEmu::new(cfg(id))).collect();
        let meas = plant.read()?;
        Ok(Self {
            last_mode: nodes.iter().map(NodeEmu::valve).collect(),
            last_hb_sent_us: vec![None; n],
            held_pa: meas.pressure_pa.iter().copied().collect(),
            nodes,
            plant,
            meas,
            cmd: PressureCommand::default(),
            events: Vec::new(),
        })
    }

    /// The nodes.
    pub fn nodes(&self) -> &[NodeEmu] {
        &self.nodes
    }

    /// The arm's latest measurement.
    pub fn measurement(&self) -> &Measurement {
        &self.meas
    }

    /// Switches node `id`'s heartbeat off (emulates a node whose heartbeat dies).
    pub fn kill_heartbeat(&mut self, id: u8, now_us: u64) {
        if let Some(i) = self.index(id) {
            self.nodes[i].heartbeat_enabled = false;
            self.events.push(NodeEvent::HeartbeatKilled {
                node: id,
                at_us: now_us,
                last_sent_us: self.last_hb_sent_us[i],
            });
        }
    }

    fn index(&self, id: u8) -> Option<usize> {
        self.nodes.iter().position(|n| n.id() == id)
    }

    /// Takes the events since the last call.
    pub fn take_events(&mut self) -> Vec<NodeEvent> {
        std::mem::take(&mut self.events)
    }

    /// Dispatches one received frame to every node.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        for i in 0..self.nodes.len() {
            let before = out.len();
            self.nodes[i].on_frame(now_us, frame, out);
            self.note_heartbeats(i, now_us, &out[before..]);
        }
        self.note_valves(now_us);
    }

    fn note_heartbeats(&mut self, i: usize, now_us: u64, sent: &[CanFrame]) {
        let hb_id = 0x700 + u32::from(self.nodes[i].id());
        if sent.iter().any(|f| f.id() == hb_id) {
            self.last_hb_sent_us[i] = Some(now_us);
        }
    }

    fn note_valves(&mut self, now_us: u64) {
        for i in 0..self.nodes.len() {
            let mode = self.nodes[i].valve();
            if mode != self.last_mode[i] {
                if mode == ValveMode::Hold {
                    self.held_pa[i] = self.meas.pressure_pa.get(i).copied().unwrap_or([0.0, 0.0]);
                }
                self.last_mode[i] = mode;
                self.events.push(NodeEvent::Valve {
                    node: self.nodes[i].id(),
                    mode,
                    at_us: now_us,
                });
            }
        }
    }

    /// Moves the arm on by `dt_s`: sensors to the nodes, node timers, valve outputs to the arm.
    pub fn step(
        &mut self,
        now_us: u64,
        dt_s: f64,
        out: &mut Vec<CanFrame>,
    ) -> Result<(), PlantError> {
        self.meas = self.plant.read()?;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            node.sensors.pressure_pa = self.meas.pressure_pa[i];
            node.sensors.angle_rad = self.meas.q_rad[i];
        }
        for i in 0..self.nodes.len() {
            let before = out.len();
            self.nodes[i].poll(now_us, out);
            self.note_heartbeats(i, now_us, &out[before..]);
        }
        self.note_valves(now_us);
        self.cmd.pressure_pa.clear();
        for (i, node) in self.nodes.iter().enumerate() {
            self.cmd.pressure_pa.push(match node.valve() {
                ValveMode::Track => node.setpoint_pa(),
                ValveMode::Hold => self.held_pa[i],
                ValveMode::Vent => [0.0, 0.0],
            });
        }
        self.plant.write(&self.cmd)?;
        self.plant.advance(dt_s)
    }
}

/// Plant steps [`run`] takes at most to catch up after a late wake-up.
const MAX_CATCH_UP: usize = 50;

/// How [`run`] behaves.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Plant step, s.
    pub step_s: f64,
    /// Stop after this long (None = until the transport fails).
    pub duration: Option<Duration>,
    /// Switch this node's heartbeat off after this long.
    pub kill_heartbeat: Option<(u8, Duration)>,
}

/// Runs the node set against a transport until `duration` passes or `stop()` says so, calling
/// `report` with every event.
pub fn run(
    set: &mut NodeSet,
    transport: &mut dyn CanTransport,
    clock: &dyn Clock,
    opts: &RunOptions,
    mut report: impl FnMut(&NodeEvent),
    stop: impl Fn() -> bool,
) -> Result<(), TransportError> {
    let step_us = (opts.step_s * 1e6).max(100.0) as u64;
    let start = now_us(clock);
    let mut next_step = start;
    let mut out = Vec::with_capacity(64);
    let mut killed = false;
    loop {
        let now = now_us(clock);
        if opts
            .duration
            .is_some_and(|d| now - start >= d.as_micros() as u64)
            || stop()
        {
            return Ok(());
        }
        if let Some((node, after)) = opts.kill_heartbeat
            && !killed
            && now - start >= after.as_micros() as u64
        {
            set.kill_heartbeat(node, now);
            killed = true;
        }
        if now >= next_step {
            // Take in everything that has arrived first: after a stall of this process the
            // queue holds the master's heartbeats and SYNCs, and the node timers must see them
            // before they judge the master silent.
            loop {
                match transport.recv(Duration::ZERO) {
                    Ok(Some(frame)) => set.on_frame(now, &frame, &mut out),
                    Ok(None) => break,
                    Err(TransportError::Malformed(_)) => {}
                    Err(e) => return Err(e),
                }
            }
            // The arm lives in real time: after a late wake-up it catches up step by step (a
            // plant that skipped the lost time would run slow against the master's SYNC clock),
            // up to MAX_CATCH_UP steps; a longer stall is let go.
            let now = now_us(clock);
            let mut steps = 0;
            while next_step <= now && steps < MAX_CATCH_UP {
                set.step(next_step, opts.step_s, &mut out)
                    .map_err(|e| TransportError::Malformed(format!("plant: {e}")))?;
                next_step += step_us;
                steps += 1;
            }
            if next_step <= now {
                next_step = now + step_us;
            }
            // What the drain produced (the feedback to a SYNC that came queued behind another
            // frame) goes out now, not after the wait.
            send_all(transport, &mut out)?;
        }
        let wait = Duration::from_micros(next_step.saturating_sub(now_us(clock)).max(1));
        match transport.recv(wait) {
            Ok(Some(frame)) => set.on_frame(now_us(clock), &frame, &mut out),
            Ok(None) | Err(TransportError::Malformed(_)) => {}
            Err(e) => return Err(e),
        }
        send_all(transport, &mut out)?;
        for e in set.take_events() {
            report(&e);
        }
    }
}

/// Sends `out` (emptying it) in one flush.
fn send_all(
    transport: &mut dyn CanTransport,
    out: &mut Vec<CanFrame>,
) -> Result<(), TransportError> {
    for f in out.drain(..) {
        transport.send(&f)?;
    }
    transport.flush()
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::{Arc, Mutex};

    use pneumarm::config::SafeState;
    use pneumarm::plant::PlantHealth;

    use super::*;
    use crate::can::transport::MemoryTransport;

    /// A clock that has moved on by 2.5 ms each time it is read: a process that always wakes
    /// late.
    #[derive(Default)]
    struct LateClock(AtomicU64);

    impl Clock for LateClock {
        fn now(&self) -> Duration {
            Duration::from_micros(self.0.fetch_add(2500, Ordering::SeqCst))
        }
        fn sleep_until(&self, _deadline: Duration) {}
    }

    /// One joint that only counts the time it was stepped.
    struct Counting(Arc<Mutex<f64>>);

    impl Plant for Counting {
        fn joints(&self) -> usize {
            1
        }
        fn advance(&mut self, dt_s: f64) -> Result<(), PlantError> {
            *self
                .0
                .lock()
                .map_err(|_| PlantError::Link("poisoned".into()))? += dt_s;
            Ok(())
        }
        fn read(&mut self) -> Result<Measurement, PlantError> {
            Ok(Measurement {
                q_rad: [0.0].into_iter().collect(),
                qd_rad_s: [0.0].into_iter().collect(),
                pressure_pa: [[0.0, 0.0]].into_iter().collect(),
            })
        }
        fn write(&mut self, _cmd: &PressureCommand) -> Result<(), PlantError> {
            Ok(())
        }
        fn safe_state(&mut self, _state: SafeState) -> Result<(), PlantError> {
            Ok(())
        }
        fn health(&self) -> PlantHealth {
            PlantHealth::default()
        }
    }

    #[test]
    fn the_arm_keeps_real_time_when_the_process_wakes_late() {
        let stepped = Arc::new(Mutex::new(0.0));
        let mut set = NodeSet::new(Box::new(Counting(stepped.clone())), NodeConfig::new).unwrap();
        let (mut ours, _theirs) = MemoryTransport::pair(64);
        let clock = LateClock::default();
        let opts = RunOptions {
            step_s: 0.001,
            duration: Some(Duration::from_millis(200)),
            kill_heartbeat: None,
        };
        run(&mut set, &mut ours, &clock, &opts, |_| {}, || false).unwrap();
        let elapsed_s = clock.now().as_secs_f64();
        let stepped_s = *stepped.lock().unwrap();
        // Every wake-up is ≥ 2.5 steps late: without catching up the arm would run at < 40 %.
        assert!(
            stepped_s > 0.9 * (elapsed_s - 0.01),
            "arm time {stepped_s:.3} s of {elapsed_s:.3} s"
        );
    }
}
