//! [`CanPlant`]: the arm behind a CAN bus. Each cycle `advance` takes in what arrived (TPDO1
//! feedback, heartbeats, EMCY, error frames), lets the [`Master`] run its timers (SYNC, master
//! heartbeat, supervision) and sends what it queued; `write` sends RPDO1 set-points that the
//! nodes apply at the next SYNC. Faults surface through `health`, latched until `reset`.

use std::time::Duration;

use pneumarm::config::SafeState;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::protocol::ErrorCode;

use super::{Plant, PlantError};
use std::sync::Arc;

use crate::can::canopen::master::{Master, MasterConfig, Phase};
use crate::can::frame::CanFrame;
use crate::can::now_us;
use crate::can::transport::CanTransport;
use crate::runtime::clock::Clock;

/// Frames taken from the transport per `advance` at most (a babbling bus cannot stall the loop).
const MAX_RX_PER_CYCLE: usize = 256;
/// Share of the SYNC period `advance` waits, after its SYNC, for every node's feedback to that
/// SYNC (the synchronous window): six TPDO1 frames take ≈ 0.7 ms at 1 Mbit/s.
const FEEDBACK_WINDOW_SHARE: f64 = 0.4;
/// How long [`Plant::start_up`] gives the NMT start-up.
const START_TIMEOUT: Duration = Duration::from_secs(5);

/// What one look at the transport gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Received {
    /// A frame (taken in, or counted as malformed): look again.
    Frame,
    /// Nothing queued.
    Nothing,
    /// The transport failed (raised as a link fault).
    LinkError,
}

/// The CAN plant.
pub struct CanPlant {
    transport: Box<dyn CanTransport>,
    clock: Arc<dyn Clock>,
    master: Master,
    out: Vec<CanFrame>,
    meas: Measurement,
    link_errors: u64,
    last_drain_us: u64,
    feedback_window: Duration,
}

impl CanPlant {
    /// A plant on `transport`; call [`CanPlant::start`] (or [`Plant::start_up`], as the control
    /// thread does, or let the first cycles do it).
    pub fn new(transport: Box<dyn CanTransport>, clock: Arc<dyn Clock>, cfg: MasterConfig) -> Self {
        let window_us = (cfg.sync_period_us as f64 * FEEDBACK_WINDOW_SHARE) as u64;
        Self {
            transport,
            clock,
            master: Master::new(cfg),
            out: Vec::with_capacity(64),
            meas: Measurement::default(),
            link_errors: 0,
            last_drain_us: 0,
            feedback_window: Duration::from_micros(window_us),
        }
    }

    /// How long `advance` waits after its SYNC for the nodes' feedback to it (default 40 % of
    /// the period; zero: take only what has arrived, the feedback is then a SYNC old).
    pub fn with_feedback_window(mut self, window: Duration) -> Self {
        self.feedback_window = window;
        self
    }

    /// Takes in frames until every node has answered the last SYNC or `window` has passed.
    /// Blocks in the transport's wait (`poll` on a socket), so the control thread uses no CPU
    /// while the nodes answer and wakes when a frame comes.
    pub fn collect_feedback(&mut self, window: Duration) {
        let deadline = now_us(self.clock.as_ref()) + window.as_micros() as u64;
        for _ in 0..MAX_RX_PER_CYCLE {
            if self.master.feedback_fresh() {
                break;
            }
            let now = now_us(self.clock.as_ref());
            let wait = Duration::from_micros(deadline.saturating_sub(now));
            match self.transport.recv(wait) {
                Ok(Some(frame)) => {
                    let at = now_us(self.clock.as_ref());
                    self.master.on_frame(at, &frame, &mut self.out);
                }
                Ok(None) => break,
                Err(crate::can::transport::TransportError::Malformed(_)) => self.link_errors += 1,
                Err(e) => {
                    self.link_error(now, &e.to_string());
                    break;
                }
            }
        }
        if !self.out.is_empty() {
            self.send_out();
        }
    }

