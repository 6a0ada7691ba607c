//! The driver against the fake D415 behind its seam, and the real backend as far as a
//! machine without a camera allows.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::conformance::check_camera;
use vinescan_drivers::{Clock, DepthCamera, ErrorKind, SystemClock};
use vinescan_protocol::capture::{DepthFormat, Distortion};
use vinescan_v4l2::fake::{FakeBackend, FakeNode};
use vinescan_v4l2::{CameraGeometry, FourCc, V4l2Camera, V4l2Config};

/// Every await of these tests is bounded by this.
const LIMIT: Duration = Duration::from_secs(20);

fn small() -> CameraGeometry {
    CameraGeometry {
        width: 64,
        height: 48,
        hfov_deg: 65.0,
        vfov_deg: 40.0,
    }
}

fn cfg() -> V4l2Config {
    V4l2Config {
        fps: 90,
        frame_timeout_s: 0.5,
        ..V4l2Config::default()
    }
}

fn camera(cfg: V4l2Config, backend: &FakeBackend) -> V4l2Camera {
    cfg.validate(&small()).expect("a valid config");
    V4l2Camera::with_backend(
        cfg,
        small(),
        Arc::new(backend.clone()),
        Arc::new(SystemClock::new()),
    )
}

async fn bounded<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(LIMIT, f)
        .await
        .expect("test step overran")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driver_conforms_on_the_fake_d415() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut cam = camera(cfg(), &b);
    let clock = SystemClock::new();
    bounded(check_camera(&mut cam, &clock)).await.unwrap();
    // And with the IR node, scaled depth and explicit intrinsics.
    let mut c = cfg();
    c.ir_path = Some("/dev/video2".into());
    c.depth_unit_mm = 0.25;
    (c.fx, c.fy, c.cx, c.cy) = (Some(50.0), Some(51.0), Some(31.0), Some(24.5));
    let mut cam = camera(c, &b);
    bounded(check_camera(&mut cam, &clock)).await.unwrap();
    assert_eq!(cam.mode().format, DepthFormat::Z16Scaled);
    assert_eq!(cam.intrinsics().fx, 50.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_carries_the_decoded_depth_and_its_confidence() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut cam = camera(cfg(), &b);
    bounded(cam.open()).await.unwrap();
    assert_eq!(b.sim_streaming(), vec![PathBuf::from("/dev/video0")]);
    let clock = SystemClock::new();
    let before = clock.now();
    let f = bounded(cam.capture()).await.unwrap();
    assert!(f.acquired_at >= before);
    assert_eq!(f.depth.len(), 64 * 48);
    assert_eq!(f.depth_unit_mm, 1.0);
    assert!(f.color.is_none());
    assert_eq!(f.distortion, Distortion::None);
    let mut zeros = 0;
    for y in 0..48u32 {
        for x in 0..64u32 {
            let i = (y * 64 + x) as usize;
            let want = FakeBackend::sim_depth_at(x, y, 0);
            // The sequence number only moves the value by < 7 counts.
            if want == 0 {
                zeros += 1;
                assert_eq!((f.depth[i], f.confidence[i]), (0, 0), "at {x},{y}");
            } else {
                assert!(f.depth[i] >= want && f.depth[i] < want + 7, "at {x},{y}");
                assert_eq!(f.confidence[i], 255);
            }
        }
    }
    assert!(zeros > 0);
    assert_eq!(cam.info().kind, "v4l2");
    assert_eq!(cam.info().serial.as_deref(), Some("usb-0000:00:14.0-2"));
    assert!(cam
        .modes()
        .iter()
        .any(|m| (m.width, m.height, m.fps) == (1280, 720, 6)));
    assert!(f.ir.is_none());
    let notes = cam.notes().join("\n");
    assert!(
        notes.contains("ideal pinhole from hfov_deg 65 and vfov_deg 40"),
        "{notes}"
    );
    assert!(!notes.contains("IR"), "{notes}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ir_node_streams_y8_widened() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut c = cfg();
    c.ir_path = Some("/dev/video2".into());
    let mut cam = camera(c, &b);
    bounded(cam.open()).await.unwrap();
    assert_eq!(cam.ir_format(), Some(FourCc::Y8));
    let f = bounded(cam.capture()).await.unwrap();
    let ir = f.ir.as_ref().expect("an IR image");
    assert_eq!((ir.width, ir.height, ir.mono16.len()), (64, 48, 64 * 48));
    for (i, v) in ir.mono16.iter().enumerate() {
        assert_eq!(v % 257, 0, "widened × 257 at {i}");
    }
    // The fake's IR pixel is the low byte of its depth pattern, of the IR stream's own
    // frame number (the two nodes count their frames apart).
    let seq_matches = |seq: u64| {
        (0..48u32).all(|y| {
            (0..64u32).all(|x| {
                let want = FakeBackend::sim_depth_at(x, y, seq) % 256 * 257;
                ir.mono16[(y * 64 + x) as usize] == want
            })
        })
    };
    assert!((0..7).any(seq_matches), "IR is not the fake's pattern");
    // A second capture brings a new IR image too.
    let g = bounded(cam.capture()).await.unwrap();
    assert!(g.ir.is_some() && g.acquired_at > f.acquired_at);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mode_the_device_lacks_lists_what_it_offers() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut c = cfg();
    c.fps = 25;
    let mut cam = camera(c, &b);
    let e = bounded(cam.open()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidArgument);
    let m = e.to_string();
    assert!(
        m.contains("/dev/video0 does not offer Z16 at 64x48 and 25 fps"),
        "{m}"
    );
    assert!(
        m.contains("Z16 (16-bit Depth): 1280x720 at 6/15/30 fps, 848x480 at 6/15/30/60/90 fps"),
        "{m}"
    );
    // The IR node without Y16 or Y8.
    let mut depth_only = FakeNode::d415_depth();
    depth_only.info.card = "no IR".into();
    b.sim_add("/dev/video2", depth_only);
    let mut c = cfg();
    c.ir_path = Some("/dev/video2".into());
    let e = bounded(camera(c, &b).open()).await.unwrap_err();
    assert!(
        e.to_string()
            .contains("/dev/video2 does not offer Y16 or GREY"),
        "{e}"
    );
    // The wrong format: Y16 asked of a Z16 node.
    let mut c = cfg();
    c.format = "Y16".into();
    let e = bounded(camera(c, &b).open()).await.unwrap_err();
    assert!(e.to_string().contains("does not offer Y16 at 64x48"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_device_that_adjusts_the_size_is_refused() {
    let b = FakeBackend::new();
    let mut n = FakeNode::d415_depth();
    n.adjust_size = Some((640, 480));
    b.sim_add("/dev/video0", n);
    let e = bounded(camera(cfg(), &b).open()).await.unwrap_err();
    assert!(
        e.to_string()
            .contains("was asked for Z16 at 64x48 and 90 fps but set Z16 at 640x480"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controls_are_set_by_well_known_key_and_device_name() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut c = cfg();
    c.controls.insert("exposure".into(), 8500);
    c.controls.insert("laser_power".into(), 150);
    c.controls.insert("Gain".into(), 20);
    let mut cam = camera(c, &b);
    bounded(cam.open()).await.unwrap();
    let set: Vec<(String, i32)> = b
        .sim_controls_set()
        .into_iter()
        .map(|(p, n, v)| {
            assert_eq!(p, PathBuf::from("/dev/video0"));
            (n, v)
        })
        .collect();
    assert_eq!(
        set,
        vec![
            ("Gain".to_owned(), 20),
            ("Exposure Time, Absolute".to_owned(), 8500),
            ("Laser Power".to_owned(), 150),
        ]
    );
    let mut c = cfg();
    c.controls.insert("laser_power".into(), 155);
    let e = bounded(camera(c, &b).open()).await.unwrap_err();
    assert!(
        e.to_string()
            .contains("takes 0 to 360 in steps of 30, not 155"),
        "{e}"
    );
    let mut c = cfg();
    c.controls.insert("focus".into(), 1);
    let e = bounded(camera(c, &b).open()).await.unwrap_err();
    assert!(e.to_string().contains("has no control `focus`"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_camera_times_out_closes_and_reopens() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut c = cfg();
    c.frame_timeout_s = 0.05;
    let mut cam = camera(c, &b);
    bounded(cam.open()).await.unwrap();
    b.sim_stall(true);
    let e = bounded(cam.capture()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    let e = bounded(cam.capture()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::NotReady, "closed after the failure: {e}");
    // The thread closes its streams once it ended.
    for _ in 0..100 {
        if b.sim_streaming().is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(b.sim_streaming().is_empty());
    b.sim_stall(false);
    bounded(cam.open()).await.unwrap();
    bounded(cam.capture()).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_capture_never_returns_a_frame_buffered_before_it() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut cam = camera(cfg(), &b);
    bounded(cam.open()).await.unwrap();
    let clock = SystemClock::new();
    // Let the queue fill (the gantry moving), then capture.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let called = std::time::Instant::now();
    let at = clock.now();
    let f = bounded(cam.capture()).await.unwrap();
    // At 90 fps a fresh frame takes at least one period to arrive.
    assert!(
        called.elapsed() >= Duration::from_millis(11),
        "{:?}",
        called.elapsed()
    );
    assert!(f.acquired_at >= at);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrupt_buffers_are_skipped_and_a_run_of_them_is_a_device_fault() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut cam = camera(cfg(), &b);
    bounded(cam.open()).await.unwrap();
    // The first fresh frame is corrupt: the next one is taken.
    b.sim_corrupt_next(2);
    let f = bounded(cam.capture()).await.unwrap();
    assert_eq!(f.depth.len(), 64 * 48);
    b.sim_corrupt_next(100);
    let e = bounded(cam.capture()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::DeviceFault, "{e}");
    assert!(e.to_string().contains("frames in a row as corrupt"), "{e}");
    b.sim_corrupt_next(0);
    bounded(cam.open()).await.unwrap();
    bounded(cam.capture()).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panic_in_the_library_is_an_error_not_a_crash() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    b.sim_panic_listing_formats(true);
    let mut cam = camera(cfg(), &b);
    let e = bounded(cam.open()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Protocol, "{e}");
    assert!(
        e.to_string().contains(
            "/dev/video0: the V4L2 library failed while opening: unknown frame size type 7"
        ),
        "{e}"
    );
    b.sim_panic_listing_formats(false);
    bounded(cam.open()).await.unwrap();
}

#[tokio::test]
async fn a_missing_node_names_its_path() {
    // No /dev/video* on a machine without a camera; a path that cannot exist elsewhere.
    let dir = std::env::temp_dir().join(format!("vinescan-v4l2-{}", std::process::id()));
    let path = dir.join("video0");
    assert!(!path.exists());
    let c = V4l2Config {
        path: path.clone(),
        ..V4l2Config::default()
    };
    let mut cam = V4l2Camera::new(c, small(), Arc::new(SystemClock::new()));
    let e = bounded(cam.open()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Disconnected);
    let m = e.to_string();
    assert!(
        m.contains(&format!("no such device {}", path.display()))
            && m.contains("is the camera plugged in? `v4l2-ctl --list-devices`"),
        "{m}"
    );
    if !std::path::Path::new("/dev/video0").exists() {
        let mut cam = V4l2Camera::new(V4l2Config::default(), small(), Arc::new(SystemClock::new()));
        let e = bounded(cam.open()).await.unwrap_err();
        assert!(e.to_string().contains("no such device /dev/video0"), "{e}");
    }
}

#[tokio::test]
async fn a_file_that_is_not_a_video_node_is_refused() {
    let c = V4l2Config {
        path: "/dev/null".into(),
        ..V4l2Config::default()
    };
    let mut cam = V4l2Camera::new(c, small(), Arc::new(SystemClock::new()));
    let e = bounded(cam.open()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Unsupported, "{e}");
    assert!(
        e.to_string()
            .contains("/dev/null is not a V4L2 video capture node"),
        "{e}"
    );
}

#[tokio::test]
async fn capturing_before_opening_is_not_ready() {
    let b = FakeBackend::d415("/dev/video0", "/dev/video2");
    let mut cam = camera(cfg(), &b);
    let e = bounded(cam.capture()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::NotReady);
    assert_eq!(cam.modes(), vec![cam.mode()]);
}
