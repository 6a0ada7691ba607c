//! `vinescan router-config`: the configuration of a `zenohd` router that several rigs
//! reach their clients through, with the access control that decides who may control
//! which rig.
//!
//! Behind a router a daemon sees only the router, never the client behind it, so the
//! router must enforce the roles: each rig's daemon runs with `zenoh.control =
//! "router"` (client mode, logging in with `[zenoh.auth] user`), and this command turns
//! every rig's config into one router config (JSON, which `zenohd -c` reads as JSON5):
//! user/password authentication with the lab's users file, multicast scouting off, and
//! an `access_control` block that denies by default and allows, per rig `R`:
//!
//! - the rig's daemon (its `[zenoh.auth] user`) and its `[zenoh.roles] operators`:
//!   everything on `vinescan/R/**`;
//! - its viewers: the rig's live data, and queries of its schemas, catalog, `tf_static`
//!   and latest `scan/status`, never `vinescan/R/control/**`;
//! - everyone known: declaring subscribers on `vinescan/**` (a subscription to
//!   `vinescan/*/scan/status` sees every rig the subscriber may watch).
//!
//! The router applies the rules on every face it routes through: a control query is let
//! in only from an operator of that rig, and out only to that rig's daemon.

use crate::cli::CliError;
use crate::config_file;
use clap::Args;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::ExitCode;
use vinescan_protocol::config::zenoh::check_endpoint;
use vinescan_protocol::config::{Config, ControlAccess};

/// Most rigs behind one router.
pub const MAX_RIGS: usize = 64;

/// `vinescan router-config`.
#[derive(Debug, Args, Clone)]
pub struct RouterConfigArgs {
    /// A rig's config (its daemon runs with `zenoh.control = "router"`); repeatable.
    #[arg(long = "rig-config", value_name = "FILE", required = true)]
    pub rig_configs: Vec<PathBuf>,
    /// The router's users file (`user:password` lines): every daemon, operator and viewer
    /// the rigs' configs name must be in it.
    #[arg(long, value_name = "FILE")]
    pub users_file: PathBuf,
    /// Where the router listens, `tcp/HOST:PORT`; repeatable (default
    /// `tcp/0.0.0.0:7447`).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Write the config here instead of standard output (never overwrites a file).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Who may do what on one rig, as the router sees them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigAccess {
    /// The rig's name (`vinescan/<rig>/**`).
    pub rig: String,
    /// The user name its daemon logs in to the router with.
    pub daemon_user: String,
    /// Who may control it.
    pub operators: Vec<String>,
    /// Who may watch it.
    pub viewers: Vec<String>,
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(format!("vinescan router-config: {e}"))
}

impl RigAccess {
    /// The access of the rig `config` describes (read from `source`, named in errors):
    /// it must run with `zenoh.control = "router"` and log in with `[zenoh.auth] user`.
    pub fn of(config: &Config, source: &str) -> Result<Self, String> {
        let z = &config.zenoh;
        if z.control != ControlAccess::Router {
            return Err(format!(
                "{source}: zenoh.control must be \"router\" for a rig behind a router (it is {:?}); the router decides who may control it",
                z.control
            ));
        }
        if let Some(why) = z.control_refusal(&z.non_loopback_listen()) {
            return Err(format!("{source}: {why}"));
        }
        let Some(daemon_user) = z.auth.user.clone() else {
            return Err(format!(
                "{source}: [zenoh.auth] user is needed: the daemon logs in to the router with it"
            ));
        };
        if z.roles.operators.is_empty() {
            return Err(format!(
                "{source}: [zenoh.roles] names no operators; nobody could control rig `{}`",
                config.rig.name
            ));
        }
        Ok(Self {
            rig: config.rig.name.clone(),
            daemon_user,
            operators: z.roles.operators.clone(),
            viewers: z.roles.viewers.clone(),
        })
    }

    fn everyone(&self) -> impl Iterator<Item = &String> {
        std::iter::once(&self.daemon_user)
            .chain(&self.operators)
            .chain(&self.viewers)
    }
}

/// The router's `access_control` block for `rigs` (default deny).
pub fn access_control(rigs: &[RigAccess]) -> Value {
    let mut rules = vec![crate::session_security::subscribe_rule(
        "subscribe",
        &["egress", "ingress"],
    )];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut everyone: Vec<&String> = Vec::new();
    for r in rigs {
        rules.extend(crate::session_security::rig_rules(
            &r.rig,
            &format!("{}_", r.rig),
        ));
        for (who, names, role_rules) in [
            (
                "daemon",
                vec![r.daemon_user.clone()],
                json!([format!("{}_all", r.rig)]),
            ),
            (
                "operators",
                r.operators.clone(),
                json!([format!("{}_all", r.rig)]),
            ),
            (
                "viewers",
                r.viewers.clone(),
                json!([format!("{}_live", r.rig), format!("{}_queries", r.rig)]),
            ),
        ] {
            if names.is_empty() {
                continue;
            }
            let id = format!("{}_{who}", r.rig);
            subjects.push(json!({"id": id, "usernames": names}));
            policies.push(json!({"id": id, "rules": role_rules, "subjects": [id]}));
        }
        everyone.extend(r.everyone());
    }
    everyone.sort();
    everyone.dedup();
    subjects.push(json!({"id": "everyone", "usernames": everyone}));
    policies.push(json!({"id": "everyone", "rules": ["subscribe"], "subjects": ["everyone"]}));
    crate::session_security::deny_by_default(rules, subjects, policies)
}

