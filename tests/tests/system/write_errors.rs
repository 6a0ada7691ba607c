//! Write errors on a real filesystem: a full disk (a small tmpfs, mounted for the test:
//! these machines run tests as root) and a recording removed mid-scan. Each stops the
//! scan safely: the gantry held, the file closed valid up to its last complete point
//! (read back by the `mcap` crate), a fault naming the file and the OS's reason, and
//! the counts of the report and the status equal to what the file holds.
//!
//! A read-only remount cannot be made while the recording is open for writing (Linux
//! refuses it with EBUSY), so EROFS is covered by the recorder's seam test.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics;
use vinescan_recording::ScanFile;
use vinescan_system_tests::sim_config;

/// A tmpfs mounted at a directory for the test's lifetime.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Self {
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "none"])
            .arg(dir)
            .output()
            .expect("the `mount` command runs");
        assert!(
            out.status.success(),
            "mounting a {size} tmpfs at {} failed (this test needs root, as on CI): {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        Self(dir.to_owned())
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// 12 points × 4 recordings and a depth frame: a few MB compressed.
fn plan() -> PlanOverrides {
    PlanOverrides {
        width_mm: Some(100.0),
        height_mm: Some(50.0),
        recordings_per_point: Some(4),
        ..Default::default()
    }
}

/// Fills the filesystem of `dir` with a file until it is full, then gives back `left`
/// bytes: someone else's data filling the disk during a scan.
fn fill(dir: &Path, left: u64) {
    use std::io::Write;
    let path = dir.join("filler");
    let mut f = std::fs::File::create(&path).unwrap();
    let block = vec![0x5au8; 1 << 20];
    let mut written = 0u64;
    loop {
        match f.write(&block) {
            Ok(0) => break,
            Ok(n) => written += n as u64,
            Err(e) if e.raw_os_error() == Some(28) => break,
            Err(e) => panic!("filling {}: {e}", path.display()),
        }
    }
    f.set_len(written.saturating_sub(left)).unwrap();
}

/// Checks a scan stopped by a write error: the report, the status and the file agree.
fn check_stopped(
    outcome: &vinescan::scan_run::ScanOutcome,
    status: &v1::ScanStatus,
    reason: &str,
) -> String {
    let r = &outcome.report;
    assert_eq!(r.state, v1::ScanState::Failed, "{}", r.message);
    assert!(r.message.contains(reason), "the OS reason: {}", r.message);
    assert!(
        r.message.contains(".mcap.part"),
        "names the file: {}",
        r.message
    );
    assert!(r.message.contains("gantry held"), "{}", r.message);
    assert!(outcome.file_complete, "{}", r.message);
    assert_eq!(outcome.mcap.extension().unwrap(), "mcap");
    let scan = ScanFile::open(&outcome.mcap).unwrap_or_else(|e| panic!("{e}: {}", r.message));
    let acoustic = scan.count(&topics::ACOUSTIC);
    assert_eq!(acoustic, r.recordings, "recordings on disk = reported");
    assert_eq!(scan.points().len() as u64, r.points_done, "points on disk");
    assert!(scan.points().iter().all(|p| p.recordings.len() == 4));
    assert_eq!(scan.count(&topics::DEPTH_IMAGE), r.depth_frames);
    assert!(
        r.points_done > 0,
        "some points were complete: {}",
        r.message
    );
    assert_eq!(
        status.recordings_done, r.recordings,
        "status = what is on disk"
    );
    assert_eq!(u64::from(status.points_done), r.points_done);
    assert_eq!(status.state, v1::ScanState::Failed as i32);
    assert_eq!(status.fault_kind, "write_error");
    format!(
        "{} points, {} recordings, {} depth frames on disk, file {} ({} bytes)",
        r.points_done,
        r.recordings,
        r.depth_frames,
        outcome.mcap.display(),
        outcome.bytes
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_stops_the_scan_with_a_valid_file_and_true_counts() {
    let dir = tempfile::tempdir().unwrap();
    let _fs = Tmpfs::mount(dir.path(), "64m");
    let rig = Rig::open(
        sim_config(None),
        Some(dir.path().to_owned()),
        FaultPolicy::Suspend,
    )
    .await
    .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    // The preflight passed; now the disk fills up, leaving 1.5 MB.
    fill(dir.path(), 1_500_000);
    let outcome = tokio::time::timeout(Duration::from_secs(120), handle.done)
        .await
        .expect("the scan stops")
        .unwrap();
    let status = rig.status().borrow().clone();
    let said = check_stopped(&outcome, &status, "No space left on device");
    println!("full disk: {said}; {}", outcome.report.message);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_removed_mid_scan_is_noticed_and_put_back_valid() {
    let dir = tempfile::tempdir().unwrap();
    let rig = Rig::open(
        sim_config(None),
        Some(dir.path().to_owned()),
        FaultPolicy::Suspend,
    )
    .await
    .unwrap();
    let handle = rig.start_scan(&plan()).await.unwrap();
    let part = dir.path().join(format!("{}.mcap.part", handle.scan_id));
    let mut status = rig.status();
    tokio::time::timeout(Duration::from_secs(60), async {
        while status.borrow_and_update().points_done < 2 {
            status.changed().await.unwrap();
        }
    })
    .await
    .expect("two points done");
    std::fs::remove_file(&part).unwrap();
    let outcome = tokio::time::timeout(Duration::from_secs(60), handle.done)
        .await
        .expect("the scan stops")
        .unwrap();
    let status = rig.status().borrow().clone();
    let said = check_stopped(&outcome, &status, "removed");
    println!("removed: {said}; {}", outcome.report.message);
}
