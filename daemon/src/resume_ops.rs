//! `vinescan scan --resume FILE`: continue an interrupted scan from its first
//! incomplete point, into a new part of the same scan.
//!
//! FILE is a closed recording (a scan aborted, failed or interrupted) or one that
//! `vinescan recover` rebuilt; a crash's `.mcap.part` is refused with the command that
//! recovers it. FILE and the parts it resumes (found next to it by the `resumes`
//! metadata) are read as one [`ScanSet`]: its complete points (end mark and every
//! recording and frame of the plan) are skipped, every other point is scanned again from
//! the start, into `<scan_id>.part<N>.mcap` (next to FILE unless `--out` says otherwise)
//! with the same scan id and plan and `part = N`, `resumes = <FILE's name>` in its
//! `vinescan` metadata.
//!
//! The plan comes from the file; plan flags are refused. The current config must agree
//! with the one the scan was recorded with in what shapes the data: the rig name, the
//! whole `[acquisition]` table, the camera mount, and each device's role and driver
//! kind; every difference is named. The plan must still lie inside the current soft
//! limits. The gantry homes first when `devices.gantry.home_before_scan` says so (the
//! default), and every move goes through the daemon's soft limits as in any scan.

use crate::cli::CliError;
use crate::config_file::LoadedConfig;
use crate::engine::ResumeFrom;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use vinescan_protocol::capture::DeviceInfo;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::plan::ScanPlan;
use vinescan_recording::{ScanSet, DEVICES_METADATA};

/// A scan to resume, checked against the config.
#[derive(Debug, Clone)]
pub struct Resume {
    /// The scan id (kept).
    pub scan_id: String,
    /// The plan (from the file).
    pub plan: ScanPlan,
    /// What the engine skips.
    pub from: ResumeFrom,
    /// The file name of the part resumed.
    pub resumes: String,
    /// The new part's file stem: `<scan_id>.part<N>`.
    pub stem: String,
    /// Role → driver kind of the devices the scan was recorded with.
    pub devices: BTreeMap<String, String>,
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(e.to_string())
}

/// Reads `file` and the parts it resumes, and checks that the scan can be resumed with
/// `loaded` into `out` (see the module docs).
pub fn prepare(
    file: &Path,
    loaded: &LoadedConfig,
    overrides: &PlanOverrides,
    out: &Path,
) -> Result<Resume, CliError> {
    if !overrides.is_empty() {
        return Err(CliError::Input(
            "--resume takes the plan from the recording; drop the plan flags (--width-mm, \
             --recordings, ...)"
                .into(),
        ));
    }
    let shown = file.display();
    if !file.exists() {
        return Err(CliError::Input(format!("--resume {shown}: no such file")));
    }
    let mut set = ScanSet::chain(file).map_err(|e| input(format!("--resume: {e}")))?;
    let scan_id = set.scan_id().to_owned();
    let plan = set.plan().clone();
    let names: Vec<String> = set.parts().iter().map(|p| p.file_name()).collect();
    if set.is_scan_complete() {
        return Err(CliError::Input(format!(
            "--resume {shown}: scan `{scan_id}` is complete: all {} points of its plan are \
             complete in {}; nothing to resume",
            plan.total_points(),
            names.join(", ")
        )));
    }
    let part = set.next_part();
    let stem = format!("{scan_id}.part{part}");
    for name in [format!("{stem}.mcap"), format!("{stem}.mcap.part")] {
        let there = out.join(&name);
        if there.exists() {
            return Err(CliError::Input(format!(
                "--resume {shown}: scan `{scan_id}` was already resumed from it as {}; \
                 resume that file instead",
                there.display()
            )));
        }
    }
    let last = set.parts_mut().len() - 1;
    let stream = set.parts_mut()[last].stream();
    let devices = recorded_devices(stream.metadata(DEVICES_METADATA));
    let rig = stream
        .metadata(vinescan_recording::VINESCAN_METADATA)
        .and_then(|m| m.get("rig").cloned())
        .unwrap_or_default();
    let text = stream
        .attachment("config.toml")
        .map_err(input)?
        .ok_or_else(|| {
            CliError::Input(format!(
                "--resume {shown}: the recording has no `config.toml` attachment to check \
                 the config against"
            ))
        })?;
    let text = String::from_utf8(text).map_err(|_| {
        CliError::Input(format!(
            "--resume {shown}: its `config.toml` attachment is not UTF-8"
        ))
    })?;
    let recorded_at = PathBuf::from(format!("{shown} (its config.toml)"));
    let recorded = vinescan_protocol::config::file::parse(&recorded_at, &text)
        .map_err(|e| input(format!("--resume: {e}")))?;
    let mut diffs = Vec::new();
    let cfg = &loaded.config;
    if rig != cfg.rig.name {
        diffs.push(format!(
            "rig.name: `{rig}` in the recording, `{}` now",
            cfg.rig.name
        ));
    }
    diffs.extend(table_diffs(
        "acquisition",
        &serde_json::to_value(&recorded.acquisition).unwrap_or_default(),
        &serde_json::to_value(&cfg.acquisition).unwrap_or_default(),
    ));
    if recorded.devices.camera.mount_mm != cfg.devices.camera.mount_mm {
        diffs.push(format!(
            "devices.camera.mount_mm: {:?} in the recording, {:?} now",
            recorded.devices.camera.mount_mm, cfg.devices.camera.mount_mm
        ));
    }
    if !diffs.is_empty() {
        return Err(CliError::Input(format!(
            "--resume {shown}: {} differs from the scan's recorded config in what shapes \
             the data: {}",
            loaded.path.display(),
            diffs.join("; ")
        )));
    }
    if let Some(p) = plan.first_outside(&cfg.devices.gantry.envelope) {
        return Err(CliError::Input(format!(
            "--resume {shown}: grid point {} at {} lies outside {}'s soft limits \
             (devices.gantry.envelope)",
            p.index + 1,
            p.position,
            loaded.path.display()
        )));
    }
    let complete = set.complete_points();
    let recordings_before = complete.len() as u64 * u64::from(plan.recordings_per_point);
    Ok(Resume {
        from: ResumeFrom {
            part,
            skip: complete.keys().copied().collect(),
            recordings_before,
        },
        resumes: names.last().cloned().unwrap_or_default(),
        scan_id,
        plan,
        stem,
        devices,
    })
}

