use super::*;

fn geometry() -> CameraGeometry {
    CameraGeometry {
        width: 848,
        height: 480,
        hfov_deg: 65.0,
        vfov_deg: 40.0,
    }
}

fn parse(toml_text: &str) -> Result<V4l2Config, String> {
    toml::from_str::<V4l2Config>(toml_text).map_err(|e| e.to_string())
}

fn key_of(c: &V4l2Config) -> String {
    c.validate(&geometry()).unwrap_err().key
}

#[test]
fn the_defaults_are_valid_and_documented() {
    let c = V4l2Config::default();
    c.validate(&geometry()).unwrap();
    assert_eq!(c, parse("").unwrap());
    assert_eq!(c.path, PathBuf::from("/dev/video0"));
    assert_eq!(
        (c.fps, c.format.as_str(), c.depth_unit_mm),
        (30, "Z16", 1.0)
    );
    assert_eq!(c.open_timeout(), Duration::from_secs(5));
    assert_eq!(c.frame_timeout(), Duration::from_secs(1));
}

#[test]
fn every_key_parses() {
    let c = parse(
        r#"
        path = "/dev/v4l/by-id/realsense-video-index0"
        ir_path = "/dev/video2"
        fps = 15
        format = "Y16"
        depth_unit_mm = 0.25
        fx = 600.0
        fy = 601.0
        cx = 420.5
        cy = 240.0
        open_timeout_s = 2.0
        frame_timeout_s = 0.5
        [controls]
        exposure = 8500
        "Laser Power" = 150
        "#,
    )
    .unwrap();
    c.validate(&geometry()).unwrap();
    assert_eq!(c.ir_path, Some(PathBuf::from("/dev/video2")));
    assert_eq!(c.controls.get("Laser Power"), Some(&150));
    let k = c.intrinsics(&geometry());
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (600.0, 601.0, 420.5, 240.0));
    assert_eq!((k.width, k.height), (848, 480));
}

#[test]
fn an_unknown_key_is_rejected() {
    let e = parse("buffers = 4").unwrap_err();
    assert!(e.contains("unknown field `buffers`"), "{e}");
    let e = parse("[controls]\nexposure = \"high\"").unwrap_err();
    assert!(e.contains("invalid type"), "{e}");
}

#[test]
fn each_number_is_bounded_and_its_key_named() {
    let d = V4l2Config::default;
    let cases: Vec<(V4l2Config, &str)> = vec![
        (V4l2Config { fps: 0, ..d() }, "fps"),
        (V4l2Config { fps: 301, ..d() }, "fps"),
        (
            V4l2Config {
                depth_unit_mm: 0.0,
                ..d()
            },
            "depth_unit_mm",
        ),
        (
            V4l2Config {
                depth_unit_mm: -1.0,
                ..d()
            },
            "depth_unit_mm",
        ),
        (
            V4l2Config {
                depth_unit_mm: 100.5,
                ..d()
            },
            "depth_unit_mm",
        ),
        (
            V4l2Config {
                depth_unit_mm: f64::NAN,
                ..d()
            },
            "depth_unit_mm",
        ),
        (
            V4l2Config {
                open_timeout_s: 0.05,
                ..d()
            },
            "open_timeout_s",
        ),
        (
            V4l2Config {
                open_timeout_s: 61.0,
                ..d()
            },
            "open_timeout_s",
        ),
        (
            V4l2Config {
                frame_timeout_s: 0.001,
                ..d()
            },
            "frame_timeout_s",
        ),
        (
            V4l2Config {
                frame_timeout_s: 11.0,
                ..d()
            },
            "frame_timeout_s",
        ),
        (
            V4l2Config {
                format: "MJPG".into(),
                ..d()
            },
            "format",
        ),
        (
            V4l2Config {
                path: PathBuf::new(),
                ..d()
            },
            "path",
        ),
        (
            V4l2Config {
                ir_path: Some(PathBuf::new()),
                ..d()
            },
            "ir_path",
        ),
        (
            V4l2Config {
                ir_path: Some("/dev/video0".into()),
                ..d()
            },
            "ir_path",
        ),
    ];
    for (c, key) in cases {
        assert_eq!(key_of(&c), format!("devices.camera.{key}"), "{c:?}");
    }
    // The edges are in.
    for c in [
        V4l2Config { fps: 1, ..d() },
        V4l2Config { fps: 300, ..d() },
        V4l2Config {
            depth_unit_mm: 100.0,
            ..d()
        },
        V4l2Config {
            open_timeout_s: 0.1,
            ..d()
        },
        V4l2Config {
            frame_timeout_s: 10.0,
            ..d()
        },
        V4l2Config {
            format: "Y16".into(),
            ..d()
        },
    ] {
        c.validate(&geometry()).unwrap();
    }
}

#[test]
fn controls_are_checked_by_name_and_value() {
    let with = |name: &str, v: i64| {
        let mut c = V4l2Config::default();
        c.controls.insert(name.into(), v);
        c
    };
    let e = with("exposure", i64::from(i32::MAX) + 1)
        .validate(&geometry())
        .unwrap_err();
    assert_eq!(e.key, "devices.camera.controls.exposure");
    let e = with("()", 1).validate(&geometry()).unwrap_err();
    assert_eq!(e.key, "devices.camera.controls.()");
    let e = with(&"x".repeat(65), 1).validate(&geometry()).unwrap_err();
    assert!(e.reason.contains("64"), "{e}");
    with("White Balance, Automatic", 0)
        .validate(&geometry())
        .unwrap();
    with("exposure", i64::from(i32::MIN))
        .validate(&geometry())
        .unwrap();
}

#[test]
fn intrinsics_come_all_four_or_from_the_fields_of_view() {
    let d = V4l2Config::default;
    let e = V4l2Config {
        fx: Some(600.0),
        fy: Some(600.0),
        ..d()
    }
    .validate(&geometry())
    .unwrap_err();
    assert_eq!(e.key, "devices.camera.cx");
    assert!(e.reason.contains("missing cx, cy"), "{e}");
    let all = |fx: f64, cx: f64| V4l2Config {
        fx: Some(fx),
        fy: Some(600.0),
        cx: Some(cx),
        cy: Some(240.0),
        ..d()
    };
    assert_eq!(key_of(&all(0.0, 424.0)), "devices.camera.fx");
    assert_eq!(key_of(&all(-5.0, 424.0)), "devices.camera.fx");
    assert_eq!(key_of(&all(600.0, 848.5)), "devices.camera.cx");
    assert_eq!(key_of(&all(600.0, -0.5)), "devices.camera.cx");
    all(600.0, 848.0).validate(&geometry()).unwrap();
    let k = d().intrinsics(&geometry());
    let from_fov = Intrinsics::from_fov(848, 480, 65.0, 40.0);
    assert_eq!(k, from_fov);
    // 65° across 848 px: fx = 424 / tan(32.5°).
    assert!((k.fx - 424.0 / 32.5f64.to_radians().tan()).abs() < 1e-9);
}
