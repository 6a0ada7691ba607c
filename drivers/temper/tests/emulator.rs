//! The driver against the emulated stick of `vinescan-simulator`: readings follow the
//! world, every fault gives its error kind in words.

use std::sync::{Arc, Mutex};
use std::time::Duration;
use vinescan_drivers::{conformance, DeviceError, EnvSensor, ErrorKind};
use vinescan_protocol::config::Config;
use vinescan_simulator::{
    lock_world, SharedWorld, SimClock, TemperEmulator, TemperEmulatorConfig, TemperEmulatorHandle,
    TemperFault, TemperFaultPlan, World,
};
use vinescan_temper::{TemperConfig, TemperSensor};

/// Half the report's resolution (0.01), plus float slack.
const RESOLUTION: f64 = 0.005 + 1e-9;

struct Rig {
    sensor: TemperSensor,
    stick: TemperEmulatorHandle,
    world: SharedWorld,
}

fn rig_with(cfg: TemperConfig, emu: TemperEmulatorConfig) -> Rig {
    let sim = Config::with_rig("sim");
    let clock = Arc::new(SimClock::starting_now(0.0));
    let world: SharedWorld = Arc::new(Mutex::new(World::new(&sim.sim.world, 7, clock.start())));
    let emulator = TemperEmulator::new(Arc::clone(&world), Arc::clone(&clock), emu);
    let stick = emulator.handle();
    Rig {
        sensor: TemperSensor::new(cfg, Box::new(emulator), clock),
        stick,
        world,
    }
}

fn rig() -> Rig {
    rig_with(TemperConfig::default(), TemperEmulatorConfig::default())
}

/// Bounds every await of a test (paused time: only runaway loops hit it).
async fn bounded<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(600), f)
        .await
        .expect("test step overran")
}

fn expect_kind(e: &DeviceError, kind: ErrorKind, words: &str) {
    assert_eq!(e.kind, kind, "{e}");
    assert!(e.to_string().contains(words), "`{words}` not in: {e}");
}

#[tokio::test(start_paused = true)]
async fn readings_are_the_worlds_temperature_to_the_hundredth() {
    let mut r = rig();
    bounded(r.sensor.open()).await.unwrap();
    let info = r.sensor.info();
    assert_eq!(info.kind, "temper");
    assert_eq!(info.role, "env");
    assert_eq!(info.firmware.as_deref(), Some("TEMPerX_V3.1"));
    assert!(
        info.model.starts_with("PCsensor TEMPerHUM"),
        "{}",
        info.model
    );
    let mut last = None;
    for _ in 0..20 {
        let reading = bounded(r.sensor.read()).await.unwrap();
        // The emulator samples the world when the query arrives and answers after its
        // 10 ms reply time; the world drifts far less than 0.01 °C in 10 ms.
        let truth = lock_world(&r.world).true_temperature_c(reading.acquired_at);
        assert!(
            (reading.temperature_c - truth).abs() <= RESOLUTION + 1e-4,
            "{} vs {truth}",
            reading.temperature_c
        );
        assert_eq!(reading.relative_humidity_pct, Some(50.0));
        if let Some(prev) = last {
            assert!(reading.acquired_at > prev, "stamps must increase");
        }
        last = Some(reading.acquired_at);
    }
    assert_eq!(r.stick.sim_queries(), 20);
}

#[tokio::test(start_paused = true)]
async fn calibration_offsets_are_added() {
    let cfg = TemperConfig {
        temperature_offset_c: -0.4,
        humidity_offset_pct: 60.0 - 50.0,
        ..TemperConfig::default()
    };
    let mut r = rig_with(cfg, TemperEmulatorConfig::default());
    bounded(r.sensor.open()).await.unwrap();
    let reading = bounded(r.sensor.read()).await.unwrap();
    let truth = lock_world(&r.world).true_temperature_c(reading.acquired_at);
    assert!((reading.temperature_c - (truth - 0.4)).abs() <= RESOLUTION + 1e-4);
    assert_eq!(reading.relative_humidity_pct, Some(60.0));
    // Clamped to 100 %.
    r.stick.sim_set_humidity(Some(95.0));
    let reading = bounded(r.sensor.read()).await.unwrap();
    assert_eq!(reading.relative_humidity_pct, Some(100.0));
    // A stick without humidity sensor.
    r.stick.sim_set_humidity(None);
    let reading = bounded(r.sensor.read()).await.unwrap();
    assert_eq!(reading.relative_humidity_pct, None);
}

#[tokio::test(start_paused = true)]
async fn each_fault_has_its_kind_and_the_next_read_recovers() {
    let cases = [
        (
            TemperFault::NoReply,
            ErrorKind::Timeout,
            "no answer to the reading query",
        ),
        (
            TemperFault::Hang,
            ErrorKind::Timeout,
            "no answer to the reading query",
        ),
        (
            TemperFault::Garbage,
            ErrorKind::Protocol,
            "does not understand",
        ),
        (
            TemperFault::OutOfRange,
            ErrorKind::DeviceFault,
            "temperature 100 °C",
        ),
        (
            TemperFault::SensorAbsent,
            ErrorKind::DeviceFault,
            "no temperature sensor",
        ),
    ];
    for (fault, kind, words) in cases {
        let mut r = rig();
        bounded(r.sensor.open()).await.unwrap();
        r.stick.sim_fault_next(fault);
        let e = bounded(r.sensor.read()).await.unwrap_err();
        expect_kind(&e, kind, words);
        assert!(
            e.to_string()
                .starts_with("env (temper): reading temperature"),
            "{e}"
        );
        // Still open: the next read works.
        bounded(r.sensor.read())
            .await
            .unwrap_or_else(|e| panic!("after {fault:?}: {e}"));
    }
}

