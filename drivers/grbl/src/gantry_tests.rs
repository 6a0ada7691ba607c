use super::*;
use crate::test_peer::{Peer, Script};
use vinescan_drivers::ErrorKind;

const BOUND: Duration = Duration::from_secs(5);

async fn bounded<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(BOUND, f)
        .await
        .expect("test step hung")
}

/// A config for the peer: its machine space is −100…0 per axis, the rig's origin at
/// (−100, −100), so the rig travel is 0…100.
fn cfg(peer: &Peer) -> GrblConfig {
    let mut c = GrblConfig::new(&peer.path);
    c.origin_mm = [-100.0, -100.0];
    c.status_poll_hz = 100.0;
    c.idle_poll_hz = 20.0;
    c.status_timeout_s = 0.3;
    c.reply_timeout_s = 0.3;
    c.banner_timeout_s = 0.5;
    c.homing_timeout_s = 2.0;
    c.validate().expect("valid test config");
    c
}

async fn opened(script: Script) -> (Peer, GrblGantry) {
    let peer = Peer::start(script);
    let g = GrblGantry::new(cfg(&peer));
    bounded(g.open()).await.expect("open");
    (peer, g)
}

#[tokio::test]
async fn travel_comes_from_the_settings_minus_the_origin() {
    let peer = Peer::start(Script::default());
    let mut c = cfg(&peer);
    c.expect.travel_mm = Some([300.0, 200.0]);
    let g = GrblGantry::new(c);
    let before = g.travel();
    assert_eq!((before.x_min_mm, before.x_max_mm), (-200.0, 100.0));
    assert_eq!((before.y_min_mm, before.y_max_mm), (-100.0, 100.0));
    // The peer says $130 = $131 = 100: open fails on the mismatch…
    let e = bounded(g.open()).await.expect_err("mismatch");
    assert!(e.message.contains("$130"), "{e}");
    // …and with the right expectation the travel is the controller's.
    let (_peer, g) = opened(Script::default()).await;
    let t = g.travel();
    assert_eq!(
        (t.x_min_mm, t.x_max_mm, t.y_min_mm, t.y_max_mm),
        (0.0, 100.0, 0.0, 100.0)
    );
    assert_eq!(g.info().firmware.as_deref(), Some("Grbl 1.1h.20190830"));
}

#[tokio::test]
async fn a_mismatched_setting_fails_open_naming_it() {
    let peer = Peer::start(Script::default());
    let mut c = cfg(&peer);
    c.expect.steps_per_mm = Some([80.0, 100.0]);
    let g = GrblGantry::new(c);
    let e = bounded(g.open()).await.expect_err("mismatch");
    assert_eq!(e.kind, ErrorKind::DeviceFault);
    assert!(
        e.message
            .contains("setting $101 (y steps/mm) is 80.000, the config expects 100"),
        "{e}"
    );
    assert!(peer.log().lines.iter().any(|l| l == "$$"));
    // Not open afterwards.
    let e = bounded(g.status()).await.expect_err("closed");
    assert_eq!(e.kind, ErrorKind::Disconnected);
}

#[tokio::test]
async fn open_resets_and_reports_homing_required() {
    let mut s = Script {
        homing: true,
        ..Script::default()
    };
    s.settings.retain(|(n, _)| *n != 22);
    s.settings.push((22, "1".into()));
    let (peer, g) = opened(s).await;
    assert_eq!(peer.log().bytes.first(), Some(&0x18), "soft reset first");
    let st = bounded(g.status()).await.expect("status");
    assert!(
        matches!(
            st.state,
            GantryState::Alarm {
                code: AlarmCode::HomingRequired,
                ..
            }
        ),
        "{st:?}"
    );
    // Unlocking an alarm that lost the position is refused; homing clears it.
    let e = bounded(g.unlock()).await.expect_err("refused");
    assert_eq!(e.kind, ErrorKind::Alarm);
    let e = bounded(g.move_to(Position::new(10.0, 10.0), 6000.0))
        .await
        .expect_err("alarm");
    assert_eq!(e.kind, ErrorKind::Alarm);
    let home = bounded(g.home()).await.expect("home");
    assert_eq!(
        home,
        Position::new(100.0, 100.0),
        "machine 0,0 is rig 100,100"
    );
    assert_eq!(g.watch_status().borrow().state, GantryState::Idle);
}

#[tokio::test]
async fn a_move_returns_idle_at_the_target_in_machine_coordinates() {
    let (peer, g) = opened(Script::default()).await;
    let p = bounded(g.move_to(Position::new(40.0, 70.0), 12_000.0))
        .await
        .expect("move");
    assert!(p.distance_to(&Position::new(40.0, 70.0)) < 0.05, "{p}");
    assert!(
        peer.log()
            .lines
            .iter()
            .any(|l| l == "G21 G90 G53 G1 X-60.000 Y-30.000 F12000.0"),
        "{:?}",
        peer.log().lines
    );
    let s = bounded(g.status()).await.expect("status");
    assert_eq!(s.state, GantryState::Idle);
    // Outside the travel: refused before anything is sent.
    let n = peer.log().lines.len();
    let e = bounded(g.move_to(Position::new(110.0, 70.0), 12_000.0))
        .await
        .expect_err("outside");
    assert_eq!(e.kind, ErrorKind::LimitViolation);
    let e = bounded(g.jog(Position::new(-1.0, 70.0), 1000.0))
        .await
        .expect_err("outside");
    assert_eq!(e.kind, ErrorKind::LimitViolation);
    assert_eq!(peer.log().lines.len(), n);
}

