//! `vinescan scan --resume` on the simulator: a scan interrupted twice and resumed to
//! completion, every point of the plan complete exactly once over its parts, `process`
//! over the parts against an uninterrupted scan, and the refusals.

#![allow(clippy::unwrap_used)]

mod common;
use common::{bin, points_done, repo, run, spawn_with_engine_log, stderr};

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use vinescan_recording::ScanSet;

/// The small plan: 4 × 2 points, 5 recordings each, one depth frame.
const SMALL: [&str; 8] = [
    "--width-mm",
    "60",
    "--height-mm",
    "50",
    "--recordings",
    "5",
    "--settle-s",
    "0.1",
];
const POINTS: u64 = 8;

/// Runs `scan` and sends it SIGINT once the engine logs `points_done >= n` (within
/// 120 s); returns its exit code and stderr.
fn interrupt_at(scan: Command, n: u64) -> (Option<i32>, String) {
    let (mut child, rx) = spawn_with_engine_log(scan);
    let started = Instant::now();
    let mut text = String::new();
    let mut sent = false;
    loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok((_, line)) => {
                let done = points_done(&line);
                text.push_str(&line);
                text.push('\n');
                if !sent && done.is_some_and(|d| d >= n) {
                    let pid = child.id().to_string();
                    assert!(Command::new("kill")
                        .args(["-INT", &pid])
                        .status()
                        .unwrap()
                        .success());
                    sent = true;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            Err(_) => {}
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no interrupt within 120 s: {text}"
        );
    }
    assert!(sent, "the scan ended before {n} points: {text}");
    (child.wait().unwrap().code(), text)
}

fn scan(out: &Path) -> Command {
    let mut c = bin();
    c.args([
        "scan",
        "--no-zenoh",
        "--config",
        "configs/sim.toml",
        "--out",
    ])
    .arg(out);
    c
}

fn resume(file: &Path) -> Command {
    let mut c = bin();
    c.args([
        "scan",
        "--no-zenoh",
        "--config",
        "configs/sim.toml",
        "--resume",
    ])
    .arg(file);
    c
}

