//! The `vinescan` binary as an operator uses it: exit codes, one-line errors for bad
//! input with no file created, `--json`, Ctrl-C, and `daemon` + `ctl` over Zenoh.

#![allow(clippy::unwrap_used)]

mod common;
use common::{bin, points_done, repo, run, spawn_with_engine_log, stderr};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn sim_toml() -> String {
    std::fs::read_to_string(repo().join("configs/sim.toml")).unwrap()
}

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// Writes `text` as a config in a fresh directory; returns (dir, config path, out dir).
fn config(text: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    (dir, path, out)
}

/// Starts `scan` and sends it SIGINT once more than 3 MB are in `out` (within 60 s);
/// returns what it printed and its exit status.
fn interrupt_once_recording(mut scan: Command, out: &Path) -> Output {
    let child = scan
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let started = Instant::now();
    loop {
        let size: u64 = std::fs::read_dir(out)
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
    child.wait_with_output().unwrap()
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
            "berries",
            "depth_frames",
            "duration_s",
            "live_dropped",
            "mcap",
            "points",
            "points_flagged",
            "processing",
            "recordings",
            "recordings_recaptured",
            "volumes_ml"
        ]
    );
    assert_eq!(v["points"], 6);
    // Processed live: every point, the volumes per phase and region.
    assert_eq!(v["processing"]["points_processed"], 6);
    assert!(v["volumes_ml"]["static"]["all"]["mean"].is_number(), "{v}");
    assert_eq!(
        v["berries"]["frames_searched"].as_u64().unwrap()
            + v["berries"]["frames_dropped"].as_u64().unwrap(),
        6
    );
    assert_eq!(v["points_flagged"], 0);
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
    let o = interrupt_once_recording(c, &out);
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
    // Opens only with a valid summary and statistics that match the messages.
    let scan = vinescan_recording::ScanFile::open(&files[0]).unwrap();
    assert!(scan.message_count() > 0);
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
    // The gantry over the control plane: status, a move outside the limits refused with
    // them named, a move inside done.
    let (ok, v, err) = ctl(&["gantry", "status"]);
    assert!(ok, "{v} {err}");
    assert_eq!(v["gantry"]["state"], "idle", "{v}");
    let (ok, v, _) = ctl(&["gantry", "move", "--", "-5", "10"]);
    assert!(
        !ok && v["error"]
            .as_str()
            .unwrap()
            .contains("soft limits x 0..1400"),
        "{v}"
    );
    let (ok, v, err) = ctl(&["gantry", "move", "30", "40"]);
    assert!(ok, "{v} {err}");
    assert_eq!(v["gantry"]["x_mm"], 30.0, "{v}");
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
    let (ok, v, _) = ctl(&["gantry", "home"]);
    assert!(
        !ok && v["error"]
            .as_str()
            .unwrap()
            .contains("only status, hold and estop"),
        "{v}"
    );
    let (ok, v, _) = ctl(&["resume"]);
    assert!(ok, "{v}");
    let s = wait_for("finished");
    assert_eq!(s["status"]["recordings_done"], 6 * 4, "{s}");
    assert_eq!(s["status"]["scan_id"], scan_id.as_str());
    let (ok, v, _) = ctl(&["abort"]);
    assert!(
        !ok && v["error"]
            .as_str()
            .unwrap()
            .starts_with("no scan is running"),
        "{v}"
    );
    // A request applies to the state it arrives in: nothing to resume while running,
    // one pause. The whole default scan takes seconds, long enough to ask.
    let (ok, v, err) = ctl(&["start"]);
    assert!(ok, "{v} {err}");
    let second = v["scan_id"].as_str().unwrap().to_owned();
    wait_for("running");
    let (ok, v, _) = ctl(&["resume"]);
    assert!(
        !ok && v["error"].as_str().unwrap().contains("nothing to resume"),
        "{v}"
    );
    let (ok, v, _) = ctl(&["pause"]);
    assert!(ok, "{v}");
    let (ok, v, _) = ctl(&["pause"]);
    assert!(
        !ok && v["error"].as_str().unwrap().contains("already"),
        "{v}"
    );
    // SIGTERM mid-scan: the daemon exits only once the file is closed and renamed.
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
    let second_file = out.join(format!("{second}.mcap"));
    assert!(
        second_file.exists() && !out.join(format!("{second}.mcap.part")).exists(),
        "the interrupted scan's file is closed before the daemon exits"
    );
    let scan = vinescan_recording::ScanFile::open(&second_file).unwrap();
    let outcome = scan.scan_outcome().unwrap();
    assert_eq!(outcome["state"], "aborted");
    assert!(
        outcome["message"].contains("terminated (SIGTERM)"),
        "{outcome:?}"
    );
    let mut daemon_err = String::new();
    use std::io::Read;
    daemon
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut daemon_err)
        .unwrap();
    assert!(
        !daemon_err.contains('\u{1b}'),
        "no colour codes: {daemon_err}"
    );
    drop(dir);
}