#[tokio::test]
async fn wpos_only_reports_convert_with_the_offset_read_at_open() {
    let (_peer, g) = opened(Script {
        wpos_g54: Some([-30.0, -20.0]),
        ..Script::default()
    })
    .await;
    assert_eq!(
        g.watch_status().borrow().position,
        Position::new(100.0, 100.0),
        "machine 0,0 is rig 100,100 whatever the work offset"
    );
    let p = bounded(g.move_to(Position::new(40.0, 70.0), 12_000.0))
        .await
        .expect("move");
    assert!(p.distance_to(&Position::new(40.0, 70.0)) < 0.05, "{p}");
}

#[tokio::test]
async fn a_hard_limit_during_a_move_is_an_alarm_that_wants_a_reset_then_homing() {
    let (_peer, g) = opened(Script {
        hard_limit_on_motion: true,
        ..Script::default()
    })
    .await;
    let e = bounded(g.move_to(Position::new(40.0, 70.0), 12_000.0))
        .await
        .expect_err("alarm");
    assert_eq!(e.kind, ErrorKind::Alarm);
    assert!(e.message.contains("ALARM:1 (hard limit triggered"), "{e}");
    let e = bounded(g.unlock()).await.expect_err("critical");
    assert_eq!(e.kind, ErrorKind::Alarm);
    assert!(e.message.contains("until it is reset"), "{e}");
    bounded(g.reset()).await.expect("reset");
    let s = g.watch_status().borrow().clone();
    assert!(
        matches!(
            s.state,
            GantryState::Alarm {
                code: AlarmCode::HardLimit,
                ..
            }
        ),
        "{s:?}"
    );
    assert_eq!(
        bounded(g.unlock()).await.expect_err("lost").kind,
        ErrorKind::Alarm
    );
    bounded(g.home()).await.expect("home");
}

#[tokio::test]
async fn the_conformance_suite_passes_against_the_scripted_peer() {
    let (_peer, g) = opened(Script::default()).await;
    bounded(vinescan_drivers::conformance::check_gantry(
        &g, 9000.0, 0.05,
    ))
    .await
    .expect("conforms");
}

#[tokio::test]
async fn a_dropped_ok_ends_in_a_bounded_timeout() {
    let (_peer, g) = opened(Script {
        no_reply_to: Some("G10".into()),
        ..Script::default()
    })
    .await;
    let t = Instant::now();
    let e = bounded(g.set_work_offset(Position::new(1.0, 2.0)))
        .await
        .expect_err("no reply");
    assert_eq!(e.kind, ErrorKind::Timeout);
    assert!(
        e.message.contains("no reply to `G10 L20 P1 X1.000 Y2.000`"),
        "{e}"
    );
    assert!(t.elapsed() < Duration::from_millis(600));
    // The lost reply is forgotten: the next lines get their own replies.
    let p = bounded(g.move_to(Position::new(95.0, 95.0), 12_000.0))
        .await
        .expect("move after a lost reply");
    assert!(p.distance_to(&Position::new(95.0, 95.0)) < 0.05);
    bounded(g.jog(Position::new(90.0, 95.0), 12_000.0))
        .await
        .expect("jog");
}

#[tokio::test]
async fn an_error_reply_reads_as_words() {
    let (_peer, g) = opened(Script {
        errors: vec![("G10".into(), 20), ("$J=".into(), 15)],
        ..Script::default()
    })
    .await;
    let e = bounded(g.set_work_offset(Position::new(1.0, 2.0)))
        .await
        .expect_err("refused");
    assert!(
        e.message
            .contains("error:20 (unsupported or invalid G-code command)"),
        "{e}"
    );
    let e = bounded(g.jog(Position::new(10.0, 10.0), 1000.0))
        .await
        .expect_err("refused");
    assert_eq!(
        e.kind,
        ErrorKind::LimitViolation,
        "error:15 is a travel refusal"
    );
    assert!(
        e.message.contains("jog target exceeds machine travel"),
        "{e}"
    );
    // Not busy afterwards.
    bounded(g.move_to(Position::new(95.0, 95.0), 12_000.0))
        .await
        .expect("move");
}

