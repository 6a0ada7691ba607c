//! `[zenoh]`'s security keys as Zenoh's own settings: `transport.auth.usrpwd` (the users
//! file of peers accepted, this session's user and password), `transport.link.tls` (CA,
//! certificate, key, mutual TLS) and, with `control = "authorised"`, an `access_control`
//! block that denies by default and allows per role:
//!
//! - operators: everything on `vinescan/<rig>/**`;
//! - viewers: subscribe (to `vinescan/**`; what reaches them is the rig's live data),
//!   and query only the schemas, the catalog, `tf_static` and the latest
//!   `scan/status`, never
//!   `vinescan/<rig>/control/**`.
//!
//! A name in `[zenoh.roles]` matches a user name (user/password) or a certificate's
//! common name (mutual TLS). Files are checked here, before Zenoh reads them, so a
//! missing or malformed one is named with its key; a password is never put in an error.

use anyhow::Context;
use serde_json::{json, Value};
use std::path::Path;
use vinescan_protocol::config::zenoh_security::{check_name, MAX_PASSWORD_BYTES};
use vinescan_protocol::config::{ControlAccess, ZenohConfig};

/// Most lines in a users file.
pub const MAX_USERS: usize = 1024;
/// Largest users or password file, bytes.
const MAX_SECRET_FILE_BYTES: u64 = 1 << 20;

/// Sets `zc`'s authentication, TLS and access control from `cfg` for rig `rig`.
pub fn apply(zc: &mut zenoh::Config, cfg: &ZenohConfig, rig: &str) -> anyhow::Result<()> {
    let a = &cfg.auth;
    if let Some(users) = &a.users_file {
        check_users_file(users)?;
        insert(
            zc,
            "transport/auth/usrpwd/dictionary_file",
            &json!(users.display().to_string()),
        )?;
    }
    if let Some(user) = &a.user {
        let password = match (&a.password, &a.password_file) {
            (Some(p), _) => p.clone(),
            (None, Some(f)) => read_password_file(f)?,
            (None, None) => anyhow::bail!("zenoh.auth.user: needs password or password_file"),
        };
        insert(zc, "transport/auth/usrpwd/user", &json!(user))?;
        // Not through `insert`: its error would carry the value.
        zc.insert_json5(
            "transport/auth/usrpwd/password",
            &json!(password).to_string(),
        )
        .map_err(|_| anyhow::anyhow!("zenoh config: zenoh.auth.password was refused"))?;
    }
    if let Some(t) = &cfg.tls {
        for (key, p) in [
            ("zenoh.tls.ca", &t.ca),
            ("zenoh.tls.cert", &t.cert),
            ("zenoh.tls.key", &t.key),
        ] {
            check_pem(key, p)?;
        }
        let ca = json!(t.ca.display().to_string());
        let cert = json!(t.cert.display().to_string());
        let key = json!(t.key.display().to_string());
        insert(zc, "transport/link/tls/root_ca_certificate", &ca)?;
        insert(zc, "transport/link/tls/listen_certificate", &cert)?;
        insert(zc, "transport/link/tls/listen_private_key", &key)?;
        insert(zc, "transport/link/tls/connect_certificate", &cert)?;
        insert(zc, "transport/link/tls/connect_private_key", &key)?;
        insert(
            zc,
            "transport/link/tls/enable_mtls",
            &json!(t.require_client_certs),
        )?;
    }
    if cfg.control == ControlAccess::Authorised && cfg.peers_authenticate() {
        insert(zc, "access_control", &access_control(cfg, rig))?;
    }
    Ok(())
}

fn insert(zc: &mut zenoh::Config, key: &str, v: &Value) -> anyhow::Result<()> {
    zc.insert_json5(key, &v.to_string())
        .map_err(crate::live::zerr)
        .with_context(|| format!("zenoh config: {key}"))
}

