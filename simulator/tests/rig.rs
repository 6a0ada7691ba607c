//! Behaviour of the simulated rig through the driver traits, at time scale 0.

use std::future::Future;
use std::time::Duration;
use vinescan_drivers::{
    AcquisitionSetup, AlarmCode, Clock, Daq, DepthCamera, EnvSensor, ErrorKind, Fan, Gantry,
    GantryState,
};
use vinescan_processing::{
    envelope_peak_range_mm, far_field_sum, matched_filter, resample_reference,
};
use vinescan_protocol::acoustics::speed_of_sound_m_s;
use vinescan_protocol::capture::{AcousticFrame, Position};
use vinescan_protocol::config::*;
use vinescan_protocol::waveform::Waveform;
use vinescan_simulator::{
    lock_world, trapezoid_move_time, CameraModel, Lighting, SimCameraSettings, SimError, SimRig,
    FRAME_PERIOD, SPIN_TIME,
};

const CENTRE: Position = Position::new(700.0, 700.0);

fn config() -> Config {
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = 0.0;
    cfg
}

/// Every await in these tests is bounded: a hang fails instead of blocking CI.
async fn bounded<F: Future>(f: F) -> F::Output {
    tokio::time::timeout(Duration::from_secs(20), f)
        .await
        .expect("simulated call hung")
}

fn waveform(cfg: &Config) -> Waveform {
    cfg.acquisition.chirp.to_waveform(
        cfg.acquisition.dac_channels,
        cfg.acquisition.dac_volts_per_count(),
    )
}

async fn ready_rig(cfg: &Config) -> SimRig {
    let mut rig = SimRig::from_config(cfg).expect("valid config");
    bounded(
        rig.daq
            .configure(&AcquisitionSetup::from_config(&cfg.acquisition)),
    )
    .await
    .expect("configure");
    bounded(rig.daq.load_waveform(&waveform(cfg)))
        .await
        .expect("load waveform");
    bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect("move to centre");
    rig
}

/// Far-field sum, matched filter, range and peak of the strongest echo beyond 500 mm.
fn strongest_echo(cfg: &Config, frame: &AcousticFrame, temperature_c: f64) -> (f64, f64) {
    let h = resample_reference(&cfg.acquisition.chirp, frame.sample_rate_hz);
    let r = matched_filter(&far_field_sum(frame), &h);
    envelope_peak_range_mm(
        &r,
        frame.sample_rate_hz,
        speed_of_sound_m_s(temperature_c),
        500.0,
    )
    .expect("an echo")
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let ma = a.iter().sum::<f64>() / a.len() as f64;
    let mb = b.iter().sum::<f64>() / b.len() as f64;
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        ab += (x - ma) * (y - mb);
        aa += (x - ma) * (x - ma);
        bb += (y - mb) * (y - mb);
    }
    ab / (aa * bb).sqrt()
}

/// Far-field sums of two successive recordings over 500–1400 mm of range.
async fn two_recordings(rig: &mut SimRig) -> (Vec<f64>, Vec<f64>, AcousticFrame, AcousticFrame) {
    let a = bounded(rig.daq.acquire()).await.expect("acquire");
    let b = bounded(rig.daq.acquire()).await.expect("acquire");
    let window = |f: &AcousticFrame| {
        let c = speed_of_sound_m_s(23.0);
        let n = |mm: f64| (2.0 * mm / 1000.0 / c * f.sample_rate_hz) as usize;
        far_field_sum(f)[n(500.0)..n(1400.0)].to_vec()
    };
    (window(&a), window(&b), a, b)
}

