//! The control plane: Zenoh queryables `vinescan/<rig>/control/{start,pause,resume,abort,status}`.
//!
//! Requests and replies are JSON. `start` takes an optional body of plan overrides (the
//! keys of `[scan]`, `phases` as a list of names). Every reply is an object with `ok`;
//! failures carry `error`. The control plane is not authenticated yet: it listens where
//! the config's `zenoh.listen` says (loopback by default).

use crate::engine::Command;
use crate::live::zerr;
use crate::rig::Rig;
use anyhow::Context;
use serde_json::{json, Value};
use std::sync::Arc;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::topics::{ControlVerb, PREFIX};
use zenoh::bytes::Encoding;

/// Declares the control queryables and serves them until the session closes.
pub async fn serve(rig: Arc<Rig>) -> anyhow::Result<tokio::task::JoinHandle<()>> {
    let Some(session) = rig.session() else {
        anyhow::bail!("the control plane needs zenoh (zenoh.enabled = false)");
    };
    let name = rig.loaded().config.rig.name.clone();
    let key = format!("{PREFIX}/{name}/control/*");
    let queryable = session
        .declare_queryable(key.clone())
        .await
        .map_err(zerr)
        .with_context(|| format!("declaring zenoh queryable {key}"))?;
    Ok(tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let key = query.key_expr().clone();
            let verb = key
                .as_str()
                .rsplit('/')
                .next()
                .and_then(ControlVerb::from_name);
            let body = query
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let reply = match verb {
                Some(v) => handle(&rig, v, &body).await,
                None => json!({"ok": false, "error": format!("unknown control verb in `{key}`")}),
            };
            let bytes = serde_json::to_vec(&reply).unwrap_or_default();
            if let Err(e) = query
                .reply(key, bytes)
                .encoding(Encoding::APPLICATION_JSON)
                .await
            {
                tracing::debug!("control reply failed: {e}");
            }
        }
    }))
}

/// Handles one control request.
pub async fn handle(rig: &Arc<Rig>, verb: ControlVerb, body: &[u8]) -> Value {
    match verb {
        ControlVerb::Start => {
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
        ControlVerb::Pause => command(rig, Command::Pause).await,
        ControlVerb::Resume => command(rig, Command::Resume).await,
        ControlVerb::Abort => {
            command(
                rig,
                Command::Abort("abort requested over the control plane".into()),
            )
            .await
        }
        ControlVerb::Status => {
            let s = rig.status().borrow().clone();
            json!({"ok": true, "status": crate::status_json::status(&s)})
        }
    }
}

async fn command(rig: &Rig, cmd: Command) -> Value {
    match rig.command(cmd).await {
        Ok(id) => json!({"ok": true, "scan_id": id}),
        Err(e) => json!({"ok": false, "error": e}),
    }
}
