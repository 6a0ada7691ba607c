//! The live path: an embedded Zenoh session that publishes every stream on
//! `vinescan/<rig>/<stream>` and serves the schemas and the stream catalog.
//!
//! Each stream has a bounded drop-oldest queue drained by a thread of its own, so a slow
//! or absent subscriber never stalls acquisition; what the queue drops is counted and
//! reported (`live_dropped`).
//!
//! Every stream is put with Zenoh's `Drop` congestion control: a subscriber that cannot
//! keep up loses samples in its own transport queue, and the others do not wait for it.
//! Zenoh does not count those losses; a subscriber sees its own against
//! `recordings_done` in the status. The load test (8 subscribers, one slow) showed why:
//! with `Block`, Zenoh dispatches a put to each subscriber in turn and waits up to 5 s for
//! a full queue before closing that transport, so one slow subscriber stalled every other
//! one and a `control/status` query went unanswered for 10 s (zenoh issues #2584, #2585).
//! That held for status and events too while they were put with `Block`: a subscriber
//! that stopped reading still stalled the control plane for seconds at a time.
//!
//! Status, events and transforms (`LivePolicy::Reliable`: small, rare) go at a higher
//! priority than bulk data, ahead of it on a congested link, and with a deeper local
//! queue, so a subscriber that keeps reading gets every one of them. One that lost some
//! asks for what is kept ([`crate::sinks::LiveLatch`]): `get vinescan/<rig>/scan/status`
//! answers the latest status (its state, counts and fault), and
//! `get vinescan/<rig>/tf_static/**` the latest scan's static transforms. Every recorded
//! message is in the MCAP file whatever the live path lost. Payloads are the same
//! protobuf bytes as in the MCAP file, with the Zenoh encoding
//! `application/protobuf;<full.Message.Name>`.

use crate::drop_queue::DropOldestQueue;
use anyhow::Context;
use bytes::Bytes;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use vinescan_protocol::config::{ZenohConfig, ZenohMode};
use vinescan_protocol::schema::{descriptor_set_for, DESCRIPTOR_SET_BYTES};
use vinescan_protocol::topics::{self, Stream, ALL_STREAMS};
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};

/// Opens the Zenoh session the config describes (embedded peer by default, listening on
/// the configured endpoints, multicast scouting off unless enabled), with its
/// authentication, TLS and access control for rig `rig` ([`crate::session_security`]).
pub async fn open_session(cfg: &ZenohConfig, rig: &str) -> anyhow::Result<zenoh::Session> {
    let mut zc = zenoh::Config::default();
    let mode = match cfg.mode {
        ZenohMode::Peer => "peer",
        ZenohMode::Client => "client",
    };
    zc.insert_json5("mode", &json(mode))
        .map_err(zerr)
        .context("zenoh config: mode")?;
    zc.insert_json5("listen/endpoints", &json(&cfg.listen))
        .map_err(zerr)
        .context("zenoh config: listen endpoints")?;
    zc.insert_json5("connect/endpoints", &json(&cfg.connect))
        .map_err(zerr)
        .context("zenoh config: connect endpoints")?;
    zc.insert_json5("scouting/multicast/enabled", &json(&cfg.multicast_scouting))
        .map_err(zerr)
        .context("zenoh config: multicast scouting")?;
    crate::session_security::apply(&mut zc, cfg, rig)?;
    zenoh::open(zc).await.map_err(zerr).with_context(|| {
        format!(
            "opening the zenoh {mode} session (listen {:?}, connect {:?})",
            cfg.listen, cfg.connect
        )
    })
}

/// A config value as JSON5 text for `insert_json5`.
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".into())
}

/// Zenoh errors are boxed trait objects; give them to anyhow as text.
pub fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// The encoding of a stream's payloads.
pub fn encoding_of(stream: &Stream) -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(stream.schema)
}

/// Publishes streams live.
pub struct LivePublisher {
    queues: HashMap<&'static str, Lane>,
    tasks: std::sync::Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// The latest scan's static transforms and status, served to late subscribers.
    latched: Arc<crate::sinks::LiveLatch>,
}

/// One stream's live path.
struct Lane {
    queue: Arc<DropOldestQueue<Bytes>>,
    subscribed: Arc<AtomicBool>,
}

