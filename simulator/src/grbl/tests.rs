//! Firmware state-machine tests, no pty.

use super::core::{Event, GrblCore, State, ALARM_PAUSE, RX_BUFFER_SIZE};
use super::{GrblEmulatorConfig, GrblFault};
use std::time::Duration;

fn cfg() -> GrblEmulatorConfig {
    GrblEmulatorConfig::new("/unused")
}

fn core() -> GrblCore {
    GrblCore::new(&cfg(), [-1400.0, -1400.0])
}

fn out(c: &mut GrblCore) -> String {
    String::from_utf8_lossy(&c.take_output()).into_owned()
}

fn send(c: &mut GrblCore, s: &str) -> String {
    c.receive(s.as_bytes());
    out(c)
}

fn run(c: &mut GrblCore, secs: f64) {
    let steps = (secs / 0.01).ceil() as usize;
    for _ in 0..steps {
        c.advance(Duration::from_millis(10));
    }
}

/// Powered up and unlocked, output drained.
fn unlocked() -> GrblCore {
    let mut c = core();
    out(&mut c);
    assert_eq!(send(&mut c, "$X\n"), "[MSG:Caution: Unlocked]\r\nok\r\n");
    c
}

fn status(c: &mut GrblCore) -> String {
    send(c, "?")
}

