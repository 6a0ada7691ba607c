//! `vinescan process FILE.mcap`: a recorded scan into acoustic volumes, offline (thesis
//! ch. 5 §4, app. 1 §IV–V; the pipeline is `vinescan_processing::PointProcessor`).
//!
//! Every point of the plan (in the file's `scan_plan` metadata) is checked before it is
//! processed: a point that is missing, has fewer or more recordings than the plan's
//! `recordings_per_point`, or whose recordings differ in shape, rate, scale or waveform
//! from the scan's first recording is **not** processed and is listed under `problems`
//! with its phase, index and grid cell; the volumes are then over the remaining points
//! and the command exits 2 (bad input). A file that does not open or decode exits 2
//! too; 0 when every point was processed, 1 for any other failure.
//!
//! Parameters come from `--config`'s `[processing]` table, or the thesis's defaults;
//! `--mode` overrides the mode. Points are processed on `--threads` workers, each with
//! its own planned processor.
//!
//! Several files (or a directory of them) are the parts of one resumed scan, read as one
//! [`vinescan_recording::ScanSet`]: same scan id and plan, every part there, each point
//! from the part that completed it (the rule is in `recording/src/set.rs`); the JSON's
//! `file` is the first part and `parts` lists them all.
//!
//! The file is streamed ([`vinescan_recording::ScanStream`]): one point's recordings are
//! read while the workers process the points before it, behind a queue of `--threads`
//! points, so memory holds about `2 × threads + 2` points (≈ 2.2 MB each for 20
//! recordings) and not the scan. A point whose recordings are split by another point's
//! in the file is reported, not merged.
//!
//! `--ply DIR` writes per phase `<phase>_voxels.ply`, `<phase>_isosurface.ply` and
//! `<phase>_isosurface_filtered.ply` ([`crate::ply`]); `--png DIR` the depth slices of
//! [`crate::figures`]. Both directories are created first (an error naming the one
//! that cannot be, exit 2, before the file is read); every file is written under a
//! temporary name and renamed, so none is ever left half written.

use crate::cli::{CliError, ProcessArgs};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};
use vinescan_processing::frame_shape::FrameShape;
use vinescan_processing::{
    occupied_voxels, phase_isosurface, transmit_reference, IsoField, PointProcessor, PointProfile,
    PointSignals, PointVoxels, ScanVolume,
};
use vinescan_protocol::config::{ProcessingConfig, ProcessingMode};
use vinescan_protocol::decode::AcousticRecord;
use vinescan_recording::{PointSource, ScanSet, StreamedPoint};

/// A point that was not processed, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PointProblem {
    /// Phase name.
    pub phase: String,
    /// Index of the point in the phase.
    pub point_index: u32,
    /// Grid column.
    pub grid_x: u32,
    /// Grid row.
    pub grid_y: u32,
    /// What is wrong.
    pub reason: String,
}

