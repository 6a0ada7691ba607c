//! `[zenoh]`: live publishing and the control plane.

use super::bounds;
use super::zenoh_security::{self, ControlAccess, ZenohAuth, ZenohRoles, ZenohTls};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    /// Embedded peer: no router needed (default).
    #[default]
    Peer,
    /// Client of a router named in `connect`.
    Client,
}

/// Deepest live queue per stream, messages.
pub const MAX_LIVE_QUEUE_DEPTH: usize = 4096;
/// Most endpoints in `listen` or `connect`.
pub const MAX_ENDPOINTS: usize = 16;

/// `[zenoh]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// Publish live and serve control; `false` records only.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Session mode.
    #[serde(default)]
    pub mode: ZenohMode,
    /// Endpoints to listen on, `tcp/HOST:PORT` (`tls/HOST:PORT` with `[zenoh.tls]`; at most 16), e.g. `tcp/127.0.0.1:7447`.
    #[serde(default = "default_listen")]
    pub listen: Vec<String>,
    /// Endpoints to connect to, `tcp/HOST:PORT` or `tls/HOST:PORT` (at most 16).
    #[serde(default)]
    pub connect: Vec<String>,
    /// Multicast scouting (off by default: clients connect to `listen`).
    #[serde(default)]
    pub multicast_scouting: bool,
    /// Live messages queued per stream before the oldest is dropped (1 to 4096).
    #[serde(default = "default_live_queue")]
    pub live_queue_depth: usize,
    /// Who may use the control plane: `open` (anyone reaching the session; loopback or
    /// authenticating peers only) or `authorised` (`roles.operators` only).
    #[serde(default)]
    pub control: ControlAccess,
    /// `[zenoh.auth]`: user/password authentication.
    #[serde(default)]
    pub auth: ZenohAuth,
    /// `[zenoh.tls]`: TLS links with certificates.
    #[serde(default)]
    pub tls: Option<ZenohTls>,
    /// `[zenoh.roles]`: operators and viewers.
    #[serde(default)]
    pub roles: ZenohRoles,
    /// Control requests per second per verb once its burst is spent (0.1 to 1000; hold,
    /// e-stop and abort are never limited).
    #[serde(default = "zenoh_security::default_rate")]
    pub control_rate_per_s: f64,
    /// Control requests each verb takes at once before the rate applies (1 to 1000).
    #[serde(default = "zenoh_security::default_burst")]
    pub control_burst: u32,
}

fn default_true() -> bool {
    true
}
fn default_listen() -> Vec<String> {
    vec!["tcp/127.0.0.1:7447".into()]
}
fn default_live_queue() -> usize {
    8
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: ZenohMode::Peer,
            listen: default_listen(),
            connect: Vec::new(),
            multicast_scouting: false,
            live_queue_depth: default_live_queue(),
            control: ControlAccess::Open,
            auth: ZenohAuth::default(),
            tls: None,
            roles: ZenohRoles::default(),
            control_rate_per_s: zenoh_security::default_rate(),
            control_burst: zenoh_security::default_burst(),
        }
    }
}

