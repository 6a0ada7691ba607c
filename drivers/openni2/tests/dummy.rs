//! The real driver, through Debian's libOpenNI2, against its software device `Dummy`
//! (320 × 240 depth in millimetres and RGB888 colour at 30 frames/s, no infrared, no
//! registration, no fields of view).
//!
//! Depth only, and the device opened once per process: Debian's `Dummy` device
//! crashes the process (SIGSEGV in libDummyDevice's own frame thread) when it is
//! re-opened, or closed with a colour stream. Measured on this machine with
//! `examples/probe.rs`-style runs: open, capture three times, close, open again:
//! 3 crashes in 20 runs; a standalone program opening Dummy with depth and colour once
//! and closing it: 3 in 20; one open and close of depth alone: 0 in 20. So one test
//! opens it, runs the conformance suite and every check of a streaming camera on that
//! one open, and the other tests exercise errors that come before any stream exists.
//! Colour frames are covered by the pixel conversions' unit tests.

#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::Duration;
use vinescan_drivers::{conformance, Clock, DepthCamera, ErrorKind, SystemClock};
use vinescan_openni2::{Openni2Camera, Openni2Config, Openni2Error};
use vinescan_protocol::capture::{CameraMode, DepthFormat};
use vinescan_protocol::config::CameraConfig;

/// OpenNI2 is one library per process: the tests take turns.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn run<T>(f: impl std::future::Future<Output = T>) -> T {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
        .block_on(f)
}

fn dummy(color: bool, f: impl FnOnce(&mut Openni2Config)) -> (Openni2Camera, Arc<SystemClock>) {
    let common = CameraConfig {
        width: 320,
        height: 240,
        color,
        ..CameraConfig::default()
    };
    let mut cfg = Openni2Config {
        uri: Some("Dummy".into()),
        ..Openni2Config::default()
    };
    f(&mut cfg);
    let clock = Arc::new(SystemClock::new());
    let clock_dyn: Arc<dyn Clock> = clock.clone();
    (Openni2Camera::new(common, cfg, clock_dyn), clock)
}

#[test]
fn a_mode_the_device_lacks_lists_the_modes_it_has() {
    let (mut cam, _) = dummy(false, |c| c.fps = 60);
    run(async {
        let e = cam.open_device().await.unwrap_err();
        assert!(matches!(e, Openni2Error::NoSuchMode { .. }), "{e}");
        let s = e.to_string();
        assert!(
            s.contains("no mode 320x240 at 60 fps in 1mm")
                && s.contains("320x240 at 30 fps in 1mm"),
            "{s}"
        );
        assert!(
            s.contains("devices.camera.width/height/fps/depth_unit"),
            "{s}"
        );
    });
    let common = CameraConfig {
        width: 640,
        height: 480,
        color: true,
        ..CameraConfig::default()
    };
    let cfg = Openni2Config {
        uri: Some("Dummy".into()),
        color_width: Some(320),
        color_height: Some(240),
        ..Openni2Config::default()
    };
    let mut cam = Openni2Camera::new(common, cfg, Arc::new(SystemClock::new()));
    run(async {
        let s = cam.open_device().await.unwrap_err().to_string();
        assert!(
            s.contains("640x480") && s.contains("it has: 320x240"),
            "{s}"
        );
    });
}

#[test]
fn what_the_dummy_device_cannot_do_is_an_error_naming_the_key() {
    let (mut cam, _) = dummy(false, |c| c.ir = true);
    run(async {
        let e = cam.open_device().await.unwrap_err();
        assert_eq!(
            e.to_string(),
            "the device has no infrared sensor; set devices.camera.ir = false"
        );
    });
    let (mut cam, _) = dummy(true, |c| c.registration = true);
    run(async {
        let e = cam.open_device().await.unwrap_err().to_string();
        assert!(e.contains("devices.camera.registration"), "{e}");
    });
    let (mut cam, _) = dummy(false, |c| c.uri = Some("no-such-camera://7".into()));
    run(async {
        let e = cam.open().await.unwrap_err();
        assert_eq!(e.kind, ErrorKind::Disconnected);
        assert!(
            e.message
                .contains("no OpenNI2 device `no-such-camera://7` could be opened"),
            "{e}"
        );
    });
}

#[test]
fn one_open_dummy_device_passes_the_conformance_suite_and_streams_its_pixels() {
    let (mut cam, clock) = dummy(false, |_| {});
    run(async {
        assert!(cam.info().model.contains("not open"));
        // Opens the camera, captures, cancels one capture, captures again.
        conformance::check_camera(&mut cam, clock.as_ref())
            .await
            .unwrap();
        let info = cam.info();
        assert_eq!(info.kind, "openni2");
        assert!(info.model.contains("(Dummy)"), "{}", info.model);
        assert!(info.firmware.unwrap().starts_with("OpenNI2 2."));
        let mode = CameraMode {
            width: 320,
            height: 240,
            fps: 30,
            format: DepthFormat::Z16Millimetres,
        };
        assert_eq!(cam.mode(), mode);
        assert!(cam.modes().contains(&mode));
        // Dummy reports no field of view: the configured one is used, and said so.
        assert!(
            cam.notes().iter().any(|n| n.contains("no field of view")),
            "{:?}",
            cam.notes()
        );
        let want = vinescan_protocol::capture::Intrinsics::from_fov(320, 240, 58.5, 46.6);
        assert_eq!(cam.intrinsics(), want);
        assert!(cam.calibration().color.is_none());
        assert!(!cam.has_ir());
        let mut last = None;
        for i in 0..6 {
            if i % 2 == 1 {
                drop(tokio::time::timeout(Duration::from_millis(5), cam.capture()).await);
            }
            let called = clock.now();
            let started = std::time::Instant::now();
            let f = cam.capture().await.unwrap();
            // At least one frame period at 30 frames/s (assumptions: exposure after
            // the call).
            assert!(
                started.elapsed() >= Duration::from_millis(33),
                "{:?}",
                started.elapsed()
            );
            assert!(f.acquired_at >= called);
            if let Some(prev) = last {
                assert!(f.acquired_at > prev);
            }
            last = Some(f.acquired_at);
            assert_eq!(f.depth.len(), 320 * 240);
            assert_eq!(f.depth_unit_mm, 1.0);
            // Dummy draws a moving pattern with depths up to 2 m and holes.
            assert!(f.depth.iter().any(|&d| d > 0), "all depth is zero");
            assert!(f.depth.iter().all(|&d| d <= 10_000));
            for (d, c) in f.depth.iter().zip(&f.confidence) {
                assert_eq!(*c == 0, *d == 0);
            }
            assert!(f.color.is_none());
            assert!(f.ir.is_none());
        }
        cam.close().await;
        cam.close().await;
        let e = cam.capture().await.unwrap_err();
        assert_eq!(e.kind, ErrorKind::Disconnected);
        assert!(e.message.contains("not open"), "{e}");
    });
}
