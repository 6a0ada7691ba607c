//! The control plane: Zenoh queryables `vinescan/<rig>/control/{start,pause,resume,abort,status}`
//! and the gantry's `vinescan/<rig>/control/gantry/{status,home,unlock,move,jog,hold,resume,estop}`
//! ([`vinescan_protocol::gantry_control`]).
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
use vinescan_protocol::gantry_control::{GantryOp, GantryVerb};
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
        let rig = rig.clone();
        let handler = move |body: &[u8]| {
            let rig = rig.clone();
            let body = body.to_vec();
            async move { handle(&rig, verb, &body).await }
        };
        threads.push(serve_one(session, verb.key_expr(&name), &runtime, handler)?);
    }
    for verb in GantryVerb::ALL {
        let key = verb.key_expr(&name);
        let rig = rig.clone();
        let handler = move |body: &[u8]| {
            let rig = rig.clone();
            let body = body.to_vec();
            async move { handle_gantry(&rig, verb, &body).await }
        };
        threads.push(serve_one(session, key, &runtime, handler)?);
    }
    Ok(threads)
}

/// Declares a queryable on `key` and answers it on a thread of its own with `handler`.
fn serve_one<F, Fut>(
    session: &zenoh::Session,
    key: String,
    runtime: &tokio::runtime::Handle,
    handler: F,
) -> anyhow::Result<std::thread::JoinHandle<()>>
where
    F: Fn(&[u8]) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Value>,
{
    let queryable = session
        .declare_queryable(key.clone())
        .wait()
        .map_err(zerr)
        .with_context(|| format!("declaring zenoh queryable {key}"))?;
    let runtime = runtime.clone();
    std::thread::Builder::new()
        .name(format!("control {key}"))
        .spawn(move || {
            while let Ok(query) = queryable.recv() {
                let body = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let reply = runtime.block_on(handler(&body));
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
        .with_context(|| format!("starting the thread serving {key}"))
}

/// Handles one gantry request.
pub async fn handle_gantry(rig: &Arc<Rig>, verb: GantryVerb, body: &[u8]) -> Value {
    let op = match GantryOp::parse(verb, body) {
        Ok(op) => op,
        Err(e) => return json!({"ok": false, "error": e.to_string()}),
    };
    match rig.gantry(op).await {
        Ok((message, status)) => json!({
            "ok": true,
            "message": message,
            "gantry": crate::gantry_ops::status_json(&status),
        }),
        Err(e) => json!({"ok": false, "error": e}),
    }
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
            json!({
                "ok": true,
                "status": crate::status_json::status(&s),
                "daemon": crate::health::snapshot(),
            })
        }
    }
}

fn answer(r: Result<String, String>) -> Value {
    match r {
        Ok(what) => json!({"ok": true, "message": what}),
        Err(e) => json!({"ok": false, "error": e}),
    }
}