/// Hands a stream's queued payloads to Zenoh until the queue is closed.
fn drain(
    runtime: tokio::runtime::Handle,
    q: Arc<DropOldestQueue<Bytes>>,
    publisher: zenoh::pubsub::Publisher<'static>,
) {
    use zenoh::Wait;
    while let Some(payload) = runtime.block_on(q.pop()) {
        // With nobody subscribed there is nothing to deliver and nothing lost.
        let matching = publisher
            .matching_status()
            .wait()
            .map(|m| m.matching())
            .unwrap_or(true);
        if !matching {
            continue;
        }
        if let Err(e) = publisher.put(payload).wait() {
            tracing::debug!(key = %publisher.key_expr(), "live put failed: {e}");
        }
    }
}

impl LivePublisher {
    /// Declares a publisher per stream on `session` and starts its drain task.
    pub async fn start(
        session: &zenoh::Session,
        rig: &str,
        queue_depth: usize,
    ) -> anyhow::Result<Self> {
        let mut queues = HashMap::new();
        let mut tasks = Vec::new();
        for stream in ALL_STREAMS {
            let key = stream.key_expr(rig);
            // Status and events are small and rare: they go ahead of bulk data on a
            // congested link, so a slow subscriber still sees progress promptly.
            let (depth, priority) = match stream.live {
                topics::LivePolicy::DropOldest => (queue_depth, Priority::Data),
                topics::LivePolicy::Reliable => (queue_depth.max(256), Priority::DataHigh),
            };
            let publisher = session
                .declare_publisher(key.clone())
                .encoding(encoding_of(&stream))
                .congestion_control(CongestionControl::Drop)
                .priority(priority)
                .await
                .map_err(zerr)
                .with_context(|| format!("declaring zenoh publisher {key}"))?;
            // With nobody subscribed there is nothing to deliver and nothing lost: such
            // streams are not queued at all (a matching listener keeps the flag current).
            let subscribed = Arc::new(AtomicBool::new(false));
            let flag = subscribed.clone();
            publisher
                .matching_listener()
                .callback(move |m| flag.store(m.matching(), Ordering::Relaxed))
                .background()
                .await
                .map_err(zerr)
                .with_context(|| format!("watching subscribers of {key}"))?;
            if let Ok(m) = publisher.matching_status().await {
                subscribed.fetch_or(m.matching(), Ordering::Relaxed);
            }
            let q = Arc::new(DropOldestQueue::new(depth));
            queues.insert(
                stream.name,
                Lane {
                    queue: q.clone(),
                    subscribed,
                },
            );
            let runtime = tokio::runtime::Handle::current();
            let thread = std::thread::Builder::new()
                .name(format!("live {}", stream.name))
                .spawn(move || drain(runtime, q, publisher))
                .with_context(|| format!("starting the live thread for {key}"))?;
            tasks.push(thread);
        }
        // Static transforms are published once per scan: a subscriber that comes later
        // gets them with `get vinescan/<rig>/tf_static/**`, one reply per transform on
        // `vinescan/<rig>/tf_static/<child frame>`.
        let latched: Arc<crate::sinks::LiveLatch> = Arc::default();
        {
            use zenoh::Wait;
            let key = topics::TF_STATIC.key_expr(rig);
            let latched = latched.clone();
            let encoding = encoding_of(&topics::TF_STATIC);
            // Ends when the session closes (not joined: it outlives the drain threads).
            serve_queries(session, &format!("{key}/**"), "tf_static", move |query| {
                for (_, p) in latched.latest() {
                    // Each reply on the key of its child frame, so that a `get` with the
                    // default consolidation keeps all of them.
                    let child = <vinescan_protocol::proto::foxglove::FrameTransform as prost::Message>::decode(&p[..])
                        .map(|t| t.child_frame_id)
                        .unwrap_or_default();
                    if vinescan_protocol::topics::validate_rig_name(&child).is_err() {
                        continue;
                    }
                    if let Err(e) = query
                        .reply(format!("{key}/{child}"), p.to_vec())
                        .encoding(encoding.clone())
                        .wait()
                    {
                        tracing::debug!("tf_static reply failed: {e}");
                    }
                }
            })?;
        }
        serve_latest_status(session, rig, latched.clone())?;
        Ok(Self {
            queues,
            tasks: std::sync::Mutex::new(tasks),
            latched,
        })
    }

    /// Offers a payload (logged at `at`) for live publishing; never waits.
    pub fn offer(&self, stream: &Stream, at: vinescan_protocol::time::Timestamp, payload: Bytes) {
        self.latched.keep(stream, at, &payload);
        if let Some(lane) = self.queues.get(stream.name) {
            if lane.subscribed.load(Ordering::Relaxed) {
                lane.queue.push(payload);
            }
        }
    }

    /// Messages dropped so far, over all streams.
    pub fn dropped(&self) -> u64 {
        self.queues.values().map(|l| l.queue.dropped()).sum()
    }

