//! The live view in Foxglove: a Foxglove WebSocket server (`[foxglove] listen`) with the
//! same channels, schemas and payloads as the MCAP file.
//!
//! It speaks the Foxglove WebSocket protocol's subset a viewer needs to watch a scan:
//! `serverInfo`, `advertise` (every stream, protobuf with its `FileDescriptorSet`),
//! `subscribe` / `unsubscribe`, and binary message data. The handshake accepts the
//! protocol under both its names, `foxglove.websocket.v1` (Foxglove Studio and apps up to
//! 2024) and `foxglove.sdk.v1` (current apps); Foxglove's own SDK server accepts only the
//! latter, which is why vinescan serves the protocol itself (on `tokio-tungstenite`).
//!
//! Never stalling acquisition: [`FoxgloveServer::offer`] only pushes into each subscribed
//! client's bounded drop-oldest queue, and counts what a slow client loses, as the Zenoh
//! path does. Transforms are latched: a viewer that subscribes to `/tf_static` or
//! `/gantry/pose` late still gets the latest static transforms and the recent poses at
//! once, so it can place the live volume's clouds, stamped with their data's (earlier)
//! time; one that subscribes to `/scan/status` gets the latest status at once.

use crate::drop_queue::DropOldestQueue;
use anyhow::Context;
use base64::Engine as _;
use bytes::Bytes;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;
use vinescan_protocol::schema::descriptor_set_for;
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics::{Stream, ALL_STREAMS, GANTRY_POSE, SCAN_STATUS, TF_STATIC};

/// The protocol's names, in the order the server prefers them.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// One message for one client: its subscription id, log time and payload.
#[derive(Debug, Clone)]
struct Frame {
    subscription: u32,
    log_time: u64,
    payload: Bytes,
}

impl Frame {
    /// The binary "message data" frame: opcode 1, subscription id (u32 LE), log time
    /// (u64 LE, ns), payload.
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(13 + self.payload.len());
        out.push(1);
        out.extend_from_slice(&self.subscription.to_le_bytes());
        out.extend_from_slice(&self.log_time.to_le_bytes());
        out.extend_from_slice(&self.payload);
        out
    }
}

/// A connected viewer.
struct Client {
    /// Channel id → subscription id.
    subscriptions: HashMap<u32, u32>,
    queue: Arc<DropOldestQueue<Frame>>,
}

struct Shared {
    clients: Mutex<HashMap<u64, Client>>,
    /// The latest static transforms, for late subscribers.
    latched: crate::sinks::LiveLatch,
    queue_depth: usize,
    /// Messages dropped for clients that disconnected (the live ones count in their queue).
    dropped_gone: AtomicU64,
    delivered: AtomicU64,
    advertise: String,
}

/// The channel id of a stream: its index in [`ALL_STREAMS`], from 1.
fn channel_id(stream: &Stream) -> Option<u32> {
    ALL_STREAMS
        .iter()
        .position(|s| s.name == stream.name)
        .map(|i| i as u32 + 1)
}

/// A running Foxglove WebSocket server.
pub struct FoxgloveServer {
    shared: Arc<Shared>,
    addr: SocketAddr,
    accept: tokio::task::JoinHandle<()>,
}

