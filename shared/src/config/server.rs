//! `[server]`: who may talk to `pneumarm serve` and how much of it one peer may take.

use serde::{Deserialize, Serialize};

use super::ConfigError;

/// `[server]`: who may talk to `pneumarm serve` and how much of it one peer may take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Web origins (`scheme://host[:port]`) allowed to open `/foxglove` from a browser; the
    /// desktop apps send no `Origin` and are always let in.
    #[serde(default)]
    pub foxglove_origins: Vec<String>,
    /// Highest rate of each `/foxglove` channel, Hz (the loop's states are decimated to it).
    #[serde(default = "default_foxglove_rate_hz")]
    pub foxglove_rate_hz: f64,
    /// Host names (without port) accepted in the `Host` header besides the bound address,
    /// `localhost` and loopback addresses, e.g. the name a reverse proxy forwards.
    #[serde(default)]
    pub allowed_hosts: Vec<String>,
    /// Origins (`scheme://host[:port]`) allowed to write and open `/ws` besides the server's own.
    #[serde(default)]
    pub allowed_origins: Vec<String>,
    /// Open HTTP connections served normally; beyond it only stop and e-stop are answered.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
    /// Open WebSocket clients; a further upgrade is refused with 503.
    #[serde(default = "default_max_ws_clients")]
    pub max_ws_clients: usize,
    /// Commands one connection may send per second (stop and e-stop are never limited).
    #[serde(default = "default_commands_per_s")]
    pub commands_per_s: f64,
}

fn default_foxglove_rate_hz() -> f64 {
    60.0
}

fn default_max_connections() -> usize {
    512
}

fn default_max_ws_clients() -> usize {
    256
}

fn default_commands_per_s() -> f64 {
    100.0
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            foxglove_origins: Vec::new(),
            foxglove_rate_hz: default_foxglove_rate_hz(),
            allowed_hosts: Vec::new(),
            allowed_origins: Vec::new(),
            max_connections: default_max_connections(),
            max_ws_clients: default_max_ws_clients(),
            commands_per_s: default_commands_per_s(),
        }
    }
}

impl ServerConfig {
    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fox_hz = self.foxglove_rate_hz;
        if !(fox_hz.is_finite() && fox_hz > 0.0 && fox_hz <= 1000.0) {
            return Err(ConfigError::invalid(
                "server.foxglove_rate_hz",
                fox_hz,
                "must be in (0, 1000]",
            ));
        }
        for (i, o) in self.foxglove_origins.iter().enumerate() {
            if !(o.starts_with("http://") || o.starts_with("https://")) || o.ends_with('/') {
                return Err(ConfigError::invalid(
                    format!("server.foxglove_origins[{}]", i + 1),
                    o,
                    "must be an origin: http(s)://host[:port], no path",
                ));
            }
        }
        if !(1..=65_536).contains(&self.max_connections) {
            return Err(ConfigError::invalid(
                "server.max_connections",
                self.max_connections,
                "must be in 1..=65536",
            ));
        }
        if !(1..=self.max_connections).contains(&self.max_ws_clients) {
            return Err(ConfigError::invalid(
                "server.max_ws_clients",
                self.max_ws_clients,
                "must be in 1..=server.max_connections",
            ));
        }
        let rate = self.commands_per_s;
        if !(rate.is_finite() && (1.0..=10_000.0).contains(&rate)) {
            return Err(ConfigError::invalid(
                "server.commands_per_s",
                rate,
                "must be in 1..=10000",
            ));
        }
        for (i, h) in self.allowed_hosts.iter().enumerate() {
            let ok = !h.is_empty()
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | ':' | '[' | ']'));
            if !ok {
                return Err(ConfigError::invalid(
                    format!("server.allowed_hosts[{}]", i + 1),
                    h,
                    "must be a host name or address without port, scheme or path",
                ));
            }
        }
        for (i, o) in self.allowed_origins.iter().enumerate() {
            let rest = o
                .strip_prefix("http://")
                .or_else(|| o.strip_prefix("https://"));
            if !rest.is_some_and(|r| !r.is_empty() && !r.contains('/')) {
                return Err(ConfigError::invalid(
                    format!("server.allowed_origins[{}]", i + 1),
                    o,
                    "must be scheme://host[:port] with scheme http or https and no path",
                ));
            }
        }
        Ok(())
    }
}
