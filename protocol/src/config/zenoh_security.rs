//! `[zenoh]`'s control-plane security: who may control the rig (`control`), how peers
//! authenticate (`[zenoh.auth]` user/password, `[zenoh.tls]` certificates), which of
//! them are operators or viewers (`[zenoh.roles]`), and the control rate limit.
//!
//! These are only the keys and their checks (no I/O); the daemon turns them into Zenoh's
//! own `transport.auth.usrpwd`, `transport.link.tls` and `access_control` settings.

use super::bounds;
use super::zenoh::ZenohConfig;
use super::ConfigError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Who may use the control plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlAccess {
    /// Any peer that reaches the session may control the rig; served only while every
    /// `listen` endpoint is loopback or peers must authenticate (default: `configs/sim.toml`).
    #[default]
    Open,
    /// Only `roles.operators` may query control keys; needs `[zenoh.auth] users_file` or
    /// `[zenoh.tls]` with client certificates, else control is refused (live data only).
    #[serde(alias = "authorized")]
    Authorised,
    /// The daemon is a client of `zenohd` routers (`mode = "client"`, `connect`, no
    /// `listen`), logs in to them with `[zenoh.auth] user`, and the routers decide who
    /// may control: their `access_control` comes from `vinescan router-config`. Behind a
    /// router the daemon sees only the router, never the client behind it, so it could
    /// not tell an operator from a viewer itself.
    Router,
}

/// Longest path in `[zenoh.auth]` or `[zenoh.tls]`, bytes.
pub const MAX_PATH_BYTES: usize = 4096;
/// Longest user name or certificate common name, bytes.
pub const MAX_NAME_BYTES: usize = 128;
/// Longest password, bytes.
pub const MAX_PASSWORD_BYTES: usize = 1024;
/// Most names in `roles.operators` or `roles.viewers`.
pub const MAX_ROLE_NAMES: usize = 256;
/// Fastest control rate, requests per second per verb.
pub const MAX_CONTROL_RATE_PER_S: f64 = 1000.0;
/// Largest control burst, requests per verb.
pub const MAX_CONTROL_BURST: u32 = 1000;

/// `[zenoh.auth]`: user/password authentication (Zenoh's `transport.auth.usrpwd`).
/// Its `Debug` shows `password` as `<redacted>`.
#[derive(Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohAuth {
    /// File of `user:password` lines: the peers this session accepts. Keep it 0600.
    #[serde(default)]
    pub users_file: Option<PathBuf>,
    /// This session's own user name when it connects out (to a router or another daemon).
    #[serde(default)]
    pub user: Option<String>,
    /// This session's own password, inline (never logged or recorded: the recorded
    /// config shows `<redacted>`); prefer `password_file`.
    #[serde(default)]
    pub password: Option<String>,
    /// A file whose first line is this session's own password.
    #[serde(default)]
    pub password_file: Option<PathBuf>,
}

impl std::fmt::Debug for ZenohAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohAuth")
            .field("users_file", &self.users_file)
            .field("user", &self.user)
            .field("password", &self.password.as_ref().map(|_| "<redacted>"))
            .field("password_file", &self.password_file)
            .finish()
    }
}

/// `[zenoh.tls]`: TLS links (Zenoh's `transport.link.tls`); endpoints are `tls/HOST:PORT`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohTls {
    /// The CA certificate (PEM) that signed the peers' certificates.
    pub ca: PathBuf,
    /// This session's certificate (PEM), for listening and connecting.
    pub cert: PathBuf,
    /// This session's private key (PEM).
    pub key: PathBuf,
    /// Require client certificates signed by `ca` (mutual TLS; default true). Their
    /// common names are what `roles` name.
    #[serde(default = "default_true")]
    pub require_client_certs: bool,
}

/// `[zenoh.roles]`: user names (from `[zenoh.auth]`) or certificate common names (from
/// `[zenoh.tls]`) by what they may do.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohRoles {
    /// May query every key of the rig, control included.
    #[serde(default)]
    pub operators: Vec<String>,
    /// May subscribe to live data and query schemas, the catalog and `tf_static`; never
    /// `vinescan/<rig>/control/**`.
    #[serde(default)]
    pub viewers: Vec<String>,
}

pub(super) fn default_rate() -> f64 {
    5.0
}
pub(super) fn default_burst() -> u32 {
    10
}

fn default_true() -> bool {
    true
}

fn check_path(key: &str, p: &std::path::Path) -> Result<(), ConfigError> {
    let n = p.as_os_str().len();
    if n == 0 {
        return Err(ConfigError::new(key, "is empty; give a file path"));
    }
    bounds::int(key, n, 1, MAX_PATH_BYTES).map(|_| ())
}

/// Checks a user or certificate common name: 1 to 128 printable characters, no `:`.
pub fn check_name(key: &str, name: &str) -> Result<(), ConfigError> {
    if name.is_empty() || name.len() > MAX_NAME_BYTES {
        return Err(ConfigError::new(
            key,
            format!(
                "`{}` must be 1 to {MAX_NAME_BYTES} bytes long",
                name.escape_debug()
            ),
        ));
    }
    if name.chars().any(|c| c.is_control() || c == ':') {
        return Err(ConfigError::new(
            key,
            format!(
                "`{}` may not contain `:` or control characters",
                name.escape_debug()
            ),
        ));
    }
    Ok(())
}

