//! `--plant` selection: the one place that parses a plant name and opens the backend. The CAN
//! backends (`can:IFACE`, `can-udp:L:R`) plug in here as more variants.

use std::fmt;
use std::str::FromStr;

use pneumarm::config::ArmConfig;

use super::can::CanSpec;
use super::sim::SimPlant;
use super::{IdealPlant, Plant, PlantError};

/// [`PlantSpec::io_latency_periods`] of a CAN plant.
pub const CAN_LATENCY_PERIODS: f64 = 1.5;

/// Which plant backend to run.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum PlantSpec {
    /// The simulated arm (`pneumarm::sim`), the default.
    #[default]
    Sim,
    /// The ideal first-order stand-in (no gravity, no delay): for tests of the runtime.
    Ideal,
    /// A CAN bus, `can:IFACE` (SocketCAN) or `can-udp:LOCAL_PORT:REMOTE_PORT` (loopback tunnel),
    /// optionally `@RATE_HZ` (default 200); the control loop runs at the bus rate.
    Can(CanSpec),
}

impl FromStr for PlantSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(can) = CanSpec::parse(s)? {
            return Ok(Self::Can(can));
        }
        match s {
            "sim" => Ok(Self::Sim),
            "ideal" => Ok(Self::Ideal),
            other => Err(format!(
                "unknown plant `{other}`: use `sim`, `ideal`, `can:IFACE` or `can-udp:LOCAL_PORT:REMOTE_PORT`"
            )),
        }
    }
}

impl fmt::Display for PlantSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim => write!(f, "sim"),
            Self::Ideal => write!(f, "ideal"),
            Self::Can(c) => write!(f, "{c}"),
        }
    }
}

impl PlantSpec {
    /// Whether the model-based controllers of `pneumarm::control` drive this plant: the simulated
    /// arm and a CAN arm (real muscles behind the nodes); the ideal plant, which has no muscle
    /// model, gets the PI stand-ins.
    pub fn model_controllers(&self) -> bool {
        matches!(self, Self::Sim | Self::Can(_))
    }

    /// Opens the backend for `cfg`; `seed` seeds a simulator's noise.
    pub fn open(&self, cfg: &ArmConfig, seed: u64) -> Result<Box<dyn Plant>, PlantError> {
        Ok(match self {
            Self::Sim => Box::new(SimPlant::new(cfg, seed)?),
            Self::Ideal => Box::new(IdealPlant::new(cfg.n())),
            Self::Can(c) => Box::new(c.open(cfg)?.0),
        })
    }

    /// The control rate this plant imposes (a CAN bus runs the loop at its cycle), Hz.
    pub fn loop_rate_hz(&self) -> Option<f64> {
        match self {
            Self::Can(c) => Some(c.rate_hz),
            _ => None,
        }
    }

    /// The input/output latency this plant imposes, loop periods (`control.io_latency_periods`):
    /// a CAN node samples its sensors on a SYNC, the master takes them in within the same cycle
    /// (the synchronous window) and the set-point it writes then is applied on the next SYNC
    /// (1 + ½ for the hold).
    pub fn io_latency_periods(&self) -> Option<f64> {
        match self {
            Self::Can(_) => Some(CAN_LATENCY_PERIODS),
            _ => None,
        }
    }

    /// For a CAN plant, the bus-load arithmetic at its rate (printed at start).
    pub fn bus_load(&self, nodes: usize) -> Option<String> {
        match self {
            Self::Can(c) => Some(c.bus_load(nodes).explain()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_known_plants_only() {
        assert_eq!("sim".parse::<PlantSpec>(), Ok(PlantSpec::Sim));
        assert_eq!("ideal".parse::<PlantSpec>(), Ok(PlantSpec::Ideal));
        assert!("simulator".parse::<PlantSpec>().is_err());
        assert_eq!(PlantSpec::Sim.to_string(), "sim");
        let can = "can-udp:5000:5001".parse::<PlantSpec>().unwrap();
        assert_eq!(
            (can.to_string(), can.loop_rate_hz()),
            ("can-udp:5000:5001".into(), Some(200.0))
        );
        assert!(can.bus_load(6).unwrap().contains("33.4 % worst case"));
        assert!("can-udp:5000".parse::<PlantSpec>().is_err());
    }
}