/// Runs `vinescan process`: prints the report (JSON with `--json`) and gives the exit
/// code (see the module docs).
pub fn run(args: ProcessArgs) -> Result<ExitCode, CliError> {
    let mut cfg = match &args.config {
        Some(path) => {
            crate::config_file::load(path)
                .map_err(CliError::Config)?
                .config
                .processing
        }
        None => ProcessingConfig::default(),
    };
    if let Some(m) = &args.mode {
        cfg.mode = ProcessingMode::parse(m)
            .ok_or_else(|| CliError::Input(format!("--mode: unknown mode `{m}`")))?;
    }
    if !(1..=64).contains(&args.threads) {
        return Err(CliError::Input(format!(
            "--threads: must be 1 to 64 (got {})",
            args.threads
        )));
    }
    for (flag, dir) in [("--ply", &args.ply), ("--png", &args.png)] {
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir).map_err(|e| {
                CliError::Input(format!(
                    "{flag} {}: cannot create the directory: {e}",
                    dir.display()
                ))
            })?;
        }
    }
    let started = Instant::now();
    let mut file = ScanSet::open(&args.files).map_err(|e| CliError::Input(e.to_string()))?;
    let report = process_file(&mut file, &cfg, args.threads)?;
    let mut written = Vec::new();
    if let Some(dir) = &args.ply {
        written.extend(write_ply(dir, &report.volume, &cfg)?);
    }
    if let Some(dir) = &args.png {
        written.extend(write_png(dir, &report.volume, &cfg)?);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let complete = report.problems.is_empty();
    let paths = file.paths();
    let mut json = report.to_json(&paths[0], file.scan_id(), &cfg, elapsed);
    json["parts"] = paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .into();
    json["files"] = written
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .into();
    if args.json {
        println!("{json}");
    } else {
        print_text(&json);
    }
    Ok(if complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}

/// The outcome of processing a file.
#[derive(Debug, Clone)]
pub struct ProcessReport {
    /// The volume over the processed points.
    pub volume: ScanVolume,
    /// Points not processed.
    pub problems: Vec<PointProblem>,
    /// Points processed.
    pub processed: usize,
    /// Seconds spent in the pipeline (excluding reading the file): the busiest worker's
    /// processing time.
    pub pipeline_s: f64,
}

/// Why a recording does not fit the scan's first one, if it does not: its shape
/// ([`FrameShape::mismatch`], as the live processing checks it) or its waveform.
fn mismatch(first: &AcousticRecord, r: &AcousticRecord) -> Option<String> {
    FrameShape::of(&first.frame)
        .mismatch(r.recording_index, &r.frame)
        .or_else(|| {
            (first.waveform != r.waveform).then(|| {
                format!(
                    "recording {}: another transmit waveform than the scan's first",
                    r.recording_index
                )
            })
        })
}

/// A point that passed the checks, for a worker.
struct Job {
    phase: usize,
    cell: usize,
    point: StreamedPoint,
}

/// What a worker gives back for one job.
struct Outcome {
    phase: usize,
    cell: usize,
    key: (u32, u32),
    grid: (u32, u32),
    position_mm: (f64, f64),
    result: Result<PointProfile, String>,
}

/// Processes every point of `file`'s plan with `cfg` on `threads` workers, streaming the
/// file (see the module docs).
pub fn process_file(
    file: &mut impl PointSource,
    cfg: &ProcessingConfig,
    threads: usize,
) -> Result<ProcessReport, CliError> {
    cfg.validate()
        .map_err(|e| CliError::Input(format!("processing config: {e}")))?;
    let plan = file
        .plan()
        .cloned()
        .ok_or_else(|| CliError::Input("the file has no scan plan metadata".into()))?;
    let names: Vec<String> = plan.phases.iter().map(|p| p.name.clone()).collect();
    let (nx, ny) = (plan.nx as usize, plan.ny as usize);
    let mut volume = ScanVolume::new(nx, ny, plan.step_x_mm, plan.step_y_mm, cfg, &names);
    let mut problems: BTreeMap<(u32, u32), PointProblem> = BTreeMap::new();
    let mut runs: HashMap<(u32, u32), usize> = HashMap::new();
    let input = |e: vinescan_recording::ReadError| CliError::Input(e.to_string());
    let mut points = file.points();
    let Some(first_point) = points.next().transpose().map_err(input)? else {
        for (pi, phase) in plan.phases.iter().enumerate() {
            for sp in plan.points() {
                problems.insert(
                    (pi as u32, sp.index),
                    PointProblem {
                        phase: phase.name.clone(),
                        point_index: sp.index,
                        grid_x: sp.grid_x,
                        grid_y: sp.grid_y,
                        reason: "no recordings: the point is missing".into(),
                    },
                );
            }
        }
        return Ok(ProcessReport {
            volume,
            problems: problems.into_values().collect(),
            processed: 0,
            pipeline_s: 0.0,
        });
    };
    let Some(first) = first_point.recordings.first().cloned() else {
        return Err(CliError::Other(anyhow::anyhow!(
            "a streamed point without recordings"
        )));
    };
    let fr = &first.frame;
    let reference = transmit_reference(&first.waveform, fr.sample_rate_hz, cfg.notch);
    let workers = threads.max(1);
    let (tx, rx) = mpsc::sync_channel::<Job>(workers);
    let rx = Mutex::new(rx);
    let (outcomes, busy, read_error, panicked) = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                let reference = reference.clone();
                let (rx, first) = (&rx, &first);
                s.spawn(move || worker(cfg, first, reference, rx))
            })
            .collect();
        let mut read_error = None;
        let mut next = Some(Ok(first_point));
        while let Some(item) = next {
            let point = match item {
                Ok(p) => p,
                Err(e) => {
                    read_error = Some(e);
                    break;
                }
            };
            let key = (point.phase_index, point.point_index);
            *runs.entry(key).or_default() += 1;
            match check_point(&plan, &first, &point) {
                Ok(Some((phase, cell))) => {
                    if tx.send(Job { phase, cell, point }).is_err() {
                        break; // every worker is gone: their panics are reported below
                    }
                }
                Ok(None) => {}
                Err(problem) => {
                    problems.insert(key, problem);
                }
            }
            next = points.next();
        }
        drop(tx);
        let mut outcomes = Vec::new();
        let mut busy = Duration::ZERO;
        let mut panicked = false;
        for h in handles {
            match h.join() {
                Ok((o, b)) => {
                    outcomes.extend(o);
                    busy = busy.max(b);
                }
                Err(_) => panicked = true,
            }
        }
        (outcomes, busy, read_error, panicked)
    });
    if let Some(e) = read_error {
        return Err(input(e));
    }
    if panicked {
        return Err(CliError::Other(anyhow::anyhow!(
            "a processing worker panicked"
        )));
    }
    for o in outcomes {
        if problems.contains_key(&o.key) || runs.get(&o.key).copied().unwrap_or(0) > 1 {
            continue;
        }
        match o.result {
            Ok(profile) => {
                volume.phases[o.phase].points[o.cell] = Some(PointVoxels {
                    x_mm: o.position_mm.0,
                    y_mm: o.position_mm.1,
                    profile,
                });
            }
            Err(reason) => {
                problems.insert(
                    o.key,
                    PointProblem {
                        phase: names.get(o.phase).cloned().unwrap_or_default(),
                        point_index: o.key.1,
                        grid_x: o.grid.0,
                        grid_y: o.grid.1,
                        reason,
                    },
                );
            }
        }
    }
    for (pi, phase) in plan.phases.iter().enumerate() {
        for sp in plan.points() {
            let key = (pi as u32, sp.index);
            let n = runs.get(&key).copied().unwrap_or(0);
            let reason = match n {
                0 => "no recordings: the point is missing".to_string(),
                1 => continue,
                n => format!(
                    "its recordings are split in {n} runs by other points' in the file; \
                     not merged"
                ),
            };
            if let Some(p) = volume.phases.get_mut(pi).and_then(|ph| {
                ph.points
                    .get_mut(sp.grid_y as usize * nx + sp.grid_x as usize)
            }) {
                *p = None;
            }
            problems.insert(
                key,
                PointProblem {
                    phase: phase.name.clone(),
                    point_index: sp.index,
                    grid_x: sp.grid_x,
                    grid_y: sp.grid_y,
                    reason,
                },
            );
        }
    }
    // Counted from the volume: a point cleared above for its split runs is not processed.
    let processed = volume
        .phases
        .iter()
        .map(|p| p.points.iter().flatten().count())
        .sum();
    Ok(ProcessReport {
        volume,
        problems: problems.into_values().collect(),
        processed,
        pipeline_s: busy.as_secs_f64(),
    })
}

