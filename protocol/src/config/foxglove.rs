//! `[foxglove]`: the live view in Foxglove (a Foxglove WebSocket server), off by default.

use super::bounds;
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Deepest per-viewer queue, messages.
pub const MAX_QUEUE_DEPTH: usize = 4096;

/// `[foxglove]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveConfig {
    /// Where to serve the Foxglove WebSocket protocol, `HOST:PORT` (e.g.
    /// `127.0.0.1:8765`; port 0 for any free one); absent = no live view.
    #[serde(default)]
    pub listen: Option<String>,
    /// Messages queued per viewer before the oldest is dropped (1 to 4096).
    #[serde(default = "default_queue_depth")]
    pub queue_depth: usize,
}

fn default_queue_depth() -> usize {
    256
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        Self {
            listen: None,
            queue_depth: default_queue_depth(),
        }
    }
}

impl FoxgloveConfig {
    /// Checks the address and the queue depth.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int("foxglove.queue_depth", self.queue_depth, 1, MAX_QUEUE_DEPTH)?;
        if let Some(l) = &self.listen {
            check_host_port(l).map_err(|r| ConfigError::new("foxglove.listen", r))?;
        }
        Ok(())
    }
}

/// Checks `HOST:PORT` (an IP address, `[IPv6]`, or a host name, and a port).
pub fn check_host_port(s: &str) -> Result<(), String> {
    let shown = s.escape_debug();
    let Some((host, port)) = s.rsplit_once(':') else {
        return Err(format!("`{shown}` is not HOST:PORT, e.g. 127.0.0.1:8765"));
    };
    port.parse::<u16>().map_err(|_| {
        format!(
            "`{shown}`: port `{}` is not 0 to 65535",
            port.escape_debug()
        )
    })?;
    let ok = if let Some(v6) = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        v6.parse::<std::net::Ipv6Addr>().is_ok()
    } else {
        !host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.'))
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "`{shown}`: `{}` is not a host",
            host.escape_debug()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_host_port() {
        assert!(check_host_port("127.0.0.1:8765").is_ok());
        assert!(check_host_port("[::1]:0").is_ok());
        assert!(check_host_port("localhost:8765").is_ok());
        assert!(check_host_port("8765").is_err());
        assert!(check_host_port("ws://127.0.0.1:8765").is_err());
        assert!(check_host_port("127.0.0.1:70000").is_err());
    }
}
