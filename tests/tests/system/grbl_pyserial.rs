//! The GRBL emulator as any sender sees it: a Python pyserial script (an independent
//! implementation of the conversation) talks to it over its pseudo-terminal as to a board.

#![allow(clippy::unwrap_used)]

use std::time::Duration;
use vinescan_simulator::{GrblEmulator, GrblEmulatorConfig};
use vinescan_system_tests::run_python;

#[test]
fn a_pyserial_script_drives_the_emulator_like_a_board() {
    let dir = tempfile::tempdir().unwrap();
    let pty = dir.path().join("grbl");
    let mut cfg = GrblEmulatorConfig::new(&pty);
    cfg.time_scale = Some(0.01);
    let _emulator = GrblEmulator::standalone(&cfg).unwrap();
    let (ok, v, err) = run_python(
        "grbl_pyserial.py",
        &[pty.display().to_string()],
        Duration::from_secs(60),
    );
    assert!(ok, "{err}");
    assert!(v["banner"].as_str().unwrap().starts_with("Grbl 1.1"), "{v}");
    assert_eq!(v["settings"]["130"], 1400.0, "{v}");
    assert_eq!(v["settings"]["22"], 1.0, "{v}");
    assert_eq!(
        v["locked_state"], "Alarm",
        "homing enabled: locked at power-up"
    );
    assert_eq!(v["unlock"].as_array().unwrap().last().unwrap(), "ok");
    assert_eq!(v["bad"].as_array().unwrap().last().unwrap(), "error:22");
    assert_eq!(v["moved"].as_array().unwrap().last().unwrap(), "ok");
    assert_eq!(v["final"][0], "Idle");
}