    /// Runs NMT start-up and the first SYNC cycles until every node has sent feedback, polling
    /// at the SYNC period; fails with the fault if start-up does not finish within `timeout`.
    pub fn start(&mut self, timeout: Duration) -> Result<(), PlantError> {
        let t0 = now_us(self.clock.as_ref());
        let period = Duration::from_micros(self.master.config().sync_period_us);
        loop {
            self.cycle();
            if self.master.phase() == Phase::Operational && self.master.measurement(&mut self.meas)
            {
                return Ok(());
            }
            if let Some(f) = self.master.faults().first() {
                return Err(PlantError::Link(format!("{}: {}", f.code, f.message)));
            }
            if now_us(self.clock.as_ref()) - t0 > timeout.as_micros() as u64 {
                return Err(PlantError::Link(format!(
                    "CAN start-up did not finish within {} ms (phase {:?}) on {}",
                    timeout.as_millis(),
                    self.master.phase(),
                    self.transport.describe()
                )));
            }
            std::thread::sleep(period);
        }
    }

    /// The master (for phase, faults and counters).
    pub fn master(&self) -> &Master {
        &self.master
    }

    /// Transport errors seen so far.
    pub fn link_errors(&self) -> u64 {
        self.link_errors
    }

    fn cycle(&mut self) {
        let now = now_us(self.clock.as_ref());
        // Frames drained now arrived at some time since the last drain: stamp them with the
        // earliest, so that a timeout never runs late by the up-to-one-cycle wait in the queue
        // (a lost heartbeat is then declared 3 periods after the last one, give or take a
        // cycle, and the safe state follows within 3 periods plus one cycle).
        let stamp = self
            .last_drain_us
            .max(now.saturating_sub(self.master.config().sync_period_us));
        self.last_drain_us = now;
        for _ in 0..MAX_RX_PER_CYCLE {
            if self.receive_one(stamp, now) != Received::Frame {
                break;
            }
        }
        let syncs = self.master.syncs_sent();
        self.master.poll(now_us(self.clock.as_ref()), &mut self.out);
        self.send_out();
        if self.master.syncs_sent() != syncs && !self.feedback_window.is_zero() {
            // The synchronous window: this cycle's command is computed from the feedback to
            // this cycle's SYNC, not the previous one (a period less latency).
            self.collect_feedback(self.feedback_window);
        }
    }

    /// Takes one queued frame (no waiting) into the master, stamped `stamp_us`; a malformed one
    /// is counted and a transport failure raised (at `now_us`).
    fn receive_one(&mut self, stamp_us: u64, now_us: u64) -> Received {
        match self.transport.recv(Duration::ZERO) {
            Ok(Some(frame)) => {
                self.master.on_frame(stamp_us, &frame, &mut self.out);
                Received::Frame
            }
            Ok(None) => Received::Nothing,
            Err(crate::can::transport::TransportError::Malformed(_)) => {
                self.link_errors += 1;
                Received::Frame
            }
            Err(e) => {
                self.link_error(now_us, &e.to_string());
                Received::LinkError
            }
        }
    }

    fn send_out(&mut self) {
        let mut failed = None;
        for f in self.out.drain(..) {
            if let Err(e) = self.transport.send(&f) {
                failed = Some(e.to_string());
                break;
            }
        }
        self.out.clear();
        if failed.is_none()
            && let Err(e) = self.transport.flush()
        {
            failed = Some(e.to_string());
        }
        if let Some(e) = failed {
            let now = now_us(self.clock.as_ref());
            self.link_error(now, &e);
        }
    }

    fn link_error(&mut self, now_us: u64, e: &str) {
        self.link_errors += 1;
        let msg = format!("{}: {e}", self.transport.describe());
        let mut discard = Vec::new();
        self.master
            .raise(now_us, ErrorCode::CanLink, 0, msg, &mut discard);
        // Try once to get the safe set-points out; the nodes' own timeouts cover the rest.
        for f in &discard {
            if self.transport.send(f).is_err() {
                break;
            }
        }
        let _ = self.transport.flush();
    }
}

impl Plant for CanPlant {
    fn joints(&self) -> usize {
        usize::from(self.master.config().nodes)
    }

