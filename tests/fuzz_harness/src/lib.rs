//! What each fuzz target checks, one function per target, shared by the cargo-fuzz
//! targets in `fuzz/fuzz_targets/` and by `tests/corpus.rs`, which runs every input of
//! `fuzz/corpus/<target>/` and `fuzz/regressions/<target>/` through the same function on
//! every `cargo test`.
//!
//! Each function takes arbitrary bytes and must return without panicking; where a
//! decoder has an encoder, what decodes must encode back to the same value, and what
//! the validators accept must keep their promises (a plan's points inside the gantry's
//! envelope, a gantry request's numbers in range).

use std::path::Path;
use vinescan_dt9836::{command::Reply, packet, stream};
use vinescan_protocol::config::{file, Config, PlanOverrides};
use vinescan_protocol::gantry_control::{GantryOp, GantryVerb};
use vinescan_temper::report as hid;

/// What one target checks.
pub type Check = fn(&[u8]);

/// The names of the targets, as `fuzz/fuzz_targets/<name>.rs` and the corpus folders.
pub const TARGETS: [(&str, Check); 7] = [
    ("config", config),
    ("plan", plan),
    ("control_request", control_request),
    ("grbl_line", grbl_line),
    ("dt9836", dt9836),
    ("hid_report", hid_report),
    ("recover", recover),
];

/// The simulator's configuration, the base that plan overrides apply to.
const SIM_TOML: &str = include_str!("../../../configs/sim.toml");

/// A configuration file's text: parsed, validated and planned as `vinescan scan` does
/// (without starting drivers); every error has words, every plan stays inside its
/// envelope.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match file::parse(Path::new("fuzz.toml"), text) {
        Ok(cfg) => match cfg.validate() {
            Ok(()) => check_plan(&cfg, &PlanOverrides::default()),
            Err(e) => assert!(!e.reason.is_empty() && !e.key.is_empty(), "{e:?}"),
        },
        Err(e) => assert!(!e.to_string().is_empty()),
    }
    for key in [
        "scan.width_mm",
        "devices.gantry.envelope.x_max_mm",
        "rig.name",
    ] {
        let _ = file::locate(text, key);
    }
}

/// A `control/start` body (plan overrides, JSON) applied to the simulator's config.
pub fn plan(data: &[u8]) {
    let Ok(overrides) = serde_json::from_slice::<PlanOverrides>(data) else {
        return;
    };
    let Ok(cfg) = file::parse(Path::new("configs/sim.toml"), SIM_TOML) else {
        panic!("configs/sim.toml does not parse");
    };
    check_plan(&cfg, &overrides);
}

/// The plan of `cfg` with `overrides`, if valid: at most the promised number of points,
/// each inside the gantry's envelope.
fn check_plan(cfg: &Config, overrides: &PlanOverrides) {
    let Ok(plan) = cfg.plan_for(&overrides.apply(&cfg.scan)) else {
        return;
    };
    let envelope = cfg.devices.gantry.envelope;
    assert!(
        u64::from(plan.points_per_phase()) <= vinescan_protocol::config::scan::MAX_POINTS_PER_PHASE
    );
    for p in plan.points() {
        assert!(
            envelope.contains(&p.position),
            "point {p:?} outside {envelope:?}"
        );
    }
}

/// A gantry control request: the first byte picks the verb, the rest is the body. An
/// accepted request's numbers are in range and it encodes to a body that parses back
/// to the same request.
pub fn control_request(data: &[u8]) {
    let Some((&first, body)) = data.split_first() else {
        return;
    };
    let verb = GantryVerb::ALL[usize::from(first) % GantryVerb::ALL.len()];
    if let Ok(op) = GantryOp::parse(verb, body) {
        assert!(op.validate().is_ok(), "{op:?}");
        let again = GantryOp::parse(verb, &op.body());
        assert_eq!(again.as_ref().ok(), Some(&op), "{op:?} → {:?}", op.body());
    }
    // The same bytes as a start request.
    let _ = serde_json::from_slice::<PlanOverrides>(data);
}

/// Lines from a GRBL controller, as the serial link splits them.
pub fn grbl_line(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    for line in text.split(['\n', '\r']) {
        let _ = vinescan_grbl::report::parse(line);
    }
}

/// DT9836 traffic: the first byte picks the decoder (host packets with the board's
/// answer, EEPROM replies, the A/D stream), the rest is the bytes.
pub fn dt9836(data: &[u8]) {
    let Some((&first, bytes)) = data.split_first() else {
        return;
    };
    match first % 3 {
        0 => {
            // A host packet, then its answer; the next byte says where they split.
            let channels = 1 + first / 3 % 16;
            let Some((&n, rest)) = bytes.split_first() else {
                return;
            };
            let (pkt, answer) = rest.split_at(usize::from(n).min(rest.len()));
            if let Ok(cmd) = packet::parse(pkt, channels) {
                if let Ok(reply) = cmd.decode_reply(answer) {
                    if reply != Reply::None {
                        let encoded = packet::encode_reply(&cmd, &reply);
                        assert_eq!(encoded.as_deref().ok(), Some(answer), "{cmd:?} {reply:?}");
                    }
                }
            }
        }
        1 => {
            let _ = vinescan_dt9836::eeprom::parse_serial(bytes);
            let _ = vinescan_dt9836::eeprom::Eeprom::parse(bytes);
        }
        _ => {
            // The stream in one piece and in pieces must deinterleave the same.
            let channels = 1 + usize::from(first / 3) % stream::MAX_CHANNELS;
            let whole = stream::deinterleave(bytes, channels);
            if let Ok(mut d) = stream::Deinterleaver::new(channels) {
                let step = 1 + usize::from(first) % 7;
                for chunk in bytes.chunks(step) {
                    d.push(chunk);
                }
                assert_eq!(d.finish().ok(), whole.ok());
            }
        }
    }
}

/// A report from the HID thermometer: a reading, firmware name reports, a query. A
/// reading that decodes encodes back to the same values.
pub fn hid_report(data: &[u8]) {
    if let Ok(r) = hid::parse_reading(data) {
        let encoded = hid::encode_reading(&r);
        let back = encoded
            .as_ref()
            .ok()
            .and_then(|e| hid::parse_reading(e).ok());
        assert_eq!(back, Some(r), "{r:?}");
    }
    let _ = hid::parse_firmware(data);
    let _ = hid::Query::from_report(data);
}

/// A crash's `.mcap.part` (any bytes): `vinescan recover` either refuses it with words
/// or writes a file that the `mcap` crate reads back whole, with the messages it
/// counted.
pub fn recover(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else {
        return;
    };
    let (input, output) = (dir.path().join("in.mcap.part"), dir.path().join("out.mcap"));
    if std::fs::write(&input, data).is_err() {
        return;
    }
    match vinescan_recording::recover::recover(&input, &output) {
        Ok(r) => {
            let Ok(bytes) = std::fs::read(&output) else {
                panic!("the recovered file cannot be read back");
            };
            assert_eq!(r.output_bytes, bytes.len() as u64);
            let messages = mcap::MessageStream::new(&bytes)
                .map(|s| s.map(|m| m.map(|_| ())).collect::<Result<Vec<()>, _>>());
            let Ok(Ok(messages)) = messages else {
                panic!("the recovered file does not read back: {r:?}");
            };
            assert_eq!(messages.len() as u64, r.messages, "{r:?}");
            assert!(
                mcap::Summary::read(&bytes).is_ok_and(|s| s.is_some()),
                "{r:?}"
            );
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            assert!(!output.exists(), "{e}: an output was left behind");
        }
    }
}
