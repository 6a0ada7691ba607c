//! One scan from start to a closed file: metadata and attachments, the engine, the
//! outcome, and the final rename.

use crate::config_file::LoadedConfig;
use crate::devices::Devices;
use crate::engine::{self, Controls, ScanJob};
use crate::live::LivePublisher;
use crate::live_berries::{BerriesSummary, BerrySink, DepthFeed};
use crate::live_volume::{ScanVolumes, VolumeProcessor};
use crate::processing_sink::{PointFeed, ProcessingSink};
use crate::recorder::Recorder;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;
use tokio::sync::watch;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};

/// How a scan ended, with its file.
#[derive(Debug, Clone)]
pub struct ScanOutcome {
    /// Scan id.
    pub scan_id: String,
    /// The MCAP file: final `.mcap` if it was closed, else the `.part` left behind.
    pub mcap: PathBuf,
    /// Whether the file was closed validly.
    pub file_complete: bool,
    /// Bytes in the file.
    pub bytes: u64,
    /// The engine's report.
    pub report: engine::ScanReport,
    /// The acoustic volumes of the live processing (`[processing] live`), if it ran.
    pub volumes: Option<ScanVolumes>,
    /// What the live berry search did (`[berries] live`), if it ran.
    pub berries: Option<BerriesSummary>,
}

impl ScanOutcome {
    /// Whether everything planned was recorded.
    pub fn finished(&self) -> bool {
        self.report.state == ScanState::Finished && self.file_complete
    }
}

/// Records a scan: writes metadata, runs the engine, writes the outcome, closes the file.
#[allow(clippy::too_many_arguments)]
pub async fn record(
    devices: &mut Devices,
    job: &ScanJob,
    resumes: Option<&str>,
    loaded: &LoadedConfig,
    recorder: Recorder,
    live: Option<&LivePublisher>,
    foxglove: Option<&crate::foxglove_ws::FoxgloveServer>,
    controls: &mut Controls,
    status: &watch::Sender<ScanStatus>,
) -> ScanOutcome {
    let part = recorder.part_path().to_owned();
    let started = devices.clock.now();
    let header = match write_header(devices, job, resumes, loaded, &recorder, started).await {
        // The header is the first thing a write error keeps.
        Ok(()) => recorder.checkpoint_point().await,
        Err(e) => Err(e),
    };
    let mut live_paths: Vec<&dyn crate::sinks::LiveSink> = Vec::new();
    if let Some(l) = live {
        live_paths.push(l);
    }
    if let Some(f) = foxglove {
        live_paths.push(f);
    }
    let processing = &loaded.config.processing;
    let sink = if processing.live {
        let processor =
            VolumeProcessor::new(processing, &job.plan, engine::waveform_of(&job.acquisition));
        match ProcessingSink::start(processor, processing.live_queue_points) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!("live processing not started: {e}");
                None
            }
        }
    } else {
        None
    };
    let berries = if loaded.config.berries.live && devices.camera.is_some() {
        match BerrySink::start(&loaded.config.berries) {
            Ok(b) => Some(b),
            Err(e) => {
                tracing::warn!("live berry search not started: {e}");
                None
            }
        }
    } else {
        None
    };
    let report = match header {
        Ok(()) => {
            engine::run(
                devices,
                job,
                crate::sinks::Sinks {
                    recorder: &recorder,
                    live: live_paths.clone(),
                    processing: sink.as_ref().map(|s| s as &dyn PointFeed),
                    depth: berries.as_ref().map(|b| b as &dyn DepthFeed),
                },
                controls,
                status,
            )
            .await
        }
        Err(e) => engine::ScanReport {
            state: ScanState::Failed,
            points_done: 0,
            recordings: 0,
            depth_frames: 0,
            live_dropped: 0,
            points_flagged: 0,
            recordings_recaptured: 0,
            wall: Duration::ZERO,
            message: format!("recording the scan header failed: {e}"),
        },
    };
    let mut report = report;
    let sinks = crate::sinks::Sinks {
        recorder: &recorder,
        live: live_paths,
        processing: None,
        depth: None,
    };
    // What the live paths drop from here on (the processing's last messages) counts too.
    let dropped_before = sinks.live_dropped();
    let berries = match berries {
        Some(b) => {
            let (messages, summary) = b.finish().await;
            let messages = crate::sinks::logged_at(messages, devices.clock.now());
            if let Err(e) = sinks.emit_encoded(&messages).await {
                report.state = ScanState::Failed;
                report.message = format!("{}; recording the berries failed: {e}", report.message);
            }
            Some(summary)
        }
        None => None,
    };
    let volumes = match sink {
        Some(sink) => match finish_volumes(sink, &sinks, loaded, job, devices, status).await {
            Ok(v) => Some(v),
            Err(e) => {
                report.state = ScanState::Failed;
                report.message = format!(
                    "{}; recording the acoustic volumes failed: {e}",
                    report.message
                );
                None
            }
        },
        None => None,
    };
    report.live_dropped += sinks.live_dropped().saturating_sub(dropped_before);
    let outcome = BTreeMap::from([
        (
            "state".to_string(),
            crate::status_json::state_name(report.state as i32).to_string(),
        ),
        ("points_done".to_string(), report.points_done.to_string()),
        ("recordings".to_string(), report.recordings.to_string()),
        ("depth_frames".to_string(), report.depth_frames.to_string()),
        ("live_dropped".to_string(), report.live_dropped.to_string()),
        ("message".to_string(), report.message.clone()),
        ("ended_at".to_string(), devices.clock.now().to_rfc3339()),
    ]);
    let closed = match recorder.metadata("scan_outcome", outcome).await {
        Ok(()) => recorder.finish().await,
        Err(e) => Err(e),
    };
    if let Some(l) = live {
        l.drain(Duration::from_secs(2)).await;
    }
    match closed {
        Ok(summary) => ScanOutcome {
            scan_id: job.scan_id.clone(),
            mcap: summary.path,
            file_complete: true,
            bytes: summary.bytes,
            report,
            volumes,
            berries,
        },
        Err(crate::recorder::RecorderError::Write {
            closed: Some(path), ..
        }) => {
            // A write error closed the file validly at its last complete point; the
            // report already says so and counts what it holds.
            report.state = ScanState::Failed;
            let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            ScanOutcome {
                scan_id: job.scan_id.clone(),
                mcap: path,
                file_complete: true,
                bytes,
                report,
                volumes,
                berries,
            }
        }
        Err(e) => {
            report.state = ScanState::Failed;
            report.message = format!("{}; closing the recording failed: {e}", report.message);
            let bytes = std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0);
            ScanOutcome {
                scan_id: job.scan_id.clone(),
                mcap: part,
                file_complete: false,
                bytes,
                report,
                volumes,
                berries,
            }
        }
    }
}