/// The whole router config: router mode on `listen`, scouting off, the users file, and
/// [`access_control`] for `rigs`.
pub fn router_config(rigs: &[RigAccess], listen: &[String], users_file: &std::path::Path) -> Value {
    json!({
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": false}, "gossip": {"enabled": false}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": users_file.display().to_string()}}},
        "access_control": access_control(rigs),
    })
}

/// Checks what `rigs` need of each other and of the users file's `users`: distinct rig
/// names, and every name they use in the file.
pub fn check(rigs: &[RigAccess], users: &[String]) -> Result<(), String> {
    if rigs.is_empty() || rigs.len() > MAX_RIGS {
        return Err(format!(
            "give 1 to {MAX_RIGS} --rig-config (got {})",
            rigs.len()
        ));
    }
    for (i, r) in rigs.iter().enumerate() {
        if rigs[..i].iter().any(|o| o.rig == r.rig) {
            return Err(format!(
                "two rig configs name rig `{}`; every rig behind a router needs its own name",
                r.rig
            ));
        }
        if let Some(missing) = r.everyone().find(|n| !users.contains(n)) {
            return Err(format!(
                "`{}` (rig `{}`) is not in the users file, so it could never log in to the router",
                missing.escape_debug(),
                r.rig
            ));
        }
    }
    Ok(())
}

/// Runs `vinescan router-config`.
pub fn run(args: RouterConfigArgs) -> Result<ExitCode, CliError> {
    let users = crate::session_security::users_in(&args.users_file).map_err(input)?;
    let mut rigs = Vec::new();
    for path in &args.rig_configs {
        let loaded = config_file::load(path).map_err(CliError::Config)?;
        rigs.push(RigAccess::of(&loaded.config, &path.display().to_string()).map_err(input)?);
    }
    check(&rigs, &users).map_err(input)?;
    let listen = if args.listen.is_empty() {
        vec!["tcp/0.0.0.0:7447".to_owned()]
    } else {
        args.listen.clone()
    };
    if listen.len() > vinescan_protocol::config::zenoh::MAX_ENDPOINTS {
        return Err(input(format!(
            "--listen: at most {} endpoints",
            vinescan_protocol::config::zenoh::MAX_ENDPOINTS
        )));
    }
    for e in &listen {
        check_endpoint(e).map_err(|why| input(format!("--listen: {why}")))?;
    }
    let users_file = std::path::absolute(&args.users_file)
        .map_err(|e| input(format!("--users-file {}: {e}", args.users_file.display())))?;
    let text = serde_json::to_string_pretty(&router_config(&rigs, &listen, &users_file))
        .map_err(|e| input(format!("writing the config: {e}")))?;
    match &args.out {
        None => println!("{text}"),
        Some(out) => {
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(out)
                .map_err(|e| input(format!("--out {}: {e}", out.display())))?;
            std::io::Write::write_all(&mut f, format!("{text}\n").as_bytes())
                .map_err(|e| input(format!("--out {}: {e}", out.display())))?;
            eprintln!(
                "router config for {} rig(s) written to {}; run `zenohd -c {}`",
                rigs.len(),
                out.display(),
                out.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig(name: &str, daemon: &str, op: &str, viewer: &str) -> RigAccess {
        RigAccess {
            rig: name.into(),
            daemon_user: daemon.into(),
            operators: vec![op.into()],
            viewers: vec![viewer.into()],
        }
    }

    fn policy<'a>(acl: &'a Value, id: &str) -> &'a Value {
        acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == id)
            .unwrap_or_else(|| panic!("no policy {id}"))
    }

    #[test]
    fn operators_control_only_their_rig_and_viewers_never_control() {
        let acl = access_control(&[
            rig("a", "rig-a", "alice", "bob"),
            rig("b", "rig-b", "bob", "carol"),
        ]);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(policy(&acl, "a_operators")["rules"], json!(["a_all"]));
        assert_eq!(policy(&acl, "b_operators")["rules"], json!(["b_all"]));
        assert_eq!(policy(&acl, "a_daemon")["rules"], json!(["a_all"]));
        assert_eq!(
            policy(&acl, "a_viewers")["rules"],
            json!(["a_live", "a_queries"])
        );
        let rules = acl["rules"].as_array().unwrap();
        let a_all = rules.iter().find(|r| r["id"] == "a_all").unwrap();
        assert_eq!(a_all["key_exprs"], json!(["vinescan/a/**"]));
        let queries = rules.iter().find(|r| r["id"] == "a_queries").unwrap();
        assert!(!queries["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|k| k.as_str().unwrap().contains("control")));
        let everyone = &acl["subjects"].as_array().unwrap().last().unwrap()["usernames"];
        assert_eq!(
            everyone,
            &json!(["alice", "bob", "carol", "rig-a", "rig-b"])
        );
    }

    #[test]
    fn every_name_must_be_in_the_users_file_and_rigs_distinct() {
        let users: Vec<String> = ["rig-a", "alice", "bob"].map(String::from).to_vec();
        let a = rig("a", "rig-a", "alice", "bob");
        assert!(check(std::slice::from_ref(&a), &users).is_ok());
        let e = check(&[rig("a", "rig-a", "alice", "mallory")], &users).unwrap_err();
        assert!(
            e.contains("`mallory` (rig `a`) is not in the users file"),
            "{e}"
        );
        let e = check(&[a.clone(), a], &users).unwrap_err();
        assert!(e.contains("two rig configs name rig `a`"), "{e}");
        assert!(check(&[], &users).is_err());
    }
}