    fn advance(&mut self, _dt_s: f64) -> Result<(), PlantError> {
        // The bus keeps its own time (SYNC deadlines on the injected clock); dt is the loop's.
        self.cycle();
        Ok(())
    }

    fn read(&mut self) -> Result<Measurement, PlantError> {
        if self.master.measurement(&mut self.meas) {
            Ok(self.meas.clone())
        } else {
            Err(PlantError::Link("no feedback from every node yet".into()))
        }
    }

    fn write(&mut self, cmd: &PressureCommand) -> Result<(), PlantError> {
        super::check_command(cmd, self.joints())?;
        self.master.write_setpoints(&cmd.pressure_pa, &mut self.out);
        self.send_out();
        Ok(())
    }

    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        self.master.command_safe_state(state, &mut self.out);
        self.send_out();
        Ok(())
    }

    fn start_up(&mut self) -> Result<(), PlantError> {
        self.start(START_TIMEOUT)
    }
    fn health(&self) -> PlantHealth {
        PlantHealth {
            faults: self.master.faults().to_vec(),
        }
    }

    /// After a CAN fault: clears the latch and runs NMT start-up again (the only recovery); the
    /// last measurement stays readable meanwhile, and the nodes hold until they run again.
    /// Without a CAN fault (reset after an e-stop) the bus keeps running: the next `write`
    /// resumes tracking.
    fn reset(&mut self) -> Result<(), PlantError> {
        if self.master.phase() == Phase::Fault {
            self.master.reset();
            self.cycle();
        }
        Ok(())
    }
}

/// Which bus a CAN plant talks on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanLink {
    /// A SocketCAN interface (`can0`, `vcan0`).
    SocketCan(String),
    /// The loopback UDP tunnel with cannelloni framing: local port, remote port.
    Udp(u16, u16),
}

/// A `--plant` choice for CAN: `can:IFACE` or `can-udp:LOCAL_PORT:REMOTE_PORT`, each with an
/// optional `@RATE_HZ` (default 200); a rate whose worst-case bus load exceeds 80 % is refused.
#[derive(Debug, Clone, PartialEq)]
pub struct CanSpec {
    /// The bus.
    pub link: CanLink,
    /// Control (= SYNC) rate, Hz; the loop runs at it.
    pub rate_hz: f64,
}

impl std::fmt::Display for CanSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.link {
            CanLink::SocketCan(iface) => write!(f, "can:{iface}")?,
            CanLink::Udp(l, r) => write!(f, "can-udp:{l}:{r}")?,
        }
        if self.rate_hz != crate::can::DEFAULT_RATE_HZ {
            write!(f, "@{}", self.rate_hz)?;
        }
        Ok(())
    }
}

impl CanSpec {
    /// Parses `can:IFACE[@HZ]` or `can-udp:L:R[@HZ]`; `Ok(None)` for a name that is not CAN.
    pub fn parse(text: &str) -> Result<Option<Self>, String> {
        let (body, rate) = match text.split_once('@') {
            Some((b, r)) => {
                let hz: f64 = r
                    .parse()
                    .map_err(|_| format!("`{text}`: rate `{r}` is not a number of Hz"))?;
                if !(hz.is_finite() && hz >= 1.0) {
                    return Err(format!("`{text}`: rate must be ≥ 1 Hz"));
                }
                (b, hz)
            }
            None => (text, crate::can::DEFAULT_RATE_HZ),
        };
        let link = if let Some(ports) = body.strip_prefix("can-udp:") {
            let bad = || {
                format!("`{text}`: expected can-udp:LOCAL_PORT:REMOTE_PORT, e.g. can-udp:5000:5001")
            };
            let (l, r) = ports.split_once(':').ok_or_else(bad)?;
            CanLink::Udp(l.parse().map_err(|_| bad())?, r.parse().map_err(|_| bad())?)
        } else if let Some(iface) = body.strip_prefix("can:") {
            if iface.is_empty()
                || iface.len() > 15
                || !iface
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            {
                return Err(format!(
                    "`{text}`: expected can:IFACE with an interface name such as can0"
                ));
            }
            CanLink::SocketCan(iface.to_string())
        } else {
            return Ok(None);
        };
        Ok(Some(Self {
            link,
            rate_hz: rate,
        }))
    }

