//! The one scan policy: a device fault suspends the scan with the gantry held and the
//! fault published; resume retries the failed step, so no point is skipped. Ctrl-C and
//! unattended faults close the file validly and say where the scan stopped.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeSet;
use std::path::Path;
use std::time::Duration;
use vinescan::cli::{run_scan, ScanRequest};
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::{PlanOverrides, SimFault};
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{sim_config, wait_state};

fn small_plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(60.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(4),
        ..Default::default()
    }
}

/// `configs/sim.toml` without Zenoh, with one injected fault.
fn with_fault(device: &str, nth: u64, kind: &str) -> vinescan::config_file::LoadedConfig {
    let mut loaded = sim_config(None);
    loaded.config.sim.faults = vec![SimFault {
        device: device.into(),
        nth,
        kind: kind.into(),
        ..SimFault::default()
    }];
    // One fault, no automatic retry: these tests check the suspension (the fault
    // matrix checks the retries).
    loaded.config.faults.retries = 0;
    loaded
}

struct Read {
    recordings: BTreeSet<(u32, u32)>,
    acoustic: usize,
    events: Vec<String>,
    outcome: std::collections::BTreeMap<String, String>,
}

/// Reads a closed recording back with `vinescan-recording` (which also requires its
/// summary and statistics, and checks the statistics against the messages).
fn read(path: &Path) -> Read {
    let scan = ScanFile::open(path).unwrap();
    Read {
        recordings: scan
            .recordings()
            .map(|a| (a.context.point.index, a.recording_index))
            .collect(),
        acoustic: scan.count(&topics::ACOUSTIC) as usize,
        events: scan.events().iter().map(|e| e.message.clone()).collect(),
        outcome: scan.scan_outcome().cloned().unwrap_or_default(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daq_timeout_suspends_and_resume_retries_without_skipping() {
    let out = tempfile::tempdir().unwrap();
    let loaded = with_fault("daq", 9, "timeout");
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&small_plan()).await.unwrap();
    let suspended = wait_state(&rig, v1::ScanState::Suspended, Duration::from_secs(60)).await;
    assert_eq!(suspended.fault_kind, "timeout");
    assert!(
        suspended.fault_device.starts_with("daq"),
        "{}",
        suspended.fault_device
    );
    assert!(
        suspended.message.contains("gantry held"),
        "{}",
        suspended.message
    );
    // 9 recordings done: the 10th (point 3, recording 2) failed.
    assert_eq!(suspended.recordings_done, 9);
    // Still suspended a moment later: nothing moves on without the operator.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(rig.status().borrow().state, v1::ScanState::Suspended as i32);
    let outcome = resume_to_the_end(&rig, handle).await;
    let r = read(&outcome.mcap);
    assert_eq!(r.acoustic, 4 * 2 * 4, "every recording exactly once");
    assert_eq!(r.recordings.len(), 4 * 2 * 4);
    assert!(
        r.events
            .iter()
            .any(|e| e.contains("fault while acquiring recording 2")),
        "{:?}",
        r.events
    );
    assert!(
        r.events.iter().any(|e| e.contains("resumed; retrying")),
        "{:?}",
        r.events
    );
    assert_eq!(r.outcome["state"], "finished");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unattended_gantry_fault_fails_the_scan_and_closes_the_file() {
    let out = tempfile::tempdir().unwrap();
    let loaded = with_fault("gantry", 3, "disconnected");
    let req = ScanRequest {
        loaded,
        overrides: small_plan(),
        out: Some(out.path().to_owned()),
        fault_policy: FaultPolicy::Abort,
        progress: false,
    };
    let outcome = tokio::time::timeout(
        Duration::from_secs(60),
        run_scan(req, std::future::pending()),
    )
    .await
    .unwrap()
    .unwrap();
    assert!(!outcome.finished());
    assert_eq!(outcome.report.state, v1::ScanState::Failed);
    assert!(
        outcome.report.message.contains("disconnected"),
        "{}",
        outcome.report.message
    );
    assert!(
        outcome.file_complete,
        "the file is closed validly even on failure"
    );
    let r = read(&outcome.mcap);
    assert_eq!(r.outcome["state"], "failed");
    assert!(r.outcome["message"].contains("gantry"), "{:?}", r.outcome);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interrupt_closes_the_file_validly_and_says_where_it_stopped() {
    let out = tempfile::tempdir().unwrap();
    let loaded = sim_config(None);
    let req = ScanRequest {
        loaded,
        overrides: PlanOverrides::default(),
        out: Some(out.path().to_owned()),
        fault_policy: FaultPolicy::Suspend,
        progress: false,
    };
    // "Ctrl-C" once the scan is under way: when the recording has passed 2 MB on disk.
    let dir = out.path().to_owned();
    let interrupt = async move {
        loop {
            let big = std::fs::read_dir(&dir)
                .map(|rd| {
                    rd.flatten()
                        .any(|e| e.metadata().map(|m| m.len() > 2_000_000).unwrap_or(false))
                })
                .unwrap_or(false);
            if big {
                break "interrupted (Ctrl-C)".to_string();
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    let outcome = tokio::time::timeout(Duration::from_secs(120), run_scan(req, interrupt))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        outcome.report.state,
        v1::ScanState::Aborted,
        "{}",
        outcome.report.message
    );
    assert!(outcome.file_complete);
    assert!(
        outcome.report.message.contains("interrupted (Ctrl-C)"),
        "{}",
        outcome.report.message
    );
    assert!(
        outcome.report.message.contains("phase `static` point"),
        "{}",
        outcome.report.message
    );
    let r = read(&outcome.mcap);
    assert_eq!(r.outcome["state"], "aborted");
    assert_eq!(r.acoustic as u64, outcome.report.recordings);
    assert!(outcome.report.recordings < 216 * 20);
}

/// Resumes the scan and waits for it to finish with its file closed.
async fn resume_to_the_end(
    rig: &Rig,
    handle: vinescan::rig::ScanHandle,
) -> vinescan::scan_run::ScanOutcome {
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(60), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    outcome
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_holds_the_scan_until_resume_and_nothing_is_lost() {
    let out = tempfile::tempdir().unwrap();
    let rig = Rig::open(
        sim_config(None),
        Some(out.path().to_owned()),
        FaultPolicy::Suspend,
    )
    .await
    .unwrap();
    let handle = rig.start_scan(&small_plan()).await.unwrap();
    rig.command(Command::Pause).await.unwrap();
    let paused = wait_state(&rig, v1::ScanState::Paused, Duration::from_secs(30)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let still = rig.status().borrow().clone();
    assert_eq!(still.state, v1::ScanState::Paused as i32);
    assert_eq!(
        still.recordings_done, paused.recordings_done,
        "nothing is acquired while paused"
    );
    let outcome = resume_to_the_end(&rig, handle).await;
    let r = read(&outcome.mcap);
    assert_eq!(r.recordings.len(), 4 * 2 * 4);
    assert!(
        r.events.iter().any(|e| e.starts_with("paused at")),
        "{:?}",
        r.events
    );
}

/// In real time the first move takes ≈ 14 s (0,0 → 470,500 mm at 50 mm/s); an abort
/// must not wait for it to end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn abort_interrupts_a_real_time_move() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(None);
    loaded.config.sim.time_scale = 1.0;
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&small_plan()).await.unwrap();
    wait_state(&rig, v1::ScanState::Running, Duration::from_secs(10)).await;
    rig.abort("test").unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(8), handle.done)
        .await
        .expect("abort ends the scan without waiting for the move")
        .unwrap();
    assert_eq!(outcome.report.state, v1::ScanState::Aborted);
    assert_eq!(outcome.report.points_done, 0);
    assert!(outcome.file_complete);
}

/// Hostile `control/start` bodies are refused in words, and the control plane keeps
/// answering (it once died on `settle_s = 1e300`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_start_requests_are_refused_and_control_keeps_answering() {
    use vinescan_protocol::topics::ControlVerb;
    let out = tempfile::tempdir().unwrap();
    let rig = Rig::open(
        sim_config(None),
        Some(out.path().to_owned()),
        FaultPolicy::Suspend,
    )
    .await
    .unwrap();
    let long_name = format!(r#"{{"phases": ["{}"]}}"#, "x".repeat(10 << 20));
    let big = format!(r#"{{"phases": ["{}"]}}"#, "y".repeat(60_000));
    let cases: Vec<(&[u8], &str)> = vec![
        (br#"{"settle_s": 1e300}"#, "scan.settle_s"),
        (br#"{"settle_s": 1e19}"#, "scan.settle_s"),
        (
            br#"{"depth_frames_per_point": 4294967295}"#,
            "scan.depth_frames_per_point",
        ),
        (
            br#"{"recordings_per_point": 1000000000}"#,
            "scan.recordings_per_point",
        ),
        (br#"{"step_x_mm": 0.02}"#, "scan.step_x_mm"),
        (long_name.as_bytes(), "at most 65536"),
        (big.as_bytes(), "scan.phases[0].name"),
        (br#"{"settle": 1}"#, "unknown field"),
    ];
    for (body, expect) in cases {
        let v = vinescan::control::handle(&rig, ControlVerb::Start, body).await;
        assert_eq!(v["ok"], false, "{v}");
        let e = v["error"].as_str().unwrap();
        assert!(e.contains(expect), "{expect}: {e}");
        assert!(e.len() < 400, "short: {}", e.len());
        let s = vinescan::control::handle(&rig, ControlVerb::Status, b"").await;
        assert_eq!(s["status"]["state"], "idle", "{s}");
    }
    assert!(
        std::fs::read_dir(out.path()).map_or(true, |mut d| d.next().is_none()),
        "no file for refused requests"
    );
    // And a sane one still starts; the clock was not pushed to the year 2554.
    let h = rig.start_scan(&small_plan()).await.unwrap();
    assert!(h.scan_id.starts_with("sim-20"), "{}", h.scan_id);
    let outcome = tokio::time::timeout(Duration::from_secs(60), h.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
}

/// A gantry that drops off the bus comes back reset and lost: resume re-opens it,
/// homes it, and retries the move; every recording is there exactly once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resume_after_a_gantry_disconnect_reopens_and_rehomes() {
    let out = tempfile::tempdir().unwrap();
    let loaded = with_fault("gantry", 3, "disconnected");
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&small_plan()).await.unwrap();
    let s = wait_state(&rig, v1::ScanState::Suspended, Duration::from_secs(60)).await;
    assert_eq!(s.fault_kind, "disconnected");
    assert!(
        s.message.contains("gantry held") || s.message.contains("HOLDING"),
        "{}",
        s.message
    );
    // Still suspended: a second resume would be refused once it has resumed.
    let outcome = resume_to_the_end(&rig, handle).await;
    let r = read(&outcome.mcap);
    assert_eq!(r.recordings.len(), 4 * 2 * 4);
    assert_eq!(r.acoustic, 4 * 2 * 4, "no recording twice");
    assert!(
        r.events
            .iter()
            .any(|e| e.contains("lost its position; homing")),
        "{:?}",
        r.events
    );
}

/// Requests apply to the state they arrive in: a resume while running is refused, and
/// is not kept to swallow a later fault.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_resume_while_running_is_refused_and_does_not_consume_a_later_fault() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = with_fault("daq", 9, "timeout");
    loaded.config.sim.time_scale = 0.05;
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&small_plan()).await.unwrap();
    wait_state(&rig, v1::ScanState::Running, Duration::from_secs(30)).await;
    let e = rig.command(Command::Resume).await.unwrap_err();
    assert!(e.contains("nothing to resume"), "{e}");
    let s = wait_state(&rig, v1::ScanState::Suspended, Duration::from_secs(60)).await;
    assert_eq!(s.fault_kind, "timeout");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        rig.status().borrow().state,
        v1::ScanState::Suspended as i32,
        "the earlier resume did not resume this fault"
    );
    let e = rig.command(Command::Pause).await.unwrap_err();
    assert!(e.contains("already suspended"), "{e}");
    rig.abort("test").unwrap();
    let e = rig.abort("again").unwrap_err();
    assert!(e.contains("already aborting"), "{e}");
    let outcome = tokio::time::timeout(Duration::from_secs(30), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(outcome.report.state, v1::ScanState::Aborted);
    assert!(outcome.file_complete);
}
