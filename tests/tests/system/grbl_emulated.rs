//! The real `grbl` driver on the GRBL emulator's pseudo-terminal, through the daemon:
//! a default scan (with the `dt9836` driver on its emulator too) recorded like a
//! simulated one, with the same echoes, and each fault the emulator can inject
//! ending in a suspended scan with the gantry held and the fault named, which a resume
//! then finishes with no point skipped.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::gantry_control::GantryOp;
use vinescan_protocol::proto::v1::ScanState;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{emulated_config, finished_scan_of, sim_config, wait_state};

/// Topic → message count, and the metadata names, of a closed recording.
fn structure(path: &Path) -> (BTreeMap<String, u64>, Vec<String>) {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    let topics = summary
        .channels
        .values()
        .map(|c| {
            (
                c.topic.clone(),
                stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0),
            )
        })
        .collect();
    let mut meta: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.clone())
        .collect();
    meta.sort();
    (topics, meta)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emulated_default_scan_is_recorded_like_a_simulated_one() {
    let dir = tempfile::tempdir().unwrap();
    let emulated = finished_scan_of(
        emulated_config(&dir.path().join("grbl")),
        &dir.path().join("emulated"),
        PlanOverrides::default(),
        Duration::from_secs(300),
    )
    .await;
    let simulated = finished_scan_of(
        sim_config(None),
        &dir.path().join("sim"),
        PlanOverrides::default(),
        Duration::from_secs(300),
    )
    .await;
    let (e, em) = structure(&emulated.mcap);
    let (s, sm) = structure(&simulated.mcap);
    assert_eq!(e, s, "same topics and counts");
    assert_eq!(em, sm, "same metadata");
    let scan = ScanFile::open(&emulated.mcap).unwrap();
    let devices = scan.metadata("devices").cloned().unwrap_or_default();
    for driver in ["grbl", "dt9836", "temper"] {
        assert!(
            devices.values().any(|v| v.contains(driver)),
            "the recording names the {driver} driver: {devices:?}"
        );
    }
    // The same echoes: the DT9836 emulator records the same world with the same noise
    // as the simulated DAQ, from the D/A counts the driver sent rather than the
    // analytic chirp, so the records agree closely but not to the count. The two scans'
    // timelines also differ (GRBL's moves and polling against the simulated gantry's),
    // and the world's air temperature drifts with time: the speed of sound, so the echo
    // delays, differ by a little at each recording.
    //
    // With the array echo model (every element pair, leaf shadowing) the inner rings of
    // a few points decorrelate a little more than with the simple model: over the 45
    // recordings × 12 channels compared here the lowest was 0.967 (point 77, ring 2)
    // and the mean 0.9995. With the experiment scene's canopy at 500–900 mm the lowest
    // was 0.945 (point 155, ring 1), so every channel must exceed 0.9 and the mean 0.995.
    let sim = ScanFile::open(&simulated.mcap).unwrap();
    let mut compared = 0;
    let mut correlations = Vec::new();
    for (e, s) in scan.recordings().zip(sim.recordings()).step_by(97) {
        assert_eq!(
            (
                e.context.phase_index,
                e.context.point.index,
                e.recording_index
            ),
            (
                s.context.phase_index,
                s.context.point.index,
                s.recording_index
            )
        );
        assert!(
            (e.temperature_c - s.temperature_c).abs() < 0.5,
            "air temperatures {} and {} °C",
            e.temperature_c,
            s.temperature_c
        );
        for c in 0..e.frame.channel_count {
            let (a, b) = (e.frame.channel(c).unwrap(), s.frame.channel(c).unwrap());
            let dot: f64 = a
                .iter()
                .zip(b)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum();
            let na: f64 = a.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
            let nb: f64 = b.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
            let r = dot / (na * nb);
            correlations.push(r);
            assert!(
                r > 0.9,
                "point {} channel {c}: correlation {r}",
                e.context.point.index
            );
        }
        compared += 1;
    }
    assert!(compared >= 40, "compared {compared} recordings");
    let mean = correlations.iter().sum::<f64>() / correlations.len() as f64;
    assert!(mean > 0.995, "mean correlation {mean}");
}

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(300.0),
        height_mm: Some(150.0),
        recordings_per_point: Some(2),
        depth_frames_per_point: Some(0),
        ..Default::default()
    }
}

