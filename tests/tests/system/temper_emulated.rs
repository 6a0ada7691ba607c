//! The real `temper` driver on the TEMPerHUM emulator, through the daemon: a stick that
//! fails suspends the scan like any device; with `devices.env.fallback_temperature_c`
//! the point is recorded with the fallback instead, a warning says so, and the `/env`
//! message names the fallback as its source.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::config_file::LoadedConfig;
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::proto::v1::ScanState;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{emulated_config, finished_scan_of, wait_state};

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(100.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(1),
        depth_frames_per_point: Some(0),
        ..Default::default()
    }
}

/// The emulated rig with a garbled reply from the stick at its 4th reading.
fn with_garbled_reading(dir: &std::path::Path) -> LoadedConfig {
    let mut loaded = emulated_config(&dir.join("grbl"));
    loaded.config.emulators.get_mut("temper").unwrap().insert(
        "faults".into(),
        serde_json::json!([{"kind": "garbage", "after_queries": 3}]),
    );
    // One fault, no automatic retry: the tests check the suspension and the fallback.
    loaded.config.faults.retries = 0;
    loaded
}

/// The `sensor` field of every `/env` message, in order.
fn env_sources(path: &std::path::Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/env" {
            let r: vinescan_protocol::proto::v1::EnvReading =
                prost::Message::decode(m.data.as_ref()).unwrap();
            out.push(r.sensor);
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_reading_suspends_and_resume_reads_again() {
    let dir = tempfile::tempdir().unwrap();
    let loaded = with_garbled_reading(dir.path());
    let rig = Rig::open(loaded, Some(dir.path().join("out")), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    let s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(60)).await;
    assert!(s.fault_device.starts_with("env (temper)"), "{s:?}");
    assert_eq!(s.fault_kind, "protocol", "{s:?}");
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    let sources = env_sources(&outcome.mcap);
    assert_eq!(sources.len(), 12, "one reading per point");
    assert!(
        sources.iter().all(|s| s.contains("TEMPerHUM")),
        "{sources:?}"
    );
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_fallback_a_failed_reading_is_recorded_as_the_fallback_and_said() {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = with_garbled_reading(dir.path());
    loaded.config.devices.env.fallback_temperature_c = Some(18.5);
    let outcome = finished_scan_of(
        loaded,
        &dir.path().join("out"),
        plan(),
        Duration::from_secs(120),
    )
    .await;
    let sources = env_sources(&outcome.mcap);
    assert_eq!(sources.len(), 12, "one reading per point");
    let fallbacks: Vec<usize> = (0..sources.len())
        .filter(|&i| sources[i].starts_with("fallback: devices.env.fallback_temperature_c"))
        .collect();
    assert_eq!(fallbacks, [3], "the 4th reading failed: {sources:?}");
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    let point = scan.point(0, 3).unwrap();
    assert_eq!(point.env.as_ref().unwrap().temperature_c, 18.5);
    assert_eq!(
        point.recordings[0].temperature_c, 18.5,
        "and its recordings use it"
    );
    let other = scan.point(0, 4).unwrap();
    assert_ne!(other.env.as_ref().unwrap().temperature_c, 18.5);
    assert!(
        scan.events().iter().any(|e| e
            .message
            .contains("uses devices.env.fallback_temperature_c = 18.5 °C")),
        "a warning says so"
    );
}
