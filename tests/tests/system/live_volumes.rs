//! Live acoustic volumes: a simulated scan processed point by point as it runs gives
//! the same volumes as `vinescan process` on its file, and records what the viewer and
//! remote clients see (voxels per point, the final volume scene, the quality of every
//! recording, the volumes in the status and the metadata).

use mcap::MessageStream;
use std::collections::BTreeMap;
use std::time::Duration;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::proto::{foxglove, v1};
use vinescan_recording::ScanFile;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scan_processed_live_matches_the_offline_pipeline_and_records_its_volumes() {
    let dir = tempfile::tempdir().unwrap();
    let loaded = vinescan_system_tests::sim_config(None);
    let cfg = loaded.config.processing.clone();
    assert!(cfg.live, "configs/sim.toml processes scans live");
    let outcome = vinescan_system_tests::finished_scan_of(
        loaded,
        dir.path(),
        PlanOverrides {
            width_mm: Some(100.0),
            height_mm: Some(50.0),
            recordings_per_point: Some(4),
            phases: Some(vec!["static".into(), "agitated".into()]),
            ..Default::default()
        },
        Duration::from_secs(240),
    )
    .await;
    let points = outcome.report.points_done;
    assert_eq!(points, 24);
    let live = outcome
        .volumes
        .as_ref()
        .expect("the scan was processed live");
    assert_eq!(live.processed as u64, points);
    assert!(live.problems.is_empty(), "{:?}", live.problems);

    // The summary's volumes are those of the offline pipeline on the same file.
    let summary = vinescan::cli::summary_json(&outcome);
    let live_json = summary
        .volumes_ml
        .clone()
        .expect("volumes_ml in the summary");
    let file = ScanFile::open(&outcome.mcap).unwrap();
    let mut stream = vinescan_recording::ScanStream::open(&outcome.mcap).unwrap();
    let offline = vinescan::process_ops::process_file(&mut stream, &cfg, 1).unwrap();
    assert!(offline.problems.is_empty(), "{:?}", offline.problems);
    let offline_json = vinescan::volume_report::volumes_ml(&offline.volume, &cfg);
    assert_eq!(live_json, offline_json);
    for phase in ["static", "agitated"] {
        let all = &live_json[phase]["all"];
        assert!(
            all["mean_voxels"].as_u64().unwrap() > 0,
            "{phase}: no occupied voxel in {live_json}"
        );
        assert!(all["variance_filtered_voxels"].as_u64() <= all["mean_voxels"].as_u64());
    }
    let processing = summary.processing.expect("processing in the summary");
    assert_eq!(processing["points_processed"], points);
    assert_eq!(processing["mode"], cfg.mode.name());

    // What the file holds for the viewer and for later.
    let bytes = std::fs::read(&outcome.mcap).unwrap();
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    let mut last_status = None;
    let mut scene = None;
    let mut voxel_points = 0;
    for m in MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        *count.entry(topic.clone()).or_default() += 1;
        match topic.as_str() {
            "/scan/status" => {
                last_status = Some(<v1::ScanStatus as prost::Message>::decode(&m.data[..]).unwrap())
            }
            "/acoustic/volume" => {
                scene =
                    Some(<foxglove::SceneUpdate as prost::Message>::decode(&m.data[..]).unwrap())
            }
            "/acoustic/voxels" => {
                let c = <foxglove::PointCloud as prost::Message>::decode(&m.data[..]).unwrap();
                assert_eq!(c.frame_id, "vine");
                assert_eq!(c.data.len() % c.point_stride as usize, 0);
                voxel_points += c.data.len() / c.point_stride as usize;
            }
            "/acoustic/quality" => {
                let q = <v1::RecordingQuality as prost::Message>::decode(&m.data[..]).unwrap();
                assert!(
                    q.passed,
                    "a simulated recording failed its gates: {:?}",
                    q.failures
                );
                assert!(q.recorded);
            }
            _ => {}
        }
    }
    assert_eq!(
        count["/acoustic/voxels"] as u64, points,
        "one voxel cloud per point"
    );
    assert!(voxel_points > 0);
    assert_eq!(count["/acoustic/volume"], 1);
    assert_eq!(count["/acoustic/quality"] as u64, outcome.report.recordings);
    // Every depth frame was searched for berries or counted as dropped.
    let berries = outcome.berries.expect("the live berry search ran");
    assert_eq!(
        berries.frames_searched + berries.frames_dropped,
        outcome.report.depth_frames
    );
    assert_eq!(count["/berries"] as u64, berries.frames_searched);
    assert_eq!(count["/depth/points"] as u64, berries.frames_searched);
    let scene = scene.unwrap();
    assert_eq!(scene.entities.len(), 2, "one entity per phase");
    let static_cubes = scene.entities[0].cubes.len() as u64;
    assert_eq!(
        static_cubes,
        live_json["static"]["all"]["mean_voxels"].as_u64().unwrap(),
        "a cube per occupied voxel"
    );
    // The last status carries the final volumes.
    let status = last_status.unwrap();
    assert_eq!(u64::from(status.points_processed), points);
    let v = status
        .volumes
        .iter()
        .find(|v| v.phase == "agitated" && v.region == "all")
        .expect("the agitated phase's volume in the status");
    assert_eq!(
        v.mean_ml,
        live_json["agitated"]["all"]["mean"].as_f64().unwrap()
    );
    assert_eq!(v.points, 12);
    let meta = file
        .metadata("acoustic_volumes")
        .expect("acoustic_volumes metadata");
    let recorded: serde_json::Value = serde_json::from_str(&meta["volumes_ml"]).unwrap();
    assert_eq!(recorded, live_json);
}