/// Scans with one emulator fault; expects a suspension whose message contains one of
/// `expect`, then (after `operator` if any: what a person at the rig would do) resumes
/// and expects every recording of the plan.
async fn fault_suspends_then_resume_finishes(
    fault: &str,
    expect: &[&str],
    operator: Option<GantryOp>,
) {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = emulated_config(&dir.path().join("grbl"));
    let faults: toml::Value = toml::from_str(&format!("f = [{{ {fault} }}]")).unwrap();
    let faults = serde_json::to_value(&faults["f"]).unwrap();
    loaded
        .config
        .emulators
        .get_mut("grbl")
        .unwrap()
        .insert("faults".into(), faults);
    // Short deadlines so that a lost reply is found quickly.
    loaded
        .config
        .devices
        .gantry
        .driver
        .insert("reply_timeout_s".into(), serde_json::json!(0.5));
    let planned = loaded.plan_with(&plan()).unwrap().total_recordings();
    let rig = Rig::open(loaded, Some(dir.path().join("out")), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    let s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(60)).await;
    assert!(s.fault_device.starts_with("gantry"), "{fault}: {s:?}");
    assert!(
        expect.iter().any(|e| s.message.contains(e)),
        "{fault}: expected one of {expect:?} in {:?}",
        s.message
    );
    // Held, or said truthfully that it could not be (a controller that is gone).
    assert!(
        s.message.contains("gantry held") || s.message.contains("HOLDING THE GANTRY FAILED"),
        "{fault}: {}",
        s.message
    );
    if let Some(op) = operator {
        rig.gantry(op).await.unwrap();
    }
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{fault}: {}", outcome.report.message);
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    assert_eq!(scan.recordings().count() as u64, planned, "{fault}");
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_reply_suspends_and_resume_finishes() {
    fault_suspends_then_resume_finishes(
        r#"kind = "drop_reply", after_lines = 15"#,
        &["no reply to `G21 G90 G53 G1"],
        None,
    )
    .await;
}

/// A status report garbled on the wire is read past (the next poll replaces it): the
/// scan goes on and finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_garbled_status_report_is_read_past() {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = emulated_config(&dir.path().join("grbl"));
    loaded.config.emulators.get_mut("grbl").unwrap().insert(
        "faults".into(),
        serde_json::json!([{"kind": "garble_line", "after_lines": 15}]),
    );
    let outcome = finished_scan_of(
        loaded,
        &dir.path().join("out"),
        plan(),
        Duration::from_secs(120),
    )
    .await;
    let planned = sim_config(None)
        .plan_with(&plan())
        .unwrap()
        .total_recordings();
    assert_eq!(outcome.report.recordings, planned);
}

/// A controller that stops answering `?` suspends the scan; it answers again only
/// after a reset, so the operator e-stops it (feed hold, reset) and resumes, and the
/// scan re-homes and finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_status_suspends_and_an_estop_then_resume_finishes() {
    fault_suspends_then_resume_finishes(
        r#"kind = "stall_status", after_lines = 15"#,
        &["stopped reporting"],
        Some(GantryOp::EStop),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hard_limit_alarm_suspends_and_resume_rehomes() {
    fault_suspends_then_resume_finishes(
        r#"kind = "alarm", code = 1, after_lines = 15"#,
        &["ALARM:1 (hard limit"],
        None,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hang_up_suspends_and_resume_reopens_and_rehomes() {
    fault_suspends_then_resume_finishes(
        r#"kind = "hang_up", after_lines = 15, reopen = true"#,
        &["disconnected"],
        None,
    )
    .await;
}
