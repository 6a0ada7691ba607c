//! The `vinescan` binary as an operator uses it: exit codes, one-line errors for bad
//! input with no file created, `--json`, Ctrl-C, and `daemon` + `ctl` over Zenoh.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vinescan"));
    c.current_dir(repo());
    c
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sim_toml() -> String {
    std::fs::read_to_string(repo().join("configs/sim.toml")).unwrap()
}

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// Runs to completion with a time limit.
fn run(mut cmd: Command, limit: Duration) -> Output {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            let _ = Command::new("kill").arg("-9").arg(pid.to_string()).status();
            panic!("vinescan did not finish within {limit:?}");
        }
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes `text` as a config in a fresh directory; returns (dir, config path, out dir).
fn config(text: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    (dir, path, out)
}

fn scan_with(path: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut c = bin();
    c.args(["scan", "--no-zenoh", "--config"])
        .arg(path)
        .arg("--out")
        .arg(out)
        .args(extra);
    run(c, Duration::from_secs(120))
}

#[test]
fn bad_input_exits_2_with_one_message_naming_file_key_and_reason_and_creates_nothing() {
    let base = sim_toml();
    let cases: Vec<(String, &[&str], &str, &str)> = vec![
        (
            base.replace("[rig]\n", "[rig]\ncolour = \"red\"\n"),
            &[],
            "colour",
            "unknown field",
        ),
        (
            base.replace("step_x_mm = 20.0", "step_x_mm = \"wide\""),
            &[],
            "scan.step_x_mm",
            "invalid type",
        ),
        (
            base.replace("step_x_mm = 20.0", "step_x_mm = 0.0"),
            &[],
            "scan.step_x_mm",
            "must be 0.025 to 20000 mm",
        ),
        (
            base.replace("step_y_mm = 50.0", "step_y_mm = -50.0"),
            &[],
            "scan.step_y_mm",
            "must be 0.025 to 20000 mm",
        ),
        (
            base.replace("recordings_per_point = 20", "recordings_per_point = 0"),
            &[],
            "scan.recordings_per_point",
            "must be 1 to 1000",
        ),
        (
            base.replace("origin_x_mm = 470.0", "origin_x_mm = 1200.0"),
            &[],
            "scan",
            "outside the gantry envelope",
        ),
        (
            base.clone(),
            &["--step-x-mm", "0"],
            "scan.step_x_mm",
            "must be 0.025 to 20000 mm",
        ),
        (
            base.clone(),
            &["--width-mm", "5000"],
            "scan",
            "outside the gantry envelope",
        ),
        (
            base.replace("time_scale = 0.0", "time_scale = -1.0"),
            &[],
            "sim.time_scale",
            "must be 0 to 10",
        ),
    ];
    for (text, extra, key, reason) in cases {
        let (_dir, path, out) = config(&text);
        let o = scan_with(&path, &out, extra);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{key}: {err}");
        let lines: Vec<_> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "one message, got: {err}");
        assert!(lines[0].starts_with("error: "), "{err}");
        assert!(lines[0].contains("bad.toml"), "names the file: {err}");
        assert!(lines[0].contains(key), "names the key {key}: {err}");
        assert!(
            lines[0].contains(reason),
            "gives the reason `{reason}`: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(
            !out.exists(),
            "no output directory or file for bad input ({key})"
        );
    }
}

