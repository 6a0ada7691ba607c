use super::*;

fn st(l: &str) -> StatusReport {
    match parse(l) {
        Ok(Report::Status(s)) => s,
        other => panic!("{l}: {other:?}"),
    }
}

#[test]
fn replies_and_codes() {
    assert_eq!(parse("ok"), Ok(Report::Ok));
    assert_eq!(parse("ok\r"), Ok(Report::Ok));
    assert_eq!(parse("error:15"), Ok(Report::Error(15)));
    assert_eq!(parse("ALARM:1"), Ok(Report::Alarm(1)));
    assert!(parse("error:").is_err());
    assert!(parse("error:x").is_err());
    assert!(parse("ALARM:300").is_err());
    assert_eq!(error_text(15), "jog target exceeds machine travel");
    assert!(alarm_text(1).contains("hard limit triggered"));
    assert_eq!(error_text(200), "unknown error code");
    for n in 1..=10 {
        assert_ne!(alarm_text(n), "unknown alarm code", "{n}");
    }
}

#[test]
fn every_state() {
    let cases = [
        ("Idle", MachineState::Idle),
        ("Run", MachineState::Run),
        ("Hold:0", MachineState::Hold(0)),
        ("Hold:1", MachineState::Hold(1)),
        ("Jog", MachineState::Jog),
        ("Alarm", MachineState::Alarm),
        ("Door:0", MachineState::Door(0)),
        ("Door:1", MachineState::Door(1)),
        ("Door:2", MachineState::Door(2)),
        ("Door:3", MachineState::Door(3)),
        ("Check", MachineState::Check),
        ("Home", MachineState::Home),
        ("Sleep", MachineState::Sleep),
    ];
    for (s, want) in cases {
        let r = st(&format!("<{s}|MPos:0.000,0.000,0.000|FS:0,0>"));
        assert_eq!(r.state, Some(want), "{s}");
        // The state alone is a report too.
        assert_eq!(st(&format!("<{s}>")).state, Some(want));
    }
    for s in ["Hold:2", "Door:4", "Idle:1", "Running", "", "Hold:"] {
        assert!(parse(&format!("<{s}|MPos:0,0>")).is_err(), "{s}");
    }
}

#[test]
fn every_field() {
    let r = st("<Run|MPos:-10.500,-20.250,0.000|Bf:15,128|Ln:99|FS:500,8000|Pn:XYZPDHRS|Ov:100,50,120|A:SFM>");
    assert_eq!(r.state, Some(MachineState::Run));
    assert_eq!(r.mpos, Some(vec![-10.5, -20.25, 0.0]));
    assert_eq!(r.buffer, Some((15, 128)));
    assert_eq!(r.line_number, Some(99));
    assert_eq!(r.feed, Some(500.0));
    assert_eq!(r.spindle, Some(8000.0));
    let p = r.pins.unwrap_or_default();
    assert!(p.x && p.y && p.z && p.probe && p.door && p.hold && p.reset && p.start);
    assert_eq!(r.overrides, Some([100, 50, 120]));
    assert_eq!(r.accessories.as_deref(), Some("SFM"));
    assert_eq!(r.machine_xy(None), Some([-10.5, -20.25]));

    let r = st("<Idle|MPos:1.000,2.000|F:300|Pn:Y>");
    assert_eq!(r.mpos, Some(vec![1.0, 2.0]), "2 axes");
    assert_eq!(r.feed, Some(300.0));
    assert_eq!(r.spindle, None);
    assert_eq!(
        r.pins,
        Some(Pins {
            y: true,
            ..Pins::default()
        })
    );
}

#[test]
fn wpos_only_reports_convert_with_wco() {
    let r = st("<Idle|WPos:10.000,20.000,0.000|FS:0,0|WCO:-100.000,-50.000,0.000>");
    assert_eq!(r.mpos, None);
    assert_eq!(r.machine_xy(None), Some([-90.0, -30.0]));
    // Later reports carry no WCO: the last one seen is used.
    let r = st("<Run|WPos:11.000,21.000,0.000|FS:100,0>");
    assert_eq!(r.machine_xy(None), None);
    assert_eq!(
        r.machine_xy(Some(&[-100.0, -50.0, 0.0])),
        Some([-89.0, -29.0])
    );
    let r = st("<Idle|WPos:1.000,2.000|WCO:3.000,4.000>");
    assert_eq!(r.machine_xy(None), Some([4.0, 6.0]));
}

#[test]
fn malformed_and_truncated_status_reports_are_errors() {
    for l in [
        "<Idle|MPos:0.000,0.0",
        "<Idle|MPos:0.000>",
        "<Idle|MPos:a,b,c>",
        "<Idle|MPos:1,2,3,4,5,6,7>",
        "<Idle|MPos:1,2|WPos:1,2>",
        "<Idle|Bf:15>",
        "<Idle|Bf:15,128,3>",
        "<Idle|FS:1>",
        "<Idle|F:1,2>",
        "<Idle|Pn:Q>",
        "<Idle|Ov:100,100>",
        "<Idle|Ln:x>",
        "<Idle|Foo:1>",
        "<Idle|MPos>",
        "<Idle|MPos:nan,1>",
        "<",
        "<>",
        "<Idle|MPos:0,0><Run|MPos:0,0>",
        "<Idle|MPos:0,0okok>",
    ] {
        let e = parse(l).expect_err(l);
        assert!(!e.reason.is_empty(), "{l}");
    }
}