fn process_json(files: &[&Path]) -> serde_json::Value {
    let mut c = bin();
    c.args(["process", "--json"]).args(files);
    let o = run(c, Duration::from_secs(120));
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn only_mcap(dir: &Path) -> PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(".mcap"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn an_interrupted_scan_resumes_to_completion_and_every_point_is_taken_once() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, out) = (dir.path().join("ref"), dir.path().join("out"));
    // The uninterrupted scan of the same plan and seed.
    let o = run(
        {
            let mut c = scan(&reference);
            c.args(SMALL);
            c
        },
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = only_mcap(&reference);

    // Part 1: interrupted after 2 points (Ctrl-C closes it validly as aborted).
    let (code, text) = interrupt_at(
        {
            let mut c = scan(&out);
            c.args(SMALL);
            c
        },
        2,
    );
    assert_eq!(code, Some(130), "{text}");
    let part1 = only_mcap(&out);
    let id = part1.file_stem().unwrap().to_string_lossy().into_owned();

    // Plan flags, a `.part` and a config that changes the data are refused.
    let mut c = resume(&part1);
    c.args(["--width-mm", "100"]);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("drop the plan flags"), "{}", stderr(&o));
    let fake_part = dir.path().join("x.mcap.part");
    std::fs::copy(&part1, &fake_part).unwrap();
    let o = run(resume(&fake_part), Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("run `vinescan recover"),
        "{}",
        stderr(&o)
    );
    let changed = dir.path().join("changed.toml");
    let text = std::fs::read_to_string(repo().join("configs/sim.toml")).unwrap();
    std::fs::write(
        &changed,
        text.replace("samples_per_channel = 4500", "samples_per_channel = 4000"),
    )
    .unwrap();
    let mut c = bin();
    c.args(["scan", "--no-zenoh", "--config"])
        .arg(&changed)
        .arg("--resume")
        .arg(&part1);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("acquisition.samples_per_channel: 4500 in the recording, 4000 now"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        1,
        "nothing created"
    );

    // Part 2: resumed, interrupted again 2 points later.
    let before = ScanSet::open(std::slice::from_ref(&part1)).unwrap();
    let k1 = before.complete_points().len() as u64;
    assert!((2..POINTS).contains(&k1), "{k1} points complete in part 1");
    let (code, text) = interrupt_at(resume(&part1), k1 + 2);
    assert_eq!(code, Some(130), "{text}");
    let part2 = out.join(format!("{id}.part2.mcap"));
    assert!(part2.exists(), "{text}");
    // Resuming part 1 again would fork the scan.
    let o = run(resume(&part1), Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("was already resumed"), "{}", stderr(&o));

    // Part 3: resume of the resumed part, to the end.
    let mut c = resume(&part2);
    c.arg("--json");
    let o = run(c, Duration::from_secs(120));
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let part3 = out.join(format!("{id}.part3.mcap"));
    assert_eq!(summary["mcap"].as_str(), part3.to_str(), "{summary}");

    // Every point of the plan complete exactly once over the parts, each with all its
    // recordings and its frame; the skipped ones are not in the later parts at all.
    let set = ScanSet::open(std::slice::from_ref(&out)).unwrap();
    assert_eq!(set.parts().len(), 3);
    assert!(set.is_scan_complete());
    let plan = set.plan().clone();
    assert_eq!(plan.total_points(), POINTS);
    let mut recorded_in_later_parts = 0;
    for sp in plan.points() {
        let key = (0, sp.index);
        let complete: Vec<u32> = set
            .parts()
            .iter()
            .filter(|p| {
                p.points.get(&key).is_some_and(|c| {
                    c.marked && c.recordings.len() == 5 && c.depth_frames.len() == 1
                })
            })
            .map(|p| p.number)
            .collect();
        assert_eq!(
            complete.len(),
            1,
            "point {key:?} complete in parts {complete:?}"
        );
        let owner = set.owner(key).unwrap();
        assert_eq!(set.parts()[owner].number, complete[0]);
        recorded_in_later_parts += set.parts()[owner + 1..]
            .iter()
            .filter(|p| p.points.contains_key(&key))
            .count();
    }
    assert_eq!(
        recorded_in_later_parts, 0,
        "a complete point was recorded again"
    );
    assert_eq!(
        set.parts()[2].resumes.as_deref(),
        Some(&*format!("{id}.part2.mcap"))
    );
    assert_eq!(
        summary["points"].as_u64(),
        Some(
            POINTS
                - set.parts()[..2]
                    .iter()
                    .map(|p| p.points.values().filter(|c| c.marked).count() as u64)
                    .sum::<u64>()
        ),
        "{summary}"
    );

    // A complete scan refuses to resume, saying so.
    let o = run(resume(&part3), Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is complete"), "{}", stderr(&o));

    // `process` over the parts (a directory, or the files) is `process` of the whole
    // scan in what the simulator makes the same: every point processed once, the same
    // grid. (Its noise generator runs on per session, so the volumes may differ.)
    // A crash's `.part` beside the `.mcap` recovered from it is superseded; alone it is
    // refused.
    std::fs::copy(&part1, out.join(format!("{id}.mcap.part"))).unwrap();
    let lone = dir.path().join("lone");
    std::fs::create_dir(&lone).unwrap();
    std::fs::copy(&part1, lone.join("y.mcap.part")).unwrap();
    let mut c = bin();
    c.arg("process").arg(&lone);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("run `vinescan recover"),
        "{}",
        stderr(&o)
    );
    let over_set = process_json(&[&out]);
    let over_files = process_json(&[&part1, &part2, &part3]);
    let single = process_json(&[&whole]);
    assert_eq!(
        over_set["points_processed"].as_u64(),
        Some(POINTS),
        "{over_set}"
    );
    assert_eq!(over_set["problems"], serde_json::json!([]), "{over_set}");
    assert_eq!(over_set["points_processed"], single["points_processed"]);
    assert_eq!(over_set["grid"], single["grid"]);
    assert_eq!(over_set["parts"].as_array().map(Vec::len), Some(3));
    assert_eq!(over_set["volumes_ml"], over_files["volumes_ml"]);
    eprintln!(
        "volumes over the parts {} vs uninterrupted {}",
        over_set["volumes_ml"], single["volumes_ml"]
    );
    // Only the noise differs: the occupied voxels agree within 10 %.
    for kind in ["mean_voxels", "variance_filtered_voxels"] {
        let n = |v: &serde_json::Value| v["volumes_ml"]["static"]["all"][kind].as_f64().unwrap();
        let (a, b) = (n(&over_set), n(&single));
        assert!(b > 0.0 && (a - b).abs() <= 0.1 * b, "{kind}: {a} vs {b}");
    }

    // Mixing scans and a missing part are refused, naming what is wrong.
    let mut c = bin();
    c.arg("process").arg(&part1).arg(&whole);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("give the files of one scan only"),
        "{}",
        stderr(&o)
    );
    let mut c = bin();
    c.arg("process").arg(&part1).arg(&part3);
    let o = run(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("part 2 is missing"), "{}", stderr(&o));

    // `berries` over the set lists each point's frame once.
    let mut c = bin();
    c.args(["berries", "--json"]).arg(&out);
    let o = run(c, Duration::from_secs(120));
    assert!(o.status.success(), "{}", stderr(&o));
    let b: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        b["frames"].as_array().map(Vec::len),
        Some(POINTS as usize),
        "{b}"
    );
}