    /// Waits (at most `limit`) until every queue has been handed to Zenoh.
    pub async fn drain(&self, limit: std::time::Duration) {
        let _ = tokio::time::timeout(limit, async {
            while self.queues.values().any(|l| !l.queue.is_empty()) {
                tokio::time::sleep(std::time::Duration::from_millis(5)).await;
            }
        })
        .await;
    }

    /// Stops the drain threads once their queues are empty, and waits for them (at most
    /// 5 s: a put blocked on a stuck subscriber ends only when Zenoh drops that link).
    pub async fn close(&self) {
        for l in self.queues.values() {
            l.queue.close();
        }
        let tasks = self
            .tasks
            .lock()
            .map(|mut t| std::mem::take(&mut *t))
            .unwrap_or_default();
        let joined = tokio::task::spawn_blocking(move || {
            for t in tasks {
                let _ = t.join();
            }
        });
        if tokio::time::timeout(std::time::Duration::from_secs(5), joined)
            .await
            .is_err()
        {
            tracing::warn!(
                "live publishing threads still blocked on a slow subscriber at shutdown"
            );
        }
    }
}

/// Serves `get vinescan/<rig>/scan/status` with the latest scan status `latched` holds
/// (no reply before the first scan), on a thread of its own until the session closes.
fn serve_latest_status(
    session: &zenoh::Session,
    rig: &str,
    latched: Arc<crate::sinks::LiveLatch>,
) -> anyhow::Result<()> {
    use zenoh::Wait;
    let key = topics::SCAN_STATUS.key_expr(rig);
    let encoding = encoding_of(&topics::SCAN_STATUS);
    serve_queries(session, &key.clone(), "latest status", move |query| {
        let Some((_, payload)) = latched.status() else {
            return;
        };
        if let Err(e) = query
            .reply(key.clone(), payload.to_vec())
            .encoding(encoding.clone())
            .wait()
        {
            tracing::debug!("latest status reply failed: {e}");
        }
    })?;
    Ok(())
}

/// Declares a queryable on `key` and answers each query with `answer` on an OS thread
/// named `name` of its own (Zenoh replies block while a client is congested, which must
/// never stall the runtime that drives acquisition), until the session closes.
fn serve_queries(
    session: &zenoh::Session,
    key: &str,
    name: &str,
    mut answer: impl FnMut(zenoh::query::Query) + Send + 'static,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    use zenoh::Wait;
    let queryable = session
        .declare_queryable(key.to_owned())
        .wait()
        .map_err(zerr)
        .with_context(|| format!("declaring zenoh queryable {key}"))?;
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            while let Ok(query) = queryable.recv() {
                answer(query);
            }
        })
        .with_context(|| format!("starting the {name} thread"))
}

/// Serves `vinescan/<rig>/schemas[/<name>]` (FileDescriptorSet bytes) and
/// `vinescan/<rig>/catalog` (JSON) until the session closes, each on an OS thread of its
/// own: Zenoh replies block while a client is congested, which must never stall the
/// runtime that drives acquisition.
pub fn serve_schemas(
    session: &zenoh::Session,
    rig: &str,
) -> anyhow::Result<Vec<std::thread::JoinHandle<()>>> {
    use zenoh::Wait;
    let base = topics::schemas_key(rig);
    let catalog_json = serde_json::to_vec(&topics::catalog(rig))?;
    let prefix = format!("{base}/");
    let t1 = serve_queries(session, &format!("{base}/**"), "schemas", move |query| {
        let key = query.key_expr().as_str().to_owned();
        let reply = match key.strip_prefix(&prefix) {
            None => Ok(DESCRIPTOR_SET_BYTES.to_vec()),
            Some(name) => descriptor_set_for(name).map_err(|e| e.to_string()),
        };
        let sent = match reply {
            Ok(bytes) => query
                .reply(key.clone(), bytes)
                .encoding(
                    Encoding::APPLICATION_PROTOBUF.with_schema("google.protobuf.FileDescriptorSet"),
                )
                .wait(),
            Err(msg) => query.reply_err(msg).wait(),
        };
        if let Err(e) = sent {
            tracing::debug!("schema reply on {key} failed: {e}");
        }
    })?;
    let t2 = serve_queries(
        session,
        &topics::catalog_key(rig),
        "catalog",
        move |query| {
            let key = query.key_expr().clone();
            if let Err(e) = query
                .reply(key, catalog_json.clone())
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                tracing::debug!("catalog reply failed: {e}");
            }
        },
    )?;
    Ok(vec![t1, t2])
}