impl ZenohConfig {
    /// Checks the endpoints and the queue depth.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int(
            "zenoh.live_queue_depth",
            self.live_queue_depth,
            1,
            MAX_LIVE_QUEUE_DEPTH,
        )?;
        for (key, list) in [
            ("zenoh.listen", &self.listen),
            ("zenoh.connect", &self.connect),
        ] {
            bounds::int(key, list.len(), 0, MAX_ENDPOINTS)?;
            for (i, e) in list.iter().enumerate() {
                check_endpoint(e).map_err(|r| ConfigError::new(format!("{key}[{i}]"), r))?;
            }
        }
        self.validate_security()?;
        let want = if self.tls.is_some() { "tls" } else { "tcp" };
        for (key, list) in [
            ("zenoh.listen", &self.listen),
            ("zenoh.connect", &self.connect),
        ] {
            for (i, e) in list.iter().enumerate() {
                if !e.starts_with(&format!("{want}/")) {
                    let why = if want == "tls" {
                        "[zenoh.tls] is set, so endpoints are tls/HOST:PORT"
                    } else {
                        "tls/ endpoints need [zenoh.tls] (ca, cert, key)"
                    };
                    return Err(ConfigError::new(
                        format!("{key}[{i}]"),
                        format!("`{}`: {why}", e.escape_debug()),
                    ));
                }
            }
        }
        if self.enabled && self.mode == ZenohMode::Client && self.connect.is_empty() {
            return Err(ConfigError::new(
                "zenoh.connect",
                "client mode needs at least one endpoint",
            ));
        }
        Ok(())
    }

    /// The `listen` endpoints that are reachable from other machines (not loopback):
    /// with `control = "open"` and no authentication, control is refused on these.
    pub fn non_loopback_listen(&self) -> Vec<&str> {
        self.listen
            .iter()
            .filter(|e| !is_loopback_endpoint(e))
            .map(String::as_str)
            .collect()
    }

    /// The `connect` endpoints that leave this machine.
    pub fn non_loopback_connect(&self) -> Vec<&str> {
        self.connect
            .iter()
            .filter(|e| !is_loopback_endpoint(e))
            .map(String::as_str)
            .collect()
    }
}

/// Splits `tcp/HOST:PORT` into its host and port.
fn split_tcp(endpoint: &str) -> Result<(&str, u16), String> {
    let shown = endpoint.escape_debug();
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return Err(format!(
            "`{shown}` is not an endpoint; write tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447"
        ));
    };
    if proto != "tcp" && proto != "tls" {
        return Err(format!(
            "`{shown}`: only tcp/HOST:PORT and tls/HOST:PORT endpoints are supported, not `{}`",
            proto.escape_debug()
        ));
    }
    let rest = rest.split(['?', '#']).next().unwrap_or(rest);
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err(format!("`{shown}` has no port; write tcp/HOST:PORT"));
    };
    let port: u16 = port.parse().map_err(|_| {
        format!(
            "`{shown}`: port `{}` is not 0 to 65535",
            port.escape_debug()
        )
    })?;
    let host_ok = if let Some(v6) = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        v6.parse::<std::net::Ipv6Addr>().is_ok()
    } else {
        !host.is_empty()
            && host.len() <= 253
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.'))
    };
    if !host_ok {
        return Err(format!(
            "`{shown}`: `{}` is not a host name or IP address",
            host.escape_debug()
        ));
    }
    Ok((host, port))
}

/// Checks that `endpoint` is `tcp/HOST:PORT` or `tls/HOST:PORT` with a host name or IP address and a port.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    split_tcp(endpoint).map(|_| ())
}

/// Whether `endpoint` only listens on the loopback interface.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    match split_tcp(endpoint) {
        Ok((host, _)) => {
            let h = host.trim_start_matches('[').trim_end_matches(']');
            h.eq_ignore_ascii_case("localhost")
                || h.parse::<std::net::IpAddr>()
                    .is_ok_and(|ip| ip.is_loopback())
        }
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_tcp_host_port() {
        for ok in [
            "tcp/127.0.0.1:7447",
            "tcp/localhost:0",
            "tcp/[::1]:7447",
            "tcp/0.0.0.0:7447",
            "tcp/rig-1.lab:7447",
        ] {
            assert!(check_endpoint(ok).is_ok(), "{ok}");
        }
        for bad in [
            "not-an-endpoint",
            "udp/127.0.0.1:7447",
            "tcp/127.0.0.1",
            "tcp/127.0.0.1:99999",
            "tcp/:7447",
            "tcp/a b:1",
        ] {
            let e = check_endpoint(bad).unwrap_err();
            assert!(e.contains(bad.split(' ').next().unwrap_or(bad)), "{e}");
        }
    }

    #[test]
    fn loopback_is_told_apart() {
        assert!(is_loopback_endpoint("tcp/127.0.0.1:7447"));
        assert!(is_loopback_endpoint("tcp/[::1]:7447"));
        assert!(is_loopback_endpoint("tcp/localhost:7447"));
        assert!(!is_loopback_endpoint("tcp/0.0.0.0:7447"));
        assert!(!is_loopback_endpoint("tcp/192.0.2.1:7447"));
    }
}
