//! A Python `eclipse-zenoh` client starts a scan on the daemon over the control plane,
//! decodes live recordings and status with the schemas it fetched from the queryable.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan_system_tests::{free_endpoint, run_python, sim_config};

/// A rig serving the control plane on a fresh loopback endpoint.
async fn serving_rig(out: &Path) -> (Arc<Rig>, String) {
    let endpoint = free_endpoint();
    let rig = Rig::open(
        sim_config(Some(endpoint.clone())),
        Some(out.to_owned()),
        FaultPolicy::Abort,
    )
    .await
    .unwrap();
    vinescan::control::serve(rig.clone()).unwrap();
    (rig, endpoint)
}

/// Runs `tests/python/zenoh_client.py` against `endpoint`, starting a scan with `start`.
async fn python_client(
    endpoint: String,
    start: &str,
    extra: &[&str],
) -> (serde_json::Value, String) {
    let mut args = vec![
        endpoint,
        "sim".into(),
        "--start".into(),
        start.into(),
        "--timeout".into(),
        "120".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let (ok, json, log) = tokio::task::spawn_blocking(move || {
        run_python("zenoh_client.py", &args, Duration::from_secs(180))
    })
    .await
    .unwrap();
    assert!(ok, "python zenoh client failed: {log}");
    (json, log)
}

/// The one closed `.mcap` in `dir`. The status says finished just before the recorder
/// closes the file, so give the rename a moment.
async fn closed_recording(dir: &Path) -> PathBuf {
    for _ in 0..300 {
        let files: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        if let [only] = files.as_slice() {
            if only.extension().is_some_and(|e| e == "mcap") {
                return only.clone();
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("no closed recording in {}", dir.display());
}

fn acoustic_messages(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter(|m| m.as_ref().unwrap().channel.topic == "/acoustic")
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_subscriber_decodes_live_recordings_and_status() {
    use prost::Message;
    let out = tempfile::tempdir().unwrap();
    let (rig, endpoint) = serving_rig(out.path()).await;
    // A smaller plan than the default keeps the test short: 6 × 3 points × 5 recordings.
    let (json, log) = python_client(
        endpoint.clone(),
        r#"{"width_mm": 100, "height_mm": 100, "recordings_per_point": 5}"#,
        &[],
    )
    .await;
    assert!(json["recordings_received"].as_u64().unwrap() > 0, "{log}");
    assert_eq!(json["last_status"]["points_done"], 18, "{log}");
    assert_eq!(json["last_status"]["recordings_done"], 90, "{log}");
    // The latest status is also queryable, for a subscriber that lost it live.
    let latest = &json["latest_status_queried"];
    assert_eq!(latest["state"], "SCAN_STATE_FINISHED", "{log}");
    assert_eq!(latest["scan_id"], json["scan_id"], "{log}");
    assert_eq!(latest["recordings_done"], 90, "{log}");
    assert_eq!(acoustic_messages(&closed_recording(out.path()).await), 90);
    // A subscriber that comes after the scan started still gets the static transforms.
    let client = vinescan_protocol::config::ZenohConfig {
        enabled: true,
        mode: vinescan_protocol::config::ZenohMode::Client,
        listen: vec![],
        connect: vec![endpoint.clone()],
        multicast_scouting: false,
        live_queue_depth: 1,
        ..Default::default()
    };
    let session = vinescan::live::open_session(&client, "sim").await.unwrap();
    let replies = session
        .get("vinescan/sim/tf_static/**")
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let mut children = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        let sample = r.result().unwrap();
        let tf = vinescan_protocol::proto::foxglove::FrameTransform::decode(
            &*sample.payload().to_bytes(),
        )
        .unwrap();
        children.push(tf.child_frame_id);
    }
    children.sort();
    assert_eq!(children, ["array", "color_camera", "depth_camera"]);
    session.close().await.unwrap();
    tokio::time::timeout(Duration::from_secs(10), rig.close())
        .await
        .unwrap();
}

/// A subscriber that takes 100 ms per recording cannot keep up with the scan: it loses
/// live messages, the scan is not slowed to its pace, a subscriber that keeps up is not
/// held back by it (bulk streams are put with Zenoh's `Drop` congestion control), and the
/// MCAP file still holds every recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_subscriber_loses_live_messages_never_recorded_ones_nor_a_fast_ones() {
    let out = tempfile::tempdir().unwrap();
    let (rig, endpoint) = serving_rig(out.path()).await;
    // A second client that only watches, subscribed before the scan starts.
    let marks = tempfile::tempdir().unwrap();
    let ready = marks.path().join("watcher.ready");
    let watch_args = vec![
        endpoint.clone(),
        "sim".into(),
        "--watch".into(),
        ready.display().to_string(),
        "--timeout".into(),
        "150".into(),
    ];
    let watcher = tokio::task::spawn_blocking(move || {
        run_python("zenoh_client.py", &watch_args, Duration::from_secs(180))
    });
    for _ in 0..600 {
        if ready.exists() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        ready.exists(),
        "the watching client did not subscribe within 30 s"
    );
    // 6 × 3 points × 20 recordings = 360 recordings.
    let (json, log) = python_client(
        endpoint,
        r#"{"width_mm": 100, "height_mm": 100}"#,
        &["--slow-ms", "100"],
    )
    .await;
    let (ok, fast, fast_log) = watcher.await.unwrap();
    assert!(ok, "the watching client failed: {fast_log}");
    let received = json["recordings_received"].as_u64().unwrap();
    assert_eq!(json["last_status"]["recordings_done"], 360, "{log}");
    assert_eq!(
        json["latest_status_queried"]["recordings_done"], 360,
        "the slow subscriber's query for the latest status: {log}"
    );
    assert!(
        received < 360,
        "a 100 ms/message subscriber cannot see all 360: {log}"
    );
    let fast_received = fast["recordings_received"].as_u64().unwrap();
    let dropped = fast["last_status"]["live_dropped"].as_u64().unwrap();
    eprintln!("live: fast {fast_received}, slow {received}, daemon dropped {dropped}");
    // The watcher loses at most what the daemon's own queues dropped (counted), plus a
    // margin for a loaded machine, and is not held to the slow one's pace. Measured on a
    // loaded 2-core machine: fast 356, slow 134, dropped 0; with `Block` congestion for
    // the bulk streams it was fast 132, slow 138, dropped 220 (shared fate).
    assert!(
        fast_received + dropped >= 330 && fast_received >= 270 && fast_received > received,
        "the fast subscriber got {fast_received} (daemon dropped {dropped}), the slow one \
         {received}: {fast_log}"
    );
    assert_eq!(acoustic_messages(&closed_recording(out.path()).await), 360);
    tokio::time::timeout(Duration::from_secs(10), rig.close())
        .await
        .unwrap();
}
