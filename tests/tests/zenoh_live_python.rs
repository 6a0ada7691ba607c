//! A Python `eclipse-zenoh` client starts a scan on the daemon over the control plane,
//! decodes live recordings and status with the schemas it fetched from the queryable.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan_system_tests::{free_endpoint, run_python, sim_config};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_subscriber_decodes_live_recordings_and_status() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let loaded = sim_config(Some(endpoint.clone()));
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Abort)
        .await
        .unwrap();
    vinescan::control::serve(rig.clone()).await.unwrap();
    // A smaller plan than the default keeps the test short: 6 × 3 points × 5 recordings.
    let start = r#"{"width_mm": 100, "height_mm": 100, "recordings_per_point": 5}"#.to_string();
    let args = vec![
        endpoint,
        "sim".into(),
        "--start".into(),
        start,
        "--timeout".into(),
        "120".into(),
    ];
    let (ok, json, log) = tokio::task::spawn_blocking(move || {
        run_python("zenoh_client.py", &args, Duration::from_secs(180))
    })
    .await
    .unwrap();
    assert!(ok, "python zenoh client failed: {log}");
    assert!(json["recordings_received"].as_u64().unwrap() > 0, "{log}");
    assert_eq!(json["last_status"]["points_done"], 18, "{log}");
    assert_eq!(json["last_status"]["recordings_done"], 90, "{log}");
    // Live may drop, the file never does. The status says finished just before the
    // recorder closes the file, so give the rename a moment.
    let mut files = Vec::new();
    for _ in 0..300 {
        files = std::fs::read_dir(out.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect::<Vec<_>>();
        if files.len() == 1 && files[0].extension().is_some_and(|e| e == "mcap") {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let _ = &files;
    let files: Vec<_> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        files[0].extension().is_some_and(|e| e == "mcap"),
        "{files:?}"
    );
    tokio::time::timeout(Duration::from_secs(10), rig.close())
        .await
        .unwrap();
}

/// A subscriber that takes 20 ms per recording cannot keep up with the scan: live
/// messages are dropped and counted, the scan is not slowed to its pace, and the MCAP
/// file still holds every recording.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_subscriber_loses_live_messages_counted_never_recorded_ones() {
    let out = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let rig = Rig::open(
        sim_config(Some(endpoint.clone())),
        Some(out.path().to_owned()),
        FaultPolicy::Abort,
    )
    .await
    .unwrap();
    vinescan::control::serve(rig.clone()).await.unwrap();
    // 6 × 3 points × 20 recordings = 360 recordings.
    let start = r#"{"width_mm": 100, "height_mm": 100}"#.to_string();
    let args = vec![
        endpoint,
        "sim".into(),
        "--start".into(),
        start,
        "--timeout".into(),
        "120".into(),
        "--slow-ms".into(),
        "20".into(),
    ];
    let (ok, json, log) = tokio::task::spawn_blocking(move || {
        run_python("zenoh_client.py", &args, Duration::from_secs(180))
    })
    .await
    .unwrap();
    assert!(ok, "python zenoh client failed: {log}");
    let received = json["recordings_received"].as_u64().unwrap();
    let dropped = json["last_status"]["live_dropped"].as_u64().unwrap();
    assert_eq!(json["last_status"]["recordings_done"], 360, "{log}");
    assert!(
        received < 360,
        "a 20 ms/message subscriber cannot see all 360: {log}"
    );
    assert!(dropped > 0, "drops are counted: {log}");
    // The file has everything.
    let mut mcap = None;
    for _ in 0..300 {
        mcap = std::fs::read_dir(out.path())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|e| e == "mcap"));
        if mcap.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let bytes = std::fs::read(mcap.expect("the recording is closed")).unwrap();
    let acoustic = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter(|m| m.as_ref().unwrap().channel.topic == "/acoustic")
        .count();
    assert_eq!(acoustic, 360);
    tokio::time::timeout(Duration::from_secs(10), rig.close())
        .await
        .unwrap();
}