#[tokio::test]
async fn a_controller_that_stops_reporting_fails_the_move_and_the_watch_keeps_its_value() {
    let (_peer, g) = opened(Script {
        mute_on_motion: true,
        ..Script::default()
    })
    .await;
    let before = g.watch_status().borrow().clone();
    let t = Instant::now();
    let e = bounded(g.move_to(Position::new(40.0, 40.0), 600.0))
        .await
        .expect_err("stalled");
    assert_eq!(e.kind, ErrorKind::Timeout);
    assert!(
        e.message.contains("controller stopped reporting status"),
        "{e}"
    );
    assert!(
        t.elapsed() < Duration::from_millis(800),
        "{:?}",
        t.elapsed()
    );
    assert_eq!(*g.watch_status().borrow(), before);
}

#[tokio::test]
async fn open_without_status_reports_is_a_timeout() {
    let peer = Peer::start(Script {
        answer_status: false,
        ..Script::default()
    });
    let g = GrblGantry::new(cfg(&peer));
    let e = bounded(g.open()).await.expect_err("no status");
    assert_eq!(e.kind, ErrorKind::Timeout);
    assert!(
        e.message.contains("controller stopped reporting status"),
        "{e}"
    );
}

#[tokio::test]
async fn a_hang_up_during_a_move_is_disconnected_and_the_watch_keeps_its_value() {
    let (peer, g) = opened(Script::default()).await;
    let status = g.watch_status();
    let mv = g.move_to(Position::new(90.0, 90.0), 600.0);
    tokio::pin!(mv);
    // Let it get under way.
    let _ = tokio::time::timeout(Duration::from_millis(150), &mut mv).await;
    let seen = status.borrow().clone();
    assert_eq!(seen.state, GantryState::Moving);
    peer.hang_up();
    let e = bounded(mv).await.expect_err("hung up");
    assert_eq!(e.kind, ErrorKind::Disconnected);
    assert!(!e.message.contains("os error"), "{e}");
    assert_eq!(
        status.borrow().state,
        GantryState::Moving,
        "the watch keeps its last value"
    );
    let e = bounded(g.status()).await.expect_err("closed");
    assert_eq!(e.kind, ErrorKind::Disconnected);
}

#[tokio::test]
async fn opening_again_reopens_the_port() {
    let (peer, g) = opened(Script::default()).await;
    bounded(g.open()).await.expect("open again");
    let resets = peer.log().bytes.iter().filter(|b| **b == 0x18).count();
    assert_eq!(resets, 2, "each open soft-resets");
    bounded(g.move_to(Position::new(90.0, 90.0), 12_000.0))
        .await
        .expect("move on the re-opened port");
}

#[tokio::test]
async fn a_reset_during_a_move_ends_it_with_an_alarm() {
    let (_peer, g) = opened(Script::default()).await;
    let mv = g.move_to(Position::new(90.0, 90.0), 600.0);
    tokio::pin!(mv);
    let _ = tokio::time::timeout(Duration::from_millis(100), &mut mv).await;
    let (r, m) = tokio::join!(g.reset(), mv);
    r.expect("reset");
    let e = m.expect_err("alarm");
    assert_eq!(e.kind, ErrorKind::Alarm);
    let s = bounded(g.status()).await.expect("status");
    assert!(s.state.needs_homing(), "{s:?}");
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
    assert_eq!(
        bounded(g.unlock()).await.expect_err("lost").kind,
        ErrorKind::Alarm
    );
}

#[tokio::test]
async fn jogs_are_sent_in_machine_coordinates_and_cancel() {
    let (peer, g) = opened(Script::default()).await;
    bounded(g.jog(Position::new(90.0, 50.0), 600.0))
        .await
        .expect("jog");
    assert!(peer
        .log()
        .lines
        .iter()
        .any(|l| l == "$J=G53 G21 G90 X-10.000 Y-50.000 F600.0"));
    let e = bounded(g.move_to(Position::new(10.0, 10.0), 600.0))
        .await
        .expect_err("busy");
    assert_eq!(e.kind, ErrorKind::Busy);
    let mut w = g.watch_status();
    bounded(w.wait_for(|s| s.state == GantryState::Jog))
        .await
        .expect("jogging");
    bounded(g.jog_cancel()).await.expect("cancel");
    bounded(w.wait_for(|s| s.state == GantryState::Idle))
        .await
        .expect("idle");
    assert!(peer.log().bytes.contains(&0x85));
    // The motion is over: a move is accepted again (after the pump saw it end).
    tokio::time::sleep(Duration::from_millis(50)).await;
    let at = g.watch_status().borrow().position;
    bounded(g.move_to(Position::new(at.x_mm - 5.0, at.y_mm), 12_000.0))
        .await
        .expect("move");
}

#[tokio::test]
async fn calls_before_open_are_disconnected() {
    let g = GrblGantry::new(GrblConfig::new("/dev/does-not-exist-grbl"));
    assert_eq!(
        bounded(g.status()).await.expect_err("not open").kind,
        ErrorKind::Disconnected
    );
    let e = bounded(g.open()).await.expect_err("no port");
    assert_eq!(e.kind, ErrorKind::Disconnected);
    assert!(
        e.to_string()
            .ends_with("serial port /dev/does-not-exist-grbl: not found"),
        "{e}"
    );
}
