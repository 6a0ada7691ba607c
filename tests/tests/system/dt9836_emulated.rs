//! The real `dt9836` driver on the DT9836 board emulator, through the daemon: each
//! fault the emulator can inject on the USB side ends in a suspended scan with the DAQ
//! named and the fault in words, no recording of the failed acquisition in the file,
//! and a resume that finishes every planned recording; a board that loses power comes
//! back without firmware and gets it downloaded again from the configured files.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::Duration;
use vinescan::config_file::LoadedConfig;
use vinescan::engine::{Command, FaultPolicy};
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::proto::v1::ScanState;
use vinescan_recording::ScanFile;
use vinescan_system_tests::{emulated_config, wait_state};

fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(100.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(3),
        depth_frames_per_point: Some(0),
        ..Default::default()
    }
}

/// Minimal Intel HEX images for the emulator's download: a loader of 3 bytes at 0, and
/// a firmware with one byte of external RAM (0x4000) and 3 bytes on chip.
fn write_firmware(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let loader = dir.join("loader.hex");
    let firmware = dir.join("firmware.hex");
    std::fs::write(&loader, ":0300000002000CEF\n:00000001FF\n").unwrap();
    std::fs::write(&firmware, ":01400000AA15\n:0300000002000CEF\n:00000001FF\n").unwrap();
    (loader, firmware)
}

fn with_daq_fault(dir: &Path, fault: &str) -> LoadedConfig {
    let mut loaded = emulated_config(&dir.join("grbl"));
    let faults: toml::Value = toml::from_str(&format!("f = [{{ {fault} }}]")).unwrap();
    let faults = serde_json::to_value(&faults["f"]).unwrap();
    let emu = loaded.config.emulators.get_mut("dt9836").unwrap();
    emu.insert("faults".into(), faults);
    emu.insert("reenumerate_ms".into(), serde_json::json!(200));
    // One fault, no automatic retry: these tests check the suspension.
    loaded.config.faults.retries = 0;
    let (loader, firmware) = write_firmware(dir);
    let daq = &mut loaded.config.devices.daq.driver;
    // Short deadlines so that a lost answer or a stopped stream is found quickly.
    daq.insert("command_timeout_s".into(), serde_json::json!(0.5));
    daq.insert("stream_margin_s".into(), serde_json::json!(0.3));
    daq.insert("loader".into(), loader.display().to_string().into());
    daq.insert("firmware".into(), firmware.display().to_string().into());
    loaded
}

/// Scans with one DAQ fault armed after `after` transfers; expects a suspension naming
/// the DAQ with one of `expect` in its message, then resumes and expects every planned
/// recording, each decoded and checked by `ScanFile`.
async fn daq_fault_suspends_then_resume_finishes(fault: &str, expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let loaded = with_daq_fault(dir.path(), fault);
    let planned = loaded.plan_with(&plan()).unwrap().total_recordings();
    let rig = Rig::open(loaded, Some(dir.path().join("out")), FaultPolicy::Suspend)
        .await
        .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    let s = wait_state(&rig, ScanState::Suspended, Duration::from_secs(60)).await;
    assert!(s.fault_device.starts_with("daq"), "{fault}: {s:?}");
    assert!(
        expect.iter().any(|e| s.message.contains(e)),
        "{fault}: expected one of {expect:?} in {:?}",
        s.message
    );
    let recorded_before = s.recordings_done;
    // A board that left the bus is back after `reenumerate_ms` (200): resume after it,
    // as an operator would once the board shows again.
    tokio::time::sleep(Duration::from_millis(600)).await;
    rig.command(Command::Resume).await.unwrap();
    let mut done = handle.done;
    let outcome = tokio::select! {
        o = &mut done => o.unwrap(),
        again = async {
            // Past the resumed state first, then suspended again: a fault that stays.
            wait_state(&rig, ScanState::Running, Duration::from_secs(30)).await;
            wait_state(&rig, ScanState::Suspended, Duration::from_secs(120)).await
        } => panic!("{fault}: suspended again after resume: {}", again.message),
    };
    assert!(outcome.finished(), "{fault}: {}", outcome.report.message);
    assert!(
        recorded_before < planned,
        "{fault}: the fault came mid-scan"
    );
    let scan = ScanFile::open(&outcome.mcap).unwrap();
    assert_eq!(scan.recordings().count() as u64, planned, "{fault}");
    for r in scan.recordings() {
        assert_eq!(
            r.frame.samples.len(),
            12 * 4500,
            "{fault}: whole records only"
        );
    }
    rig.close().await;
}

// One acquisition is about 40 transfers and opening about 20: 150 lands mid-scan.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_stream_endpoint_suspends_and_resume_finishes() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"stall\", endpoint = 0x82, after_transfers = 150",
        &["A/D stream endpoint 0x82", "stalled"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_stream_suspends_and_resume_finishes() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"short_transfer\", after_transfers = 150",
        &["the A/D stream stopped after 54000 of 108000 bytes"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn babble_on_the_reply_endpoint_suspends_and_resume_finishes() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"babble\", after_transfers = 150",
        &["babble"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fifo_overflow_fails_the_recording_and_resume_finishes() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"fifo_overflow\", after_transfers = 150",
        &["input FIFO overflow"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reenumerated_board_is_opened_again_on_resume() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"reenumerate\", after_transfers = 150",
        &["disconnected"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_power_cycled_board_gets_its_firmware_again_on_resume() {
    daq_fault_suspends_then_resume_finishes(
        "kind = \"disconnect\", after_transfers = 150",
        &["disconnected"],
    )
    .await;
}

/// A board fresh from power-up is given its loader and firmware by `open`, and comes
/// back running them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_downloads_the_firmware_to_a_fresh_board() {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = with_daq_fault(dir.path(), "kind = \"babble\", after_transfers = 1000000");
    let emu = loaded.config.emulators.get_mut("dt9836").unwrap();
    emu.insert("firmware_loaded".into(), serde_json::json!(false));
    let mut devices = vinescan::devices::Devices::build(&loaded.config).unwrap();
    devices.reopen(vinescan::devices::Role::Daq).await.unwrap();
    let info = devices.daq.info();
    assert_eq!(info.serial.as_deref(), Some("00123456"), "{info:?}");
    let board = devices.dt9836_emulator().unwrap();
    assert_eq!(board.sim_product_id(), Some(0x3698));
    let images = board.sim_downloads();
    assert_eq!(images.len(), 2, "loader, then firmware");
    assert_eq!(
        images[1].get(&0x4000),
        Some(&0xAA),
        "the firmware's external byte"
    );
}

/// Without the files, a board without firmware is refused in words that say which keys
/// to set.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fresh_board_without_firmware_files_is_refused_in_words() {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = emulated_config(&dir.path().join("grbl"));
    let emu = loaded.config.emulators.get_mut("dt9836").unwrap();
    emu.insert("firmware_loaded".into(), serde_json::json!(false));
    let mut devices = vinescan::devices::Devices::build(&loaded.config).unwrap();
    let e = devices
        .reopen(vinescan::devices::Role::Daq)
        .await
        .unwrap_err();
    assert_eq!(e.kind, vinescan_drivers::ErrorKind::InvalidArgument, "{e}");
    assert!(
        e.message.contains("devices.daq.loader") && e.message.contains("0x9836"),
        "{e}"
    );
}
