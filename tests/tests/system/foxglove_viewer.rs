//! A fresh recording opened in the real Foxglove web app (Studio 1.48, headless Chromium,
//! `tests/foxglove/run.mjs`): the player reports no problem, the timeline spans the scan,
//! the depth image draws at a depth frame, and the 3D panel misses no transform.
//! The same for a scan seen live over the daemon's Foxglove WebSocket. Screenshots go to
//! `target/foxglove-viewer/`.
//!
//! Needs Debian's `chromium` and `npm ci` in `tests/foxglove` (`.ci/run` installs both).

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vinescan::engine::FaultPolicy;
use vinescan_protocol::config::PlanOverrides;
use vinescan_system_tests::{finished_scan, repo_root, sim_config};

/// Runs the harness with `args` (screens in `target/foxglove-viewer/<name>`); returns its
/// findings, having asserted that every check passed.
async fn viewer(name: &str, args: Vec<String>) -> serde_json::Value {
    let harness = repo_root().join("tests/foxglove");
    assert!(
        harness.join("node_modules/@foxglove/studio-base").exists(),
        "run `npm ci` in tests/foxglove (and `apt-get install chromium`) first: .ci/run does"
    );
    let screens = repo_root().join("target/foxglove-viewer").join(name);
    let started = Instant::now();
    let output = tokio::task::spawn_blocking(move || {
        let child = Command::new("node")
            .arg(harness.join("run.mjs"))
            .args(&args)
            .arg("--out")
            .arg(&screens)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("node runs");
        let pid = child.id();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(child.wait_with_output());
        });
        match rx.recv_timeout(Duration::from_secs(240)) {
            Ok(o) => o.unwrap(),
            Err(_) => {
                let _ = Command::new("kill").arg("-9").arg(pid.to_string()).status();
                panic!("the viewer test did not finish within 240 s");
            }
        }
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let findings: serde_json::Value = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or_else(|| panic!("no findings: {stdout}\n{stderr}"));
    eprintln!(
        "foxglove viewer ({name}): page open to depth image {} ms; whole run {:.1} s",
        findings["timings"]["pageOpenToDepthImageMs"],
        started.elapsed().as_secs_f64()
    );
    for check in [
        "no_problems",
        "timeline",
        "depth_image",
        "no_missing_transform",
    ] {
        assert_eq!(
            findings["checks"][check]["pass"], true,
            "{name}: {check}: {}",
            findings["checks"][check]
        );
    }
    assert_eq!(findings["allRequiredPassed"], true, "{findings}");
    assert!(output.status.success(), "{stderr}");
    findings
}

/// A scan in progress seen live in the same web app over the daemon's Foxglove
/// WebSocket, with no shim: the app offers only the protocol's old name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scan_is_seen_live_in_the_foxglove_web_app() {
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(None);
    loaded.config.foxglove.listen = Some("127.0.0.1:0".into());
    loaded.config.sim.time_scale = 1.0;
    // A fast gantry, so that the vine is in view within seconds of the start.
    loaded.config.devices.gantry.feed_rate_mm_min = 20_000.0;
    loaded.config.devices.gantry.acceleration_mm_s2 = 2_000.0;
    let rig = vinescan::rig::Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Abort)
        .await
        .unwrap();
    let addr = rig.foxglove_addr().unwrap();
    // Real time around the vine, about a second per point: 11 x 9 points, two
    // minutes or more, so that the scan is still running when the viewer is done
    // (on a busy 2-core machine the app took 44 s to show the first depth image,
    // and a one-minute scan had ended before the abort).
    let plan = PlanOverrides {
        origin_x_mm: Some(600.0),
        origin_y_mm: Some(600.0),
        width_mm: Some(200.0),
        height_mm: Some(400.0),
        settle_s: Some(0.5),
        recordings_per_point: Some(5),
        ..Default::default()
    };
    let handle = rig.start_scan(&plan).await.unwrap();
    let findings = viewer(
        "live",
        vec!["--ws".into(), format!("ws://{addr}"), "--no-ws-shim".into()],
    )
    .await;
    eprintln!(
        "foxglove viewer (live): {} messages delivered, {} dropped",
        rig.foxglove().unwrap().delivered(),
        rig.foxglove().unwrap().dropped()
    );
    assert!(findings["checks"]["depth_image"]["pass"] == true);
    // The scan must still be running: the viewer saw it live, not a finished one.
    rig.abort("viewer test done")
        .expect("the scan was still running when the viewer was done");
    let outcome = tokio::time::timeout(Duration::from_secs(30), handle.done)
        .await
        .unwrap()
        .unwrap();
    assert!(outcome.file_complete);
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fresh_recording_opens_in_the_foxglove_web_app() {
    let out = tempfile::tempdir().unwrap();
    let outcome = finished_scan(
        out.path(),
        PlanOverrides {
            width_mm: Some(100.0),
            height_mm: Some(50.0),
            recordings_per_point: Some(3),
            ..Default::default()
        },
        Duration::from_secs(120),
    )
    .await;
    viewer(
        "recording",
        vec!["--mcap".into(), outcome.mcap.display().to_string()],
    )
    .await;
}