#[tokio::test(start_paused = true)]
async fn a_hung_read_is_cut_off_at_its_deadline() {
    let mut r = rig();
    bounded(r.sensor.open()).await.unwrap();
    r.stick.sim_fault_next(TemperFault::Hang);
    let start = tokio::time::Instant::now();
    let e = bounded(r.sensor.read()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout);
    let took = start.elapsed();
    let limit = Duration::from_secs(1) + vinescan_temper::DEADLINE_GRACE;
    assert!(took <= limit + Duration::from_millis(10), "{took:?}");
}

#[tokio::test(start_paused = true)]
async fn a_disconnect_closes_the_sensor_until_the_stick_is_back() {
    let mut r = rig();
    bounded(r.sensor.open()).await.unwrap();
    r.stick.sim_fault_next(TemperFault::Disconnect);
    let e = bounded(r.sensor.read()).await.unwrap_err();
    expect_kind(&e, ErrorKind::Disconnected, "unplugged");
    let e = bounded(r.sensor.read()).await.unwrap_err();
    expect_kind(&e, ErrorKind::Disconnected, "not open");
    let e = bounded(r.sensor.open()).await.unwrap_err();
    expect_kind(&e, ErrorKind::Disconnected, "413d:2107 interface 1");
    assert!(e.to_string().contains("99-vinescan.rules"), "{e}");
    r.stick.sim_plug();
    bounded(r.sensor.open()).await.unwrap();
    bounded(r.sensor.read()).await.unwrap();
    // Unplugged between reads.
    r.stick.sim_unplug();
    let e = bounded(r.sensor.read()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Disconnected);
    assert!(!r.stick.sim_is_open());
}

#[tokio::test(start_paused = true)]
async fn planned_faults_count_reading_queries() {
    let emu = TemperEmulatorConfig {
        faults: vec![TemperFaultPlan {
            kind: TemperFault::Garbage,
            after_queries: 2,
        }
        .into()],
        ..TemperEmulatorConfig::default()
    };
    let mut r = rig_with(TemperConfig::default(), emu);
    bounded(r.sensor.open()).await.unwrap();
    bounded(r.sensor.read()).await.unwrap();
    bounded(r.sensor.read()).await.unwrap();
    let e = bounded(r.sensor.read()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Protocol);
    bounded(r.sensor.read()).await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn opening_refuses_what_it_cannot_read() {
    // Another TEMPer generation under the same ids.
    let emu = TemperEmulatorConfig {
        firmware: "TEMPerF1.4".into(),
        ..TemperEmulatorConfig::default()
    };
    let mut r = rig_with(TemperConfig::default(), emu);
    let e = bounded(r.sensor.open()).await.unwrap_err();
    expect_kind(
        &e,
        ErrorKind::Unsupported,
        "firmware `TEMPerF1.4` is not supported",
    );
    let e = bounded(r.sensor.read()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Disconnected);

    // A stick with another serial number.
    let cfg = TemperConfig {
        serial: Some("LAB-2".into()),
        ..TemperConfig::default()
    };
    let emu = TemperEmulatorConfig {
        serial: Some("LAB-1".into()),
        ..TemperEmulatorConfig::default()
    };
    let mut r = rig_with(cfg, emu);
    let e = bounded(r.sensor.open()).await.unwrap_err();
    expect_kind(&e, ErrorKind::Disconnected, "serial `LAB-2`");

    // The TEMPerGold's ids and firmware: temperature only.
    let cfg = TemperConfig {
        vendor_id: 0x1a86,
        product_id: 0xe025,
        ..TemperConfig::default()
    };
    let emu = TemperEmulatorConfig {
        vendor_id: 0x1a86,
        product_id: 0xe025,
        firmware: "TEMPerGold_V3.3".into(),
        humidity: false,
        ..TemperEmulatorConfig::default()
    };
    let mut r = rig_with(cfg, emu);
    bounded(r.sensor.open()).await.unwrap();
    assert_eq!(r.sensor.info().firmware.as_deref(), Some("TEMPerGold_V3.3"));
    let reading = bounded(r.sensor.read()).await.unwrap();
    assert_eq!(reading.relative_humidity_pct, None);

    // A config that does not validate.
    let cfg = TemperConfig {
        read_timeout_s: 0.0,
        ..TemperConfig::default()
    };
    let mut r = rig_with(cfg, TemperEmulatorConfig::default());
    let e = bounded(r.sensor.open()).await.unwrap_err();
    expect_kind(&e, ErrorKind::InvalidArgument, "devices.env.read_timeout_s");
}

#[tokio::test(start_paused = true)]
async fn the_sensor_conforms_to_the_env_contract() {
    let mut r = rig();
    bounded(conformance::check_env(&mut r.sensor))
        .await
        .unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_late_reply_is_discarded_before_the_next_query() {
    let mut r = rig();
    bounded(r.sensor.open()).await.unwrap();
    r.stick.sim_fault_next(TemperFault::LateReply);
    let e = bounded(r.sensor.read()).await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout);
    assert_eq!(r.stick.sim_queued(), 1, "the late reply is waiting");
    // The next read drops it and takes the answer to its own query.
    bounded(r.sensor.read()).await.unwrap();
    assert_eq!(r.stick.sim_queued(), 0);
    assert_eq!(r.stick.sim_queries(), 2);
}
