use super::*;
use vinescan_drivers::{DriverError, ErrorKind};

fn reading(t: f64, rh: Option<f64>) -> Reading {
    Reading {
        temperature_c: t,
        relative_humidity_pct: rh,
    }
}

#[test]
fn published_replies_decode() {
    // TEMPered issue #51: internal probe, humidity absent.
    assert_eq!(
        parse_reading(&[0x80, 0x80, 0x09, 0x98, 0x4e, 0x20, 0x00, 0x00]).unwrap(),
        reading(24.56, None)
    );
    // Its external-probe report: byte 1 differs, not checked.
    assert_eq!(
        parse_reading(&[0x80, 0x01, 0x07, 0xc9, 0x4e, 0x20, 0x00, 0x00]).unwrap(),
        reading(19.93, None)
    );
    // Temperature and humidity.
    assert_eq!(
        parse_reading(&[0x80, 0x80, 0x0a, 0x28, 0x17, 0x70, 0x00, 0x00]).unwrap(),
        reading(26.0, Some(60.0))
    );
}

#[test]
fn lengths_other_than_eight() {
    // Six bytes carry everything; extra bytes are ignored.
    assert_eq!(
        parse_reading(&[0x80, 0x80, 0x00, 0x64, 0x00, 0x00]).unwrap(),
        reading(1.0, Some(0.0))
    );
    let long = [0x80, 0x80, 0x00, 0x64, 0x00, 0x00, 0, 0, 0xff, 0xff];
    assert_eq!(parse_reading(&long).unwrap(), reading(1.0, Some(0.0)));
    for n in 0..6 {
        let short = &[0x80, 0x80, 0x09, 0x98, 0x10, 0x22][..n];
        let e = parse_reading(short).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{n} bytes");
        assert!(e.to_string().contains("needs at least 6"), "{e}");
    }
}

#[test]
fn below_zero_is_signed() {
    // -2.00 °C = 0xff38.
    assert_eq!(
        parse_reading(&[0x80, 0x80, 0xff, 0x38, 0x13, 0x88, 0, 0]).unwrap(),
        reading(-2.0, Some(50.0))
    );
}

#[test]
fn garbage_is_a_protocol_error_naming_the_bytes() {
    // A firmware-name report ("TEMPerX_") arriving where a reading was expected.
    let e = parse_reading(b"TEMPerX_").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Protocol);
    let s = e.to_string();
    assert!(s.contains("first byte 54") && s.contains("54 45 4d"), "{s}");
    assert_eq!(
        parse_reading(&[0xff; 8]).unwrap_err().kind(),
        ErrorKind::Protocol
    );
}

#[test]
fn out_of_range_and_absent_values_are_device_faults() {
    // 100.00 °C: beyond the stick's +85 °C.
    let e = parse_reading(&[0x80, 0x80, 0x27, 0x10, 0x13, 0x88, 0, 0]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceFault);
    assert!(e.to_string().contains("temperature 100 °C"), "{e}");
    // -50.00 °C.
    let e = parse_reading(&[0x80, 0x80, 0xec, 0x78, 0x13, 0x88, 0, 0]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceFault);
    // 120.00 %RH and a negative humidity.
    for h in [[0x2e, 0xe0], [0xff, 0x9c]] {
        let e = parse_reading(&[0x80, 0x80, 0x09, 0x98, h[0], h[1], 0, 0]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::DeviceFault);
        assert!(e.to_string().contains("relative humidity"), "{e}");
    }
    // Temperature marked absent.
    let e = parse_reading(&[0x80, 0x80, 0x4e, 0x20, 0x13, 0x88, 0, 0]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceFault);
    assert!(e.to_string().contains("no temperature sensor"), "{e}");
}

#[test]
fn readings_round_trip_to_the_hundredth() {
    for (t, rh) in [
        (-40.0, Some(0.0)),
        (-0.01, Some(100.0)),
        (0.0, None),
        (21.234, Some(55.555)),
        (85.0, Some(12.3)),
    ] {
        let bytes = encode_reading(&reading(t, rh)).unwrap();
        let back = parse_reading(&bytes).unwrap();
        assert!((back.temperature_c - t).abs() <= 0.005 + 1e-9, "{t}");
        match (rh, back.relative_humidity_pct) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 0.005 + 1e-9),
            (None, None) => {}
            other => panic!("{other:?}"),
        }
    }
    for bad in [f64::NAN, 90.0, -41.0] {
        let e = encode_reading(&reading(bad, None)).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    }
}

#[test]
fn firmware_names() {
    let reports: Vec<u8> = encode_firmware("TEMPerX_V3.1").concat();
    assert_eq!(reports.len(), 16);
    assert_eq!(&reports[..8], b"TEMPerX_");
    let name = parse_firmware(&reports).unwrap();
    assert_eq!(name, "TEMPerX_V3.1");
    assert!(firmware_is_known(&name));
    assert!(firmware_is_known("TEMPerGold_V3.3"));
    assert!(!firmware_is_known("TEMPerF1.4"));
    assert!(parse_firmware(&[b' '; 8]).is_err());
    assert!(parse_firmware(&[0x80, 0x80, 0x09, 0x98, 0x4e, 0x20, 0, 0]).is_err());
    assert_eq!(parse_firmware(b"TEMPerF1.4\0\0").unwrap(), "TEMPerF1.4");
}

#[test]
fn queries_are_recognised() {
    assert_eq!(Query::from_report(&QUERY_READING), Some(Query::Reading));
    assert_eq!(Query::from_report(&QUERY_FIRMWARE), Some(Query::Firmware));
    assert_eq!(Query::from_report(&[0; 8]), None);
}

#[test]
fn arbitrary_bytes_never_panic() {
    // A small LCG: every length 0..=16, many contents; parsing either succeeds within
    // range or fails with a kind, never panics.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for i in 0..20_000usize {
        let len = i % 17;
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                (x >> 56) as u8
            })
            .collect();
        match parse_reading(&bytes) {
            Ok(r) => {
                assert!((-40.0..=85.0).contains(&r.temperature_c));
                assert!(r
                    .relative_humidity_pct
                    .is_none_or(|h| (0.0..=100.0).contains(&h)));
            }
            Err(e) => assert!(matches!(
                e.kind(),
                ErrorKind::Protocol | ErrorKind::DeviceFault
            )),
        }
        let _ = parse_firmware(&bytes);
    }
}