#[tokio::test]
async fn clock_advances_by_simulated_durations_without_sleeping() {
    let cfg = config();
    let mut rig = SimRig::from_config(&cfg).expect("valid config");
    let real = std::time::Instant::now();
    let t0 = rig.clock.now();
    bounded(rig.gantry.move_to(Position::new(300.0, 400.0), 3000.0))
        .await
        .expect("move");
    let moved = trapezoid_move_time(500.0, 3000.0, cfg.devices.gantry.acceleration_mm_s2);
    assert_eq!(rig.clock.now().since(t0), moved);
    bounded(
        rig.daq
            .configure(&AcquisitionSetup::from_config(&cfg.acquisition)),
    )
    .await
    .expect("configure");
    bounded(rig.daq.load_waveform(&waveform(&cfg)))
        .await
        .expect("load waveform");
    let a = bounded(rig.daq.acquire()).await.expect("acquire");
    let b = bounded(rig.daq.acquire()).await.expect("acquire");
    assert_eq!(a.acquired_at, t0.plus(moved));
    assert_eq!(
        b.acquired_at.since(a.acquired_at),
        Duration::from_millis(20)
    );
    bounded(rig.camera.capture()).await.expect("capture");
    bounded(rig.fan.set_running(true)).await.expect("fan");
    bounded(rig.env.read()).await.expect("env");
    let expected =
        moved + Duration::from_millis(40) + FRAME_PERIOD + SPIN_TIME + Duration::from_millis(10);
    assert_eq!(rig.clock.now().since(t0), expected);
    assert!(
        real.elapsed() < Duration::from_secs(2),
        "time scale 0 must not sleep"
    );
}

#[tokio::test]
async fn daq_accepts_only_rates_the_board_clock_can_make() {
    let cfg = config();
    let mut rig = SimRig::from_config(&cfg).expect("valid config");
    let good = AcquisitionSetup::from_config(&cfg.acquisition);
    // 220 kHz is 36 MHz / 163.6: not an integer divisor.
    let bad = AcquisitionSetup {
        adc_sample_rate_hz: 220_000.0,
        ..good.clone()
    };
    let e = bounded(rig.daq.configure(&bad))
        .await
        .expect_err("must fail");
    assert_eq!(e.kind, ErrorKind::InvalidArgument);
    assert!(e.to_string().contains("220000"), "{e}");
    // 200 kHz is 36 MHz / 180 exactly, so the board can make it.
    let ok200 = AcquisitionSetup {
        adc_sample_rate_hz: 200_000.0,
        ..good.clone()
    };
    bounded(rig.daq.configure(&ok200))
        .await
        .expect("200 kHz = 36 MHz / 180");
    let dac = AcquisitionSetup {
        dac_sample_rate_hz: 470_000.0,
        ..good.clone()
    };
    assert_eq!(
        bounded(rig.daq.configure(&dac))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::InvalidArgument
    );
    let adc13 = AcquisitionSetup {
        adc_channels: 13,
        ..good.clone()
    };
    assert_eq!(
        bounded(rig.daq.configure(&adc13))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::InvalidArgument
    );
    let dac3 = AcquisitionSetup {
        dac_channels: 3,
        ..good.clone()
    };
    assert_eq!(
        bounded(rig.daq.configure(&dac3))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::InvalidArgument
    );
    // A failed configure leaves the board unconfigured.
    let e = bounded(rig.daq.acquire()).await.expect_err("must fail");
    assert_eq!(e.kind, ErrorKind::InvalidArgument);
    assert!(e.to_string().contains("not configured"), "{e}");
    bounded(rig.daq.configure(&good))
        .await
        .expect("225 kHz = 36 MHz / 160");
    assert!(rig.daq.setup().is_some());
}

#[tokio::test]
async fn frames_have_the_configured_shape_and_scale() {
    let cfg = config();
    let mut rig = ready_rig(&cfg).await;
    let f = bounded(rig.daq.acquire()).await.expect("acquire");
    assert_eq!(
        (f.channel_count, f.samples_per_channel, f.samples.len()),
        (12, 4500, 12 * 4500)
    );
    assert_eq!(f.sample_rate_hz, 225_000.0);
    assert!((f.volts_per_count - 10.0 / 32768.0).abs() < 1e-15);
    // Direct coupling dominates the start of every channel, without clipping.
    for c in 0..12 {
        let ch = f.channel(c).expect("channel");
        let early = ch[..400]
            .iter()
            .map(|v| i32::from(*v).abs())
            .max()
            .unwrap_or(0);
        assert!(early > 1000 && early < 32767, "channel {c}: {early}");
    }
    // A waveform at another DAC rate is refused.
    let mut w = waveform(&cfg);
    w.sample_rate_hz = 400_000.0;
    assert_eq!(
        bounded(rig.daq.load_waveform(&w))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::InvalidArgument
    );
}