    /// The bus load of `nodes` nodes at this rate.
    pub fn bus_load(&self, nodes: usize) -> crate::can::busload::BusLoad {
        crate::can::busload::BusLoad::compute(
            self.rate_hz,
            nodes,
            crate::can::BITRATE,
            crate::can::canopen::HEARTBEAT_PERIOD_US as f64 * 1e-6,
        )
    }

    /// The master's settings for `cfg` at this rate.
    pub fn master_config(&self, cfg: &pneumarm::config::ArmConfig) -> MasterConfig {
        let mech_max = cfg.mechanical_rad().iter().fold(0.0f64, |a, &b| a.max(b));
        MasterConfig {
            p_max_pa: cfg.muscle.p_max_pa,
            safe_state: cfg.safety.safe_state,
            // A sensor can read a little past the stops; much further is a broken sensor.
            plausible_angle_max_rad: mech_max + 10f64.to_radians(),
            plausible_pressure_max_pa: (cfg.muscle.p_max_pa * 1.5).max(1e6),
            ..MasterConfig::new(cfg.n() as u8, self.rate_hz)
        }
    }

    /// Checks the bus load (refusing above 80 % with the arithmetic), opens the transport and
    /// returns the plant with the bus-load line for the start-up log. The NMT start-up (5 s at
    /// most) is the plant's [`Plant::start_up`], which the control thread runs right before its
    /// first cycle: the nodes see SYNCs and the master's heartbeat without a gap from then on.
    pub fn open(
        &self,
        cfg: &pneumarm::config::ArmConfig,
    ) -> Result<(CanPlant, String), PlantError> {
        let load = self.bus_load(cfg.n());
        load.check().map_err(PlantError::Refused)?;
        let transport: Box<dyn CanTransport> = match &self.link {
            CanLink::Udp(l, r) => Box::new(
                crate::can::udp::UdpTransport::loopback(*l, *r)
                    .map_err(|e| PlantError::Link(e.to_string()))?,
            ),
            #[cfg(target_os = "linux")]
            CanLink::SocketCan(iface) => Box::new(
                crate::can::socketcan::SocketCanTransport::open(
                    iface,
                    &crate::can::socketcan::MASTER_FILTERS,
                )
                .map_err(|e| PlantError::Link(e.to_string()))?,
            ),
            #[cfg(not(target_os = "linux"))]
            CanLink::SocketCan(_) => return Err(PlantError::Link("SocketCAN needs Linux".into())),
        };
        let plant = CanPlant::new(
            transport,
            Arc::new(crate::runtime::clock::MonotonicClock::new()),
            self.master_config(cfg),
        );
        Ok((plant, load.explain()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_can_specs_and_refuses_overload() {
        let s = CanSpec::parse("can-udp:5000:5001").unwrap().unwrap();
        assert_eq!(
            (s.link.clone(), s.rate_hz),
            (CanLink::Udp(5000, 5001), 200.0)
        );
        let s = CanSpec::parse("can:can0@250").unwrap().unwrap();
        assert_eq!(
            (s.link.clone(), s.rate_hz),
            (CanLink::SocketCan("can0".into()), 250.0)
        );
        assert_eq!(s.to_string(), "can:can0@250");
        assert_eq!(CanSpec::parse("sim").unwrap(), None);
        assert!(CanSpec::parse("can-udp:5000").is_err());
        assert!(CanSpec::parse("can:").is_err());
        assert!(CanSpec::parse("can:can0@fast").is_err());
        let cfg = pneumarm::config::ArmConfig::builtin().unwrap();
        let too_fast = CanSpec::parse("can-udp:1:2@1000").unwrap().unwrap();
        let Err(PlantError::Refused(msg)) = too_fast.open(&cfg).map(|_| ()) else {
            panic!("1 kHz must be refused")
        };
        assert!(msg.contains("refused") && msg.contains("1000 Hz"), "{msg}");
        assert!(
            CanSpec::parse("can-udp:1:2")
                .unwrap()
                .unwrap()
                .bus_load(6)
                .check()
                .is_ok()
        );
    }
}
