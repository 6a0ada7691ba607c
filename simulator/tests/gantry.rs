//! The simulated gantry's motion task: real-time commands act on a move in flight, and
//! a dropped `move_to` leaves the controller consistent. Tests in simulated real time
//! (time scale 1) run on paused tokio time, so they take no real time and need no
//! retries.

#![allow(clippy::unwrap_used)]

use std::future::Future;
use std::time::Duration;
use vinescan_drivers::{AlarmCode, Clock, ErrorKind, Gantry, GantryState, GantryStatus};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::Config;
use vinescan_simulator::{trapezoid_move_time, SimRig};

const FAR: Position = Position::new(1000.0, 800.0);

fn rig(time_scale: f64) -> SimRig {
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = time_scale;
    SimRig::from_config(&cfg).unwrap()
}

/// Every await is bounded (tokio time: paused in most tests).
async fn bounded<F: Future>(f: F) -> F::Output {
    tokio::time::timeout(Duration::from_secs(120), f)
        .await
        .expect("simulated call hung")
}

/// Waits until the status watch shows a status `wanted` accepts.
async fn until(g: &dyn Gantry, wanted: impl Fn(&GantryStatus) -> bool) -> GantryStatus {
    let mut rx = g.watch_status();
    let seen = bounded(rx.wait_for(|s| wanted(s))).await.unwrap().clone();
    seen
}

/// Polls `f` for `d` of tokio time; it must still be pending after it.
async fn pending_for<F: Future + Unpin>(f: &mut F, d: Duration) {
    assert!(
        tokio::time::timeout(d, f).await.is_err(),
        "the future ended within {d:?}"
    );
}

fn between(p: Position, from: Position, to: Position) -> bool {
    let d = from.distance_to(&to);
    p.distance_to(&from) > 1.0 && p.distance_to(&to) > 1.0 && p.distance_to(&from) < d
}

#[tokio::test(start_paused = true)]
async fn a_hold_stops_a_real_time_move_short_and_resume_finishes_it() {
    let rig = rig(1.0);
    let g = &rig.gantry;
    let t0 = rig.clock.now();
    let mut mv = g.move_to(FAR, 3000.0);
    pending_for(&mut mv, Duration::from_secs(2)).await;
    let s = bounded(g.status()).await.unwrap();
    assert_eq!(s.state, GantryState::Moving);
    assert!(between(s.position, Position::new(0.0, 0.0), FAR), "{s:?}");
    bounded(g.hold()).await.unwrap();
    assert_eq!(
        bounded(g.status()).await.unwrap().state,
        GantryState::Hold { complete: false },
        "decelerating"
    );
    let held = until(g, |s| s.state == GantryState::Hold { complete: true }).await;
    assert!(between(held.position, s.position, FAR), "{held:?}");
    // 50 mm/s at 200 mm/s²: it stops within 6.25 mm (plus a step) of where it was held.
    assert!(held.position.distance_to(&s.position) < 8.0, "{held:?}");
    pending_for(&mut mv, Duration::from_secs(5)).await;
    let still = bounded(g.status()).await.unwrap();
    assert_eq!(still, held, "the position stays put while held");
    assert_eq!(
        vinescan_simulator::lock_world(&rig.world()).gantry_position(),
        held.position,
        "the vine is where the carriage is"
    );
    bounded(g.cycle_resume()).await.unwrap();
    assert_eq!(
        bounded(g.status()).await.unwrap().state,
        GantryState::Moving
    );
    let reached = bounded(mv).await.unwrap();
    assert_eq!(reached, FAR);
    let s = bounded(g.status()).await.unwrap();
    assert_eq!((s.state, s.position), (GantryState::Idle, FAR));
    let straight = trapezoid_move_time(FAR.distance_to(&Position::new(0.0, 0.0)), 3000.0, 200.0);
    assert!(
        rig.clock.now().since(t0) > straight,
        "stopping and restarting takes longer than the straight move"
    );
}