#[tokio::test]
async fn bunch_echo_is_at_its_range_and_vanishes_out_of_the_beam() {
    let mut cfg = config();
    cfg.sim.world.leaves = 0;
    let mut rig = ready_rig(&cfg).await;
    let (near, mean) = {
        let world = rig.world();
        let w = lock_world(&world);
        (
            w.scene().bunch_nearest_surface_mm().expect("berries"),
            w.scene().bunch_mean_distance_mm().expect("berries"),
        )
    };
    let f = bounded(rig.daq.acquire()).await.expect("acquire");
    let (range, peak) = strongest_echo(&cfg, &f, 23.0);
    assert!(
        range > near - 15.0 && range < mean + 15.0,
        "echo at {range} mm, bunch {near}..{mean} mm"
    );
    bounded(
        rig.gantry
            .move_to(Position::new(CENTRE.x_mm + 400.0, CENTRE.y_mm), 3000.0),
    )
    .await
    .expect("move");
    let f = bounded(rig.daq.acquire()).await.expect("acquire");
    let (_, gone) = strongest_echo(&cfg, &f, 23.0);
    assert!(gone < 0.1 * peak, "bunch out of the beam: {gone} vs {peak}");
}

#[tokio::test]
async fn noise_is_new_each_recording_and_the_fan_decorrelates_the_leaves() {
    let cfg = config();
    let mut rig = ready_rig(&cfg).await;
    // Put the leaf nearest the array on the array axis, as the raster does at some point.
    let leaf = {
        let world = rig.world();
        let w = lock_world(&world);
        let l = w
            .scene()
            .leaves
            .iter()
            .min_by(|a, b| a.centre_mm[2].total_cmp(&b.centre_mm[2]))
            .cloned();
        l.expect("leaves").centre_mm
    };
    let target = Position::new(CENTRE.x_mm - leaf[0], CENTRE.y_mm - leaf[1]);
    bounded(rig.gantry.move_to(target, 3000.0))
        .await
        .expect("move leaf into the beam");
    let (a, b, fa, fb) = two_recordings(&mut rig).await;
    let late = 4000..4500;
    assert_ne!(
        fa.channel(0).expect("ch")[late.clone()],
        fb.channel(0).expect("ch")[late]
    );
    let still = correlation(&a, &b);
    bounded(rig.fan.set_running(true)).await.expect("fan on");
    let (a, b, _, _) = two_recordings(&mut rig).await;
    let windy = correlation(&a, &b);
    assert!(still > 0.95, "static scene correlation {still}");
    assert!(windy < still - 0.1, "fan on {windy} vs off {still}");
}

#[tokio::test]
async fn camera_sees_the_vine_where_the_gantry_put_it() {
    // Without the canopy: the default scene's leaves hang in front of the bunch, and
    // from the camera 150 mm above the array some cover the bunch's centre.
    let mut cfg = config();
    cfg.sim.world.leaves = 0;
    let mut rig = ready_rig(&cfg).await;
    let k = rig.camera.intrinsics();
    assert_eq!((k.width, k.height), (640, 480));
    let f = bounded(rig.camera.capture()).await.expect("capture");
    assert_eq!(f.depth.len(), 640 * 480);
    assert_eq!(f.confidence.len(), 640 * 480);
    assert_eq!(f.color.as_ref().map(|c| c.rgb.len()), Some(3 * 640 * 480));
    assert_eq!(f.depth_unit_mm, 1.0);
    // The bunch axis sits on the array axis; the camera is 150 mm above the array.
    let cam = rig.camera.position_mm();
    let d = cfg.sim.world.vine_distance_mm;
    let (u, v) = (
        k.cx.round() as usize,
        (k.cy + k.fy * cam[1] / (d - cam[2])).round() as usize,
    );
    let mut hits = Vec::new();
    for y in v - 10..=v + 10 {
        for x in u - 10..=u + 10 {
            let z = f.depth[y * 640 + x];
            if z > 0 {
                hits.push(f64::from(z));
                assert!(f.confidence[y * 640 + x] > 0);
            }
        }
    }
    assert!(hits.len() > 100, "{} hits near the bunch", hits.len());
    let median = {
        hits.sort_by(f64::total_cmp);
        hits[hits.len() / 2]
    };
    assert!((median - d).abs() < 150.0, "median depth {median} mm");
    assert!(f
        .depth
        .iter()
        .zip(&f.confidence)
        .all(|(z, c)| (*z == 0) == (*c == 0)));
    bounded(
        rig.gantry
            .move_to(Position::new(CENTRE.x_mm + 300.0, CENTRE.y_mm), 3000.0),
    )
    .await
    .expect("move");
    let g = bounded(rig.camera.capture()).await.expect("capture");
    let changed = f
        .depth
        .iter()
        .zip(&g.depth)
        .filter(|(a, b)| a.abs_diff(**b) > 20)
        .count();
    assert!(changed > 5000, "{changed} pixels changed");
    assert!(g.acquired_at > f.acquired_at);
}

