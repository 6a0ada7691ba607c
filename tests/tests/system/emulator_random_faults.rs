//! Random faults from the emulators' `faults` lists (`probability`, `seed`) through the
//! daemon: an emulated scan (`configs/emulated.toml`: the real `grbl`, `dt9836` and
//! `temper` drivers on their emulators) with short A/D streams drawn at random on the
//! DT9836's transfers, garbled readings on the TEMPer's queries and hard-limit alarms
//! on the GRBL's lines, each from a fixed seed. The scan must end as the fault policy
//! (`daemon/src/fault_policy.rs`) says: the DAQ and the air sensor retried by
//! themselves, then suspended; the gantry never retried, suspended at once with the
//! gantry held and not moving; every suspension resumed; in the end every planned point
//! in the file with all its recordings, its frame and its reading, no failed attempt
//! kept (read back by `ScanFile` and by Python `mcap`).
//!
//! `--nocapture` prints what fired and how the scan ended.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::gantry_control::GantryOp;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};
use vinescan_protocol::topics;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{emulated_config, read_mcap_in_python, repo_root, wait_state};

/// Points of the plan: 100 × 50 mm in 20 × 50 mm steps.
const POINTS: u64 = 12;
/// Recordings per point.
const RECORDINGS: u32 = 3;

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(100.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(RECORDINGS),
        depth_frames_per_point: Some(1),
        settle_s: Some(0.1),
        ..Default::default()
    }
}

/// The emulated rig with random faults in all three emulators.
fn config(dir: &std::path::Path) -> vinescan::config_file::LoadedConfig {
    let mut loaded = emulated_config(&dir.join("grbl"));
    let c = &mut loaded.config;
    // One retry by itself: two failures in a row suspend the scan, so both paths run.
    c.faults.retries = 1;
    // Cheap recordings: the test is about the faults.
    c.sim.world.echo_model = vinescan_protocol::config::EchoModelKind::Simple;
    let set = |c: &mut vinescan_protocol::config::Config, emulator: &str, faults| {
        c.emulators
            .get_mut(emulator)
            .unwrap()
            .insert("faults".into(), faults);
    };
    // About 40 transfers an acquisition: a short stream in about one acquisition of two
    // (the retries' transfers draw too).
    set(
        c,
        "dt9836",
        serde_json::json!([{"kind": "short_read", "probability": 0.02, "seed": 4}]),
    );
    set(
        c,
        "temper",
        serde_json::json!([{"kind": "garbage", "probability": 0.3, "seed": 2}]),
    );
    set(
        c,
        "grbl",
        serde_json::json!([{"kind": "alarm", "code": 1, "probability": 0.03, "seed": 3}]),
    );
    // Short deadlines: a short stream is found by its margin.
    let daq = &mut c.devices.daq.driver;
    daq.insert("command_timeout_s".into(), serde_json::json!(0.5));
    daq.insert("stream_margin_s".into(), serde_json::json!(0.3));
    loaded
}

/// Waits until the scan is no longer suspended (after a resume).
async fn left_suspension(rig: &Rig) {
    let mut status = rig.status();
    tokio::time::timeout(Duration::from_secs(30), async {
        while status.borrow_and_update().state == ScanState::Suspended as i32 {
            status.changed().await.unwrap();
        }
    })
    .await
    .expect("the scan left the suspension after resume");
}