#[tokio::test(start_paused = true)]
async fn a_dropped_move_goes_on_and_the_next_calls_work() {
    let rig = rig(1.0);
    let g = &rig.gantry;
    let first = Position::new(400.0, 300.0);
    let r = tokio::time::timeout(Duration::from_secs(3), g.move_to(first, 3000.0)).await;
    assert!(r.is_err(), "the move must still be under way");
    let s = bounded(g.status()).await.unwrap();
    assert_eq!(s.state, GantryState::Moving, "the dropped move goes on");
    let e = bounded(g.move_to(FAR, 3000.0)).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Busy, "{e}");
    let s = until(g, |s| s.state == GantryState::Idle).await;
    assert_eq!(s.position, first);
    assert_eq!(bounded(g.move_to(FAR, 3000.0)).await.unwrap(), FAR);
}

#[tokio::test]
async fn a_dropped_move_at_time_scale_zero_completes_in_the_background() {
    let rig = rig(0.0);
    let g = &rig.gantry;
    let t0 = rig.clock.now();
    let first = Position::new(400.0, 300.0);
    // Dropped at its first await: the move was taken, the task plays it.
    drop(tokio::time::timeout(Duration::ZERO, g.move_to(first, 3000.0)).await);
    let s = until(g, |s| s.state == GantryState::Idle).await;
    assert_eq!(s.position, first);
    assert_eq!(
        rig.clock.now().since(t0),
        trapezoid_move_time(500.0, 3000.0, 200.0),
        "the clock advanced by the whole move"
    );
    assert_eq!(bounded(g.move_to(FAR, 3000.0)).await.unwrap(), FAR);
    assert_eq!(bounded(g.status()).await.unwrap().position, FAR);
}

#[tokio::test]
async fn the_status_watch_follows_a_move_at_time_scale_zero() {
    let rig = rig(0.0);
    let g = &rig.gantry;
    let mut rx = g.watch_status();
    let mut mv = g.move_to(FAR, 3000.0);
    let mut seen = Vec::new();
    let reached = loop {
        tokio::select! {
            biased;
            r = &mut mv => break r.unwrap(),
            c = rx.changed() => {
                c.unwrap();
                seen.push(rx.borrow_and_update().clone());
            }
        }
    };
    assert_eq!(reached, FAR);
    let moving: Vec<_> = seen
        .iter()
        .filter(|s| s.state == GantryState::Moving)
        .collect();
    assert!(moving.len() > 10, "{} moving updates", moving.len());
    assert!(moving
        .windows(2)
        .all(|w| w[1].position.distance_to(&FAR) <= w[0].position.distance_to(&FAR) + 0.05));
}

#[tokio::test(start_paused = true)]
async fn a_reset_during_a_move_loses_the_position() {
    let rig = rig(1.0);
    let g = &rig.gantry;
    let mut mv = g.move_to(FAR, 3000.0);
    pending_for(&mut mv, Duration::from_secs(2)).await;
    bounded(g.reset()).await.unwrap();
    let e = bounded(mv).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Alarm, "{e}");
    let s = bounded(g.status()).await.unwrap();
    assert!(
        matches!(
            s.state,
            GantryState::Alarm {
                code: AlarmCode::AbortCycle,
                ..
            }
        ),
        "{s:?}"
    );
    assert!(s.state.needs_homing());
    assert!(between(s.position, Position::new(0.0, 0.0), FAR), "{s:?}");
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert_eq!(bounded(g.status()).await.unwrap(), s, "stopped at once");
    assert_eq!(
        bounded(g.unlock()).await.unwrap_err().kind,
        ErrorKind::Alarm
    );
    assert_eq!(bounded(g.home()).await.unwrap(), Position::new(0.0, 0.0));
    // At rest a reset is an e-stop.
    bounded(g.reset()).await.unwrap();
    assert!(matches!(
        bounded(g.status()).await.unwrap().state,
        GantryState::Alarm {
            code: AlarmCode::EStop,
            ..
        }
    ));
}

