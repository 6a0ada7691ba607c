//! The driver against the GRBL emulator over a real pseudo-terminal: the conformance
//! suite, the RX-buffer budget under a stream of moves, e-stop and the alarms that
//! follow, and a status report that stops.

#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::Duration;
use vinescan_drivers::{conformance, ErrorKind, Gantry, GantryState};
use vinescan_grbl::{GrblConfig, GrblGantry};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::WorldConfig;
use vinescan_simulator::{
    GrblEmulator, GrblEmulatorConfig, GrblFault, SharedWorld, SimClock, World,
};

struct Rig {
    _dir: tempfile::TempDir,
    emulator: GrblEmulator,
    gantry: GrblGantry,
    world: SharedWorld,
}

/// An emulator at `time_scale` and a driver configured for it (origin at the emulator's
/// machine position of the rig origin, its settings expected).
fn rig(time_scale: f64, faults: Vec<GrblFault>) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let pty = dir.path().join("grbl");
    let clock = Arc::new(SimClock::starting_now(time_scale));
    let world: SharedWorld = Arc::new(Mutex::new(World::new(
        &WorldConfig::default(),
        1,
        vinescan_drivers::Clock::now(clock.as_ref()),
    )));
    let mut e = GrblEmulatorConfig::new(&pty);
    e.faults = faults.into_iter().map(Into::into).collect();
    e.homing_seek_mm_min = 6000.0;
    let emulator = GrblEmulator::start(&e, world.clone(), clock).unwrap();
    let mut c = GrblConfig::new(&pty);
    c.origin_mm = e.origin_mm;
    c.expect.travel_mm = Some(e.travel_mm);
    c.expect.homing = Some(true);
    c.expect.soft_limits = Some(true);
    Rig {
        _dir: dir,
        emulator,
        gantry: GrblGantry::new(c),
        world,
    }
}

async fn bounded<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(60), f)
        .await
        .expect("bounded")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driver_conforms_against_the_emulator() {
    let r = rig(0.1, vec![]);
    bounded(conformance::check_gantry(&r.gantry, 6000.0, 0.05))
        .await
        .unwrap();
    // The world follows the carriage, in the rig frame.
    let s = r.gantry.status().await.unwrap();
    let w = vinescan_simulator::lock_world(&r.world).gantry_position();
    assert!(
        w.distance_to(&s.position) < 0.05,
        "world {w}, driver {}",
        s.position
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_of_moves_reaches_every_target_within_the_buffer_budget() {
    let r = rig(0.0, vec![]);
    bounded(r.gantry.open()).await.unwrap();
    bounded(r.gantry.home()).await.unwrap();
    for i in 0..40 {
        let t = Position::new(
            100.0 + 25.0 * f64::from(i % 20),
            200.0 + 25.0 * f64::from(i / 20),
        );
        let at = bounded(r.gantry.move_to(t, 6000.0)).await.unwrap();
        assert!(at.distance_to(&t) <= 0.05, "{at} vs {t}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_during_a_move_is_an_alarm_that_needs_homing() {
    let r = rig(0.2, vec![]);
    bounded(r.gantry.open()).await.unwrap();
    bounded(r.gantry.home()).await.unwrap();
    let g = r.gantry.clone();
    let mv = tokio::spawn(async move { g.move_to(Position::new(200.0, 200.0), 6000.0).await });
    let mut w = r.gantry.watch_status();
    bounded(w.wait_for(|s| s.state == GantryState::Moving))
        .await
        .unwrap();
    bounded(r.gantry.hold()).await.unwrap();
    bounded(r.gantry.reset()).await.unwrap();
    let e = bounded(mv).await.unwrap().unwrap_err();
    assert!(matches!(e.kind, ErrorKind::Alarm | ErrorKind::EStop), "{e}");
    let s = bounded(r.gantry.status()).await.unwrap();
    assert!(s.state.needs_homing(), "{s:?}");
    let e = bounded(r.gantry.unlock()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Alarm, "{e}");
    bounded(r.gantry.home()).await.unwrap();
    bounded(r.gantry.move_to(Position::new(300.0, 300.0), 6000.0))
        .await
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_that_stops_reporting_fails_the_move() {
    let r = rig(0.2, vec![]);
    bounded(r.gantry.open()).await.unwrap();
    bounded(r.gantry.home()).await.unwrap();
    r.emulator.inject(GrblFault::StallStatus {
        after_lines: 0,
        duration_ms: None,
    });
    let e = bounded(r.gantry.move_to(Position::new(200.0, 200.0), 6000.0))
        .await
        .unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
}
