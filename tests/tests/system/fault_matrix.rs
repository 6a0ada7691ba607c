//! The fault matrix: every kind of the simulator's fault vocabulary, on the device it
//! belongs to, injected at the first, the middle and the last point of a 3-point scan.
//! Each case checks the policy end to end: transient faults of idempotent steps are
//! retried `faults.retries` times, then the scan suspends with the gantry held, the
//! daemon answers `control/status` while suspended, the gantry does not move until the
//! operator resumes, resume brings the device back and retries the step, and the file
//! (read back by the `mcap` crate, once by Python `mcap`) holds every planned point
//! with exactly the plan's recordings and frames, and the fault as a `foxglove.Log`.
//!
//! The table kind × point → outcome is printed (`--nocapture` shows it).

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::{PlanOverrides, SimFault};
use vinescan_protocol::gantry_control::GantryOp;
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics::{self, ControlVerb};
use vinescan_recording::ScanFile;
use vinescan_system_tests::{read_mcap_in_python, sim_config, wait_state};

/// Points of the scan (3 columns, one row): start, middle, last.
const POINTS: u64 = 3;
/// Recordings per point.
const RECORDINGS: u64 = 2;
/// Automatic retries (`faults.retries`).
const RETRIES: u64 = 2;

/// One row of the matrix: a fault kind on a device, and what the policy must do.
struct Row {
    kind: &'static str,
    device: &'static str,
    /// The shared error kind the suspended status must show.
    suspends_with: &'static str,
    /// Whether the step is retried by itself first (so `RETRIES + 1` faults in a row
    /// are injected to make it suspend).
    retried: bool,
}

static ROWS: [Row; 14] = [
    row("transfer_error", "daq", "device_fault", true),
    row("timeout", "daq", "timeout", true),
    row("short_read", "daq", "protocol", true),
    row("frame_drop", "camera", "timeout", true),
    row("alarm", "gantry", "alarm", false),
    row("disconnect", "daq", "disconnected", false),
    row("disconnect", "camera", "disconnected", false),
    row("disconnect", "env", "disconnected", false),
    row("disconnect", "gantry", "disconnected", false),
    row("sensor_missing", "env", "device_fault", true),
    row("hang", "daq", "timeout", true),
    row("hang", "camera", "timeout", true),
    row("hang", "env", "timeout", true),
    row("hang", "gantry", "timeout", false),
];

const fn row(
    kind: &'static str,
    device: &'static str,
    suspends_with: &'static str,
    retried: bool,
) -> Row {
    Row {
        kind,
        device,
        suspends_with,
        retried,
    }
}

/// The device's call number of the first call at `point` (the DAQ counts acquisitions,
/// the others one call per point: a move, a capture, a reading).
fn first_call(device: &str, point: u64) -> u64 {
    match device {
        "daq" => point * RECORDINGS,
        _ => point,
    }
}

fn config(r: &Row, point: u64) -> vinescan::config_file::LoadedConfig {
    let mut loaded = sim_config(None);
    let c = &mut loaded.config;
    c.faults.retries = RETRIES as u32;
    // The simple echo model: cheap recordings, so that the deadlines below are never
    // reached by a device that answers.
    c.sim.world.echo_model = vinescan_protocol::config::EchoModelKind::Simple;
    // Short deadlines: a hang ends by them.
    c.devices.daq.timeout_s = 3.0;
    c.devices.camera.timeout_s = 3.0;
    c.devices.env.timeout_s = 3.0;
    c.devices.gantry.move_timeout_s = 3.0;
    let n = if r.retried { RETRIES + 1 } else { 1 };
    let first = first_call(r.device, point);
    c.sim.faults = (0..n)
        .map(|i| SimFault {
            device: r.device.into(),
            nth: first + i,
            // A hang, then (to save the deadline's wait) immediate timeouts until the
            // retries are spent.
            kind: if r.kind == "hang" && i > 0 {
                "timeout".into()
            } else {
                r.kind.into()
            },
            ..SimFault::default()
        })
        .collect();
    loaded
}

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(40.0),
        height_mm: Some(0.0),
        recordings_per_point: Some(RECORDINGS as u32),
        depth_frames_per_point: Some(1),
        settle_s: Some(0.1),
        ..Default::default()
    }
}

/// What one case found.
struct Outcome {
    line: String,
    file: PathBuf,
}

