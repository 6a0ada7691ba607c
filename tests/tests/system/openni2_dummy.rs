//! A scan whose camera is the real OpenNI2 driver on Debian's software device `Dummy`
//! (`configs/openni2-dummy.toml`; every other device simulated), read back by the
//! Python `mcap` reader and by vinescan's own.
//!
//! The only test in this binary that opens `Dummy`: Debian's Dummy device crashes a
//! process that re-opens it (drivers/openni2/tests/dummy.rs has the measurements).

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::config_file;
use vinescan_protocol::config::PlanOverrides;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{finished_scan_of, repo_root, run_python};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scan_with_the_openni2_dummy_camera_records_depth_the_python_reader_decodes() {
    let path = repo_root().join("configs/openni2-dummy.toml");
    let mut loaded = config_file::load(&path).expect("configs/openni2-dummy.toml loads");
    loaded.config.zenoh.enabled = false;
    let out = tempfile::tempdir().unwrap();
    let outcome = finished_scan_of(
        loaded,
        out.path(),
        PlanOverrides::default(),
        Duration::from_secs(120),
    )
    .await;
    assert_eq!(outcome.report.points_done, 9);
    assert_eq!(outcome.report.depth_frames, 18);

    let args = vec![
        outcome.mcap.display().to_string(),
        "--points".into(),
        "9".into(),
        "--recordings".into(),
        "1".into(),
        "--depth-frames".into(),
        "2".into(),
    ];
    let (ok, json, log) = tokio::task::spawn_blocking(move || {
        run_python("read_mcap.py", &args, Duration::from_secs(300))
    })
    .await
    .unwrap();
    assert!(ok, "independent reader failed: {log}");
    assert_eq!(
        json["depth_sizes"],
        serde_json::json!([[320, 240]]),
        "{log}"
    );
    // Dummy's pattern measures some pixels in every frame.
    assert!(
        json["depth_nonzero_pixels"].as_u64().unwrap() >= 18,
        "{log}"
    );
    let camera: serde_json::Value =
        serde_json::from_str(json["devices"]["camera"].as_str().unwrap()).unwrap();
    assert_eq!(camera["kind"], "openni2", "{log}");
    assert!(
        camera["model"].as_str().unwrap().contains("(Dummy)"),
        "{log}"
    );

    // vinescan's own reader decodes every frame back, at its point, in order.
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    let mut frames = 0;
    let mut last = None;
    for p in scan.points() {
        assert_eq!(p.depth_frames.len(), 2);
        for d in &p.depth_frames {
            assert_eq!(d.frame.depth.len(), 320 * 240);
            assert_eq!(d.frame.intrinsics.width, 320);
            assert!(d.frame.color.is_none() && d.frame.ir.is_none());
            if let Some(prev) = last {
                assert!(d.frame.acquired_at > prev);
            }
            last = Some(d.frame.acquired_at);
            frames += 1;
        }
    }
    assert_eq!(frames, 18);
}