/// Where a streamed point goes (`(phase, grid cell)`), `None` for a point the plan does
/// not have (ignored, as before streaming), or why it is not processed.
fn check_point(
    plan: &vinescan_protocol::plan::ScanPlan,
    first: &AcousticRecord,
    point: &StreamedPoint,
) -> Result<Option<(usize, usize)>, PointProblem> {
    let pi = point.phase_index as usize;
    let (Some(phase), Some(sp)) = (plan.phases.get(pi), plan.point(point.point_index)) else {
        return Ok(None);
    };
    let problem = |reason: String| PointProblem {
        phase: phase.name.clone(),
        point_index: sp.index,
        grid_x: sp.grid_x,
        grid_y: sp.grid_y,
        reason,
    };
    let want = plan.recordings_per_point as usize;
    if point.recordings.len() != want {
        return Err(problem(format!(
            "{} recordings, the plan has {want}",
            point.recordings.len()
        )));
    }
    let indices_ok = point
        .recordings
        .iter()
        .enumerate()
        .all(|(i, r)| r.recording_index as usize == i);
    if !indices_ok {
        return Err(problem("recording indices are not 0, 1, 2, …".into()));
    }
    if let Some(reason) = point.recordings.iter().find_map(|r| mismatch(first, r)) {
        return Err(problem(reason));
    }
    let (nx, ny) = (plan.nx as usize, plan.ny as usize);
    let gi = sp.grid_y as usize * nx + sp.grid_x as usize;
    if gi >= nx * ny {
        return Err(problem("grid cell outside the plan".into()));
    }
    Ok(Some((pi, gi)))
}

