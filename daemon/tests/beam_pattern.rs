//! `vinescan beam-pattern`: the JSON's shape, near-field RX focusing narrower than the
//! far field at 700 mm, the PNG, and bad flags exiting 2 with one line naming the flag.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn beam_pattern(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vinescan"))
        .current_dir(repo())
        .arg("beam-pattern")
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn sixty_khz_at_700_mm_near_field_is_narrower_than_far_field() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("pattern.png");
    let o = beam_pattern(&["--json", "--png", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["depth_mm"], 700.0);
    assert_eq!(v["bin_centre_mm"], 700.0);
    let mut widths = Vec::new();
    for key in ["far_field", "rx_near", "rx_near_tx_comp"] {
        let m = v[key].as_object().unwrap_or_else(|| panic!("{key} in {v}"));
        assert_eq!(m.len(), 2, "{key}: {m:?}");
        let w = m["beamwidth_mm"].as_f64().unwrap();
        let s = m["peak_sidelobe_db"].as_f64().unwrap();
        assert!(w > 1.0 && w < 200.0, "{key}: {w} mm");
        assert!(s < 0.0, "{key}: sidelobe {s} dB");
        widths.push(w);
    }
    assert!(
        widths[1] < widths[0],
        "rx_near {} vs far {}",
        widths[1],
        widths[0]
    );
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

#[test]
fn the_chirp_gives_the_same_three_keys() {
    let o = beam_pattern(&["--chirp", "--json", "--depth-mm", "900"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["bin_centre_mm"], 900.0);
    for key in ["far_field", "rx_near", "rx_near_tx_comp"] {
        assert!(v[key]["beamwidth_mm"].as_f64().is_some(), "{key}: {v}");
    }
}

#[test]
fn bad_flags_exit_2_naming_the_flag() {
    for (args, want) in [
        (vec!["--depth-mm", "300"], "--depth-mm"),
        (vec!["--depth-mm", "NaN"], "--depth-mm"),
        (vec!["--freq-khz", "5"], "--freq-khz"),
        (vec!["--freq-khz", "inf"], "--freq-khz"),
    ] {
        let o = beam_pattern(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
    // Clap refuses a tone and the chirp together.
    let o = beam_pattern(&["--chirp", "--freq-khz", "60"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = beam_pattern(&["--config", "no/such/file.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