impl ZenohConfig {
    /// Checks the security keys (bounds, pairs that go together), naming the key.
    pub fn validate_security(&self) -> Result<(), ConfigError> {
        bounds::float(
            "zenoh.control_rate_per_s",
            self.control_rate_per_s,
            bounds::FloatRange::closed(0.1, MAX_CONTROL_RATE_PER_S, "per second"),
        )?;
        bounds::int(
            "zenoh.control_burst",
            self.control_burst,
            1,
            MAX_CONTROL_BURST,
        )?;
        let a = &self.auth;
        if let Some(p) = &a.users_file {
            check_path("zenoh.auth.users_file", p)?;
        }
        if let Some(p) = &a.password_file {
            check_path("zenoh.auth.password_file", p)?;
        }
        if let Some(u) = &a.user {
            check_name("zenoh.auth.user", u)?;
        }
        if let Some(p) = &a.password {
            // Never echo the password itself.
            if p.is_empty() || p.len() > MAX_PASSWORD_BYTES {
                return Err(ConfigError::new(
                    "zenoh.auth.password",
                    format!("must be 1 to {MAX_PASSWORD_BYTES} bytes long"),
                ));
            }
        }
        if a.password.is_some() && a.password_file.is_some() {
            return Err(ConfigError::new(
                "zenoh.auth.password",
                "give either password or password_file, not both",
            ));
        }
        let has_password = a.password.is_some() || a.password_file.is_some();
        if a.user.is_some() != has_password {
            return Err(ConfigError::new(
                "zenoh.auth.user",
                "user and password (or password_file) go together: give both or neither",
            ));
        }
        if let Some(t) = &self.tls {
            check_path("zenoh.tls.ca", &t.ca)?;
            check_path("zenoh.tls.cert", &t.cert)?;
            check_path("zenoh.tls.key", &t.key)?;
        }
        for (key, list) in [
            ("zenoh.roles.operators", &self.roles.operators),
            ("zenoh.roles.viewers", &self.roles.viewers),
        ] {
            bounds::int(key, list.len(), 0, MAX_ROLE_NAMES)?;
            for (i, n) in list.iter().enumerate() {
                check_name(&format!("{key}[{i}]"), n)?;
            }
        }
        if let Some(n) = self
            .roles
            .viewers
            .iter()
            .find(|v| self.roles.operators.contains(v))
        {
            return Err(ConfigError::new(
                "zenoh.roles.viewers",
                format!(
                    "`{}` is also an operator; name each peer in one role",
                    n.escape_debug()
                ),
            ));
        }
        Ok(())
    }

    /// Whether peers must prove who they are: a users file, or TLS with client
    /// certificates.
    pub fn peers_authenticate(&self) -> bool {
        self.auth.users_file.is_some() || self.tls.as_ref().is_some_and(|t| t.require_client_certs)
    }