/// One worker: a processor of its own, jobs from the shared queue until it closes; the
/// outcomes and the time spent processing.
fn worker(
    cfg: &ProcessingConfig,
    first: &AcousticRecord,
    reference: Vec<f64>,
    jobs: &Mutex<mpsc::Receiver<Job>>,
) -> (Vec<Outcome>, Duration) {
    let fr = &first.frame;
    let mut processor = PointProcessor::new(
        cfg,
        fr.sample_rate_hz,
        fr.channel_count,
        fr.samples_per_channel,
        reference,
    )
    .map_err(|e| e.to_string());
    let mut out = Vec::new();
    let mut busy = Duration::ZERO;
    loop {
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(poisoned) => poisoned.into_inner().recv(),
        };
        let Ok(Job { phase, cell, point }) = job else {
            break;
        };
        let started = Instant::now();
        let refs: Vec<&[i16]> = point
            .recordings
            .iter()
            .map(|r| r.frame.samples.as_slice())
            .collect();
        let temperature_c = point
            .recordings
            .iter()
            .map(|r| r.temperature_c)
            .sum::<f64>()
            / point.recordings.len().max(1) as f64;
        let sig = PointSignals {
            sample_rate_hz: fr.sample_rate_hz,
            channel_count: fr.channel_count,
            samples_per_channel: fr.samples_per_channel,
            volts_per_count: fr.volts_per_count,
            temperature_c,
            recordings: &refs,
        };
        let result = match &mut processor {
            Ok(p) => p.process(&sig).map_err(|e| e.to_string()),
            Err(e) => Err(e.clone()),
        };
        busy += started.elapsed();
        let ctx = &point.context;
        out.push(Outcome {
            phase,
            cell,
            key: (point.phase_index, point.point_index),
            grid: (ctx.point.grid_x, ctx.point.grid_y),
            position_mm: (ctx.gantry_position.x_mm, ctx.gantry_position.y_mm),
            result,
        });
    }
    (out, busy)
}

/// A phase name made safe as a file name prefix (letters, digits, `-`, `_`).
fn file_prefix(phase: &str) -> String {
    let p: String = phase
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if p.is_empty() {
        "phase".into()
    } else {
        p
    }
}

/// Writes `bytes` to `dir/name` whole: to a temporary name first, then renamed.
fn write_whole(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, CliError> {
    let path = dir.join(name);
    let tmp = dir.join(format!(".{name}.part"));
    let failed = |what: &str, e: std::io::Error| {
        let _ = std::fs::remove_file(&tmp);
        CliError::Input(format!("{}: cannot {what}: {e}", path.display()))
    };
    std::fs::write(&tmp, bytes).map_err(|e| failed("write", e))?;
    std::fs::rename(&tmp, &path).map_err(|e| failed("rename into place", e))?;
    Ok(path)
}

/// Writes the PLY files of every phase into `dir` (see the module docs); their paths.
pub fn write_ply(
    dir: &Path,
    volume: &ScanVolume,
    cfg: &ProcessingConfig,
) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    let level = volume.occupancy(cfg).level;
    for (pi, phase) in volume.phases.iter().enumerate() {
        let prefix = file_prefix(&phase.name);
        let voxels = occupied_voxels(volume, pi, cfg);
        let what = format!(
            "vinescan phase {}: occupied voxels ({} mode)",
            phase.name,
            cfg.mode.name()
        );
        let bytes = crate::volume_ply::voxels_ply(&voxels, volume.max_mean(), &what);
        out.push(write_whole(dir, &format!("{prefix}_voxels.ply"), &bytes)?);
        for (field, suffix, label) in [
            (IsoField::Mean, "isosurface", "mean RMS"),
            (
                IsoField::Filtered,
                "isosurface_filtered",
                "mean RMS without moving voxels",
            ),
        ] {
            let mesh = phase_isosurface(volume, pi, cfg, field, None);
            let what = format!(
                "vinescan phase {}: isosurface of the {label} at {level:e} V ({} mode)",
                phase.name,
                cfg.mode.name()
            );
            let bytes = crate::volume_ply::mesh_ply(&mesh, &what);
            out.push(write_whole(dir, &format!("{prefix}_{suffix}.ply"), &bytes)?);
        }
    }
    Ok(out)
}