#[test]
fn missing_config_file_is_a_clear_error() {
    let o = scan_with(
        Path::new("/nonexistent/vinescan.toml"),
        Path::new("/tmp/never"),
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/vinescan.toml: cannot read"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn json_prints_exactly_one_object_with_the_documented_keys() {
    let (_dir, path, out) = config(&sim_toml());
    let o = scan_with(
        &path,
        &out,
        &[
            "--json",
            "--width-mm",
            "40",
            "--height-mm",
            "50",
            "--recordings",
            "3",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "depth_frames",
            "duration_s",
            "live_dropped",
            "mcap",
            "points",
            "recordings"
        ]
    );
    assert_eq!(v["points"], 6);
    assert_eq!(v["recordings"], 18);
    assert_eq!(v["depth_frames"], 6);
    let mcap = PathBuf::from(v["mcap"].as_str().unwrap());
    let mcap = if mcap.is_absolute() {
        mcap
    } else {
        repo().join(mcap)
    };
    assert!(
        mcap.starts_with(&out) || mcap.exists(),
        "{}",
        mcap.display()
    );
    assert!(mcap.exists());
}

#[test]
fn plan_prints_the_grid_without_moving() {
    let mut c = bin();
    c.args(["plan", "--config", "configs/sim.toml", "--points"]);
    let o = run(c, Duration::from_secs(30));
    assert!(o.status.success(), "{}", stderr(&o));
    let s = String::from_utf8(o.stdout).unwrap();
    assert!(s.starts_with("24 × 9 = 216 points per phase"), "{s}");
    assert!(
        s.lines()
            .nth(1)
            .is_some_and(|l| l.contains("min of rig time")),
        "{s}"
    );
    assert_eq!(s.lines().count(), 2 + 216);
}

#[test]
fn sigint_closes_the_file_validly_and_says_where_it_stopped() {
    let (_dir, path, out) = config(&sim_toml());
    let mut c = bin();
    c.args(["scan", "--no-zenoh", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&out);
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let started = Instant::now();
    // Interrupt once the recording is under way.
    loop {
        let size: u64 = std::fs::read_dir(&out)
            .map(|rd| {
                rd.flatten()
                    .map(|e| e.metadata().map(|m| m.len()).unwrap_or(0))
                    .sum()
            })
            .unwrap_or(0);
        if size > 3_000_000 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the scan never got going"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains("aborted (interrupted (Ctrl-C)) at phase `static` point"),
        "{err}"
    );
    let files: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert_eq!(
        files[0].extension().unwrap(),
        "mcap",
        "closed and renamed: {files:?}"
    );
    let bytes = std::fs::read(&files[0]).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("valid summary");
    assert!(summary.stats.unwrap().message_count > 0);
}

/// `vinescan daemon` + `vinescan ctl`: start a scan that hits an injected DAQ fault,
/// see it suspended, resume it, see it finish.
#[test]
fn daemon_is_steered_by_ctl_through_a_fault() {
    let endpoint = free_endpoint();
    let text = format!(
        "{}\n[[sim.faults]]\ndevice = \"daq\"\nnth = 7\nkind = \"disconnected\"\n",
        sim_toml().replace(
            "listen = [\"tcp/127.0.0.1:7447\"]",
            &format!("listen = [\"{endpoint}\"]")
        )
    );
    let (dir, path, out) = config(&text);
    let mut d = bin();
    d.args(["daemon", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&out);
    let mut daemon = d
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let ctl = |args: &[&str]| {
        let mut c = bin();
        c.args(["ctl", "--config"])
            .arg(&path)
            .args(["--timeout-s", "5"])
            .args(args);
        let o = run(c, Duration::from_secs(30));
        let v: serde_json::Value =
            serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
        (o.status.success(), v, stderr(&o))
    };
    // The daemon needs a moment to listen.
    let started = Instant::now();
    let status = loop {
        let (ok, v, err) = ctl(&["status"]);
        if ok {
            break v;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "daemon never answered: {err}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(status["status"]["state"], "idle", "{status}");
    let (ok, v, err) = ctl(&[
        "start",
        "--width-mm",
        "40",
        "--height-mm",
        "50",
        "--recordings",
        "4",
    ]);
    assert!(ok, "{v} {err}");
    let scan_id = v["scan_id"].as_str().unwrap().to_owned();
    let wait_for = |state: &str| {
        let t = Instant::now();
        loop {
            let (_, v, _) = ctl(&["status"]);
            if v["status"]["state"] == state {
                return v;
            }
            assert!(t.elapsed() < Duration::from_secs(30), "never {state}: {v}");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let s = wait_for("suspended");
    assert_eq!(s["status"]["fault_kind"], "disconnected", "{s}");
    assert_eq!(s["status"]["recordings_done"], 7, "{s}");
    let (ok, v, _) = ctl(&["start"]);
    assert!(
        !ok && v["error"].as_str().unwrap().contains("already running"),
        "{v}"
    );
    let (ok, v, _) = ctl(&["resume"]);
    assert!(ok, "{v}");
    let s = wait_for("finished");
    assert_eq!(s["status"]["recordings_done"], 6 * 4, "{s}");
    assert_eq!(s["status"]["scan_id"], scan_id.as_str());
    let (ok, v, _) = ctl(&["abort"]);
    assert!(!ok && v["error"] == "no scan is running", "{v}");
    assert!(Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status()
        .unwrap()
        .success());
    let t = Instant::now();
    let code = loop {
        if let Some(c) = daemon.try_wait().unwrap() {
            break c;
        }
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "daemon ignored SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(code.success());
    assert!(out.join(format!("{scan_id}.mcap")).exists());
    drop(dir);
}
