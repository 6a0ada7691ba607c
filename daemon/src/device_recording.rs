//! A recording made by one device alone (`vinescan daq acquire --out`, `vinescan camera
//! capture --out`): the scan's file layout and header (metadata `vinescan`, `devices`,
//! `scan_outcome`, the config attached) around captures encoded as a scan encodes them.
//! The gantry is not read: every capture sits at the rig origin, and the metadata says
//! so.

use crate::config_file::LoadedConfig;
use crate::recorder::{Recorder, RecorderError};
use crate::sinks::{Capture, Sinks};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use vinescan_drivers::DeviceInfo;
use vinescan_protocol::capture::Position;
use vinescan_protocol::convert::CaptureContext;
use vinescan_protocol::plan::ScanPoint;
use vinescan_protocol::time::Timestamp;

/// An open one-device recording.
pub struct DeviceRecording {
    recorder: Recorder,
    id: String,
}

fn entry(k: &str, v: impl Into<String>) -> (String, String) {
    (k.to_string(), v.into())
}

impl DeviceRecording {
    /// Creates `path` (which must end in `.mcap`; written as `.mcap.part` until
    /// [`DeviceRecording::finish`]) and writes the header: `made_by` says what made it.
    pub async fn create(
        path: &Path,
        loaded: &LoadedConfig,
        started: Timestamp,
        made_by: &str,
        devices: &[DeviceInfo],
    ) -> Result<Self, String> {
        let file = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| format!("--out {}: not a file name", path.display()))?;
        let Some(id) = file.strip_suffix(".mcap").filter(|s| !s.is_empty()) else {
            return Err(format!(
                "--out {}: the file name must end in .mcap",
                path.display()
            ));
        };
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let recorder =
            Recorder::create(&dir, id, &loaded.config.recording).map_err(|e| e.to_string())?;
        let header = async {
            recorder
                .metadata(
                    "vinescan",
                    BTreeMap::from([
                        entry("version", env!("CARGO_PKG_VERSION")),
                        entry("scan_id", id),
                        entry("rig", loaded.config.rig.name.clone()),
                        entry("started_at", started.to_rfc3339()),
                        entry("config_path", loaded.path.display().to_string()),
                        entry("schema_package", "vinescan.v1"),
                        entry(
                            "made_by",
                            format!("{made_by}; the gantry was not read (position = rig origin)"),
                        ),
                    ]),
                )
                .await?;
            recorder
                .metadata(
                    "devices",
                    devices
                        .iter()
                        .map(|i| entry(&i.role, serde_json::to_string(i).unwrap_or_default()))
                        .collect(),
                )
                .await?;
            recorder
                .attach(
                    "config.toml",
                    "application/toml",
                    started,
                    loaded.recorded_text().into_bytes(),
                )
                .await
        };
        header.await.map_err(|e| e.to_string())?;
        Ok(Self {
            recorder,
            id: id.to_owned(),
        })
    }

    /// The context of every capture: phase `phase`, point 0 at the rig origin.
    pub fn context(&self, phase: &str) -> CaptureContext {
        CaptureContext {
            scan_id: self.id.clone(),
            phase: phase.into(),
            phase_index: 0,
            point: ScanPoint {
                index: 0,
                grid_x: 0,
                grid_y: 0,
                position: Position::new(0.0, 0.0),
            },
            gantry_position: Position::new(0.0, 0.0),
        }
    }

    /// Records one capture, encoded as a scan encodes it.
    pub async fn emit(&self, capture: Capture<'_>) -> Result<(), RecorderError> {
        Sinks {
            recorder: &self.recorder,
            live: Vec::new(),
            processing: None,
            depth: None,
        }
        .emit(capture)
        .await
    }

    /// Writes `scan_outcome` (`finished`, with `counts` such as `recordings = 1`) and
    /// closes the file under its final name.
    pub async fn finish(
        self,
        ended_at: Timestamp,
        counts: &[(&str, u64)],
        message: &str,
    ) -> Result<PathBuf, String> {
        let mut outcome = BTreeMap::from([
            entry("state", "finished"),
            entry("points_done", "1"),
            entry("recordings", "0"),
            entry("depth_frames", "0"),
            entry("live_dropped", "0"),
            entry("message", message),
            entry("ended_at", ended_at.to_rfc3339()),
        ]);
        for (k, n) in counts {
            outcome.insert((*k).to_string(), n.to_string());
        }
        self.recorder
            .metadata("scan_outcome", outcome)
            .await
            .map_err(|e| e.to_string())?;
        self.recorder
            .finish()
            .await
            .map(|s| s.path)
            .map_err(|e| e.to_string())
    }
}