/// Role → kind from a `devices` metadata record (one JSON `DeviceInfo` per role).
fn recorded_devices(m: Option<&BTreeMap<String, String>>) -> BTreeMap<String, String> {
    m.into_iter()
        .flatten()
        .map(|(role, json)| {
            let kind = serde_json::from_str::<DeviceInfo>(json)
                .map(|i| i.kind)
                .unwrap_or_else(|_| "(unreadable)".into());
            (role.clone(), kind)
        })
        .collect()
}

/// The devices' differences from the recorded ones (role present or not, driver kind).
pub fn device_diffs(recorded: &BTreeMap<String, String>, now: &[DeviceInfo]) -> Vec<String> {
    let now: BTreeMap<&str, &str> = now
        .iter()
        .map(|i| (i.role.as_str(), i.kind.as_str()))
        .collect();
    let mut out = Vec::new();
    for (role, kind) in recorded {
        match now.get(role.as_str()) {
            None => out.push(format!(
                "devices.{role}: a `{kind}` in the recording, none now"
            )),
            Some(k) if *k != kind => out.push(format!(
                "devices.{role}.kind: `{kind}` in the recording, `{k}` now"
            )),
            Some(_) => {}
        }
    }
    for (role, kind) in now {
        if !recorded.contains_key(role) {
            out.push(format!(
                "devices.{role}: none in the recording, a `{kind}` now"
            ));
        }
    }
    out
}

/// Every key of two tables (as JSON) whose values differ, named `table.key`.
fn table_diffs(table: &str, a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .flat_map(|k| {
                    let null = serde_json::Value::Null;
                    table_diffs(
                        &format!("{table}.{k}"),
                        x.get(k).unwrap_or(&null),
                        y.get(k).unwrap_or(&null),
                    )
                })
                .collect()
        }
        _ if a == b => Vec::new(),
        _ => vec![format!("{table}: {a} in the recording, {b} now")],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_diffs_name_every_differing_key() {
        let a = serde_json::json!({"x": 1, "chirp": {"start_hz": 45000.0, "window": "hamming"}});
        let b = serde_json::json!({"x": 1, "chirp": {"start_hz": 40000.0, "window": "hamming"}, "y": 2});
        let d = table_diffs("acquisition", &a, &b);
        assert_eq!(
            d,
            vec![
                "acquisition.chirp.start_hz: 45000.0 in the recording, 40000.0 now".to_string(),
                "acquisition.y: null in the recording, 2 now".to_string(),
            ]
        );
        assert!(table_diffs("t", &a, &a).is_empty());
    }

    #[test]
    fn device_diffs_name_missing_added_and_changed_roles() {
        let recorded = BTreeMap::from([
            ("daq".to_string(), "sim".to_string()),
            ("camera".to_string(), "sim".to_string()),
        ]);
        let info = |role: &str, kind: &str| DeviceInfo {
            role: role.into(),
            kind: kind.into(),
            model: String::new(),
            serial: None,
            firmware: None,
        };
        let d = device_diffs(&recorded, &[info("daq", "dt9836"), info("fan", "sim")]);
        assert_eq!(
            d,
            vec![
                "devices.camera: a `sim` in the recording, none now".to_string(),
                "devices.daq.kind: `sim` in the recording, `dt9836` now".to_string(),
                "devices.fan: none in the recording, a `sim` now".to_string(),
            ]
        );
        assert!(device_diffs(&recorded, &[info("daq", "sim"), info("camera", "sim")]).is_empty());
    }
}