impl FoxgloveServer {
    /// Listens on `listen` (`HOST:PORT`; port 0 for any free one) and serves viewers
    /// until [`FoxgloveServer::close`].
    pub async fn start(listen: &str, rig: &str, queue_depth: usize) -> anyhow::Result<Self> {
        let mut channels = Vec::new();
        for (i, s) in ALL_STREAMS.iter().enumerate() {
            let schema = descriptor_set_for(s.schema)?;
            channels.push(json!({
                "id": i as u32 + 1,
                "topic": s.mcap_topic(),
                "encoding": "protobuf",
                "schemaName": s.schema,
                "schema": base64::engine::general_purpose::STANDARD.encode(schema),
                "schemaEncoding": "protobuf",
            }));
        }
        let advertise = json!({"op": "advertise", "channels": channels}).to_string();
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .with_context(|| format!("foxglove.listen: cannot listen on {listen}"))?;
        let addr = listener.local_addr()?;
        let shared = Arc::new(Shared {
            clients: Mutex::new(HashMap::new()),
            latched: crate::sinks::LiveLatch::default(),
            queue_depth,
            dropped_gone: AtomicU64::new(0),
            delivered: AtomicU64::new(0),
            advertise,
        });
        let info = json!({
            "op": "serverInfo",
            "name": format!("vinescan {} (rig {rig})", env!("CARGO_PKG_VERSION")),
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {},
            "sessionId": format!("{rig}-{}", std::process::id()),
        })
        .to_string();
        let accept = {
            let shared = shared.clone();
            tokio::spawn(async move {
                let mut next_id = 0u64;
                while let Ok((tcp, peer)) = listener.accept().await {
                    next_id += 1;
                    let id = next_id;
                    let shared = shared.clone();
                    let info = info.clone();
                    tokio::spawn(async move {
                        if let Err(e) = serve_client(shared, id, tcp, &info).await {
                            tracing::debug!("foxglove client {peer}: {e}");
                        }
                    });
                }
            })
        };
        Ok(Self {
            shared,
            addr,
            accept,
        })
    }

    /// Where the server listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Offers a message to every viewer subscribed to its stream; never waits. Static
    /// transforms are also kept for viewers that subscribe later.
    pub fn offer(&self, stream: &Stream, at: Timestamp, payload: Bytes) {
        let Some(channel) = channel_id(stream) else {
            return;
        };
        self.shared.latched.keep(stream, at, &payload);
        if let Ok(clients) = self.shared.clients.lock() {
            for c in clients.values() {
                if let Some(sub) = c.subscriptions.get(&channel) {
                    c.queue.push(Frame {
                        subscription: *sub,
                        log_time: at.as_nanos(),
                        payload: payload.clone(),
                    });
                }
            }
        }
    }

    /// Messages dropped so far because a viewer was slow.
    pub fn dropped(&self) -> u64 {
        let live: u64 = self
            .shared
            .clients
            .lock()
            .map(|c| c.values().map(|c| c.queue.dropped()).sum())
            .unwrap_or(0);
        live + self.shared.dropped_gone.load(Ordering::Relaxed)
    }

    /// Messages handed to viewers' connections so far.
    pub fn delivered(&self) -> u64 {
        self.shared.delivered.load(Ordering::Relaxed)
    }

    /// Viewers connected now.
    pub fn clients(&self) -> usize {
        self.shared.clients.lock().map(|c| c.len()).unwrap_or(0)
    }

    /// Stops accepting viewers and closes every connection once its queue is sent.
    pub async fn close(&self) {
        self.accept.abort();
        let queues: Vec<_> = self
            .shared
            .clients
            .lock()
            .map(|c| c.values().map(|c| c.queue.clone()).collect())
            .unwrap_or_default();
        for q in queues {
            q.close();
        }
    }
}

/// Picks the protocol name the client offers, preferring the current one.
fn choose_subprotocol(req: &Request) -> Option<&'static str> {
    let offered: Vec<String> = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(',').map(|p| p.trim().to_owned()))
        .collect();
    SUBPROTOCOLS
        .into_iter()
        .find(|p| offered.iter().any(|o| o == p))
}