#[tokio::test]
async fn injected_faults_fire_exactly_once_at_the_nth_call() {
    let mut cfg = config();
    let fault = |device: &str, nth, kind: &str| SimFault {
        device: device.into(),
        nth,
        kind: kind.into(),
        ..SimFault::default()
    };
    cfg.sim.faults = vec![
        fault("daq", 2, "device_fault"),
        fault("gantry", 1, "timeout"),
        fault("camera", 0, "disconnected"),
        fault("env", 1, "protocol"),
        fault("fan", 0, "busy"),
    ];
    let mut rig = ready_rig(&cfg).await; // gantry call 0
    let results: Vec<Option<ErrorKind>> = {
        let mut v = Vec::new();
        for _ in 0..5 {
            v.push(bounded(rig.daq.acquire()).await.err().map(|e| e.kind));
        }
        v
    };
    assert_eq!(
        results,
        vec![None, None, Some(ErrorKind::DeviceFault), None, None]
    );
    let e = bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect_err("must fail");
    assert_eq!(e.kind, ErrorKind::Timeout);
    bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect("retry succeeds");
    assert_eq!(
        bounded(rig.camera.capture())
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::Disconnected
    );
    assert_eq!(
        bounded(rig.camera.capture())
            .await
            .expect_err("a disconnected camera stays disconnected")
            .kind,
        ErrorKind::Disconnected
    );
    bounded(rig.camera.open()).await.expect("reopen");
    bounded(rig.camera.capture()).await.expect("retry succeeds");
    bounded(rig.env.read()).await.expect("call 0");
    assert_eq!(
        bounded(rig.env.read()).await.expect_err("must fail").kind,
        ErrorKind::Protocol
    );
    bounded(rig.env.read()).await.expect("retry succeeds");
    assert_eq!(
        bounded(rig.fan.set_running(true))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::Busy
    );
    assert!(!rig.fan.running(), "a failed switch changes nothing");
    bounded(rig.fan.set_running(true))
        .await
        .expect("retry succeeds");
    assert!(rig.fan.running());
    rig.daq.sim_fail_next(ErrorKind::Timeout);
    assert_eq!(
        bounded(rig.daq.acquire())
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::Timeout
    );
    bounded(rig.daq.acquire()).await.expect("retry succeeds");
    assert_eq!(rig.daq.sim_acquisitions(), 7);
}

#[test]
fn unknown_fault_kind_is_a_config_error() {
    let mut cfg = config();
    cfg.sim.faults = vec![SimFault {
        device: "daq".into(),
        nth: 0,
        kind: "gremlins".into(),
        ..SimFault::default()
    }];
    let e = SimRig::from_config(&cfg).expect_err("must fail");
    assert!(
        matches!(&e, SimError::Config { key, .. } if key == "sim.faults[0].kind"),
        "{e}"
    );
    assert_eq!(
        vinescan_drivers::DriverError::kind(&e),
        ErrorKind::InvalidArgument
    );
}