/// Writes the PNG depth slices of every phase into `dir`; their paths.
pub fn write_png(
    dir: &Path,
    volume: &ScanVolume,
    cfg: &ProcessingConfig,
) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for (pi, phase) in volume.phases.iter().enumerate() {
        let figures = crate::figures::phase_figures(volume, pi, cfg, &file_prefix(&phase.name))
            .map_err(|e| CliError::Other(anyhow::anyhow!("phase {}: {e}", phase.name)))?;
        for f in figures {
            out.push(write_whole(dir, &f.name, &f.png)?);
        }
    }
    Ok(out)
}

impl ProcessReport {
    /// The report as printed by `--json`.
    pub fn to_json(
        &self,
        path: &Path,
        scan_id: &str,
        cfg: &ProcessingConfig,
        elapsed_s: f64,
    ) -> serde_json::Value {
        let v = &self.volume;
        let volumes = crate::volume_report::volumes_ml(v, cfg);
        serde_json::json!({
            "ok": self.problems.is_empty(),
            "file": path.display().to_string(),
            "scan_id": scan_id,
            "mode": cfg.mode.name(),
            "parameters": cfg,
            "grid": {
                "nx": v.nx,
                "ny": v.ny,
                "depth_bins": v.depths_mm.len(),
                "step_x_mm": v.step_x_mm,
                "step_y_mm": v.step_y_mm,
                "bin_mm": v.bin_mm,
                "depth_first_mm": v.depths_mm.first(),
                "depth_last_mm": v.depths_mm.last(),
                "voxel_ml": v.voxel_ml(),
                "phases": v.phases.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
            },
            "max_mean_rms_v": v.max_mean(),
            "occupancy_threshold_rms_v": cfg.occupancy_threshold * v.max_mean(),
            "points_processed": self.processed,
            "problems": self.problems,
            "volumes_ml": volumes,
            "pipeline_s": self.pipeline_s,
            "elapsed_s": elapsed_s,
        })
    }
}

fn print_text(r: &serde_json::Value) {
    println!(
        "{}: {} mode, {} × {} points × {} depth bins of {} mm ({} mL voxels), {} points processed in {:.3} s ({:.3} s total)",
        r["file"].as_str().unwrap_or(""),
        r["mode"].as_str().unwrap_or(""),
        r["grid"]["nx"],
        r["grid"]["ny"],
        r["grid"]["depth_bins"],
        r["grid"]["bin_mm"],
        r["grid"]["voxel_ml"],
        r["points_processed"],
        r["pipeline_s"].as_f64().unwrap_or(0.0),
        r["elapsed_s"].as_f64().unwrap_or(0.0),
    );
    if let Some(phases) = r["volumes_ml"].as_object() {
        for (phase, regions) in phases {
            if let Some(regions) = regions.as_object() {
                for (region, v) in regions {
                    println!(
                        "  {phase:>10} {region:>10}: mean {:>8.0} mL, variance filtered {:>8.0} mL",
                        v["mean"].as_f64().unwrap_or(0.0),
                        v["variance_filtered"].as_f64().unwrap_or(0.0)
                    );
                }
            }
        }
    }
    if let Some(problems) = r["problems"].as_array() {
        for p in problems {
            println!(
                "  not processed: phase {} point {} (grid {}, {}): {}",
                p["phase"].as_str().unwrap_or(""),
                p["point_index"],
                p["grid_x"],
                p["grid_y"],
                p["reason"].as_str().unwrap_or("")
            );
        }
    }
}