    /// Why control must not be served with these keys and `non_loopback` listen
    /// endpoints, in one line; `None` when it may be served.
    pub fn control_refusal(&self, non_loopback: &[&str]) -> Option<String> {
        match self.control {
            ControlAccess::Open => {
                let remote = self.non_loopback_connect();
                if !remote.is_empty() {
                    Some(format!(
                        "control refused: zenoh.control = \"open\" while connecting beyond this machine ({}): whoever reaches that router or peer could control the rig; use control = \"router\" behind a router, or \"authorised\"; serving live data only",
                        remote.join(", ")
                    ))
                } else if non_loopback.is_empty() || self.peers_authenticate() {
                    None
                } else {
                    Some(format!(
                        "control refused: zenoh.control = \"open\" while listening beyond this machine ({}) with no [zenoh.auth] users_file or [zenoh.tls] client certificates; serving live data only",
                        non_loopback.join(", ")
                    ))
                }
            }
            ControlAccess::Router => {
                if self.mode != super::zenoh::ZenohMode::Client {
                    Some("control refused: zenoh.control = \"router\" needs mode = \"client\" (a peer is reachable by other peers directly, past the router); serving live data only".into())
                } else if !self.listen.is_empty() {
                    Some(format!(
                        "control refused: zenoh.control = \"router\" with zenoh.listen ({}): only the router may reach the daemon; remove listen; serving live data only",
                        self.listen.join(", ")
                    ))
                } else if self.auth.user.is_none() && self.tls.is_none() {
                    Some("control refused: zenoh.control = \"router\" needs [zenoh.auth] user and password (or [zenoh.tls]) so that the router knows this daemon; serving live data only".into())
                } else {
                    None
                }
            }
            ControlAccess::Authorised => {
                if !self.peers_authenticate() {
                    Some("control refused: zenoh.control = \"authorised\" needs [zenoh.auth] users_file or [zenoh.tls] with require_client_certs, and [zenoh.roles] operators; serving live data only".into())
                } else if self.roles.operators.is_empty() {
                    Some("control refused: zenoh.control = \"authorised\" but [zenoh.roles] names no operators; serving live data only".into())
                } else {
                    None
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secured() -> ZenohConfig {
        ZenohConfig {
            control: ControlAccess::Authorised,
            auth: ZenohAuth {
                users_file: Some("users.txt".into()),
                ..Default::default()
            },
            roles: ZenohRoles {
                operators: vec!["op".into()],
                viewers: vec!["view".into()],
            },
            ..Default::default()
        }
    }

    #[test]
    fn bad_keys_are_named() {
        type Change = Box<dyn Fn(&mut ZenohConfig)>;
        let cases: Vec<(Change, &str)> = vec![
            (
                Box::new(|s| s.control_rate_per_s = 0.0),
                "zenoh.control_rate_per_s",
            ),
            (
                Box::new(|s| s.control_rate_per_s = f64::NAN),
                "zenoh.control_rate_per_s",
            ),
            (Box::new(|s| s.control_burst = 0), "zenoh.control_burst"),
            (
                Box::new(|s| s.control_burst = 1_000_000),
                "zenoh.control_burst",
            ),
            (
                Box::new(|s| s.auth.user = Some("a".into())),
                "zenoh.auth.user",
            ),
            (
                Box::new(|s| s.auth.user = Some("a:b".into())),
                "zenoh.auth.user",
            ),
            (
                Box::new(|s| s.auth.users_file = Some("".into())),
                "zenoh.auth.users_file",
            ),
            (
                Box::new(|s| s.roles.viewers.push("op".into())),
                "zenoh.roles.viewers",
            ),
            (
                Box::new(|s| s.roles.operators.push(String::new())),
                "zenoh.roles.operators[1]",
            ),
            (
                Box::new(|s| s.roles.operators = vec!["x".into(); MAX_ROLE_NAMES + 1]),
                "zenoh.roles.operators",
            ),
        ];
        for (change, key) in cases {
            let mut s = secured();
            change(&mut s);
            let e = s.validate_security().unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
        assert!(secured().validate_security().is_ok());
    }

    #[test]
    fn a_password_is_never_echoed() {
        let mut s = secured();
        s.auth.user = Some("rig".into());
        s.auth.password = Some("x".repeat(MAX_PASSWORD_BYTES + 1));
        let e = s.validate_security().unwrap_err();
        assert_eq!(e.key, "zenoh.auth.password");
        assert!(!e.to_string().contains("xxxx"), "{e}");
        assert!(
            !format!("{s:?}").contains("xxxx"),
            "Debug redacts the password"
        );
    }

    #[test]
    fn control_is_refused_unless_safe() {
        let open = ZenohConfig::default();
        assert!(open.control_refusal(&[]).is_none());
        let r = open.control_refusal(&["tcp/0.0.0.0:7447"]).unwrap();
        assert!(
            r.contains("tcp/0.0.0.0:7447") && r.contains("live data only"),
            "{r}"
        );
        let mut s = secured();
        assert!(s.control_refusal(&["tcp/0.0.0.0:7447"]).is_none());
        s.roles.operators.clear();
        assert!(s.control_refusal(&[]).unwrap().contains("no operators"));
        let lab = ZenohConfig {
            control: ControlAccess::Authorised,
            ..Default::default()
        };
        assert!(lab.control_refusal(&[]).unwrap().contains("users_file"));
        // Open control while connecting out to another machine: whoever reaches that
        // router could control the rig.
        let out = ZenohConfig {
            mode: super::super::zenoh::ZenohMode::Client,
            listen: vec![],
            connect: vec!["tcp/10.0.0.5:7447".into()],
            ..Default::default()
        };
        let r = out.control_refusal(&[]).unwrap();
        assert!(r.contains("10.0.0.5") && r.contains("\"router\""), "{r}");
    }

    #[test]
    fn router_control_needs_a_listening_nowhere_client_that_logs_in() {
        let mut r = ZenohConfig {
            control: ControlAccess::Router,
            mode: super::super::zenoh::ZenohMode::Client,
            listen: vec![],
            connect: vec!["tcp/10.0.0.5:7447".into()],
            auth: ZenohAuth {
                user: Some("rig-a".into()),
                password: Some("pw".into()),
                ..Default::default()
            },
            ..Default::default()
        };
        assert_eq!(r.control_refusal(&[]), None);
        r.listen = vec!["tcp/127.0.0.1:7447".into()];
        assert!(r.control_refusal(&[]).unwrap().contains("remove listen"));
        r.listen.clear();
        r.mode = super::super::zenoh::ZenohMode::Peer;
        assert!(r
            .control_refusal(&[])
            .unwrap()
            .contains("mode = \"client\""));
        r.mode = super::super::zenoh::ZenohMode::Client;
        r.auth = ZenohAuth::default();
        assert!(r
            .control_refusal(&[])
            .unwrap()
            .contains("[zenoh.auth] user"));
    }
}