async fn serve_client(
    shared: Arc<Shared>,
    id: u64,
    tcp: tokio::net::TcpStream,
    info: &str,
) -> anyhow::Result<()> {
    let callback = |req: &Request, mut res: Response| -> Result<Response, ErrorResponse> {
        match choose_subprotocol(req) {
            Some(p) => {
                res.headers_mut()
                    .insert("Sec-WebSocket-Protocol", HeaderValue::from_static(p));
                Ok(res)
            }
            None => {
                let mut e = ErrorResponse::new(Some(format!(
                    "offer one of the WebSocket subprotocols {SUBPROTOCOLS:?}"
                )));
                *e.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
                Err(e)
            }
        }
    };
    let ws = tokio_tungstenite::accept_hdr_async(tcp, callback).await?;
    let (mut tx, mut rx) = ws.split();
    tx.send(Message::text(info)).await?;
    tx.send(Message::text(shared.advertise.clone())).await?;
    let queue = Arc::new(DropOldestQueue::new(shared.queue_depth));
    if let Ok(mut c) = shared.clients.lock() {
        c.insert(
            id,
            Client {
                subscriptions: HashMap::new(),
                queue: queue.clone(),
            },
        );
    }
    let writer = {
        let queue = queue.clone();
        let shared = shared.clone();
        tokio::spawn(async move {
            while let Some(frame) = queue.pop().await {
                if tx.send(Message::binary(frame.encode())).await.is_err() {
                    break;
                }
                shared.delivered.fetch_add(1, Ordering::Relaxed);
            }
            let _ = tx.close().await;
        })
    };
    while let Some(msg) = rx.next().await {
        let text = match msg {
            Ok(Message::Text(t)) => t,
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => continue,
        };
        let Ok(v) = serde_json::from_str::<Value>(text.as_str()) else {
            continue;
        };
        handle_request(&shared, id, &queue, &v);
    }
    queue.close();
    writer.abort();
    if let Ok(mut c) = shared.clients.lock() {
        if let Some(gone) = c.remove(&id) {
            shared
                .dropped_gone
                .fetch_add(gone.queue.dropped(), Ordering::Relaxed);
        }
    }
    Ok(())
}

/// Handles `subscribe` and `unsubscribe`; other requests are not offered by this server.
fn handle_request(shared: &Shared, id: u64, queue: &DropOldestQueue<Frame>, v: &Value) {
    let tf_static = channel_id(&TF_STATIC);
    let gantry_pose = channel_id(&GANTRY_POSE);
    let scan_status = channel_id(&SCAN_STATUS);
    match v["op"].as_str() {
        Some("subscribe") => {
            let Some(subs) = v["subscriptions"].as_array() else {
                return;
            };
            let mut latched_for = None;
            let mut poses_for = None;
            let mut status_for = None;
            if let Ok(mut clients) = shared.clients.lock() {
                let Some(c) = clients.get_mut(&id) else {
                    return;
                };
                for s in subs {
                    let (Some(sub), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                        continue;
                    };
                    let (Ok(sub), Ok(ch)) = (u32::try_from(sub), u32::try_from(ch)) else {
                        continue;
                    };
                    c.subscriptions.insert(ch, sub);
                    if Some(ch) == tf_static {
                        latched_for = Some(sub);
                    }
                    if Some(ch) == gantry_pose {
                        poses_for = Some(sub);
                    }
                    if Some(ch) == scan_status {
                        status_for = Some(sub);
                    }
                }
            }
            let latched = [
                (latched_for, shared.latched.latest()),
                (poses_for, shared.latched.recent_poses()),
                (status_for, shared.latched.status().into_iter().collect()),
            ];
            for (sub, kept) in latched {
                let Some(sub) = sub else {
                    continue;
                };
                for (t, payload) in kept {
                    queue.push(Frame {
                        subscription: sub,
                        log_time: t.as_nanos(),
                        payload,
                    });
                }
            }
        }
        Some("unsubscribe") => {
            let Some(ids) = v["subscriptionIds"].as_array() else {
                return;
            };
            if let Ok(mut clients) = shared.clients.lock() {
                if let Some(c) = clients.get_mut(&id) {
                    let gone: Vec<u64> = ids.iter().filter_map(Value::as_u64).collect();
                    c.subscriptions
                        .retain(|_, sub| !gone.contains(&u64::from(*sub)));
                }
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_frames_follow_the_protocol() {
        let f = Frame {
            subscription: 7,
            log_time: 0x0102_0304_0506_0708,
            payload: Bytes::from_static(b"ab"),
        };
        assert_eq!(
            f.encode(),
            [1, 7, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'a', b'b']
        );
    }

    #[test]
    fn every_stream_has_a_channel() {
        for s in ALL_STREAMS {
            assert!(channel_id(&s).is_some());
        }
        assert_eq!(channel_id(&ALL_STREAMS[0]), Some(1));
    }
}