/// A daemon told to listen beyond loopback with open control and no authentication
/// refuses control in one line naming the endpoint, and serves live data only.
#[test]
fn a_daemon_listening_beyond_loopback_without_auth_refuses_control() {
    let port = free_endpoint().rsplit(':').next().unwrap().to_owned();
    let out = tempfile::tempdir().unwrap();
    let mut d = bin();
    d.args([
        "daemon",
        "--listen",
        &format!("tcp/0.0.0.0:{port}"),
        "--out",
    ])
    .arg(out.path());
    let mut daemon = d
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = daemon.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let warned = loop {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(line) if line.contains("control refused") => break line,
            Ok(_) => {}
            Err(_) => break String::new(),
        }
    };
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    let _ = daemon.wait();
    assert!(
        warned.contains(&format!("tcp/0.0.0.0:{port}")) && warned.contains("live data only"),
        "{warned:?}"
    );
    assert!(warned.contains("[zenoh.auth]"), "{warned}");
}

/// `vinescan gantry`: a target outside the limits or out of range exits 2 naming them
/// before anything moves; a move inside prints where the carriage is; `--json` is one
/// object.
#[test]
fn gantry_commands_refuse_bad_targets_and_report_the_controller() {
    let gantry = |args: &[&str]| {
        let mut c = bin();
        c.args(["gantry", "--time-scale", "0"]).args(args);
        run(c, Duration::from_secs(30))
    };
    let o = gantry(&["move", "1400.5", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("soft limits x 0..1400"),
        "{}",
        stderr(&o)
    );
    let o = gantry(&["move", "1e400", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("gantry move.x_mm"), "{}", stderr(&o));
    let o = gantry(&["jog", "1", "1", "--feed", "1e-300"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("feed_mm_min"), "{}", stderr(&o));
    let o = gantry(&["move", "250", "125.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("idle at (x 250.000 mm, y 125.500 mm)"),
        "{text}"
    );
    let o = gantry(&["--json", "status"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["gantry"]["state"], "idle");
}

/// Numbers from outside that once panicked, saturated the clock or made an endless
/// scan are refused with exit 2 and one line naming the key, from flags and files.
#[test]
fn out_of_range_numbers_are_refused_before_anything_runs() {
    let base = sim_toml();
    let cases: Vec<(String, Vec<&str>, &str)> = vec![
        (base.clone(), vec!["--settle-s", "1e300"], "scan.settle_s"),
        (base.clone(), vec!["--settle-s", "1e19"], "scan.settle_s"),
        (
            base.clone(),
            vec!["--depth-frames", "4294967295"],
            "scan.depth_frames_per_point",
        ),
        (
            base.clone(),
            vec!["--recordings", "1000000000"],
            "scan.recordings_per_point",
        ),
        (
            base.clone(),
            vec!["--step-x-mm", "0.02", "--width-mm", "460"],
            "scan.step_x_mm",
        ),
        (
            base.replace("queue_depth = 64", "queue_depth = 18446744073709551615"),
            vec![],
            "recording.queue_depth",
        ),
        (
            base.replace("time_scale = 0.0", "time_scale = 1e300"),
            vec![],
            "sim.time_scale",
        ),
        (
            base.replace("feed_rate_mm_min = 3000.0", "feed_rate_mm_min = 1e-300"),
            vec![],
            "devices.gantry.feed_rate_mm_min",
        ),
        (
            base.replace("move_timeout_s = 120.0", "move_timeout_s = 1e300"),
            vec![],
            "devices.gantry.move_timeout_s",
        ),
        (
            base.replace("timeout_s = 2.0", "timeout_s = 1e300"),
            vec![],
            "devices.daq.timeout_s",
        ),
        (
            base.replace("width = 640", "width = 4294967295"),
            vec![],
            "devices.camera.width",
        ),
        (
            base.replace("berries = 140", "berries = 4294967295"),
            vec![],
            "sim.world.berries",
        ),
        (
            base.replace("temperature_c = 23.0", "temperature_c = nan"),
            vec![],
            "sim.world.temperature_c",
        ),
        (
            base.replace("out_dir = \"scans\"", "out_dir = \"\""),
            vec![],
            "recording.out_dir",
        ),
        (
            base.replace(
                "listen = [\"tcp/127.0.0.1:7447\"]",
                "listen = [\"not-an-endpoint\"]",
            ),
            vec![],
            "zenoh.listen[0]",
        ),
        (
            base.replace(
                "adc_sample_rate_hz = 225000.0",
                "adc_sample_rate_hz = 220000.0",
            ),
            vec![],
            "acquisition.adc_sample_rate_hz",
        ),
    ];
    for (text, extra, key) in cases {
        let (_dir, path, out) = config(&text);
        for cmd in ["plan", "scan"] {
            if cmd == "plan" && key == "acquisition.adc_sample_rate_hz" {
                continue; // what the board can make is known once it is opened
            }
            let mut c = bin();
            c.arg(cmd).arg("--config").arg(&path);
            if cmd == "scan" {
                c.arg("--out").arg(&out);
            }
            c.args(&extra);
            let o = run(c, Duration::from_secs(60));
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{cmd} {key}: {err}");
            let lines: Vec<_> = err.lines().filter(|l| !l.trim().is_empty()).collect();
            assert_eq!(lines.len(), 1, "{cmd} {key}: one message, got: {err}");
            assert!(lines[0].contains(key), "{cmd}: names {key}: {err}");
            assert!(
                !err.contains("panicked") && !err.contains(".cargo"),
                "{err}"
            );
            assert!(!out.exists(), "{cmd} {key}: no file for bad input");
        }
    }
}

/// Environment problems are bad input too: one line, exit 2, no library dump.
#[test]
fn a_busy_port_and_a_bad_output_directory_are_one_line_each() {
    let holder = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    let (dir, path, out) = config(&sim_toml());
    let mut c = bin();
    c.args(["scan", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")]);
    let o = run(c, Duration::from_secs(60));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("zenoh.listen[0]") && err.contains("in use"),
        "{err}"
    );
    assert!(!err.contains(".cargo") && !err.contains("Json5"), "{err}");
    // --out naming a file.
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let mut c = bin();
    c.args(["scan", "--no-zenoh", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&file);
    let o = run(c, Duration::from_secs(60));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("not a directory"), "{err}");
    drop(holder);
}

/// `ctl --connect … --rig …` needs no config file: run where there is none.
#[test]
fn ctl_with_connect_and_rig_reads_no_config() {
    let empty = tempfile::tempdir().unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_vinescan"));
    c.current_dir(empty.path()).args([
        "ctl",
        "--connect",
        &free_endpoint(),
        "--rig",
        "sim",
        "--timeout-s",
        "0.5",
        "status",
    ]);
    let o = run(c, Duration::from_secs(60));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("configs/sim.toml"), "{err}");
    assert!(
        err.contains("no vinescan daemon") || err.contains("no reply"),
        "{err}"
    );
    let mut c = bin();
    c.args(["ctl", "--timeout-s", "1e300", "status"]);
    let o = run(c, Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// SIGTERM is reported as such, with its own exit code.
#[test]
fn sigterm_is_named_in_the_outcome() {
    let (_dir, path, out) = config(&sim_toml());
    let mut c = bin();
    c.args([
        "scan",
        "--no-zenoh",
        "--json",
        "--time-scale",
        "1",
        "--config",
    ])
    .arg(&path)
    .arg("--out")
    .arg(&out);
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while std::fs::read_dir(&out).map(|d| d.count()).unwrap_or(0) == 0 {
        assert!(started.elapsed() < Duration::from_secs(60), "never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(err.contains("terminated (SIGTERM)"), "{err}");
    assert!(!err.contains("Ctrl-C)"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["mcap"].as_str().unwrap().ends_with(".mcap"), "{v}");
}

/// `configs/emulated.toml` with the GRBL emulator's pty in `dir` (tests do not share one).
fn emulated_toml(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/emulated.toml")).unwrap();
    let pty = dir.join("grbl");
    let text = text.replace("/tmp/vinescan-grbl", &pty.display().to_string());
    let path = dir.join("emulated.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn daq_info_without_a_board_says_what_was_looked_for_and_how_to_check_permissions() {
    let mut c = bin();
    c.args(["daq", "--config", "configs/lab.toml", "info"]);
    let out = run(c, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    for words in [
        "no DT9836 found",
        "0867:9836",
        "0867:3698",
        "configs/99-vinescan.rules",
    ] {
        assert!(err.contains(words), "{words:?} in {err}");
    }
}

#[test]
fn daq_acquire_on_the_emulator_records_one_recording_and_traces_its_usb_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = emulated_toml(dir.path());
    let mcap = dir.path().join("one.mcap");
    let pcap = dir.path().join("one.pcap");
    let mut c = bin();
    c.arg("daq")
        .arg("--config")
        .arg(&cfg)
        .arg("--json")
        .arg("acquire")
        .arg("--out")
        .arg(&mcap)
        .arg("--usb-trace")
        .arg(&pcap);
    let out = run(c, Duration::from_secs(120));
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["daq"]["serial"], "00123456", "{v}");
    assert_eq!(v["recording"]["channels"], 12, "{v}");
    assert_eq!(v["recording"]["samples_per_channel"], 4500, "{v}");
    let scan = vinescan_recording::ScanFile::open(&mcap).unwrap();
    let recs: Vec<_> = scan.recordings().collect();
    assert_eq!(recs.len(), 1);
    assert_eq!(recs[0].frame.samples.len(), 12 * 4500);
    // The trace, read back by an independent decoder: every transfer of the recording.
    let py = Command::new("python3")
        .arg(repo().join("tests/python/read_usbmon.py"))
        .arg(&pcap)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let t: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(t["link_type"], 220, "{t}");
    assert_eq!(t["unmatched_submits"], 0, "{t}");
    assert_eq!(
        t["endpoints"]["0x82"]["bytes"],
        12 * 4500 * 2,
        "the whole A/D record: {t}"
    );
    // 1.5 ms of chirp at 500 kHz on 2 DACs, 2 bytes a sample.
    assert_eq!(
        t["endpoints"]["0x06"]["bytes"],
        750 * 2 * 2,
        "the D/A waveform: {t}"
    );
    let codes = t["command_codes"].as_array().unwrap();
    assert!(
        codes.contains(&serde_json::json!(30)),
        "a start command: {t}"
    );
}

#[test]
fn usb_trace_is_refused_for_a_daq_that_does_not_talk_usb() {
    let mut c = bin();
    c.args([
        "daq",
        "--config",
        "configs/sim.toml",
        "--usb-trace",
        "/tmp/x.pcap",
        "info",
    ]);
    let out = run(c, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("only the `dt9836` driver talks USB"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn camera_info_and_capture_record_frames_with_their_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("frames.mcap");
    let mut c = bin();
    c.args([
        "camera",
        "--config",
        "configs/sim.toml",
        "--json",
        "capture",
        "--frames",
        "3",
    ])
    .arg("--out")
    .arg(&mcap);
    let out = run(c, Duration::from_secs(120));
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["camera"]["depth"]["width"], 640, "{v}");
    assert_eq!(v["frames"].as_array().unwrap().len(), 3, "{v}");
    let scan = vinescan_recording::ScanFile::open(&mcap).unwrap();
    let point = scan.point(0, 0).unwrap();
    assert_eq!(point.depth_frames.len(), 3);
    assert_eq!(
        scan.topic_counts().get("/tf_static"),
        Some(&3),
        "{:?}",
        scan.topic_counts()
    );
    assert_eq!(scan.topic_counts().get("/depth/calibration"), Some(&3));
}

#[test]
fn camera_refuses_a_rig_without_one_and_a_frame_count_out_of_range() {
    let mut c = bin();
    c.args(["camera", "--config", "configs/lab.toml", "info"]);
    let out = run(c, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("devices.camera.kind is `none`"),
        "{}",
        stderr(&out)
    );
    let mut c = bin();
    c.args([
        "camera",
        "--config",
        "configs/sim.toml",
        "capture",
        "--frames",
        "0",
    ]);
    let out = run(c, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--frames"), "{}", stderr(&out));
}

#[test]
fn the_v4l2_sample_config_plans_and_a_missing_camera_names_its_node() {
    let mut c = bin();
    c.args(["plan", "--config", "configs/v4l2-realsense.toml"]);
    let out = run(c, Duration::from_secs(60));
    assert!(out.status.success(), "{}", stderr(&out));
    // The sample config with a node that exists on no machine.
    let text = std::fs::read_to_string(repo().join("configs/v4l2-realsense.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let node = dir.path().join("video0");
    let text = text.replace(
        "path = \"/dev/video0\"",
        &format!("path = {:?}", node.display().to_string()),
    );
    assert!(text.contains(&node.display().to_string()));
    let path = dir.path().join("v4l2.toml");
    std::fs::write(&path, text).unwrap();
    let mut c = bin();
    c.args(["camera", "--config"]).arg(&path).arg("info");
    let out = run(c, Duration::from_secs(60));
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains(&format!("no such device {}", node.display()))
            && err.contains("is the camera plugged in?"),
        "{err}"
    );
}

/// `vinescan berries` on a scan whose simulated vine hangs 400 mm from the camera: one
/// entry per depth frame, berries found and sized within the sphere-growing bounds; a
/// file that is not an MCAP and a flag out of range exit 2 with one line.
#[test]
fn berries_lists_every_depth_frame_of_a_recording() {
    // The leaves 150 mm in front of to 50 mm behind the vine, as the scene had them
    // before the default canopy moved to 500–900 mm from the array.
    let text = sim_toml()
        .replace("vine_distance_mm = 1100.0", "vine_distance_mm = 400.0")
        .replace(
            "leaf_distance_min_mm = 500.0",
            "leaf_distance_min_mm = 250.0",
        )
        .replace(
            "leaf_distance_max_mm = 900.0",
            "leaf_distance_max_mm = 450.0",
        );
    assert!(text.contains("vine_distance_mm = 400.0") && text.contains("= 450.0"));
    let (_dir, path, out) = config(&text);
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
            "1",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mcap = repo().join(v["mcap"].as_str().unwrap());
    let mut c = bin();
    c.arg("berries").arg(&mcap).arg("--json");
    let b = run(c, Duration::from_secs(60));
    assert!(b.status.success(), "{}", stderr(&b));
    let r: serde_json::Value = serde_json::from_slice(&b.stdout).unwrap();
    let frames = r["frames"].as_array().unwrap();
    assert_eq!(frames.len() as u64, v["depth_frames"].as_u64().unwrap());
    assert_eq!(r["failed_frames"], 0);
    assert_eq!(r["settings"]["chain"], "thesis");
    assert_eq!(r["settings"]["edge_px"], 7.0);
    let berries: Vec<&serde_json::Value> = frames
        .iter()
        .flat_map(|f| f["berries"].as_array().unwrap())
        .collect();
    assert!(!berries.is_empty(), "{r}");
    for b in berries {
        let (z, rr) = (b["z_mm"].as_f64().unwrap(), b["r_mm"].as_f64().unwrap());
        assert!((300.0..600.0).contains(&z), "{b}");
        assert!(rr > 0.0 && rr <= 10.2 + 1e-9, "{b}");
    }

    let mut c = bin();
    c.arg("berries").arg(repo().join("configs/sim.toml"));
    let bad = run(c, Duration::from_secs(30));
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        stderr(&bad).contains("not an MCAP file"),
        "{}",
        stderr(&bad)
    );
    let mut c = bin();
    c.arg("berries")
        .arg(&mcap)
        .args(["--min-persistence-mm", "1e300"]);
    let bad = run(c, Duration::from_secs(30));
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        stderr(&bad).contains("--min-persistence-mm"),
        "{}",
        stderr(&bad)
    );
}

/// `vinescan berries --sim-bunch` scores a simulated bunch: JSON with the scores and
/// the settings used; the step cut finds more of its berries than the thesis's chain;
/// a step of 0 is refused with one line.
#[test]
fn berries_sim_bunch_scores_against_the_true_berries() {
    let sim = |extra: &[&str]| {
        let mut c = bin();
        c.args(["berries", "--sim-bunch", "3", "--smooth-px", "1", "--json"])
            .args(extra);
        let o = run(c, Duration::from_secs(60));
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let thesis = sim(&["--min-persistence-mm", "2"]);
    let cut = sim(&["--max-step-mm", "1"]);
    assert_eq!(cut["settings"]["max_step_mm"], 1.0);
    assert!(thesis["settings"]["max_step_mm"].is_null());
    for r in [&thesis, &cut] {
        assert_eq!(r["sim_bunch"]["berries"], 60);
        let vis = r["sim_bunch"]["visible_centres"].as_u64().unwrap();
        let unocc = r["sim_bunch"]["unoccluded"].as_u64().unwrap();
        assert!(unocc <= vis && vis <= 60, "{r}");
        for key in ["precision", "recall", "recall_unoccluded"] {
            let x = r[key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{key}: {r}");
        }
        let found = r["frames"][0]["count"].as_u64().unwrap();
        let matched =
            r["matched_visible"].as_u64().unwrap() + r["matched_hidden"].as_u64().unwrap();
        assert_eq!(found, matched + r["false_positives"].as_u64().unwrap());
    }
    assert!(
        cut["matched_visible"].as_u64() > thesis["matched_visible"].as_u64(),
        "cut {cut}\nthesis {thesis}"
    );
    let by_radius = sim(&[
        "--max-step-mm",
        "1",
        "--edge-radius-fraction",
        "0.2",
        "--drop-off-mm",
        "5",
        "--outline-drop-mm",
        "5",
    ]);
    assert_eq!(by_radius["settings"]["edge_radius_fraction"], 0.2);
    assert_eq!(by_radius["settings"]["drop_off_mm"], 5.0);
    assert_eq!(by_radius["settings"]["outline_drop_mm"], 5.0);
    assert!(cut["settings"]["outline_drop_mm"].is_null());
    assert!(cut["settings"]["edge_radius_fraction"].is_null());
    assert!(cut["settings"]["drop_off_mm"].is_null());
    // The recommended chain, and a flag over it.
    let recommended = sim(&["--chain", "recommended"]);
    let st = &recommended["settings"];
    assert_eq!(st["chain"], "recommended");
    assert_eq!(st["max_step_mm"], 1.0);
    assert_eq!(st["smooth_max_diff_mm"], 2.0);
    assert_eq!(st["outline_drop_mm"], 5.0);
    assert_eq!(st["overlap_allowed"], 0.0);
    assert!(
        recommended["matched_visible"].as_u64() > cut["matched_visible"].as_u64(),
        "recommended {recommended}\ncut {cut}"
    );
    let over = sim(&[
        "--chain",
        "recommended",
        "--drop-off-mm",
        "4",
        "--edge-px",
        "6",
    ]);
    assert_eq!(over["settings"]["drop_off_mm"], 4.0);
    assert_eq!(over["settings"]["edge_px"], 6.0);
    assert_eq!(over["settings"]["outline_drop_mm"], 5.0);
    let mut c = bin();
    c.args(["berries", "--sim-bunch", "3", "--chain", "best"]);
    let bad = run(c, Duration::from_secs(30));
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("--chain"), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("recommended"), "{}", stderr(&bad));
    for (flag, value) in [
        ("--max-step-mm", "0"),
        ("--edge-radius-fraction", "1.5"),
        ("--drop-off-mm", "0"),
        ("--outline-drop-mm", "101"),
    ] {
        let mut c = bin();
        c.args(["berries", "--sim-bunch", "3", flag, value]);
        let bad = run(c, Duration::from_secs(30));
        assert_eq!(bad.status.code(), Some(2));
        assert!(stderr(&bad).contains(flag), "{}", stderr(&bad));
        assert_eq!(stderr(&bad).trim().lines().count(), 1, "{}", stderr(&bad));
    }
}

fn mcap_in(dir: &Path) -> PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

/// `vinescan process` on a small simulated scan: a non-zero volume, JSON of the
/// documented shape, text output, a bad file refused with exit 2.
#[test]
fn process_turns_a_small_simulated_scan_into_volumes() {
    let (_dir, path, out) = config(&sim_toml());
    let o = scan_with(
        &path,
        &out,
        &[
            "--width-mm",
            "100",
            "--height-mm",
            "50",
            "--recordings",
            "4",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let file = mcap_in(&out);
    let mut c = bin();
    c.arg("process").arg(&file).arg("--json");
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["mode"], "near-tx");
    assert_eq!(v["grid"]["nx"], 6, "{v}");
    assert_eq!(v["grid"]["ny"], 2, "{v}");
    assert_eq!(v["grid"]["depth_bins"], 89);
    assert_eq!(v["grid"]["voxel_ml"], 10.0);
    assert_eq!(v["points_processed"], 12);
    assert_eq!(v["parameters"]["window_samples"], 26);
    assert!(v["elapsed_s"].as_f64().unwrap() > 0.0);
    let all = &v["volumes_ml"]["static"]["all"];
    let mean = all["mean"].as_f64().unwrap();
    let filtered = all["variance_filtered"].as_f64().unwrap();
    assert!(mean > 0.0, "{v}");
    assert!((0.0..=mean).contains(&filtered), "{v}");
    assert!(v["problems"].as_array().unwrap().is_empty());

    // --ply and --png: every file written whole (no temporary left), named in "files".
    let (ply, png) = (out.join("ply"), out.join("figures/png"));
    let mut c = bin();
    c.arg("process").arg(&file).arg("--json");
    c.arg("--ply").arg(&ply).arg("--png").arg(&png);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let files: Vec<&str> = v["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    for name in [
        "static_voxels.ply",
        "static_isosurface.ply",
        "static_isosurface_filtered.ply",
    ] {
        assert!(ply.join(name).is_file(), "{name}");
        assert!(files.iter().any(|f| f.ends_with(name)), "{files:?}");
    }
    assert!(png.join("static_xz_row0.png").is_file() && png.join("static_xz_row1.png").is_file());
    for dir in [&ply, &png] {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            assert!(!name.ends_with(".part"), "a temporary file is left: {name}");
            assert!(
                files.iter().any(|f| f.ends_with(&name)),
                "{name} not reported"
            );
        }
    }
    // A directory that cannot be created: exit 2, its flag and path named, nothing read.
    let blocked = out.join("not.a.dir");
    std::fs::write(&blocked, b"a file").unwrap();
    let mut c = bin();
    c.arg("process")
        .arg(&file)
        .arg("--ply")
        .arg(blocked.join("ply"));
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("--ply") && err.contains("not.a.dir/ply"),
        "{err}"
    );

    let mut c = bin();
    c.arg("process").arg(&file).args(["--mode", "far"]);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("far mode") && text.contains("static"),
        "{text}"
    );

    let bad = out.join("not.mcap");
    std::fs::write(&bad, b"nothing").unwrap();
    let mut c = bin();
    c.arg("process").arg(&bad);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let mut c = bin();
    c.arg("process").arg(&file).args(["--threads", "0"]);
    assert_eq!(run(c, Duration::from_secs(60)).status.code(), Some(2));
}

/// A scan cut short by Ctrl-C: the points it never reached are reported one by one,
/// the rest processed, exit 2.
#[test]
fn process_reports_missing_points_one_by_one() {
    let (_dir, path, out) = config(&sim_toml());
    let mut c = bin();
    c.args(["scan", "--no-zenoh", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args([
            "--width-mm",
            "200",
            "--height-mm",
            "400",
            "--recordings",
            "20",
        ]);
    let o = interrupt_once_recording(c, &out);
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let mut c = bin();
    c.arg("process").arg(mcap_in(&out)).arg("--json");
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], false);
    let problems = v["problems"].as_array().unwrap();
    let processed = v["points_processed"].as_u64().unwrap();
    assert!(!problems.is_empty(), "{v}");
    assert_eq!(processed + problems.len() as u64, 11 * 9, "{v}");
    assert!(problems
        .iter()
        .all(|p| p["phase"] == "static" && p["reason"].as_str().is_some_and(|r| !r.is_empty())));
    assert!(v["volumes_ml"]["static"]["all"]["mean"].is_number(), "{v}");
}

/// `kill -9` in the middle of the default scan, then `vinescan recover` on the `.part`:
/// the recovered file reads back in full with the Python `mcap` reader, holds every point
/// the scan reported complete at least a second before the kill, and marks no point
/// complete that is not (all its recordings and its depth frame are in the file).
#[test]
fn a_scan_killed_with_sigkill_is_recovered_to_its_last_complete_point() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut scan = bin();
    scan.args([
        "scan",
        "--config",
        "configs/sim.toml",
        "--no-zenoh",
        "--out",
    ])
    .arg(&out);
    // The engine logs each point once it is complete and on disk.
    let (mut child, rx) = spawn_with_engine_log(scan);
    let started = Instant::now();
    let mut done: Vec<(Instant, u64)> = Vec::new();
    // At least 5 points, the first of them 2 s before the kill.
    while done.len() < 5 || done[0].0.elapsed() < Duration::from_secs(2) {
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "the scan did not complete 5 points in 300 s"
        );
        if let Ok((at, line)) = rx.recv_timeout(Duration::from_millis(20)) {
            done.extend(points_done(&line).map(|n| (at, n)));
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the scan ended before the kill: make it longer"
        );
    }
    child.kill().unwrap(); // SIGKILL
    let killed = Instant::now();
    child.wait().unwrap();
    // Lines still in the pipe were written before the kill.
    done.extend(
        rx.try_iter()
            .filter_map(|(at, l)| Some((at, points_done(&l)?))),
    );
    let before = |d: Duration| {
        done.iter()
            .filter(|(t, _)| *t + d <= killed)
            .map(|&(_, n)| n)
            .max()
            .unwrap_or(0)
    };
    let settled = before(Duration::from_secs(1));
    let reported = before(Duration::ZERO);
    assert!(settled >= 1, "{done:?}");
    let part = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".mcap.part"))
        .expect("a .part left by the kill");
    let o = run(
        {
            let mut c = bin();
            c.arg("recover").arg(&part).arg("--json");
            c
        },
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let recovered = v["points_complete"].as_u64().unwrap();
    let file = PathBuf::from(v["output"].as_str().unwrap());
    assert_eq!(file, part.with_extension(""), "{v}");
    assert!(
        recovered >= settled,
        "{recovered} points recovered, {settled} were complete 1 s before the kill: {v}"
    );
    // The end mark of the next point may be on disk before its log line was written.
    assert!(
        recovered <= reported + 1,
        "{recovered} > {reported} + 1: {v}"
    );
    assert_eq!(v["chunks_dropped"], 0, "{v}");
    assert_eq!(v["closed"], false, "{v}");
    let py = Command::new("python3")
        .arg(repo().join("tests/python/check_recovered.py"))
        .arg(&file)
        .args(["--recordings", "20", "--depth-frames", "1"])
        .output()
        .unwrap();
    let p: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap_or_default();
    assert!(
        py.status.success(),
        "{p} {}",
        String::from_utf8_lossy(&py.stderr)
    );
    assert_eq!(p["points_done"].as_u64(), Some(recovered), "{p} {v}");
    assert!(p["points_complete"].as_u64().unwrap() >= recovered, "{p}");
    assert_eq!(
        p["topics"]["/acoustic"].as_u64(),
        v["topics"]["/acoustic"].as_u64(),
        "{p} {v}"
    );
    // Never over an existing file; a missing input is named.
    let o = run(
        {
            let mut c = bin();
            c.arg("recover").arg(&part).arg(&file);
            c
        },
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("already exists"), "{}", stderr(&o));
    let o = run(
        {
            let mut c = bin();
            c.arg("recover").arg(dir.path().join("nothing.mcap.part"));
            c
        },
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("nothing.mcap.part: cannot open"),
        "{}",
        stderr(&o)
    );
}

/// Secrets stay secret: a scan with a users file and an inline password, logging at
/// debug level, prints neither password, records `<redacted>` in the MCAP's
/// `config.toml`, and no byte sequence of either password is anywhere in the file.
#[test]
fn passwords_never_reach_the_log_the_status_or_the_recording() {
    let users_pw = "users-file-pw-3e8a1f";
    let own_pw = "own-inline-pw-c0ffee";
    let endpoint = free_endpoint();
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("users.txt");
    std::fs::write(&users, format!("op:{users_pw}\n")).unwrap();
    let text = format!(
        "{}\n[zenoh.auth]\nusers_file = \"{}\"\nuser = \"rig\"\npassword = \"{own_pw}\"\n\n[zenoh.roles]\noperators = [\"op\"]\n",
        sim_toml()
            .replace(
                "listen = [\"tcp/127.0.0.1:7447\"]",
                &format!("listen = [\"{endpoint}\"]")
            )
            .replace("control = \"open\"", "control = \"authorised\""),
        users.display()
    );
    let path = dir.path().join("secured.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let mut c = bin();
    c.env("RUST_LOG", "debug")
        .args(["scan", "--json", "--config"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(["--width-mm", "40", "--height-mm", "50", "--recordings", "2"]);
    let o = run(c, Duration::from_secs(120));
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(o.status.success(), "{log}");
    assert!(!log.contains("control refused"), "{log}");
    for pw in [users_pw, own_pw] {
        assert!(!log.contains(pw), "the log shows a password");
    }
    let file = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    let bytes = std::fs::read(&file).unwrap();
    for pw in [users_pw, own_pw] {
        assert!(
            !bytes.windows(pw.len()).any(|w| w == pw.as_bytes()),
            "{} holds a password",
            file.display()
        );
    }
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let config = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == "config.toml")
        .unwrap();
    let config = mcap::read::attachment(&bytes, config).unwrap();
    let recorded = String::from_utf8(config.data.into_owned()).unwrap();
    assert!(recorded.contains("<redacted>"), "{recorded}");
    assert!(recorded.contains("users.txt"), "paths are kept: {recorded}");
    for m in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, m).unwrap();
        for v in m.metadata.values() {
            assert!(!v.contains(own_pw) && !v.contains(users_pw), "{}", m.name);
        }
    }
}

/// `configs/sim.toml` as rig `rig` behind a router at `router`, its daemon logging in
/// as `rig`, `operator` controlling it.
fn behind_router(rig: &str, router: &str, operator: &str) -> String {
    sim_toml()
        .replace("name = \"sim\"", &format!("name = \"{rig}\""))
        .replace("mode = \"peer\"", "mode = \"client\"")
        .replace("listen = [\"tcp/127.0.0.1:7447\"]", "listen = []")
        .replace("control = \"open\"", "control = \"router\"")
        .replace("connect = []", &format!("connect = [\"{router}\"]"))
        + &format!(
            "\n[zenoh.auth]\nuser = \"{rig}\"\npassword = \"{rig}-pw\"\n\n[zenoh.roles]\noperators = [\"{operator}\"]\nviewers = [\"carol\"]\n"
        )
}

#[test]
fn router_config_turns_rig_configs_into_a_zenohd_config_and_names_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let a = write(
        "a.toml",
        &behind_router("rig-a", "tcp/10.0.0.2:7447", "alice"),
    );
    let b = write(
        "b.toml",
        &behind_router("rig-b", "tcp/10.0.0.2:7447", "bob"),
    );
    let users = write(
        "users.txt",
        "rig-a:a-pw\nrig-b:b-pw\nalice:x\nbob:y\ncarol:z\n",
    );
    let out = dir.path().join("router.json5");
    let mut cmd = bin();
    cmd.args([
        "router-config",
        "--listen",
        "tcp/0.0.0.0:7447",
        "--users-file",
    ])
    .arg(&users)
    .arg("--rig-config")
    .arg(&a)
    .arg("--rig-config")
    .arg(&b)
    .arg("--out")
    .arg(&out);
    let o = run(cmd, Duration::from_secs(30));
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(cfg["mode"], "router");
    assert_eq!(cfg["listen"]["endpoints"][0], "tcp/0.0.0.0:7447");
    assert_eq!(cfg["access_control"]["default_permission"], "deny");
    let policies: Vec<&str> = cfg["access_control"]["policies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    assert!(policies.contains(&"rig-a_operators") && policies.contains(&"rig-b_viewers"));
    assert!(
        !std::fs::read_to_string(&out).unwrap().contains("a-pw"),
        "no password in the router config"
    );

    // Each mistake in one line, exit 2, nothing written.
    let open = write("open.toml", &sim_toml());
    let no_login = write(
        "nologin.toml",
        &behind_router("rig-c", "tcp/10.0.0.2:7447", "alice")
            .replace("user = \"rig-c\"\npassword = \"rig-c-pw\"\n", ""),
    );
    let stranger = write(
        "c.toml",
        &behind_router("rig-c", "tcp/10.0.0.2:7447", "dave"),
    );
    for (rig, want) in [
        (&open, "zenoh.control must be \"router\""),
        (&no_login, "[zenoh.auth] user"),
        (&stranger, "`rig-c` (rig `rig-c`) is not in the users file"),
        (&a, "two rig configs name rig `rig-a`"),
    ] {
        let refused = dir.path().join("refused.json5");
        let mut cmd = bin();
        cmd.arg("router-config")
            .arg("--users-file")
            .arg(&users)
            .arg("--rig-config")
            .arg(&a)
            .arg("--rig-config")
            .arg(rig)
            .arg("--out")
            .arg(&refused);
        let o = run(cmd, Duration::from_secs(30));
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{want}: {e}");
        assert!(e.contains(want), "expected `{want}` in: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        assert!(!refused.exists());
    }
}
