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
//! `start`).
//!
//! Who may query these keys is Zenoh's business (`session_security`: authentication and
//! the access-control rules of `zenoh.control = "authorised"`); control is not served at
//! all when [`refusal`] says so (open control beyond loopback without authentication, or
//! authorised control without credentials and operators). Each verb has a token bucket
//! (`zenoh.control_rate_per_s`, `zenoh.control_burst`); a request over it is refused with
//! a JSON error and changes nothing. Hold, e-stop and abort are never limited.

use crate::engine::Command;
use crate::live::zerr;
use crate::rate_limit::TokenBucket;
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

/// Why control must not be served with `cfg`, in one line (`None`: serve it).
pub fn refusal(cfg: &vinescan_protocol::config::ZenohConfig) -> Option<String> {
    cfg.control_refusal(&cfg.non_loopback_listen())
}

/// Declares one queryable per verb and serves each on a thread of its own until the
/// session closes. When [`refusal`] gives a reason, says it in one line and serves
/// nothing (live data goes on).
pub fn serve(rig: Arc<Rig>) -> anyhow::Result<Vec<std::thread::JoinHandle<()>>> {
    let Some(session) = rig.session() else {
        anyhow::bail!("the control plane needs zenoh (zenoh.enabled = false)");
    };
    let zcfg = &rig.loaded().config.zenoh;
    if let Some(why) = refusal(zcfg) {
        tracing::warn!("{why}");
        eprintln!("vinescan: {why}");
        return Ok(Vec::new());
    }
    let limit = (zcfg.control_rate_per_s, zcfg.control_burst);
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
        // Abort stops the rig: never limited.
        let limit = (verb != ControlVerb::Abort).then_some(limit);
        threads.push(serve_one(
            session,
            verb.key_expr(&name),
            &runtime,
            limit,
            handler,
        )?);
    }
    for verb in GantryVerb::ALL {
        let key = verb.key_expr(&name);
        let rig = rig.clone();
        let handler = move |body: &[u8]| {
            let rig = rig.clone();
            let body = body.to_vec();
            async move { handle_gantry(&rig, verb, &body).await }
        };
        // Hold and e-stop stop the gantry: never limited.
        let limit = (!matches!(verb, GantryVerb::Hold | GantryVerb::EStop)).then_some(limit);
        threads.push(serve_one(session, key, &runtime, limit, handler)?);
    }
    Ok(threads)
}

/// Declares a queryable on `key` and answers it on a thread of its own with `handler`,
/// at most `limit` = (rate per second, burst) when given.
fn serve_one<F, Fut>(
    session: &zenoh::Session,
    key: String,
    runtime: &tokio::runtime::Handle,
    limit: Option<(f64, u32)>,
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
    let name = key.clone();
    let mut bucket = limit.map(|(rate, burst)| (TokenBucket::new(rate, burst), rate, burst));
    std::thread::Builder::new()
        .name(format!("control {key}"))
        .spawn(move || {
            while let Ok(query) = queryable.recv() {
                let limited = bucket
                    .as_mut()
                    .and_then(|(b, rate, burst)| b.take().err().map(|w| (w, *rate, *burst)));
                let reply = if let Some((wait, rate, burst)) = limited {
                    rate_limited(&name, (rate, burst), wait)
                } else {
                    let body = query
                        .payload()
                        .map(|p| p.to_bytes().into_owned())
                        .unwrap_or_default();
                    runtime.block_on(handler(&body))
                };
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

/// The reply to a request over the rate limit.
fn rate_limited(key: &str, (rate, burst): (f64, u32), wait: std::time::Duration) -> Value {
    json!({
        "ok": false,
        "error": format!(
            "{key}: too many requests (at most {burst} at once, then {rate} per second); refused, nothing changed; try again in {:.2} s",
            wait.as_secs_f64()
        ),
        "rate_limited": true,
    })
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
                // The error names the key that was wrong (`width_mm: invalid type …`).
                let mut de = serde_json::Deserializer::from_slice(body);
                match serde_path_to_error::deserialize(&mut de) {
                    Ok(o) => o,
                    Err(e) => {
                        let at = e.path().to_string();
                        let at = if at == "." {
                            String::new()
                        } else {
                            format!("{at}: ")
                        };
                        return json!({"ok": false, "error": format!("start request: {at}{}", e.inner())});
                    }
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