#[test]
fn banner_at_power_up_with_unlock_message() {
    let mut c = core();
    assert_eq!(
        out(&mut c),
        "\r\nGrbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    );
    assert_eq!(c.state(), State::Alarm);
    let mut no_homing = cfg();
    no_homing.homing = false;
    no_homing.soft_limits = false;
    let mut c = GrblCore::new(&no_homing, [0.0, 0.0]);
    assert_eq!(out(&mut c), "\r\nGrbl 1.1h ['$' for help]\r\n");
    assert_eq!(c.state(), State::Idle);
    assert_eq!(send(&mut c, "$H\n"), "error:5\r\n");
}

#[test]
fn settings_list_and_set() {
    let mut c = unlocked();
    let s = send(&mut c, "$$\n");
    for want in [
        "$0=10\r\n",
        "$10=1\r\n",
        "$11=0.010\r\n",
        "$20=1\r\n",
        "$21=1\r\n",
        "$22=1\r\n",
        "$27=1.000\r\n",
        "$100=40.000\r\n",
        "$110=6000.000\r\n",
        "$121=200.000\r\n",
        "$130=1400.000\r\n",
        "$132=200.000\r\n",
    ] {
        assert!(s.contains(want), "{want} missing from {s}");
    }
    assert!(s.ends_with("ok\r\n"));
    assert_eq!(s.matches("\r\n").count(), 35);
    assert_eq!(send(&mut c, "$130=1000\n"), "ok\r\n");
    assert!(send(&mut c, "$$\n").contains("$130=1000.000\r\n"));
    assert_eq!(send(&mut c, "$130=-1\n"), "error:4\r\n");
    assert_eq!(send(&mut c, "$999=1\n"), "error:3\r\n");
    assert_eq!(send(&mut c, "$10x\n"), "error:3\r\n");
    assert_eq!(send(&mut c, "$x=1\n"), "error:2\r\n");
    assert_eq!(send(&mut c, "$0=2\n"), "error:6\r\n");
    assert_eq!(send(&mut c, "$22=0\n"), "ok\r\n");
    assert_eq!(send(&mut c, "$20=1\n"), "error:10\r\n");
}

#[test]
fn every_verb() {
    let mut c = unlocked();
    assert_eq!(
        send(&mut c, "$G\n"),
        "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\nok\r\n"
    );
    assert_eq!(
        send(&mut c, "$I\n"),
        "[VER:1.1h.20190825:]\r\n[OPT:V,15,128]\r\nok\r\n"
    );
    let h = send(&mut c, "$#\n");
    assert!(h.starts_with("[G54:0.000,0.000,0.000]\r\n[G55:"), "{h}");
    for w in [
        "[G59:",
        "[G28:",
        "[G30:",
        "[G92:",
        "[TLO:0.000]",
        "[PRB:0.000,0.000,0.000:0]",
    ] {
        assert!(h.contains(w), "{w} missing: {h}");
    }
    assert!(send(&mut c, "$\n").starts_with("[HLP:"));
    assert_eq!(send(&mut c, "$N\n"), "$N0=\r\n$N1=\r\nok\r\n");
    assert_eq!(
        send(&mut c, "G1F500G91G20M3S1000T2\n$G\n"),
        "ok\r\n[GC:G1 G54 G17 G20 G91 G94 M3 M9 T2 F12700 S1000]\r\nok\r\n"
    );
    // $C: check mode parses without moving, leaving it resets.
    assert_eq!(send(&mut c, "$C\n"), "[MSG:Enabled]\r\nok\r\n");
    assert_eq!(c.state(), State::Check);
    assert_eq!(send(&mut c, "G21G90G1X-10F100\n"), "ok\r\n");
    run(&mut c, 1.0);
    assert_eq!(c.machine_position(), [-1400.0, -1400.0]);
    assert_eq!(
        send(&mut c, "$C\n"),
        "[MSG:Disabled]\r\nok\r\n\r\nGrbl 1.1h ['$' for help]\r\n"
    );
    assert_eq!(c.state(), State::Idle);
    // Sleep: only a reset wakes it, into an alarm.
    assert_eq!(send(&mut c, "$SLP\n"), "[MSG:Sleeping]\r\nok\r\n");
    assert!(status(&mut c).starts_with("<Sleep|"));
    assert_eq!(send(&mut c, "$G\n"), "");
    c.receive(&[0x18]);
    assert_eq!(c.state(), State::Alarm);
}

#[test]
fn error_codes() {
    let mut c = core();
    out(&mut c);
    assert_eq!(send(&mut c, "G0X-10\n"), "error:9\r\n");
    assert_eq!(send(&mut c, "$J=G91X1F100\n"), "error:8\r\n");
    send(&mut c, "$X\n");
    for (line, code) in [
        ("G2X1", 20),
        ("G1X-10", 22),
        ("Z1", 20),
        ("G0X", 2),
        ("G0G1X-1", 21),
        ("X-1X-2", 25),
        ("G4", 28),
        ("G53X0", 30),
        ("$J=G91X1", 22),
        ("$J=G91X1F100M5", 16),
        ("$J=G91X1500F100", 15),
    ] {
        assert_eq!(
            send(&mut c, &format!("{line}\n")),
            format!("error:{code}\r\n"),
            "{line}"
        );
    }
    let long = format!("G0X-1{}\n", "0".repeat(90));
    assert_eq!(send(&mut c, &long), "error:11\r\n");
    // Comments, spaces and lower case are GRBL's.
    assert_eq!(send(&mut c, "g0 x-1 (a comment) ; more\n"), "ok\r\n");
}

#[test]
fn crlf_gives_an_extra_ok() {
    let mut c = unlocked();
    assert_eq!(send(&mut c, "G90\r\n"), "ok\r\nok\r\n");
}

#[test]
fn motion_timing_from_rate_and_acceleration() {
    let mut c = unlocked();
    // 100 mm at 50 mm/s, 200 mm/s²: 100/50 + 50/200 = 2.25 s.
    assert_eq!(send(&mut c, "G90G1X-1300F3000\n"), "ok\r\n");
    run(&mut c, 1.0);
    let s = status(&mut c);
    assert!(s.starts_with("<Run|MPos:-13"), "{s}");
    assert!(s.contains("|FS:3000,0"), "{s}");
    run(&mut c, 1.2);
    assert_eq!(c.state(), State::Run);
    run(&mut c, 0.1);
    assert_eq!(c.state(), State::Idle);
    assert_eq!(c.machine_position(), [-1300.0, -1400.0]);
    // G0 at the per-axis maxima: 100 mm at 100 mm/s: 1 + 0.5 s.
    send(&mut c, "G0X-1400\n");
    run(&mut c, 1.45);
    assert_eq!(c.state(), State::Run);
    run(&mut c, 0.1);
    assert_eq!(c.state(), State::Idle);
}

#[test]
fn soft_limit_alarm_keeps_position_and_needs_reset() {
    let mut c = unlocked();
    assert_eq!(
        send(&mut c, "G0X10\n"),
        "ALARM:2\r\n[MSG:Reset to continue]\r\n"
    );
    assert_eq!(c.state(), State::Alarm);
    run(&mut c, ALARM_PAUSE.as_secs_f64() * 2.0);
    assert_eq!(send(&mut c, "$X\n"), "", "critical: no line until reset");
    assert!(status(&mut c).starts_with("<Alarm|MPos:-1400.000,-1400.000"));
    let r = {
        c.receive(&[0x18]);
        out(&mut c)
    };
    assert_eq!(
        r,
        "\r\nGrbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    );
    // While moving: holds first, then the alarm.
    send(&mut c, "$X\n");
    send(&mut c, "G1X-1000F6000\n");
    run(&mut c, 1.0);
    assert_eq!(send(&mut c, "G1X5\n"), "");
    assert_eq!(c.state(), State::Hold { complete: false });
    run(&mut c, 1.0);
    assert!(out(&mut c).starts_with("ALARM:2\r\n"));
    let x = c.machine_position()[0];
    assert!(x > -1400.0 && x < -1000.0, "{x}");
}

#[test]
fn feed_hold_mid_move_then_resume_reaches_target() {
    let mut c = unlocked();
    send(&mut c, "G1X-1000Y-1200F3000\n");
    run(&mut c, 2.0);
    c.receive(b"!");
    assert!(status(&mut c).starts_with("<Hold:1|"));
    run(&mut c, 1.0);
    assert!(status(&mut c).starts_with("<Hold:0|"));
    let held = c.machine_position();
    run(&mut c, 1.0);
    assert_eq!(c.machine_position(), held, "held still");
    c.receive(b"~");
    assert_eq!(c.state(), State::Run);
    run(&mut c, 20.0);
    assert_eq!(c.state(), State::Idle);
    assert_eq!(c.machine_position(), [-1000.0, -1200.0]);
}

#[test]
fn reset_mid_move_is_alarm_3_and_position_lost() {
    let mut c = unlocked();
    send(&mut c, "G1X-1000F3000\nG1X-900\n");
    run(&mut c, 1.0);
    let at = c.machine_position();
    c.receive(&[0x18]);
    assert_eq!(
        out(&mut c),
        "ALARM:3\r\n\r\nGrbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    );
    assert_eq!(c.state(), State::Alarm);
    run(&mut c, 5.0);
    assert_eq!(c.machine_position(), at, "stopped dead, planner flushed");
    // A reset at rest keeps Idle.
    let mut c = unlocked();
    c.receive(&[0x18]);
    assert_eq!(out(&mut c), "\r\nGrbl 1.1h ['$' for help]\r\n");
    assert_eq!(c.state(), State::Idle);
}

#[test]
fn rx_overflow_loses_bytes_while_the_planner_is_full() {
    let mut c = unlocked();
    send(&mut c, "$10=3\n");
    let line = "G1X-1000F100\n";
    // Alternate targets of one length: GRBL drops a block that moves nothing.
    let burst: String = (0..40)
        .map(|i| if i % 2 == 0 { line } else { "G1X-1001F100\n" })
        .collect();
    let o = send(&mut c, &burst);
    assert_eq!(o.matches("ok").count(), 15, "15 planner blocks");
    assert_eq!(c.rx_len(), RX_BUFFER_SIZE);
    // 16th line waits for room, then 127 bytes fit the buffer.
    assert_eq!(
        c.lost_bytes() as usize,
        burst.len() - 16 * line.len() - RX_BUFFER_SIZE
    );
    let s = status(&mut c);
    assert!(s.contains("|Bf:0,1|"), "{s}");
}

#[test]
fn jog_and_jog_cancel() {
    let mut c = unlocked();
    assert_eq!(send(&mut c, "$J=G91X100F6000\n"), "ok\r\n");
    assert_eq!(c.state(), State::Jog);
    assert_eq!(send(&mut c, "G0X-1300\n"), "error:9\r\n");
    run(&mut c, 0.3);
    c.receive(&[0x85]);
    assert_eq!(c.state(), State::Jog, "decelerating");
    run(&mut c, 1.0);
    assert_eq!(c.state(), State::Idle);
    let x = c.machine_position()[0];
    assert!(x > -1400.0 && x < -1300.0, "{x}");
    // A full jog in machine coordinates ends Idle at its target.
    assert_eq!(send(&mut c, "$J=G53X-1200Y-1300F6000\n"), "ok\r\n");
    run(&mut c, 5.0);
    assert_eq!(c.state(), State::Idle);
    assert_eq!(c.machine_position(), [-1200.0, -1300.0]);
    // Feed hold while jogging cancels the jog.
    send(&mut c, "$J=G91X-100F6000\n");
    run(&mut c, 0.3);
    c.receive(b"!");
    run(&mut c, 1.0);
    assert_eq!(c.state(), State::Idle);
}

#[test]
fn status_fields_follow_dollar_10() {
    let mut c = unlocked();
    assert_eq!(
        status(&mut c),
        "<Idle|MPos:-1400.000,-1400.000,0.000|FS:0,0|WCO:0.000,0.000,0.000>\r\n"
    );
    assert_eq!(
        status(&mut c),
        "<Idle|MPos:-1400.000,-1400.000,0.000|FS:0,0|Ov:100,100,100>\r\n"
    );
    assert_eq!(
        status(&mut c),
        "<Idle|MPos:-1400.000,-1400.000,0.000|FS:0,0>\r\n"
    );
    send(&mut c, "G10L20P1X0Y0\n$10=0\n");
    assert_eq!(
        status(&mut c),
        "<Idle|WPos:0.000,0.000,0.000|FS:0,0|WCO:-1400.000,-1400.000,0.000>\r\n",
        "WCO at once when it changes"
    );
    status(&mut c);
    assert_eq!(status(&mut c), "<Idle|WPos:0.000,0.000,0.000|FS:0,0>\r\n");
    send(&mut c, "$10=2\n");
    assert_eq!(
        status(&mut c),
        "<Idle|WPos:0.000,0.000,0.000|Bf:15,128|FS:0,0>\r\n"
    );
    send(&mut c, "$10=3\n$13=1\n");
    for _ in 0..6 {
        status(&mut c);
    }
    assert_eq!(
        status(&mut c),
        "<Idle|MPos:-55.1181,-55.1181,0.0000|Bf:15,128|FS:0,0|WCO:-55.1181,-55.1181,0.0000>\r\n"
    );
    // G92 shifts work coordinates, G92.1 clears it.
    send(&mut c, "$10=0\n$13=0\nG92X5\n");
    assert!(status(&mut c).starts_with("<Idle|WPos:5.000,0.000,"));
    send(&mut c, "G92.1\n");
    assert!(status(&mut c).starts_with("<Idle|WPos:0.000,0.000,"));
}

#[test]
fn homing_ends_idle_after_the_pull_off_and_answers_no_status() {
    let mut c = core();
    out(&mut c);
    assert_eq!(send(&mut c, "$H\n"), "");
    assert_eq!(c.state(), State::Home);
    assert_eq!(status(&mut c), "");
    run(&mut c, 1.0);
    assert_eq!(status(&mut c), "");
    // 1400·√2 mm at 500 mm/min ≈ 238 s, then 1.4 mm at 25 mm/min ≈ 3.4 s.
    run(&mut c, 250.0);
    assert_eq!(out(&mut c), "ok\r\n");
    assert_eq!(c.state(), State::Idle);
    assert_eq!(c.machine_position(), [-1.0, -1.0]);
    // Reset while homing: ALARM:6.
    send(&mut c, "$H\n");
    run(&mut c, 0.1);
    c.receive(&[0x18]);
    assert!(out(&mut c).starts_with("ALARM:6\r\n"));
}

#[test]
fn dwell_and_sync_wait_for_motion() {
    let mut c = unlocked();
    assert_eq!(send(&mut c, "G1X-1390F600\nG4P0.5\n"), "ok\r\n");
    run(&mut c, 1.0);
    assert_eq!(out(&mut c), "", "motion 1.05 s, then dwell");
    run(&mut c, 0.6);
    assert_eq!(out(&mut c), "ok\r\n");
}

#[test]
fn faults_drop_garble_stall_alarm_hang_up() {
    let mut c = unlocked();
    c.inject(GrblFault::DropReply { after_lines: 0 });
    assert_eq!(send(&mut c, "G90\n"), "");
    assert_eq!(send(&mut c, "G90\n"), "ok\r\n");
    c.inject(GrblFault::GarbleLine { after_lines: 1 });
    assert_eq!(send(&mut c, "G90\n"), "ok\r\n");
    let g = send(&mut c, "$G\n");
    assert!(
        !g.starts_with("[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]"),
        "{g:?}"
    );
    c.inject(GrblFault::StallStatus {
        after_lines: 0,
        duration_ms: Some(500),
    });
    assert_eq!(status(&mut c), "");
    run(&mut c, 0.6);
    assert!(status(&mut c).starts_with("<Idle|"));
    c.inject(GrblFault::StallStatus {
        after_lines: 0,
        duration_ms: None,
    });
    run(&mut c, 10.0);
    assert_eq!(status(&mut c), "");
    c.receive(&[0x18]);
    out(&mut c);
    assert!(status(&mut c).starts_with("<Idle|"));
    // A hard limit mid-move.
    send(&mut c, "G1X-1000F3000\n");
    run(&mut c, 1.0);
    c.inject(GrblFault::Alarm {
        after_lines: 0,
        code: 1,
    });
    assert_eq!(out(&mut c), "ALARM:1\r\n[MSG:Reset to continue]\r\n");
    let s = status(&mut c);
    assert!(s.starts_with("<Alarm|") && s.contains("|Pn:X"), "{s}");
    c.receive(&[0x18]);
    out(&mut c);
    assert!(!status(&mut c).contains("Pn:"));
    c.inject(GrblFault::HangUp {
        after_lines: 2,
        reopen: true,
    });
    send(&mut c, "G90\n");
    assert!(c.take_events().is_empty());
    send(&mut c, "G90\n");
    assert_eq!(c.take_events(), vec![Event::HangUp { reopen: true }]);
}

#[test]
fn door_holds_and_tilde_resumes() {
    let mut c = unlocked();
    send(&mut c, "G1X-1000F3000\n");
    run(&mut c, 1.0);
    c.receive(&[0x84]);
    assert!(status(&mut c).starts_with("<Door:2|"));
    run(&mut c, 1.0);
    let s = status(&mut c);
    assert!(s.starts_with("<Door:1|") && s.contains("Pn:D"), "{s}");
    c.receive(b"~");
    run(&mut c, 20.0);
    assert_eq!(c.machine_position(), [-1000.0, -1400.0]);
}

#[test]
fn a_completed_hold_is_not_busy() {
    let mut c = unlocked();
    assert!(!c.busy());
    send(&mut c, "G1X-1000F3000\n");
    assert!(c.busy() && c.moving());
    run(&mut c, 1.0);
    c.receive(b"!");
    run(&mut c, 1.0);
    assert_eq!(c.state(), State::Hold { complete: true });
    assert!(!c.busy() && !c.moving());
}

#[test]
fn handles_cross_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<super::GrblEmulator>();
    fn assert_send<T: Send>() {}
    assert_send::<GrblCore>();
}

#[test]
fn homing_fail_alarm_stops_the_cycle() {
    let mut c = core();
    out(&mut c);
    send(&mut c, "$H\n");
    run(&mut c, 1.0);
    c.inject(GrblFault::Alarm {
        after_lines: 0,
        code: 9,
    });
    assert_eq!(out(&mut c), "ALARM:9\r\n");
    assert_eq!(c.state(), State::Alarm);
    let at = c.machine_position();
    // Status is answered during the pause; lines wait for it to end.
    assert!(status(&mut c).starts_with("<Alarm|"));
    assert_eq!(send(&mut c, "$X\n"), "");
    run(&mut c, ALARM_PAUSE.as_secs_f64() + 0.01);
    assert_eq!(out(&mut c), "[MSG:Caution: Unlocked]\r\nok\r\n");
    run(&mut c, 10.0);
    assert_eq!(c.machine_position(), at);
}

#[test]
fn faults_from_the_config_count_lines() {
    let mut cfg = cfg();
    cfg.faults
        .push(GrblFault::DropReply { after_lines: 2 }.into());
    let mut c = GrblCore::new(&cfg, [-1400.0, -1400.0]);
    out(&mut c);
    assert_eq!(send(&mut c, "$X\n"), "[MSG:Caution: Unlocked]\r\nok\r\n");
    assert_eq!(send(&mut c, "G90\n"), "ok\r\n");
    assert_eq!(
        send(&mut c, "G90\n"),
        "",
        "armed after 2 lines: the third ok is dropped"
    );
    assert_eq!(send(&mut c, "G90\n"), "ok\r\n");
}

/// Which of 1000 `G90` lines lost their `ok` to a random `drop_reply` from `seed`, and
/// how many times it fired.
fn dropped_oks(probability: f64, seed: u64) -> (Vec<bool>, u64) {
    let mut cfg = cfg();
    cfg.homing = false;
    cfg.soft_limits = false;
    cfg.faults.push(crate::EmulatorFault::random(
        GrblFault::DropReply { after_lines: 0 },
        probability,
        seed,
    ));
    let mut c = GrblCore::new(&cfg, [-1400.0, -1400.0]);
    out(&mut c);
    let lost = (0..1000)
        .map(|_| match send(&mut c, "G90\n").as_str() {
            "" => true,
            "ok\r\n" => false,
            other => panic!("{other:?}"),
        })
        .collect();
    (lost, c.random_faults_fired())
}

#[test]
fn random_faults_from_the_config_follow_their_seed_and_probability() {
    let (a, fired) = dropped_oks(0.1, 5);
    assert_eq!(dropped_oks(0.1, 5), (a.clone(), fired), "the same seed");
    assert_ne!(dropped_oks(0.1, 6).0, a, "another seed");
    let lost = a.iter().filter(|l| **l).count() as u64;
    // A firing after a line drops the next line's ok (the last one's is still owed).
    assert!(
        lost == fired || lost + 1 == fired,
        "{lost} lost, {fired} fired"
    );
    assert!((60..=140).contains(&lost), "{lost} of 1000 at p = 0.1");
    // At p = 1 every line's firing drops the next ok: only the first line is answered.
    let (all, _) = dropped_oks(1.0, 0);
    assert_eq!(all.iter().filter(|l| !**l).count(), 1);
}

#[test]
fn a_random_alarm_fires_again_after_a_reset() {
    let mut cfg = cfg();
    cfg.homing = false;
    cfg.soft_limits = false;
    cfg.faults.push(crate::EmulatorFault::random(
        GrblFault::Alarm {
            after_lines: 0,
            code: 2,
        },
        0.2,
        11,
    ));
    let mut c = GrblCore::new(&cfg, [0.0, 0.0]);
    out(&mut c);
    let mut alarms = 0;
    for _ in 0..500 {
        let o = send(&mut c, "G90\n");
        if o.contains("ALARM:2") {
            alarms += 1;
            assert_eq!(c.state(), State::Alarm);
            // Critical: only a reset continues, and then it may fire again.
            c.receive(&[0x18]);
            run(&mut c, ALARM_PAUSE.as_secs_f64() + 0.01);
            out(&mut c);
        }
    }
    assert_eq!(
        alarms,
        c.random_faults_fired(),
        "each firing raised one alarm"
    );
    assert!((60..=140).contains(&alarms), "{alarms} of 500 at p = 0.2");
}

#[test]
fn a_move_to_where_the_carriage_is_gets_ok_and_stays_idle() {
    let mut c = unlocked();
    assert!(send(&mut c, "G1 X-700 Y-700 F3000\n").contains("ok"));
    run(&mut c, 30.0);
    assert!(status(&mut c).starts_with("<Idle|MPos:-700.000,-700.000"));
    // GRBL's planner drops a block that moves no axis by a step.
    assert!(send(&mut c, "G1 X-700 Y-700.01 F3000\n").contains("ok"));
    assert!(status(&mut c).starts_with("<Idle|"), "{}", status(&mut c));
    run(&mut c, 1.0);
    assert!(status(&mut c).starts_with("<Idle|MPos:-700.000,-700.000"));
}
