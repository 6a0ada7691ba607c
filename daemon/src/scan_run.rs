//! One scan from start to a closed file: metadata and attachments, the engine, the
//! outcome, and the final rename.

use crate::config_file::LoadedConfig;
use crate::devices::Devices;
use crate::engine::{self, Controls, ScanJob};
use crate::live::LivePublisher;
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
    loaded: &LoadedConfig,
    recorder: Recorder,
    live: Option<&LivePublisher>,
    foxglove: Option<&crate::foxglove_ws::FoxgloveServer>,
    controls: &mut Controls,
    status: &watch::Sender<ScanStatus>,
) -> ScanOutcome {
    let part = recorder.part_path().to_owned();
    let started = devices.clock.now();
    let header = write_header(devices, job, loaded, &recorder, started).await;
    let report = match header {
        Ok(()) => {
            engine::run(
                devices,
                job,
                crate::sinks::Sinks {
                    recorder: &recorder,
                    live: {
                        let mut v: Vec<&dyn crate::sinks::LiveSink> = Vec::new();
                        if let Some(l) = live {
                            v.push(l);
                        }
                        if let Some(f) = foxglove {
                            v.push(f);
                        }
                        v
                    },
                    // Live per-point processing (the acoustic volumes) plugs in here.
                    processing: None,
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
            wall: Duration::ZERO,
            message: format!("recording the scan header failed: {e}"),
        },
    };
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
    let mut report = report;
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
        },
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
            }
        }
    }
}

async fn write_header(
    devices: &Devices,
    job: &ScanJob,
    loaded: &LoadedConfig,
    recorder: &Recorder,
    started: vinescan_protocol::time::Timestamp,
) -> Result<(), crate::recorder::RecorderError> {
    let plan_json = serde_json::to_string_pretty(&job.plan).unwrap_or_default();
    recorder
        .metadata(
            "vinescan",
            BTreeMap::from([
                ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                ("scan_id".to_string(), job.scan_id.clone()),
                ("rig".to_string(), loaded.config.rig.name.clone()),
                ("started_at".to_string(), started.to_rfc3339()),
                ("config_path".to_string(), loaded.path.display().to_string()),
                ("schema_package".to_string(), "vinescan.v1".to_string()),
            ]),
        )
        .await?;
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
            loaded.text.clone().into_bytes(),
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