#[test]
fn interleaved_lines_parse_one_by_one() {
    // What a sender sees while streaming: status reports between the ok's.
    let stream = "ok\r\n<Run|MPos:1.000,0.000,0.000|Bf:14,100|FS:500,0>\r\nok\r\nerror:20\r\n<Idle|MPos:2.000,0.000,0.000|Bf:15,128|FS:0,0>\r\nok\r\n";
    let kinds: Vec<_> = stream
        .split('\n')
        .map(|l| l.trim_end_matches('\r'))
        .filter(|l| !l.is_empty())
        .map(|l| parse(l).map(|r| std::mem::discriminant(&r)))
        .collect::<Result<_, _>>()
        .unwrap_or_default();
    let ok = std::mem::discriminant(&Report::Ok);
    let status = std::mem::discriminant(&Report::Status(StatusReport::default()));
    let err = std::mem::discriminant(&Report::Error(0));
    assert_eq!(kinds, vec![ok, status, ok, err, status, ok]);
}

#[test]
fn banner_and_messages() {
    assert_eq!(
        parse("Grbl 1.1h ['$' for help]"),
        Ok(Report::Banner("1.1h".into()))
    );
    assert!(parse("Grbl ").is_err());
    assert_eq!(
        parse("[MSG:'$H'|'$X' to unlock]"),
        Ok(Report::Message("'$H'|'$X' to unlock".into()))
    );
    assert_eq!(
        parse("[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]"),
        Ok(Report::ParserState(
            "G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0".into()
        ))
    );
    assert!(matches!(
        parse("[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]"),
        Ok(Report::Help(_))
    ));
    assert_eq!(
        parse("[VER:1.1h.20190830:]"),
        Ok(Report::Version("1.1h.20190830:".into()))
    );
    assert_eq!(
        parse("[OPT:V,15,128]"),
        Ok(Report::Options("V,15,128".into()))
    );
    assert_eq!(
        parse("[echo:G1X0.0F100]"),
        Ok(Report::Echo("G1X0.0F100".into()))
    );
    assert!(parse("[MSG:Reset to continue").is_err());
    assert!(parse("[FOO:1]").is_err());
    assert!(parse("[nothing]").is_err());
    assert!(parse("hello").is_err());
    assert!(parse("").is_err());
}

#[test]
fn parameters() {
    assert_eq!(
        parse("[G54:-100.000,-50.000,0.000]"),
        Ok(Report::Parameter {
            name: "G54".into(),
            values: vec![-100.0, -50.0, 0.0],
            success: None,
        })
    );
    for tag in ["G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"] {
        assert!(
            matches!(
                parse(&format!("[{tag}:0.000,0.000,0.000]")),
                Ok(Report::Parameter { .. })
            ),
            "{tag}"
        );
    }
    assert_eq!(
        parse("[TLO:0.000]"),
        Ok(Report::Parameter {
            name: "TLO".into(),
            values: vec![0.0],
            success: None,
        })
    );
    assert_eq!(
        parse("[PRB:1.000,2.000,3.000:1]"),
        Ok(Report::Parameter {
            name: "PRB".into(),
            values: vec![1.0, 2.0, 3.0],
            success: Some(true),
        })
    );
    assert!(parse("[PRB:1.000,2.000,3.000]").is_err());
    assert!(parse("[G54:x,0,0]").is_err());
}

#[test]
fn settings_lines() {
    assert_eq!(
        parse("$130=1400.000"),
        Ok(Report::Setting {
            number: 130,
            value: "1400.000".into()
        })
    );
    assert_eq!(
        parse("$N0=G21"),
        Ok(Report::StartupLine {
            number: 0,
            line: "G21".into()
        })
    );
    assert_eq!(parse(">G21:ok"), Ok(Report::StartupRun("G21:ok".into())));
    assert!(parse("$130").is_err());
    assert!(parse("$x=1").is_err());
    assert!(parse("$130=").is_err());
}

#[test]
fn nothing_panics_on_any_prefix_of_any_form() {
    let lines = [
        "<Hold:1|WPos:1.000,2.000,3.000|Bf:15,128|Ln:3|FS:0,0|Pn:XD|WCO:0.000,0.000,0.000|Ov:100,100,100|A:S>",
        "Grbl 1.1h ['$' for help]",
        "[PRB:1.000,2.000,3.000:1]",
        "$N0=G21",
        "ALARM:9",
        "error:38",
        "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]",
    ];
    for l in lines {
        for i in 0..=l.len() {
            if l.is_char_boundary(i) {
                let _ = parse(&l[..i]);
            }
        }
    }
}