/// Runs one case and checks it; panics with the case's name on any failure.
async fn case(r: &'static Row, point: u64, out: PathBuf) -> Outcome {
    let name = format!("{}@{} point {}", r.kind, r.device, point + 1);
    let rig = Arc::new(
        Rig::open(config(r, point), Some(out), FaultPolicy::Suspend)
            .await
            .unwrap_or_else(|e| panic!("{name}: {e:#}")),
    );
    let handle = rig.start_scan(&plan()).await.unwrap();
    let s = wait_state(&rig, v1::ScanState::Suspended, Duration::from_secs(40)).await;
    assert_eq!(s.fault_kind, r.suspends_with, "{name}: {}", s.message);
    assert!(
        s.fault_device.starts_with(r.device),
        "{name}: {}",
        s.fault_device
    );
    // A gantry that dropped off the bus cannot take a feed hold: the message says so
    // truthfully (and it stopped where it was).
    let unreachable = r.device == "gantry" && r.kind == "disconnect";
    assert!(
        s.message.contains("gantry held")
            || (unreachable && s.message.contains("HOLDING THE GANTRY FAILED")),
        "{name}: {}",
        s.message
    );
    assert_eq!(
        s.points_done as u64, point,
        "{name}: suspended at its point: {}",
        s.message
    );
    // The daemon answers while suspended, and nothing moves until the operator says so.
    let (_, before) = rig.gantry(GantryOp::Status).await.unwrap();
    let v = vinescan::control::handle(&rig, ControlVerb::Status, b"").await;
    assert_eq!(v["status"]["state"], "suspended", "{name}: {v}");
    tokio::time::sleep(Duration::from_millis(150)).await;
    let (_, after) = rig.gantry(GantryOp::Status).await.unwrap();
    assert_eq!(
        before.position, after.position,
        "{name}: the gantry moved while suspended"
    );
    let still = rig.status().borrow().clone();
    assert_eq!(still.state, v1::ScanState::Suspended as i32, "{name}");
    assert_eq!(still.recordings_done, s.recordings_done, "{name}");
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(40), handle.done)
        .await
        .unwrap_or_else(|_| panic!("{name}: the scan did not end after resume"))
        .unwrap();
    assert!(outcome.finished(), "{name}: {}", outcome.report.message);
    assert_eq!(outcome.report.recordings, POINTS * RECORDINGS, "{name}");
    let scan = ScanFile::open(&outcome.mcap).unwrap_or_else(|e| panic!("{name}: {e}"));
    // Every planned point, each with exactly its recordings and frame: nothing skipped,
    // no failed attempt kept.
    assert_eq!(scan.points().len() as u64, POINTS, "{name}");
    for p in scan.points() {
        let idx: Vec<u32> = p.recordings.iter().map(|a| a.recording_index).collect();
        assert_eq!(idx, [0, 1], "{name}: point {}", p.point_index);
        assert_eq!(p.depth_frames.len(), 1, "{name}: point {}", p.point_index);
    }
    assert_eq!(
        scan.count(&topics::ACOUSTIC),
        POINTS * RECORDINGS,
        "{name}: every recording exactly once"
    );
    assert_eq!(scan.count(&topics::DEPTH_IMAGE), POINTS, "{name}");
    let events: Vec<&str> = scan.events().iter().map(|e| e.message.as_str()).collect();
    let faulted = events.iter().filter(|e| e.contains("fault while")).count();
    assert_eq!(faulted, 1, "{name}: one suspension: {events:?}");
    let retries = events.iter().filter(|e| e.contains("; retrying (")).count() as u64;
    assert_eq!(
        retries,
        if r.retried { RETRIES } else { 0 },
        "{name}: {events:?}"
    );
    assert!(
        events.iter().any(|e| e.contains("resumed; retrying")),
        "{name}: {events:?}"
    );
    assert_eq!(scan.scan_outcome().unwrap()["state"], "finished", "{name}");
    let line = format!(
        "| {} | {} | {} | {} retries, suspended `{}` at point {}, gantry still, status answered; resumed; {}/{} points, {}/{} recordings valid |",
        r.kind,
        r.device,
        point + 1,
        retries,
        s.fault_kind,
        s.points_done + 1,
        scan.points().len(),
        POINTS,
        scan.count(&topics::ACOUSTIC),
        POINTS * RECORDINGS
    );
    Outcome {
        line,
        file: outcome.mcap,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_fault_kind_at_the_start_middle_and_end_of_a_scan_is_safe() {
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    use futures_util::stream::StreamExt;
    // A few cases at a time: hangs spend their deadlines waiting, the others compute.
    const AT_ONCE: usize = 6;
    let cases: Vec<(usize, u64)> = (0..ROWS.len())
        .flat_map(|r| [0, POINTS / 2, POINTS - 1].map(move |p| (r, p)))
        .collect();
    let base = dir.path().to_owned();
    let results: BTreeMap<(usize, u64), Outcome> = futures_util::stream::iter(cases)
        .map(|(r, p)| {
            let out = base.join(format!("{r}-{p}"));
            async move { ((r, p), case(&ROWS[r], p, out).await) }
        })
        .buffer_unordered(AT_ONCE)
        .collect()
        .await;
    assert_eq!(results.len(), ROWS.len() * 3);
    let mut table = String::from("| fault | device | point | outcome |\n|---|---|---|---|\n");
    for o in results.values() {
        table.push_str(&o.line);
        table.push('\n');
    }
    println!("{table}");
    println!(
        "fault matrix: {} cases in {:.1} s",
        results.len(),
        started.elapsed().as_secs_f64()
    );
    // One file through the independent reader: the Python `mcap` package.
    let one = results.values().next().unwrap().file.clone();
    read_mcap_in_python(&one, POINTS, RECORDINGS, Duration::from_secs(120)).await;
}
