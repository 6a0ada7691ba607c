//! Issue 9's validation claims on the default experiment scene (`configs/sim.toml`'s
//! `[sim.world]`: a canopy 500–900 mm from the array in front of a ≈ 590 mL bunch at
//! 1100 mm), scanned static and agitated (fan on) over the default 24 × 9 grid with
//! fewer recordings per point than the thesis's 20 (to keep the test short), and
//! processed offline as `vinescan process` does, with the regions of
//! `configs/experiment-process.toml`. docs/VALIDATION.md has the full-scan table; this
//! test asserts only what held there and follows from the physics:
//! - averaging with the fan on reduces the leaves' volume (a swaying leaf's echoes
//!   add incoherently in the mean), in every mode;
//! - the variance filter removes most of the agitated leaves' volume while keeping
//!   most of the bunch, in every mode, with the correlated method;
//! - near-field focusing gives a tighter (smaller) bunch volume than the far field.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::process_ops::process_file;
use vinescan_protocol::config::{PlanOverrides, ProcessingConfig, ProcessingMode, VarianceMethod};
use vinescan_recording::ScanStream;
use vinescan_system_tests::{finished_scan, repo_root};

/// Recordings per point (the thesis: 20).
const RECORDINGS: u32 = 6;

/// `[processing]` of configs/experiment-process.toml with `mode` and `method`.
fn processing(mode: ProcessingMode, method: VarianceMethod) -> ProcessingConfig {
    let path = repo_root().join("configs/experiment-process.toml");
    let mut cfg = vinescan::config_file::load(&path)
        .expect("configs/experiment-process.toml loads")
        .config
        .processing;
    cfg.mode = mode;
    cfg.variance_method = method;
    cfg
}

/// (static mean, agitated mean, agitated variance-filtered) mL of `region` (0 leaves,
/// 1 bunch).
fn volumes(path: &std::path::Path, cfg: &ProcessingConfig, region: usize) -> [f64; 3] {
    let mut file = ScanStream::open(path).expect("the scan opens");
    let report = process_file(&mut file, cfg, 2).expect("the scan processes");
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    let v = report.volume.region_volumes(cfg);
    [
        v[0][region].mean_ml,
        v[1][region].mean_ml,
        v[1][region].variance_filtered_ml,
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fan_averaging_variance_filtering_and_focusing_on_the_experiment_scene() {
    let out = tempfile::tempdir().unwrap();
    let outcome = finished_scan(
        out.path(),
        PlanOverrides {
            recordings_per_point: Some(RECORDINGS),
            depth_frames_per_point: Some(0),
            phases: Some(vec!["static".into(), "agitated".into()]),
            ..Default::default()
        },
        Duration::from_secs(300),
    )
    .await;
    assert_eq!(outcome.report.points_done, 2 * 216);
    let file = outcome.mcap.clone();
    let mut bunch = Vec::new();
    for mode in [
        ProcessingMode::Far,
        ProcessingMode::Near,
        ProcessingMode::NearTx,
    ] {
        let cfg = processing(mode, VarianceMethod::Correlated);
        let leaves = volumes(&file, &cfg, 0);
        let grapes = volumes(&file, &cfg, 1);
        eprintln!(
            "{}: leaves {leaves:?} mL, bunch {grapes:?} mL (static, agitated, filtered)",
            mode.name()
        );
        assert!(
            leaves[1] < leaves[0],
            "{}: fan-on averaging should shrink the leaves: {leaves:?}",
            mode.name()
        );
        assert!(
            leaves[2] < 0.5 * leaves[1],
            "{}: the variance filter should remove most leaves: {leaves:?}",
            mode.name()
        );
        assert!(
            grapes[2] > 0.7 * grapes[1],
            "{}: the variance filter should keep the bunch: {grapes:?}",
            mode.name()
        );
        bunch.push(grapes[0]);
    }
    assert!(
        bunch[1] < bunch[0] && bunch[2] < bunch[0],
        "near-field bunch volumes {:?} should be below the far field's {}",
        &bunch[1..],
        bunch[0]
    );
}