#[tokio::test]
async fn gantry_limits_timing_alarm_and_homing() {
    let cfg = config();
    let rig = SimRig::from_config(&cfg).expect("valid config");
    let e = bounded(rig.gantry.move_to(Position::new(1500.0, 10.0), 3000.0))
        .await
        .expect_err("must fail");
    assert_eq!(e.kind, ErrorKind::LimitViolation);
    assert!(e.to_string().contains("x = 1500"), "{e}");
    let t0 = rig.clock.now();
    let p = bounded(rig.gantry.move_to(Position::new(30.0, 40.0), 1200.0))
        .await
        .expect("move");
    assert_eq!(p, Position::new(30.0, 40.0));
    // 50 mm at 20 mm/s, 200 mm/s²: cruise reached, t = d/v + v/a = 2.5 + 0.1 s.
    assert_eq!(rig.clock.now().since(t0), Duration::from_secs_f64(2.6));
    let p = bounded(rig.gantry.move_to(Position::new(30.0126, 40.0), 1200.0))
        .await
        .expect("move");
    assert!((p.x_mm - 30.025).abs() < 1e-9, "quantised to 0.025 mm: {p}");
    rig.gantry.sim_alarm(AlarmCode::SoftLimit, "soft limit");
    assert_eq!(
        bounded(rig.gantry.status()).await.expect("status").state,
        GantryState::Alarm {
            code: AlarmCode::SoftLimit,
            message: "soft limit".into()
        }
    );
    assert_eq!(
        bounded(rig.gantry.move_to(CENTRE, 3000.0))
            .await
            .expect_err("must fail")
            .kind,
        ErrorKind::Alarm
    );
    bounded(rig.gantry.unlock())
        .await
        .expect("$X keeps the position");
    bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect("move after $X");
    rig.gantry.sim_alarm(AlarmCode::HardLimit, "hard limit");
    let e = bounded(rig.gantry.unlock())
        .await
        .expect_err("a lost position cannot be unlocked");
    assert_eq!(e.kind, ErrorKind::Alarm);
    let t1 = rig.clock.now();
    let home = bounded(rig.gantry.home())
        .await
        .expect("homing clears the alarm");
    assert_eq!(home, Position::new(0.0, 0.0));
    assert_eq!(
        rig.clock.now().since(t1),
        trapezoid_move_time(CENTRE.distance_to(&home), 3000.0, 200.0)
    );
    let s = bounded(rig.gantry.status()).await.expect("status");
    assert_eq!((s.state, s.position), (GantryState::Idle, home));
    bounded(rig.gantry.hold()).await.expect("hold");
    // An e-stop locks motion until homing.
    bounded(rig.gantry.reset()).await.expect("reset");
    assert!(bounded(rig.gantry.status())
        .await
        .expect("status")
        .state
        .needs_homing());
    bounded(rig.gantry.home()).await.expect("home");
}

#[tokio::test]
async fn a_disconnected_daq_must_be_reopened_and_reconfigured() {
    let cfg = config();
    let mut rig = ready_rig(&cfg).await;
    bounded(rig.daq.acquire()).await.expect("acquire");
    rig.daq.sim_fail_next(ErrorKind::Disconnected);
    let e = bounded(rig.daq.acquire()).await.expect_err("unplugged");
    assert_eq!(e.kind, ErrorKind::Disconnected);
    let e = bounded(rig.daq.acquire())
        .await
        .expect_err("still unplugged");
    assert_eq!(e.kind, ErrorKind::Disconnected);
    bounded(rig.daq.open()).await.expect("reopen");
    let e = bounded(rig.daq.acquire())
        .await
        .expect_err("a re-enumerated board forgot its setup");
    assert_eq!(e.kind, ErrorKind::InvalidArgument);
    bounded(
        rig.daq
            .configure(&AcquisitionSetup::from_config(&cfg.acquisition)),
    )
    .await
    .expect("configure");
    bounded(rig.daq.load_waveform(&waveform(&cfg)))
        .await
        .expect("load");
    bounded(rig.daq.acquire()).await.expect("acquire again");
}