#[tokio::test(start_paused = true)]
async fn an_alarm_or_a_disconnect_during_a_move_ends_it() {
    let rig = rig(1.0);
    let g = &rig.gantry;
    let mut mv = g.move_to(FAR, 3000.0);
    pending_for(&mut mv, Duration::from_secs(1)).await;
    g.sim_alarm(AlarmCode::HardLimit, "ALARM:1 hard limit");
    assert_eq!(bounded(mv).await.unwrap_err().kind, ErrorKind::Alarm);
    bounded(g.home()).await.unwrap();
    let mut mv = g.move_to(FAR, 3000.0);
    pending_for(&mut mv, Duration::from_secs(1)).await;
    g.sim_disconnect();
    assert_eq!(bounded(mv).await.unwrap_err().kind, ErrorKind::Disconnected);
    assert_eq!(
        bounded(g.status()).await.unwrap_err().kind,
        ErrorKind::Disconnected
    );
    bounded(g.open()).await.unwrap();
    assert!(bounded(g.status()).await.unwrap().state.needs_homing());
}

#[tokio::test(start_paused = true)]
async fn a_jog_respects_the_travel_and_stops_on_cancel_or_hold() {
    let rig = rig(1.0);
    let g = &rig.gantry;
    let e = bounded(g.jog(Position::new(1500.0, 10.0), 3000.0))
        .await
        .unwrap_err();
    assert_eq!(e.kind, ErrorKind::LimitViolation, "{e}");
    assert_eq!(bounded(g.status()).await.unwrap().state, GantryState::Idle);
    bounded(g.jog(FAR, 3000.0)).await.unwrap();
    assert_eq!(bounded(g.status()).await.unwrap().state, GantryState::Jog);
    assert_eq!(
        bounded(g.move_to(FAR, 3000.0)).await.unwrap_err().kind,
        ErrorKind::Busy,
        "no move while jogging"
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    bounded(g.jog_cancel()).await.unwrap();
    let s = until(g, |s| s.state == GantryState::Idle).await;
    assert!(between(s.position, Position::new(0.0, 0.0), FAR), "{s:?}");
    // A hold cancels a jog too (GRBL), ending idle; a whole jog ends idle at its target.
    bounded(g.jog(FAR, 3000.0)).await.unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    bounded(g.hold()).await.unwrap();
    let s2 = until(g, |s| s.state == GantryState::Idle).await;
    assert!(between(s2.position, s.position, FAR), "{s2:?}");
    bounded(g.jog(FAR, 3000.0)).await.unwrap();
    assert_eq!(
        until(g, |s| s.state == GantryState::Idle).await.position,
        FAR
    );
}

#[tokio::test]
async fn work_offsets_leave_reports_in_machine_coordinates() {
    let rig = rig(0.0);
    let g = &rig.gantry;
    let here = Position::new(100.0, 200.0);
    bounded(g.move_to(here, 3000.0)).await.unwrap();
    bounded(g.set_work_offset(Position::new(0.0, 0.0)))
        .await
        .unwrap();
    assert_eq!(rig.gantry.sim_work_offset(), here);
    assert_eq!(bounded(g.status()).await.unwrap().position, here);
    assert_eq!(bounded(g.move_to(FAR, 3000.0)).await.unwrap(), FAR);
    g.sim_alarm(AlarmCode::SoftLimit, "soft limit");
    assert_eq!(
        bounded(g.set_work_offset(here)).await.unwrap_err().kind,
        ErrorKind::Alarm
    );
}

/// A rig built outside any runtime works in one, and again in a second one after the
/// first shut down in the middle of a move.
#[test]
fn the_motion_task_survives_its_runtime() {
    let rig = rig(1.0);
    let runtime = || {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .start_paused(true)
            .build()
            .unwrap()
    };
    let first = Position::new(300.0, 400.0);
    runtime().block_on(async {
        let r = tokio::time::timeout(Duration::from_secs(2), rig.gantry.move_to(first, 3000.0));
        assert!(r.await.is_err(), "still moving when the runtime goes");
    });
    runtime().block_on(async {
        let g = &rig.gantry;
        assert_eq!(
            bounded(g.status()).await.unwrap().state,
            GantryState::Moving
        );
        assert_eq!(
            until(g, |s| s.state == GantryState::Idle).await.position,
            first
        );
        assert_eq!(bounded(g.move_to(FAR, 3000.0)).await.unwrap(), FAR);
    });
}
