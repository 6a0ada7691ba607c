//! The default scan (216 points × 20 recordings, one depth frame per point, time scale 0),
//! read back by the Python `mcap` + `mcap-protobuf-support` packages.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::Duration;
use vinescan::cli::{run_scan, ScanRequest};
use vinescan::engine::FaultPolicy;
use vinescan_protocol::config::PlanOverrides;
use vinescan_system_tests::{finished_scan, free_endpoint, read_mcap_in_python, sim_config};

/// Runs `tests/python/read_mcap.py` on `file`; asserts it succeeded.
async fn read_back(file: &Path, points: u32, recordings: u32) -> (serde_json::Value, String) {
    read_mcap_in_python(
        file,
        points.into(),
        recordings.into(),
        Duration::from_secs(600),
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn default_scan_reads_back_with_the_python_mcap_reader() {
    let out = tempfile::tempdir().unwrap();
    let req = ScanRequest {
        loaded: sim_config(Some(free_endpoint())),
        overrides: PlanOverrides::default(),
        out: Some(out.path().to_owned()),
        fault_policy: FaultPolicy::Abort,
        progress: false,
    };
    let outcome = tokio::time::timeout(
        Duration::from_secs(600),
        run_scan(req, std::future::pending()),
    )
    .await
    .expect("the default scan finishes")
    .expect("the scan runs");
    assert!(outcome.finished(), "{}", outcome.report.message);
    assert_eq!(outcome.report.points_done, 216);
    assert_eq!(outcome.report.recordings, 216 * 20);
    assert_eq!(outcome.report.depth_frames, 216);
    assert!(outcome.mcap.extension().is_some_and(|e| e == "mcap"));
    let (json, log) = read_back(&outcome.mcap, 216, 20).await;
    assert_eq!(json["ok"], true, "{log}");
    assert_eq!(json["topics"]["/acoustic"], 216 * 20, "{log}");
    assert_eq!(json["topics"]["/gantry/pose"], 216, "{log}");
    assert_eq!(json["compression"], serde_json::json!(["zstd"]), "{log}");
}

/// Two phases (`static`, then `agitated` with the fan on) record the raster twice; the
/// independent reader sees every (phase, point) with all its recordings.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_phase_scan_records_each_phase_in_full() {
    let out = tempfile::tempdir().unwrap();
    let outcome = finished_scan(
        out.path(),
        PlanOverrides {
            width_mm: Some(100.0),
            height_mm: Some(50.0),
            recordings_per_point: Some(3),
            phases: Some(vec!["static".into(), "agitated".into()]),
            ..Default::default()
        },
        Duration::from_secs(120),
    )
    .await;
    assert_eq!(outcome.report.points_done, 2 * 12);
    let (json, log) = read_back(&outcome.mcap, 24, 3).await;
    assert_eq!(json["points_with_recordings"], 24, "{log}");
    assert_eq!(json["topics"]["/acoustic"], 72, "{log}");
}

/// A simulated camera with `ir = true` records a `mono16` infrared image beside every
/// depth frame, on `/ir/image`, which the independent reader decodes and vinescan's own
/// reader pairs with its depth frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infrared_images_are_recorded_beside_their_depth_frames() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(None);
    loaded
        .config
        .devices
        .camera
        .driver
        .insert("ir".into(), serde_json::json!(true));
    let outcome = vinescan_system_tests::finished_scan_of(
        loaded,
        out.path(),
        PlanOverrides {
            width_mm: Some(100.0),
            height_mm: Some(50.0),
            recordings_per_point: Some(1),
            ..Default::default()
        },
        Duration::from_secs(120),
    )
    .await;
    let points = outcome.report.points_done;
    let (json, log) = read_back(&outcome.mcap, u32::try_from(points).unwrap(), 1).await;
    assert_eq!(json["ok"], true, "{log}");
    assert_eq!(json["ir_images"], points, "{log}");
    let scan = vinescan_recording::ScanFile::open(&outcome.mcap).unwrap();
    for p in scan.points() {
        for d in &p.depth_frames {
            let ir = d.frame.ir.as_ref().expect("an infrared image");
            assert_eq!(ir.mono16.len(), d.frame.depth.len());
            // The vine returns light where the camera measured depth.
            let lit = ir
                .mono16
                .iter()
                .zip(&d.frame.depth)
                .filter(|(i, z)| **i > 0 && **z > 0);
            assert!(lit.count() > 0);
        }
    }
}