/// Waits for the live processing to finish the queued points, then records what it
/// left, the final volume (scene and `acoustic_volumes` metadata) and a status with the
/// final volumes.
async fn finish_volumes(
    sink: ProcessingSink<crate::live_volume::LivePoint>,
    sinks: &crate::sinks::Sinks<'_>,
    loaded: &LoadedConfig,
    job: &ScanJob,
    devices: &Devices,
    status: &watch::Sender<ScanStatus>,
) -> Result<ScanVolumes, crate::recorder::RecorderError> {
    let finished = sink.finish().await;
    let messages = crate::sinks::logged_at(finished.messages, devices.clock.now());
    sinks.emit_encoded(&messages).await?;
    let volumes =
        ScanVolumes::from_outcomes(&loaded.config.processing, &job.plan, &finished.outcomes);
    let at = devices.clock.now();
    sinks.emit_encoded(&[volumes.scene(at)]).await?;
    sinks
        .recorder
        .metadata(
            "acoustic_volumes",
            BTreeMap::from([
                ("volumes_ml".to_string(), volumes.volumes_ml().to_string()),
                ("processing".to_string(), volumes.summary().to_string()),
                (
                    "parameters".to_string(),
                    serde_json::to_string(&volumes.cfg).unwrap_or_default(),
                ),
            ]),
        )
        .await?;
    let mut final_status = status.borrow().clone();
    final_status.timestamp = Some(at.to_proto());
    final_status.volumes = crate::live_volume::estimates_of(&volumes);
    final_status.points_processed = u32::try_from(volumes.processed).unwrap_or(u32::MAX);
    final_status.points_processing_failed =
        u32::try_from(volumes.problems.len()).unwrap_or(u32::MAX);
    status.send_replace(final_status.clone());
    sinks
        .emit(crate::sinks::Capture::Status {
            at,
            status: &final_status,
        })
        .await?;
    Ok(volumes)
}

async fn write_header(
    devices: &Devices,
    job: &ScanJob,
    resumes: Option<&str>,
    loaded: &LoadedConfig,
    recorder: &Recorder,
    started: vinescan_protocol::time::Timestamp,
) -> Result<(), crate::recorder::RecorderError> {
    let plan_json = serde_json::to_string_pretty(&job.plan).unwrap_or_default();
    let mut vinescan = BTreeMap::from([
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("scan_id".to_string(), job.scan_id.clone()),
        ("rig".to_string(), loaded.config.rig.name.clone()),
        ("started_at".to_string(), started.to_rfc3339()),
        ("config_path".to_string(), loaded.path.display().to_string()),
        ("schema_package".to_string(), "vinescan.v1".to_string()),
    ]);
    // A resumed scan's part: its number and the file it continues (recording/src/set.rs).
    if let (Some(r), Some(prev)) = (&job.resume, resumes) {
        vinescan.insert(
            vinescan_recording::set::PART_KEY.to_string(),
            r.part.to_string(),
        );
        vinescan.insert(
            vinescan_recording::set::RESUMES_KEY.to_string(),
            prev.to_string(),
        );
    }
    recorder.metadata("vinescan", vinescan).await?;
    recorder
        .metadata(
            "scan_plan",
            BTreeMap::from([
                ("json".to_string(), plan_json.clone()),
                (
                    "points_per_phase".to_string(),
                    job.plan.points_per_phase().to_string(),
                ),
                (
                    "phases".to_string(),
                    job.plan
                        .phases
                        .iter()
                        .map(|p| p.name.as_str())
                        .collect::<Vec<_>>()
                        .join(","),
                ),
                (
                    "recordings_per_point".to_string(),
                    job.plan.recordings_per_point.to_string(),
                ),
                (
                    "depth_frames_per_point".to_string(),
                    job.plan.depth_frames_per_point.to_string(),
                ),
            ]),
        )
        .await?;
    let devices_meta: BTreeMap<String, String> = devices
        .infos()
        .into_iter()
        .map(|i| {
            (
                i.role.clone(),
                serde_json::to_string(&i).unwrap_or_default(),
            )
        })
        .collect();
    recorder.metadata("devices", devices_meta).await?;
    recorder
        .attach(
            "config.toml",
            "application/toml",
            started,
            loaded.recorded_text().into_bytes(),
        )
        .await?;
    recorder
        .attach(
            "scan_plan.json",
            "application/json",
            started,
            plan_json.into_bytes(),
        )
        .await?;
    Ok(())
}
