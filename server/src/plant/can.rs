//! [`CanPlant`]: the arm behind a CAN bus. Each cycle `advance` takes in what arrived (TPDO1
//! feedback, heartbeats, EMCY, error frames), lets the [`Master`] run its timers (SYNC, master
//! heartbeat, supervision) and sends what it queued; `write` sends RPDO1 set-points that the
//! nodes apply at the next SYNC. Faults surface through `health`, latched until `reset`.

use std::time::Duration;

use pneumarm::config::SafeState;
use pneumarm::plant::{Measurement, PlantHealth, PressureCommand};
use pneumarm::protocol::Fault;

use super::{Plant, PlantError};
use crate::can::Clock;
use crate::can::canopen::master::{Master, MasterConfig, Phase, codes};
use crate::can::frame::CanFrame;
use crate::can::transport::CanTransport;

/// Frames taken from the transport per `advance` at most (a babbling bus cannot stall the loop).
const MAX_RX_PER_CYCLE: usize = 256;

/// The CAN plant.
pub struct CanPlant {
    transport: Box<dyn CanTransport>,
    clock: Box<dyn Clock>,
    master: Master,
    out: Vec<CanFrame>,
    meas: Measurement,
    link_errors: u64,
    last_drain_us: u64,
}

impl CanPlant {
    /// A plant on `transport`; call [`CanPlant::start`] (or let the first cycles do it).
    pub fn new(transport: Box<dyn CanTransport>, clock: Box<dyn Clock>, cfg: MasterConfig) -> Self {
        Self {
            transport,
            clock,
            master: Master::new(cfg),
            out: Vec::with_capacity(64),
            meas: Measurement::default(),
            link_errors: 0,
            last_drain_us: 0,
        }
    }

    /// Runs NMT start-up and the first SYNC cycles until every node has sent feedback, polling
    /// at the SYNC period; fails with the fault if start-up does not finish within `timeout`.
    pub fn start(&mut self, timeout: Duration) -> Result<(), PlantError> {
        let t0 = self.clock.now_us();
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
            if self.clock.now_us() - t0 > timeout.as_micros() as u64 {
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

    /// Clears latched faults and runs NMT start-up again (the only recovery).
    pub fn reset(&mut self) {
        self.master.reset();
    }

    fn cycle(&mut self) {
        let now = self.clock.now_us();
        // Frames drained now arrived at some time since the last drain: stamp them with the
        // earliest, so that a timeout never runs late by the up-to-one-cycle wait in the queue
        // (a lost heartbeat is then declared 3 periods after the last one, give or take a
        // cycle, and the safe state follows within 3 periods plus one cycle).
        let stamp = self
            .last_drain_us
            .max(now.saturating_sub(self.master.config().sync_period_us));
        self.last_drain_us = now;
        for _ in 0..MAX_RX_PER_CYCLE {
            match self.transport.recv(Duration::ZERO) {
                Ok(Some(frame)) => self.master.on_frame(stamp, &frame, &mut self.out),
                Ok(None) => break,
                Err(crate::can::transport::TransportError::Malformed(_)) => self.link_errors += 1,
                Err(e) => {
                    self.link_error(now, &e.to_string());
                    break;
                }
            }
        }
        self.master.poll(self.clock.now_us(), &mut self.out);
        self.send_out();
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
            let now = self.clock.now_us();
            self.link_error(now, &e);
        }
    }

    fn link_error(&mut self, now_us: u64, e: &str) {
        self.link_errors += 1;
        let msg = format!("{}: {e}", self.transport.describe());
        let mut discard = Vec::new();
        self.master.raise(now_us, codes::LINK, 0, msg, &mut discard);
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
        if cmd.pressure_pa.len() != self.joints() {
            return Err(PlantError::BadCommand(format!(
                "{} pressure pairs for {} joints",
                cmd.pressure_pa.len(),
                self.joints()
            )));
        }
        if cmd.pressure_pa.iter().flatten().any(|p| !p.is_finite()) {
            return Err(PlantError::BadCommand("non-finite pressure".into()));
        }
        self.master.write_setpoints(&cmd.pressure_pa, &mut self.out);
        self.send_out();
        Ok(())
    }

    fn safe_state(&mut self, state: SafeState) -> Result<(), PlantError> {
        self.master.command_safe_state(state, &mut self.out);
        self.send_out();
        Ok(())
    }

    fn health(&self) -> PlantHealth {
        PlantHealth {
            faults: self.master.faults().to_vec(),
        }
    }
}

/// The faults of a plant as one line, for logs.
pub fn describe_faults(faults: &[Fault]) -> String {
    faults
        .iter()
        .map(|f| format!("{}: {}", f.code, f.message))
        .collect::<Vec<_>>()
        .join("; ")
}
