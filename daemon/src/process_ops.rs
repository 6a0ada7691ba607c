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

use crate::cli::{CliError, ProcessArgs};
use std::process::ExitCode;
use std::time::Instant;
use vinescan_processing::{
    transmit_reference, PointProcessor, PointProfile, PointSignals, PointVoxels, ScanVolume,
};
use vinescan_protocol::config::{ProcessingConfig, ProcessingMode};
use vinescan_protocol::decode::AcousticRecord;
use vinescan_recording::{PointRecord, ScanFile};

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
    let started = Instant::now();
    let file = ScanFile::open(&args.file).map_err(|e| CliError::Input(e.to_string()))?;
    let report = process_file(&file, &cfg, args.threads)?;
    let elapsed = started.elapsed().as_secs_f64();
    let complete = report.problems.is_empty();
    let json = report.to_json(&file, &cfg, elapsed);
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
    /// Seconds spent in the pipeline (excluding reading the file).
    pub pipeline_s: f64,
}

/// Why a recording does not fit the scan's first one, if it does not.
fn mismatch(first: &AcousticRecord, r: &AcousticRecord) -> Option<String> {
    let (a, b) = (&first.frame, &r.frame);
    if b.samples.len() != b.channel_count * b.samples_per_channel {
        return Some(format!(
            "recording {}: {} samples for {} × {}",
            r.recording_index,
            b.samples.len(),
            b.channel_count,
            b.samples_per_channel
        ));
    }
    if (a.channel_count, a.samples_per_channel) != (b.channel_count, b.samples_per_channel) {
        return Some(format!(
            "recording {}: {} channels × {} samples, the scan's first has {} × {}",
            r.recording_index,
            b.channel_count,
            b.samples_per_channel,
            a.channel_count,
            a.samples_per_channel
        ));
    }
    if a.sample_rate_hz.to_bits() != b.sample_rate_hz.to_bits() {
        return Some(format!(
            "recording {}: {} Hz, the scan's first {} Hz",
            r.recording_index, b.sample_rate_hz, a.sample_rate_hz
        ));
    }
    if a.volts_per_count.to_bits() != b.volts_per_count.to_bits() {
        return Some(format!(
            "recording {}: {} V per count, the scan's first {}",
            r.recording_index, b.volts_per_count, a.volts_per_count
        ));
    }
    if first.waveform != r.waveform {
        return Some(format!(
            "recording {}: another transmit waveform than the scan's first",
            r.recording_index
        ));
    }
    None
}

