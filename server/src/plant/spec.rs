//! `--plant` selection: the one place that parses a plant name and opens the backend. The CAN
//! backends (`can:IFACE`, `can-udp:L:R`) plug in here as more variants.

use std::fmt;
use std::str::FromStr;

use pneumarm::config::ArmConfig;

use super::sim::SimPlant;
use super::{IdealPlant, Plant, PlantError};

/// Which plant backend to run.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum PlantSpec {
    /// The simulated arm (`pneumarm::sim`), the default.
    #[default]
    Sim,
    /// The ideal first-order stand-in (no gravity, no delay): for tests of the runtime.
    Ideal,
}

impl FromStr for PlantSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sim" => Ok(Self::Sim),
            "ideal" => Ok(Self::Ideal),
            other => Err(format!("unknown plant `{other}`: use `sim` or `ideal`")),
        }
    }
}

impl fmt::Display for PlantSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim => write!(f, "sim"),
            Self::Ideal => write!(f, "ideal"),
        }
    }
}

impl PlantSpec {
    /// Opens the backend for `cfg`; `seed` seeds a simulator's noise.
    pub fn open(&self, cfg: &ArmConfig, seed: u64) -> Result<Box<dyn Plant>, PlantError> {
        Ok(match self {
            Self::Sim => Box::new(SimPlant::new(cfg, seed)?),
            Self::Ideal => Box::new(IdealPlant::new(cfg.n())),
        })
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
    }
}
