//! `vinescan process` on a simulated two-phase scan: the streamed reader sees exactly the
//! recordings `ScanFile` decodes, and the PLY export reads back with the Python `plyfile`
//! package (not vinescan's writer): voxel counts equal the volumes' `mean_voxels`, every
//! isosurface is closed and wound outward.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::process_ops::{process_file, write_ply, write_png};
use vinescan_protocol::config::{PlanOverrides, ProcessingConfig};
use vinescan_recording::{ScanFile, ScanStream};
use vinescan_system_tests::{finished_scan, run_python};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn process_streams_the_scan_and_its_ply_export_reads_back_with_plyfile() {
    let out = tempfile::tempdir().unwrap();
    let outcome = finished_scan(
        out.path(),
        PlanOverrides {
            width_mm: Some(200.0),
            height_mm: Some(150.0),
            recordings_per_point: Some(4),
            phases: Some(vec!["static".into(), "agitated".into()]),
            ..Default::default()
        },
        Duration::from_secs(300),
    )
    .await;
    let file = outcome.mcap.clone();

    // The stream yields every point once, with the recordings ScanFile decodes.
    let whole = ScanFile::open(&file).unwrap();
    let mut stream = ScanStream::open(&file).unwrap();
    assert_eq!(stream.scan_id(), whole.scan_id());
    let streamed: Vec<_> = stream.points().collect::<Result<_, _>>().unwrap();
    assert_eq!(streamed.len(), whole.points().len());
    for s in &streamed {
        let p = whole.point(s.phase_index, s.point_index).unwrap();
        assert_eq!(s.recordings, p.recordings);
    }

    let cfg = ProcessingConfig::default();
    let report = process_file(&mut stream, &cfg, 2).unwrap();
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.processed, streamed.len());
    let ply_dir = out.path().join("ply");
    let png_dir = out.path().join("png");
    std::fs::create_dir_all(&ply_dir).unwrap();
    std::fs::create_dir_all(&png_dir).unwrap();
    let plys = write_ply(&ply_dir, &report.volume, &cfg).unwrap();
    assert_eq!(plys.len(), 2 * 3);
    let pngs = write_png(&png_dir, &report.volume, &cfg).unwrap();
    assert!(pngs.len() >= 2 * report.volume.ny, "{pngs:?}");
    assert!(pngs.iter().all(|p| p.exists()));

    let args = vec![ply_dir.display().to_string()];
    let (ok, json, log) = tokio::task::spawn_blocking(move || {
        run_python("read_ply.py", &args, Duration::from_secs(120))
    })
    .await
    .unwrap();
    assert!(ok, "plyfile check failed: {log}");
    let volumes = report.volume.region_volumes(&cfg);
    for (pi, phase) in report.volume.phases.iter().enumerate() {
        let all = volumes[pi][0];
        assert!(all.mean_voxels > 0, "{}", phase.name);
        let voxels = &json["files"][format!("{}_voxels.ply", phase.name)];
        assert_eq!(voxels["format"], "<", "{log}");
        assert_eq!(voxels["vertices"], all.mean_voxels as u64, "{log}");
        assert_eq!(
            voxels["moving"],
            (all.mean_voxels - all.filtered_voxels) as u64,
            "{log}"
        );
        // Right-handed: z = −depth, inside the processed range.
        let z = voxels["z_range"].as_array().unwrap();
        assert!(z[0].as_f64().unwrap() >= -cfg.range_max_mm, "{log}");
        assert!(z[1].as_f64().unwrap() <= -cfg.range_min_mm, "{log}");
        for suffix in ["isosurface", "isosurface_filtered"] {
            let mesh = &json["files"][format!("{}_{suffix}.ply", phase.name)];
            assert_eq!(mesh["closed"], true, "{log}");
            if suffix == "isosurface" {
                assert!(mesh["volume_ml"].as_f64().unwrap() > 0.0, "{log}");
            }
        }
        eprintln!(
            "{}: {} voxels ({} mL), {} still; isosurface {} mL, filtered {} mL",
            phase.name,
            all.mean_voxels,
            all.mean_ml,
            all.filtered_voxels,
            json["files"][format!("{}_isosurface.ply", phase.name)]["volume_ml"],
            json["files"][format!("{}_isosurface_filtered.ply", phase.name)]["volume_ml"],
        );
    }
}