/// Processes every point of `file`'s plan with `cfg` on `threads` workers.
pub fn process_file(
    file: &ScanFile,
    cfg: &ProcessingConfig,
    threads: usize,
) -> Result<ProcessReport, CliError> {
    cfg.validate()
        .map_err(|e| CliError::Input(format!("processing config: {e}")))?;
    let plan = file
        .plan()
        .ok_or_else(|| CliError::Input("the file has no scan plan metadata".into()))?;
    let names: Vec<String> = plan.phases.iter().map(|p| p.name.clone()).collect();
    let (nx, ny) = (plan.nx as usize, plan.ny as usize);
    let mut volume = ScanVolume::new(nx, ny, plan.step_x_mm, plan.step_y_mm, cfg, &names);
    let mut problems = Vec::new();
    let first = file.points().iter().find_map(|p| p.recordings.first());
    let mut jobs: Vec<(usize, usize, &PointRecord)> = Vec::new();
    for (pi, phase) in plan.phases.iter().enumerate() {
        for sp in plan.points() {
            let problem = |reason: String| PointProblem {
                phase: phase.name.clone(),
                point_index: sp.index,
                grid_x: sp.grid_x,
                grid_y: sp.grid_y,
                reason,
            };
            let Some(rec) = file.point(pi as u32, sp.index) else {
                problems.push(problem("no recordings: the point is missing".into()));
                continue;
            };
            let want = plan.recordings_per_point as usize;
            if rec.recordings.len() != want {
                problems.push(problem(format!(
                    "{} recordings, the plan has {want}",
                    rec.recordings.len()
                )));
                continue;
            }
            let indices_ok = rec
                .recordings
                .iter()
                .enumerate()
                .all(|(i, r)| r.recording_index as usize == i);
            if !indices_ok {
                problems.push(problem("recording indices are not 0, 1, 2, …".into()));
                continue;
            }
            if let Some(reason) =
                first.and_then(|f| rec.recordings.iter().find_map(|r| mismatch(f, r)))
            {
                problems.push(problem(reason));
                continue;
            }
            let gi = sp.grid_y as usize * nx + sp.grid_x as usize;
            if gi >= nx * ny {
                problems.push(problem("grid cell outside the plan".into()));
                continue;
            }
            jobs.push((pi, gi, rec));
        }
    }
    let started = Instant::now();
    let mut processed = 0;
    if let (Some(first), false) = (first, jobs.is_empty()) {
        let fr = &first.frame;
        let reference = transmit_reference(&first.waveform, fr.sample_rate_hz, cfg.notch);
        let per = jobs.len().div_ceil(threads.max(1));
        let indexed: Vec<(usize, &PointRecord)> =
            jobs.iter().enumerate().map(|(j, job)| (j, job.2)).collect();
        let results: Vec<Vec<(usize, Result<PointProfile, String>)>> = std::thread::scope(|s| {
            let handles: Vec<_> = indexed
                .chunks(per.max(1))
                .map(|chunk| {
                    let reference = reference.clone();
                    s.spawn(move || process_chunk(cfg, first, reference, chunk))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        vec![(usize::MAX, Err("a processing worker panicked".to_string()))]
                    })
                })
                .collect()
        });
        for (j, result) in results.into_iter().flatten() {
            let Some(&(pi, gi, rec)) = jobs.get(j) else {
                return Err(CliError::Other(anyhow::anyhow!(
                    "a processing worker panicked"
                )));
            };
            match result {
                Ok(profile) => {
                    let pos = &rec.context.gantry_position;
                    volume.phases[pi].points[gi] = Some(PointVoxels {
                        x_mm: pos.x_mm,
                        y_mm: pos.y_mm,
                        profile,
                    });
                    processed += 1;
                }
                Err(reason) => problems.push(PointProblem {
                    phase: names.get(pi).cloned().unwrap_or_default(),
                    point_index: rec.point_index,
                    grid_x: rec.context.point.grid_x,
                    grid_y: rec.context.point.grid_y,
                    reason,
                }),
            }
        }
    }
    Ok(ProcessReport {
        volume,
        problems,
        processed,
        pipeline_s: started.elapsed().as_secs_f64(),
    })
}

/// One worker: a processor of its own, the points of `chunk` in turn.
fn process_chunk(
    cfg: &ProcessingConfig,
    first: &AcousticRecord,
    reference: Vec<f64>,
    chunk: &[(usize, &PointRecord)],
) -> Vec<(usize, Result<PointProfile, String>)> {
    let fr = &first.frame;
    let mut processor = match PointProcessor::new(
        cfg,
        fr.sample_rate_hz,
        fr.channel_count,
        fr.samples_per_channel,
        reference,
    ) {
        Ok(p) => p,
        Err(e) => {
            return chunk
                .iter()
                .map(|(j, _)| (*j, Err(e.to_string())))
                .collect()
        }
    };
    chunk
        .iter()
        .map(|(j, rec)| {
            let refs: Vec<&[i16]> = rec
                .recordings
                .iter()
                .map(|r| r.frame.samples.as_slice())
                .collect();
            let temperature_c = rec.recordings.iter().map(|r| r.temperature_c).sum::<f64>()
                / rec.recordings.len().max(1) as f64;
            let sig = PointSignals {
                sample_rate_hz: fr.sample_rate_hz,
                channel_count: fr.channel_count,
                samples_per_channel: fr.samples_per_channel,
                volts_per_count: fr.volts_per_count,
                temperature_c,
                recordings: &refs,
            };
            (*j, processor.process(&sig).map_err(|e| e.to_string()))
        })
        .collect()
}

impl ProcessReport {
    /// The report as printed by `--json`.
    pub fn to_json(
        &self,
        file: &ScanFile,
        cfg: &ProcessingConfig,
        elapsed_s: f64,
    ) -> serde_json::Value {
        let v = &self.volume;
        let volumes = crate::volume_report::volumes_ml(v, cfg);
        serde_json::json!({
            "ok": self.problems.is_empty(),
            "file": file.path().display().to_string(),
            "scan_id": file.scan_id(),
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
