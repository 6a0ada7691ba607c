//! The control plane: Zenoh queryables `vinescan/<rig>/control/{start,pause,resume,abort,status}`.
//!
//! Requests and replies are JSON. `start` takes an optional body of plan overrides (the
//! keys of `[scan]`, `phases` as a list of names; at most 64 KiB). Every reply is an
//! object with `ok`; failures carry `error`, in words. A request is answered for the
//! state the scan is in when it arrives: a second pause, a resume while running or a
//! second abort are refused, saying why.
//!
//! Each verb is served by an OS thread of its own, which blocks on Zenoh (a congested
//! client can slow its reply, never acquisition, and an abort never waits behind a
//! `start`). The control plane is not authenticated: it listens where the config's
//! `zenoh.listen` says (loopback by default; the daemon warns otherwise).

use crate::engine::Command;
use crate::live::zerr;
use crate::rig::Rig;
use anyhow::Context;
use serde_json::{json, Value};
use std::sync::Arc;
use vinescan_protocol::config::scan::MAX_REQUEST_BYTES;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::topics::ControlVerb;
use zenoh::bytes::Encoding;
use zenoh::Wait;

/// Declares one queryable per verb and serves each on a thread of its own until the
/// session closes.
pub fn serve(rig: Arc<Rig>) -> anyhow::Result<Vec<std::thread::JoinHandle<()>>> {
    let Some(session) = rig.session() else {
        anyhow::bail!("the control plane needs zenoh (zenoh.enabled = false)");
    };
    let name = rig.loaded().config.rig.name.clone();
    let runtime = tokio::runtime::Handle::current();
    let mut threads = Vec::new();
    for verb in ControlVerb::ALL {
        let key = verb.key_expr(&name);
        let queryable = session
            .declare_queryable(key.clone())
            .wait()
            .map_err(zerr)
            .with_context(|| format!("declaring zenoh queryable {key}"))?;
        let rig = rig.clone();
        let runtime = runtime.clone();
        let t = std::thread::Builder::new()
            .name(format!("control {}", verb.name()))
            .spawn(move || {
                while let Ok(query) = queryable.recv() {
                    let body = query
                        .payload()
                        .map(|p| p.to_bytes().into_owned())
                        .unwrap_or_default();
                    let reply = runtime.block_on(handle(&rig, verb, &body));
                    let bytes = serde_json::to_vec(&reply).unwrap_or_default();
                    if let Err(e) = query
                        .reply(query.key_expr().clone(), bytes)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait()
                    {
                        tracing::debug!("control reply failed: {e}");
                    }
                }
            })
            .with_context(|| format!("starting the thread serving {key}"))?;
        threads.push(t);
    }
    Ok(threads)
}

/// Handles one control request.
pub async fn handle(rig: &Arc<Rig>, verb: ControlVerb, body: &[u8]) -> Value {
    match verb {
        ControlVerb::Start => {
            if body.len() > MAX_REQUEST_BYTES {
                return json!({"ok": false, "error": format!(
                    "start request: the body is {} bytes; at most {MAX_REQUEST_BYTES}",
                    body.len()
                )});
            }
            let overrides: PlanOverrides = if body.iter().all(u8::is_ascii_whitespace) {
                PlanOverrides::default()
            } else {
                match serde_json::from_slice(body) {
                    Ok(o) => o,
                    Err(e) => return json!({"ok": false, "error": format!("start request: {e}")}),
                }
            };
            match rig.start_scan(&overrides).await {
                Ok(h) => {
                    let part = h.part_path.display().to_string();
                    // The daemon does not wait for the scan; its outcome is in the status.
                    tokio::spawn(async move {
                        if let Ok(o) = h.done.await {
                            tracing::info!("{} ({})", o.report.message, o.mcap.display());
                        }
                    });
                    json!({"ok": true, "scan_id": h.scan_id, "recording": part})
                }
                Err(e) => json!({"ok": false, "error": e.to_string()}),
            }
        }
        ControlVerb::Pause => answer(rig.command(Command::Pause).await),
        ControlVerb::Resume => answer(rig.command(Command::Resume).await),
        ControlVerb::Abort => answer(rig.abort("abort requested over the control plane")),
        ControlVerb::Status => {
            let s = rig.status().borrow().clone();
            json!({"ok": true, "status": crate::status_json::status(&s)})
        }
    }
}

fn answer(r: Result<String, String>) -> Value {
    match r {
        Ok(what) => json!({"ok": true, "message": what}),
        Err(e) => json!({"ok": false, "error": e}),
    }
}