#[tokio::test]
async fn a_reopened_gantry_wants_homing() {
    let mut cfg = config();
    cfg.sim.faults = vec![SimFault {
        device: "gantry".into(),
        nth: 1,
        kind: "disconnected".into(),
        ..SimFault::default()
    }];
    let rig = ready_rig(&cfg).await;
    let e = bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect_err("unplugged");
    assert_eq!(e.kind, ErrorKind::Disconnected);
    bounded(rig.gantry.open()).await.expect("reopen");
    let s = bounded(rig.gantry.status()).await.expect("status");
    assert!(s.state.needs_homing(), "{:?}", s.state);
    assert_eq!(
        bounded(rig.gantry.move_to(CENTRE, 3000.0))
            .await
            .expect_err("locked")
            .kind,
        ErrorKind::Alarm
    );
    bounded(rig.gantry.home()).await.expect("home");
    bounded(rig.gantry.move_to(CENTRE, 3000.0))
        .await
        .expect("moves again");
}

#[tokio::test]
async fn env_reads_the_world_temperature_and_devices_describe_themselves() {
    let cfg = config();
    let mut rig = SimRig::from_config(&cfg).expect("valid config");
    let r = bounded(rig.env.read()).await.expect("read");
    assert!((r.temperature_c - 23.0).abs() < 0.4, "{}", r.temperature_c);
    assert!(r
        .relative_humidity_pct
        .is_some_and(|h| (h - 50.0).abs() < 3.0));
    let infos = [
        rig.daq.info(),
        rig.gantry.info(),
        rig.camera.info(),
        rig.env.info(),
        rig.fan.info(),
    ];
    let roles: Vec<&str> = infos.iter().map(|i| i.role.as_str()).collect();
    assert_eq!(roles, ["daq", "gantry", "camera", "env", "fan"]);
    assert!(infos
        .iter()
        .all(|i| i.kind == "sim" && i.serial.as_deref().is_some_and(|s| s.starts_with("SIM-"))));
    assert_eq!(infos[0].model, "simulated DT9836");
}

fn model(model: CameraModel, lighting: Lighting) -> SimCameraSettings {
    SimCameraSettings {
        model,
        lighting,
        ir: false,
        painted: false,
    }
}

#[test]
fn a_camera_model_brings_its_size_and_a_contradicting_key_is_named() {
    let mut cfg = config();
    let rig = SimRig::with_camera_settings(&cfg, model(CameraModel::D415, Lighting::Indoor))
        .expect("defaults give way to the model");
    let m = rig.camera.mode();
    assert_eq!((m.width, m.height), (1280, 720));
    assert!(rig.camera.info().model.contains("d415"));
    assert_eq!(rig.camera.berry_depth_bias_mm(), 0.0);
    cfg.devices.camera.width = 1280;
    cfg.devices.camera.hfov_deg = 69.4;
    SimRig::with_camera_settings(&cfg, model(CameraModel::D415, Lighting::Indoor))
        .expect("the model's own values");
    cfg.devices.camera.vfov_deg = 40.0;
    match SimRig::with_camera_settings(&cfg, model(CameraModel::D415, Lighting::Indoor)) {
        Err(SimError::Config { key, reason }) => {
            assert_eq!(key, "devices.camera.vfov_deg");
            assert!(
                reason.contains("d415") && reason.contains("42.5"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    // `ideal` keeps the configured size.
    let rig = SimRig::with_camera_settings(&cfg, SimCameraSettings::default()).expect("ideal");
    assert_eq!(rig.camera.mode().width, 1280);
}

#[tokio::test]
async fn models_see_the_vine_and_kinect_v1_is_blind_in_sun() {
    let cfg = config();
    for (settings, seeing) in [
        (model(CameraModel::KinectV2, Lighting::Indoor), true),
        (model(CameraModel::AzureKinect, Lighting::Sun), true),
        (model(CameraModel::KinectV1, Lighting::Shade), true),
        (model(CameraModel::KinectV1, Lighting::Sun), false),
    ] {
        let mut rig = SimRig::with_camera_settings(&cfg, settings).expect("valid");
        bounded(rig.gantry.move_to(CENTRE, 3000.0))
            .await
            .expect("move");
        let f = bounded(rig.camera.capture()).await.expect("capture");
        let k = rig.camera.intrinsics();
        assert_eq!(f.depth.len(), (k.width * k.height) as usize);
        let valid = f.depth.iter().filter(|&&d| d > 0).count();
        assert_eq!(valid > 1000, seeing, "{settings:?}: {valid}");
    }
}
