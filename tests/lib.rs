//! Helpers for vinescan's cross-crate system tests: run scans on the simulator in-process
//! and check the results with independent readers (the Python `mcap` and
//! `eclipse-zenoh` packages).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use vinescan::config_file::{self, LoadedConfig};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `configs/sim.toml`, loaded, with Zenoh listening on `listen` (or disabled).
pub fn sim_config(listen: Option<String>) -> LoadedConfig {
    let path = repo_root().join("configs/sim.toml");
    let mut loaded = config_file::load(&path).expect("configs/sim.toml loads");
    match listen {
        Some(l) => loaded.config.zenoh.listen = vec![l],
        None => loaded.config.zenoh.enabled = false,
    }
    loaded
}

/// Runs one scan of `configs/sim.toml` (no Zenoh) with `overrides` into `out`, in
/// process, and asserts it finished (within `limit`).
pub async fn finished_scan(
    out: &Path,
    overrides: vinescan_protocol::config::PlanOverrides,
    limit: Duration,
) -> vinescan::scan_run::ScanOutcome {
    finished_scan_of(sim_config(None), out, overrides, limit).await
}

/// Runs one scan of `loaded` with `overrides` into `out`, in process, and asserts it
/// finished (within `limit`).
pub async fn finished_scan_of(
    loaded: LoadedConfig,
    out: &Path,
    overrides: vinescan_protocol::config::PlanOverrides,
    limit: Duration,
) -> vinescan::scan_run::ScanOutcome {
    let req = vinescan::cli::ScanRequest {
        loaded,
        overrides,
        out: Some(out.to_owned()),
        fault_policy: vinescan::engine::FaultPolicy::Abort,
        progress: false,
    };
    let outcome = tokio::time::timeout(limit, vinescan::cli::run_scan(req, std::future::pending()))
        .await
        .expect("the scan finishes in time")
        .expect("the scan runs");
    assert!(outcome.finished(), "{}", outcome.report.message);
    outcome
}

/// A loopback TCP endpoint on a port that was free a moment ago.
pub fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    let port = l.local_addr().expect("local addr").port();
    format!("tcp/127.0.0.1:{port}")
}

/// The Python interpreter (`VINESCAN_PYTHON` or `python3`).
pub fn python() -> String {
    std::env::var("VINESCAN_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Runs a script under `tests/python/` with a time limit; returns (exit ok, stdout JSON).
pub fn run_python(
    script: &str,
    args: &[String],
    limit: Duration,
) -> (bool, serde_json::Value, String) {
    let mut child = Command::new(python())
        .arg(repo_root().join("tests/python").join(script))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3 runs");
    let started = std::time::Instant::now();
    loop {
        match child.try_wait().expect("wait on python") {
            Some(_) => break,
            None if started.elapsed() > limit => {
                let _ = child.kill();
                panic!("{script} did not finish within {limit:?}");
            }
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    }
    let out = child.wait_with_output().expect("python output");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json = serde_json::from_str(stdout.trim()).unwrap_or(serde_json::Value::Null);
    (
        out.status.success(),
        json,
        format!("stdout: {stdout}\nstderr: {stderr}"),
    )
}

/// Reads `file` with the independent Python reader (`tests/python/read_mcap.py`),
/// expecting `points` points of `recordings` recordings; asserts it succeeded and
/// returns its JSON findings and its output.
pub async fn read_mcap_in_python(
    file: &Path,
    points: u64,
    recordings: u64,
    limit: Duration,
) -> (serde_json::Value, String) {
    let args = vec![
        file.display().to_string(),
        "--points".into(),
        points.to_string(),
        "--recordings".into(),
        recordings.to_string(),
    ];
    let (ok, json, log) =
        tokio::task::spawn_blocking(move || run_python("read_mcap.py", &args, limit))
            .await
            .expect("the Python reader's thread");
    assert!(
        ok,
        "the independent reader failed on {}: {log}",
        file.display()
    );
    assert!(json.is_object(), "{log}");
    (json, log)
}

/// Waits (at most `limit`) until the rig's scan status reaches `state`; panics otherwise.
pub async fn wait_state(
    rig: &vinescan::rig::Rig,
    state: vinescan_protocol::proto::v1::ScanState,
    limit: Duration,
) -> vinescan_protocol::proto::v1::ScanStatus {
    let mut status = rig.status();
    tokio::time::timeout(limit, async {
        loop {
            {
                let s = status.borrow_and_update();
                if s.state == state as i32 {
                    return s.clone();
                }
            }
            if status.changed().await.is_err() {
                panic!("the rig went away before {state:?}");
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("never reached {state:?}"))
}

/// `configs/emulated.toml`, loaded, without Zenoh, with the GRBL emulator's pty (and
/// the driver's port) at `pty` so that tests do not share one.
pub fn emulated_config(pty: &Path) -> LoadedConfig {
    let path = repo_root().join("configs/emulated.toml");
    let mut loaded = config_file::load(&path).expect("configs/emulated.toml loads");
    let c = &mut loaded.config;
    c.zenoh.enabled = false;
    let at = serde_json::Value::String(pty.display().to_string());
    c.devices.gantry.driver.insert("port".into(), at.clone());
    c.emulators
        .get_mut("grbl")
        .expect("configs/emulated.toml has [emulators.grbl]")
        .insert("pty".into(), at);
    loaded
}
