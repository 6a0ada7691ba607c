//! The real hidapi backend. Without a stick (this machine, CI) opening must fail with
//! a clear "not found" (or, where the system has no HID support at all, a clear
//! "library could not start"), never panic. With `--features hardware-tests` and a
//! TEMPerHUM plugged in, `a_real_stick_reads` reads it.
#![cfg(feature = "hidapi")]

use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{EnvSensor, ErrorKind, SystemClock};
use vinescan_temper::{HidTransport, HidapiTransport, TemperConfig, TemperSensor};

fn sensor(cfg: TemperConfig) -> TemperSensor {
    TemperSensor::with_hidapi(cfg, Arc::new(SystemClock::new()))
}

/// What an open without a matching stick may say.
fn assert_clearly_absent(e: &vinescan_drivers::DeviceError, ids: &str) {
    let s = e.to_string();
    eprintln!("{s}");
    match e.kind {
        ErrorKind::Disconnected => {
            assert!(s.contains("no TEMPer sensor found"), "{s}");
            assert!(s.contains(ids), "{s}");
            assert!(s.contains("99-vinescan.rules"), "{s}");
        }
        ErrorKind::Unsupported => assert!(s.contains("HID library could not start"), "{s}"),
        other => panic!("unexpected kind {other}: {s}"),
    }
    assert!(s.starts_with("env (temper): opening"), "{s}");
}

#[tokio::test]
async fn no_stick_is_a_clear_not_found() {
    // A serial number no stick has: never matches, whatever is plugged in.
    let cfg = TemperConfig {
        serial: Some("vinescan-test-no-such-stick".into()),
        ..TemperConfig::default()
    };
    let mut s = sensor(cfg);
    let e = tokio::time::timeout(Duration::from_secs(30), s.open())
        .await
        .expect("open overran its deadline")
        .unwrap_err();
    assert_clearly_absent(
        &e,
        "413d:2107 interface 1 serial `vinescan-test-no-such-stick`",
    );
    let e = s.read().await.unwrap_err();
    assert_eq!(e.kind, ErrorKind::Disconnected);
}

#[tokio::test]
async fn the_default_ids_without_a_stick() {
    let mut s = sensor(TemperConfig::default());
    match tokio::time::timeout(Duration::from_secs(30), s.open())
        .await
        .expect("open overran its deadline")
    {
        Ok(()) => eprintln!("a TEMPer stick is plugged in: {:?}", s.info()),
        Err(e) => assert_clearly_absent(&e, "413d:2107 interface 1"),
    }
}

#[tokio::test]
async fn the_transport_alone_reports_not_found() {
    let mut t = HidapiTransport::new();
    let target = vinescan_temper::HidTarget {
        vendor_id: 0x413d,
        product_id: 0x2107,
        interface: Some(1),
        serial: None,
        path: Some("/dev/vinescan-no-such-hidraw".into()),
    };
    let e = t.open(&target, Duration::from_secs(10)).await.unwrap_err();
    use vinescan_drivers::DriverError;
    assert!(
        matches!(e.kind(), ErrorKind::Disconnected | ErrorKind::Unsupported),
        "{e}"
    );
}

#[tokio::test]
#[cfg_attr(not(feature = "hardware-tests"), ignore = "needs a TEMPerHUM stick")]
async fn a_real_stick_reads() {
    let mut s = sensor(TemperConfig::default());
    s.open().await.unwrap();
    let r = s.read().await.unwrap();
    eprintln!("{:?}: {r:?}", s.info());
    assert!((-40.0..=85.0).contains(&r.temperature_c));
}