/// The three rules of one rig's access, with ids `<prefix>all`, `<prefix>live` and
/// `<prefix>queries`: every message on `vinescan/<rig>/**` (operators, the daemon); its
/// live data going out; queries of its schemas, catalog, `tf_static` and latest
/// `scan/status` (viewers), never `control/**`.
pub fn rig_rules(rig: &str, prefix: &str) -> [Value; 3] {
    let base = format!("vinescan/{rig}");
    [
        json!({
            "id": format!("{prefix}all"),
            "messages": ["put", "delete", "declare_subscriber", "query", "reply",
                         "declare_queryable", "liveliness_token", "liveliness_query",
                         "declare_liveliness_subscriber"],
            "flows": ["egress", "ingress"],
            "permission": "allow",
            "key_exprs": [format!("{base}/**")],
        }),
        json!({
            "id": format!("{prefix}live"),
            "messages": ["put", "delete"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [format!("{base}/**")],
        }),
        json!({
            "id": format!("{prefix}queries"),
            "messages": ["query", "reply", "declare_queryable"],
            "flows": ["egress", "ingress"],
            "permission": "allow",
            "key_exprs": [
                format!("{base}/schemas"),
                format!("{base}/schemas/**"),
                format!("{base}/catalog"),
                format!("{base}/tf_static/**"),
                format!("{base}/scan/status"),
            ],
        }),
    ]
}

/// The rule that lets peers declare subscribers on `vinescan/**` (`flows`).
pub fn subscribe_rule(id: &str, flows: &[&str]) -> Value {
    json!({
        "id": id,
        "messages": ["declare_subscriber"],
        "flows": flows,
        "permission": "allow",
        "key_exprs": ["vinescan/**"],
    })
}

/// The `access_control` block for `cfg`'s roles on rig `rig` (default deny).
pub fn access_control(cfg: &ZenohConfig, rig: &str) -> Value {
    let mut rules = vec![subscribe_rule("subscribe", &["ingress"])];
    rules.extend(rig_rules(rig, ""));
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let by_users = cfg.auth.users_file.is_some();
    let by_certs = cfg.tls.as_ref().is_some_and(|t| t.require_client_certs);
    for (role, names, role_rules) in [
        (
            "operators",
            &cfg.roles.operators,
            json!(["all", "subscribe", "live", "queries"]),
        ),
        (
            "viewers",
            &cfg.roles.viewers,
            json!(["subscribe", "live", "queries"]),
        ),
    ] {
        if names.is_empty() {
            continue;
        }
        let mut ids = Vec::new();
        if by_users {
            ids.push(format!("{role}_by_user"));
            subjects.push(json!({"id": format!("{role}_by_user"), "usernames": names}));
        }
        if by_certs {
            ids.push(format!("{role}_by_cert"));
            subjects.push(json!({"id": format!("{role}_by_cert"), "cert_common_names": names}));
        }
        policies.push(json!({"id": role, "rules": role_rules, "subjects": ids}));
    }
    if policies.is_empty() {
        return json!({"enabled": true, "default_permission": "deny"});
    }
    deny_by_default(rules, subjects, policies)
}

/// An `access_control` block that denies what `policies` do not allow.
pub fn deny_by_default(rules: Vec<Value>, subjects: Vec<Value>, policies: Vec<Value>) -> Value {
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn read_bounded(key: &str, path: &Path) -> anyhow::Result<String> {
    let meta = std::fs::metadata(path)
        .with_context(|| format!("{key}: cannot read {}", path.display()))?;
    if meta.len() > MAX_SECRET_FILE_BYTES {
        anyhow::bail!(
            "{key}: {} is {} bytes; at most {MAX_SECRET_FILE_BYTES}",
            path.display(),
            meta.len()
        );
    }
    let bytes =
        std::fs::read(path).with_context(|| format!("{key}: cannot read {}", path.display()))?;
    String::from_utf8(bytes)
        .map_err(|_| anyhow::anyhow!("{key}: {} is not UTF-8 text", path.display()))
}

/// Checks a users file: 1 to 1024 `user:password` lines (blank lines and `#` comments
/// skipped), each name valid and each password 1 to 1024 bytes. Errors name the line,
/// never its password.
pub fn check_users_file(path: &Path) -> anyhow::Result<usize> {
    users_in(path).map(|u| u.len())
}

/// The user names of a users file, checked as [`check_users_file`] says.
pub fn users_in(path: &Path) -> anyhow::Result<Vec<String>> {
    let key = "zenoh.auth.users_file";
    let text = read_bounded(key, path)?;
    let mut users = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let at = format!("{key}: {} line {}", path.display(), i + 1);
        let Some((user, password)) = line.split_once(':') else {
            anyhow::bail!("{at}: not `user:password`");
        };
        check_name(&at, user).map_err(|e| anyhow::anyhow!("{e}"))?;
        if password.is_empty() || password.len() > MAX_PASSWORD_BYTES {
            anyhow::bail!("{at}: the password must be 1 to {MAX_PASSWORD_BYTES} bytes long");
        }
        users.push(user.to_owned());
    }
    if users.is_empty() {
        anyhow::bail!("{key}: {} names no `user:password` line", path.display());
    }
    if users.len() > MAX_USERS {
        anyhow::bail!(
            "{key}: {} has {} users; at most {MAX_USERS}",
            path.display(),
            users.len()
        );
    }
    Ok(users)
}

/// The first line of a password file (without its line end).
pub fn read_password_file(path: &Path) -> anyhow::Result<String> {
    let key = "zenoh.auth.password_file";
    let text = read_bounded(key, path)?;
    let p = text.lines().next().unwrap_or("").trim_end_matches('\r');
    if p.is_empty() || p.len() > MAX_PASSWORD_BYTES {
        anyhow::bail!(
            "{key}: the first line of {} must be a password of 1 to {MAX_PASSWORD_BYTES} bytes",
            path.display()
        );
    }
    Ok(p.to_owned())
}

fn check_pem(key: &str, path: &Path) -> anyhow::Result<()> {
    let text = read_bounded(key, path)?;
    if !text.contains("-----BEGIN ") {
        anyhow::bail!("{key}: {} is not a PEM file", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn users_file_errors_name_the_line_not_the_password() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("users.txt");
        std::fs::write(&p, "# lab\nalice:s3cret-one\n\nbob s3cret-two\n").unwrap();
        let e = check_users_file(&p).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("user:password"), "{e}");
        assert!(!e.contains("s3cret"), "{e}");
        std::fs::write(&p, "alice:s3cret-one\nbob:s3cret-two\n").unwrap();
        assert_eq!(check_users_file(&p).unwrap(), 2);
        std::fs::write(&p, "alice:\n").unwrap();
        let e = check_users_file(&p).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("password"), "{e}");
    }

    #[test]
    fn access_control_denies_by_default_and_names_both_roles() {
        let mut cfg = ZenohConfig {
            control: ControlAccess::Authorised,
            ..Default::default()
        };
        cfg.auth.users_file = Some("users.txt".into());
        cfg.roles.operators = vec!["op".into()];
        cfg.roles.viewers = vec!["viewer".into()];
        let acl = access_control(&cfg, "rig-1");
        assert_eq!(acl["default_permission"], "deny");
        let text = acl.to_string();
        assert!(text.contains("\"operators_by_user\""), "{text}");
        assert!(!text.contains("by_cert"), "{text}");
        let queries = &acl["rules"][3]["key_exprs"];
        assert!(!queries.to_string().contains("control"), "{queries}");
        let mut zc = zenoh::Config::default();
        insert(&mut zc, "access_control", &acl).unwrap();
    }
}