/// Checks one suspension: a fault of one of the three emulated devices, the gantry
/// held and not moving, the daemon answering; then resumes.
async fn check_and_resume(rig: &Rig, s: &ScanStatus, suspended: &mut Vec<String>) {
    assert!(
        ["daq (dt9836)", "env (temper)", "gantry (grbl)"]
            .iter()
            .any(|d| s.fault_device.starts_with(d)),
        "{s:?}"
    );
    assert!(s.message.contains("gantry held"), "{}", s.message);
    let (_, before) = rig.gantry(GantryOp::Status).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (_, after) = rig.gantry(GantryOp::Status).await.unwrap();
    assert_eq!(
        before.position, after.position,
        "the gantry moved while suspended: {}",
        s.message
    );
    let still = rig.status().borrow().clone();
    assert_eq!(still.state, ScanState::Suspended as i32);
    assert_eq!(still.recordings_done, s.recordings_done, "nothing recorded");
    suspended.push(format!("{} ({})", s.fault_device, s.fault_kind));
    rig.command(Command::Resume).await.unwrap();
    left_suspension(rig).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn random_emulator_faults_are_retried_or_suspended_and_nothing_is_lost() {
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let loaded = config(dir.path());
    let planned = loaded.plan_with(&plan()).unwrap();
    assert_eq!(planned.total_points() as u64, POINTS);
    let rig = Rig::open(loaded, Some(dir.path().join("out")), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    let mut done = handle.done;
    let mut suspended = Vec::new();
    let outcome = loop {
        tokio::select! {
            o = &mut done => break o.unwrap(),
            s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(90)) => {
                check_and_resume(&rig, &s, &mut suspended).await;
                assert!(suspended.len() < 20, "suspended again and again: {suspended:?}");
            }
        }
    };
    assert!(outcome.finished(), "{}", outcome.report.message);
    let recordings = POINTS * u64::from(RECORDINGS);
    assert_eq!(outcome.report.recordings, recordings);
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    // Every planned point, each with exactly its recordings, frame and reading.
    assert_eq!(scan.points().len() as u64, POINTS);
    for p in scan.points() {
        let idx: Vec<u32> = p.recordings.iter().map(|a| a.recording_index).collect();
        assert_eq!(idx, [0, 1, 2], "point {}", p.point_index);
        assert_eq!(p.depth_frames.len(), 1, "point {}", p.point_index);
        assert!(p.env.is_some(), "point {}", p.point_index);
        for r in &p.recordings {
            assert_eq!(r.frame.samples.len(), 12 * 4500, "whole records only");
        }
    }
    assert_eq!(
        scan.count(&topics::ACOUSTIC),
        recordings,
        "no failed attempt kept"
    );
    assert_eq!(scan.scan_outcome().unwrap()["state"], "finished");
    let events: Vec<&str> = scan.events().iter().map(|e| e.message.as_str()).collect();
    let retried = |device: &str| {
        events
            .iter()
            .filter(|e| e.starts_with(device) && e.contains("; retrying ("))
            .count()
    };
    let faulted = |device: &str| {
        events
            .iter()
            .filter(|e| e.starts_with("fault while") && e.contains(&format!(": {device}")))
            .count()
    };
    let (daq, env, gantry) = ("daq (dt9836)", "env (temper)", "gantry (grbl)");
    assert_eq!(retried(gantry), 0, "motion is never retried: {events:?}");
    assert_eq!(
        faulted(daq) + faulted(env) + faulted(gantry),
        suspended.len(),
        "one fault event a suspension: {events:?}"
    );
    // The seeds fire in each emulator during this scan (the counts below were those
    // of the runs so far: DAQ 7 retried and 3 suspended, env 1 retried, gantry 1
    // suspended; a slower machine may poll the board a different number of times).
    assert!(retried(daq) > 0, "no DAQ fault retried: {events:?}");
    // The idempotent steps suspend only after their retry (each fault here is one the
    // policy retries: a timeout, a protocol error).
    assert!(retried(daq) >= faulted(daq), "{events:?}");
    assert!(retried(env) >= faulted(env), "{events:?}");
    assert!(retried(env) + faulted(env) > 0, "no env fault: {events:?}");
    assert!(faulted(gantry) > 0, "no gantry alarm: {events:?}");
    println!(
        "random emulator faults: DAQ {} retried, {} suspended; env {} retried, {} \
         suspended; gantry {} suspended (0 retried); {} resumes; {}/{} points, {}/{} \
         recordings in the file; finished in {:.1} s",
        retried(daq),
        faulted(daq),
        retried(env),
        faulted(env),
        faulted(gantry),
        suspended.len(),
        scan.points().len(),
        POINTS,
        scan.count(&topics::ACOUSTIC),
        recordings,
        started.elapsed().as_secs_f64()
    );
    println!("suspensions: {suspended:?}");
    rig.close().await;
    // The independent reader: every point, recording and frame.
    read_mcap_in_python(
        &outcome.mcap,
        POINTS,
        RECORDINGS.into(),
        Duration::from_secs(120),
    )
    .await;
}

/// A random trigger that cannot be is refused when the config file loads, naming the
/// file and the key.
#[test]
fn bad_random_triggers_are_refused_when_the_config_loads() {
    let text = std::fs::read_to_string(repo_root().join("configs/emulated.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "dt9836",
            r#"{ kind = "babble" }, { kind = "stall", endpoint = 0x82, after_transfers = 3, probability = 0.5 }"#,
            "emulators.dt9836.faults[1].probability",
        ),
        (
            "temper",
            r#"{ kind = "garbage", probability = nan }"#,
            "emulators.temper.faults[0].probability",
        ),
        (
            "grbl",
            r#"{ kind = "alarm", code = 1, probability = 0 }"#,
            "emulators.grbl.faults[0].probability",
        ),
        (
            "grbl",
            r#"{ kind = "hang_up", seed = 5 }"#,
            "emulators.grbl.faults[0].seed",
        ),
    ];
    for (emulator, faults, key) in cases {
        let table = format!("[emulators.{emulator}]\n");
        assert!(text.contains(&table), "{table}");
        let bad = text.replace(&table, &format!("{table}faults = [{faults}]\n"));
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, bad).unwrap();
        let e = vinescan::config_file::load(&path)
            .err()
            .unwrap_or_else(|| panic!("{faults}: loaded"))
            .to_string();
        assert!(e.contains(key), "{faults}: {e}");
        assert!(e.contains("bad.toml"), "names the file: {e}");
    }
}
