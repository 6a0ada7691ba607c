//! Operator gantry commands on a rig: refused outside the limits before anything moves,
//! refused while a scan runs except status, hold and e-stop, which always act; a hold or
//! an e-stop during a scan suspends it with the gantry held, and a resume (re-homing
//! after the e-stop) finishes it with no point skipped.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_drivers::GantryState;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::gantry_control::{GantryOp, JogRequest, MoveRequest};
use vinescan_protocol::proto::v1::ScanState;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{sim_config, wait_state};

fn to(x_mm: f64, y_mm: f64) -> GantryOp {
    GantryOp::Move(MoveRequest {
        x_mm,
        y_mm,
        feed_mm_min: None,
    })
}

/// A rig on `configs/sim.toml` whose moves take a little real time.
async fn rig(out: &std::path::Path) -> std::sync::Arc<Rig> {
    let mut loaded = sim_config(None);
    loaded.config.sim.time_scale = 0.05;
    Rig::open(loaded, Some(out.to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap()
}

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(300.0),
        height_mm: Some(100.0),
        recordings_per_point: Some(2),
        depth_frames_per_point: Some(0),
        ..Default::default()
    }
}

fn planned_recordings() -> u64 {
    let n = sim_config(None)
        .plan_with(&plan())
        .unwrap()
        .total_recordings();
    assert!(n > 50, "the plan is big enough to be interrupted: {n}");
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_rig_moves_jogs_and_refuses_targets_outside_the_limits() {
    let out = tempfile::tempdir().unwrap();
    let rig = rig(out.path()).await;
    let (said, s) = rig.gantry(GantryOp::Home).await.unwrap();
    assert!(said.starts_with("homed"), "{said}");
    assert_eq!(s.state, GantryState::Idle);
    let (_, s) = rig.gantry(to(120.0, 80.0)).await.unwrap();
    assert!(
        s.position
            .distance_to(&vinescan_protocol::capture::Position::new(120.0, 80.0))
            < 0.1
    );
    let e = rig.gantry(to(1400.5, 80.0)).await.unwrap_err();
    assert!(e.contains("soft limits x 0..1400"), "{e}");
    let (_, s) = rig.gantry(GantryOp::Status).await.unwrap();
    assert!(
        (s.position.x_mm - 120.0).abs() < 0.1,
        "a refused move must not move: {s:?}"
    );
    let (said, s) = rig
        .gantry(GantryOp::Jog(JogRequest {
            dx_mm: -20.0,
            dy_mm: 5.5,
            feed_mm_min: Some(1500.0),
        }))
        .await
        .unwrap();
    assert!(said.starts_with("jogged"), "{said}");
    assert_eq!(s.state, GantryState::Idle);
    assert!(
        (s.position.x_mm - 100.0).abs() < 0.1 && (s.position.y_mm - 85.5).abs() < 0.1,
        "{s:?}"
    );
    let e = rig
        .gantry(GantryOp::Jog(JogRequest {
            dx_mm: -200.0,
            dy_mm: 0.0,
            feed_mm_min: None,
        }))
        .await
        .unwrap_err();
    assert!(e.contains("limit_violation"), "{e}");
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hold_during_a_scan_suspends_it_and_resume_finishes_every_point() {
    let out = tempfile::tempdir().unwrap();
    let rig = rig(out.path()).await;
    let handle = rig.start_scan(&plan()).await.unwrap();
    wait_state(&rig, ScanState::Running, Duration::from_secs(30)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let e = rig.gantry(to(10.0, 10.0)).await.unwrap_err();
    assert!(e.contains("only status, hold and estop"), "{e}");
    assert!(rig.gantry(GantryOp::Status).await.is_ok());
    rig.gantry(GantryOp::Hold).await.unwrap();
    let s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(30)).await;
    assert!(s.message.contains("did not ask for"), "{}", s.message);
    assert_eq!(s.fault_kind, "device_fault");
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    assert_eq!(scan.recordings().count() as u64, planned_recordings());
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_during_a_scan_suspends_it_and_resume_rehomes_first() {
    let out = tempfile::tempdir().unwrap();
    let rig = rig(out.path()).await;
    let handle = rig.start_scan(&plan()).await.unwrap();
    wait_state(&rig, ScanState::Running, Duration::from_secs(30)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (said, _) = rig.gantry(GantryOp::EStop).await.unwrap();
    assert!(said.contains("home"), "{said}");
    let s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(30)).await;
    assert!(s.fault_device.starts_with("gantry"), "{}", s.fault_device);
    rig.command(Command::Resume).await.unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.finished(), "{}", outcome.report.message);
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    assert_eq!(scan.recordings().count() as u64, planned_recordings());
    let events: Vec<String> = scan.events().iter().map(|e| e.message.clone()).collect();
    assert!(
        events.iter().any(|e| e.contains("homing before retrying")),
        "{events:?}"
    );
    rig.close().await;
}
