//! JSON renderings of status and summaries, for `control/status`, `vinescan ctl` and
//! `scan --json`.

use serde::Serialize;
use serde_json::{json, Value};
use std::path::PathBuf;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};

/// The stable lowercase name of a scan state (`running`, `suspended`, ...).
pub fn state_name(state: i32) -> &'static str {
    match ScanState::try_from(state).unwrap_or(ScanState::Unspecified) {
        ScanState::Unspecified => "unspecified",
        ScanState::Idle => "idle",
        ScanState::Starting => "starting",
        ScanState::Running => "running",
        ScanState::Paused => "paused",
        ScanState::Suspended => "suspended",
        ScanState::Finished => "finished",
        ScanState::Aborted => "aborted",
        ScanState::Failed => "failed",
    }
}

/// Whether a scan in `state` has ended (finished, aborted or failed).
pub fn is_terminal(state: i32) -> bool {
    matches!(
        ScanState::try_from(state),
        Ok(ScanState::Finished | ScanState::Aborted | ScanState::Failed)
    )
}

/// A status as JSON.
pub fn status(s: &ScanStatus) -> Value {
    let ctx = s.context.as_ref().map(|c| {
        json!({
            "phase": c.phase,
            "phase_index": c.phase_index,
            "point_index": c.point_index,
            "grid_x": c.grid_x,
            "grid_y": c.grid_y,
        })
    });
    json!({
        "scan_id": s.scan_id,
        "state": state_name(s.state),
        "points_done": s.points_done,
        "points_total": s.points_total,
        "recordings_done": s.recordings_done,
        "recordings_total": s.recordings_total,
        "depth_frames_done": s.depth_frames_done,
        "recordings_per_s": s.recordings_per_s,
        "eta_s": s.eta_s,
        "live_dropped": s.live_dropped,
        "message": s.message,
        "fault_kind": s.fault_kind,
        "fault_device": s.fault_device,
        "context": ctx,
        "points_flagged": s.points_flagged,
        "recordings_recaptured": s.recordings_recaptured,
        "points_processed": s.points_processed,
        "points_processing_failed": s.points_processing_failed,
        "volumes": s.volumes.iter().map(|v| json!({
            "phase": v.phase,
            "region": v.region,
            "mean_ml": v.mean_ml,
            "variance_filtered_ml": v.variance_filtered_ml,
            "points": v.points,
        })).collect::<Vec<_>>(),
    })
}

/// What `vinescan scan --json` prints: exactly these keys.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ScanSummaryJson {
    /// Path of the MCAP file.
    pub mcap: PathBuf,
    /// Points completed.
    pub points: u64,
    /// Acoustic recordings recorded.
    pub recordings: u64,
    /// Depth frames recorded.
    pub depth_frames: u64,
    /// Wall time, s.
    pub duration_s: f64,
    /// Live messages dropped.
    pub live_dropped: u64,
    /// Points with a recorded acoustic recording that failed a quality gate.
    pub points_flagged: u64,
    /// Acoustic recordings discarded for failing a gate and taken again.
    pub recordings_recaptured: u64,
    /// The acoustic volumes of the live processing (`{"<phase>": {"<region>": {"mean":
    /// mL, "variance_filtered": mL, …}}}`), null when the scan was not processed live.
    pub volumes_ml: Option<Value>,
    /// The live processing: mode, points processed, problems, time per point; null when
    /// the scan was not processed live.
    pub processing: Option<Value>,
    /// The live berry search (`frames_searched`, `frames_dropped`, `berries_found`), null
    /// when it did not run.
    pub berries: Option<Value>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_has_exactly_the_documented_keys() {
        let v = serde_json::to_value(ScanSummaryJson {
            mcap: "a.mcap".into(),
            points: 1,
            recordings: 2,
            depth_frames: 3,
            duration_s: 0.5,
            live_dropped: 0,
            points_flagged: 0,
            recordings_recaptured: 0,
            volumes_ml: None,
            processing: None,
            berries: None,
        })
        .unwrap();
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
    }

    #[test]
    fn only_ended_states_are_terminal() {
        assert!(is_terminal(ScanState::Aborted as i32));
        assert!(!is_terminal(ScanState::Suspended as i32));
    }

    #[test]
    fn state_names_are_lowercase_words() {
        assert_eq!(state_name(ScanState::Suspended as i32), "suspended");
        assert_eq!(state_name(99), "unspecified");
    }
}
