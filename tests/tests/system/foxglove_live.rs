//! The live view in Foxglove over the Foxglove WebSocket protocol: a client offering the
//! protocol's old name (as Foxglove Studio does) is accepted, sees every stream
//! advertised with its schema, and receives every message of the scan or has it counted
//! as dropped; static transforms reach a viewer that subscribes late.

#![allow(clippy::unwrap_used)]

use futures_util::{SinkExt, StreamExt};
use std::collections::HashMap;
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_system_tests::sim_config;

type Ws = tokio_tungstenite::WebSocketStream<tokio::net::TcpStream>;

async fn connect(addr: std::net::SocketAddr, protocol: &str) -> (Ws, String) {
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", protocol.parse().unwrap());
    let (ws, res) = tokio_tungstenite::client_async(req, tcp).await.unwrap();
    let chosen = res
        .headers()
        .get("Sec-WebSocket-Protocol")
        .unwrap()
        .to_str()
        .unwrap()
        .to_owned();
    (ws, chosen)
}

async fn next_json(ws: &mut Ws) -> serde_json::Value {
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap()
        {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            _ => continue,
        }
    }
}

/// Subscribes to every advertised channel, subscription id = channel id + `offset`.
async fn subscribe_all(ws: &mut Ws, channel_ids: impl Iterator<Item = u64>, offset: u64) {
    let subs: Vec<_> = channel_ids
        .map(|id| serde_json::json!({"id": id + offset, "channelId": id}))
        .collect();
    ws.send(Message::text(
        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_viewer_gets_every_message_or_its_drop_is_counted() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(None);
    loaded.config.foxglove.listen = Some("127.0.0.1:0".into());
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Abort)
        .await
        .unwrap();
    let addr = rig.foxglove_addr().unwrap();
    // A client that is not a Foxglove viewer is refused.
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("ws://{addr}/").into_client_request().unwrap();
    assert!(tokio_tungstenite::client_async(req, tcp).await.is_err());

    let (mut ws, chosen) = connect(addr, "foxglove.websocket.v1").await;
    assert_eq!(chosen, "foxglove.websocket.v1");
    let info = next_json(&mut ws).await;
    assert_eq!(info["op"], "serverInfo", "{info}");
    let adv = next_json(&mut ws).await;
    assert_eq!(adv["op"], "advertise", "{adv}");
    let channels = adv["channels"].as_array().unwrap();
    let topics: HashMap<u64, String> = channels
        .iter()
        .map(|c| {
            assert_eq!(c["encoding"], "protobuf");
            assert!(!c["schema"].as_str().unwrap().is_empty());
            (
                c["id"].as_u64().unwrap(),
                c["topic"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert!(topics.values().any(|t| t == "/acoustic"));
    assert!(topics.values().any(|t| t == "/tf_static"));
    subscribe_all(&mut ws, topics.keys().copied(), 100).await;
    let plan = PlanOverrides {
        width_mm: Some(60.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(4),
        ..Default::default()
    };
    let handle = rig.start_scan(&plan).await.unwrap();
    let mut received: HashMap<String, u64> = HashMap::new();
    let reader = async {
        loop {
            let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(3), ws.next()).await
            else {
                break;
            };
            if let Message::Binary(b) = m {
                assert_eq!(b[0], 1, "message data opcode");
                let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
                let topic = topics[&u64::from(sub - 100)].clone();
                *received.entry(topic).or_default() += 1;
            }
        }
    };
    let (outcome, ()) = tokio::join!(handle.done, reader);
    let outcome = outcome.unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    let f = rig.foxglove().unwrap();
    let dropped = f.dropped();
    let acoustic = received.get("/acoustic").copied().unwrap_or(0);
    assert_eq!(
        acoustic + dropped.min(outcome.report.recordings),
        outcome.report.recordings,
        "received {received:?}, dropped {dropped}"
    );
    assert_eq!(received.get("/tf_static"), Some(&3), "{received:?}");
    assert_eq!(received.get("/gantry/pose"), Some(&8), "{received:?}");
    eprintln!(
        "foxglove live: received {} messages ({acoustic} of {} recordings), dropped {dropped}",
        received.values().sum::<u64>(),
        outcome.report.recordings
    );

    // A viewer that subscribes after the scan started still gets the transforms.
    let (mut late, chosen) = connect(addr, "foxglove.sdk.v1").await;
    assert_eq!(chosen, "foxglove.sdk.v1");
    next_json(&mut late).await;
    let adv = next_json(&mut late).await;
    let tf = adv["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/tf_static")
        .unwrap()["id"]
        .as_u64()
        .unwrap();
    late.send(Message::text(
        serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": tf}]})
            .to_string(),
    ))
    .await
    .unwrap();
    let mut latched = 0;
    while let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(2), late.next()).await {
        if matches!(m, Message::Binary(_)) {
            latched += 1;
            if latched == 3 {
                break;
            }
        }
    }
    assert_eq!(latched, 3, "the latched static transforms");
    rig.close().await;
}

/// A viewer that stops reading loses live messages, counted in the scan's
/// `live_dropped`; the scan is not slowed and the file has everything.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_viewer_loses_counted_live_messages_never_recorded_ones() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(None);
    loaded.config.foxglove.listen = Some("127.0.0.1:0".into());
    loaded.config.foxglove.queue_depth = 4;
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Abort)
        .await
        .unwrap();
    let (mut ws, _) = connect(rig.foxglove_addr().unwrap(), "foxglove.websocket.v1").await;
    next_json(&mut ws).await;
    let adv = next_json(&mut ws).await;
    let ids: Vec<u64> = adv["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    subscribe_all(&mut ws, ids.into_iter(), 0).await;
    // Never read again: the socket's buffers fill, then the queue drops.
    let plan = PlanOverrides {
        width_mm: Some(200.0),
        height_mm: Some(100.0),
        recordings_per_point: Some(10),
        ..Default::default()
    };
    let handle = rig.start_scan(&plan).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .expect("a stalled viewer does not stall the scan")
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    assert_eq!(outcome.report.recordings, 33 * 10);
    let dropped = rig.foxglove().unwrap().dropped();
    assert!(dropped > 0, "a stalled viewer must lose something");
    assert_eq!(outcome.report.live_dropped, dropped);
    eprintln!("foxglove stalled viewer: {dropped} live messages dropped and counted");
    drop(ws);
    rig.close().await;
}
