//! `vinescan camera`: the depth camera alone. `info` opens it and prints its modes and
//! calibration; `capture` takes frames as a scan takes them and can write them, with
//! their calibration and the rig's static transforms, to MCAP the way a scan records
//! them.

use crate::cli::{CameraArgs, CameraCommand, CliError};
use crate::config_file::LoadedConfig;
use crate::device_recording::DeviceRecording;
use crate::devices::{within, Devices, Role};
use crate::sinks::Capture;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vinescan_drivers::{DeviceError, ErrorKind};
use vinescan_protocol::capture::{DepthFrame, Intrinsics};

/// Most frames one `capture` takes.
pub const MAX_FRAMES: u32 = 100;

/// Runs `vinescan camera`. Exit 0 when done, 2 for bad input (no camera configured, a
/// frame count out of range), 1 for a camera that fails.
pub async fn run(args: CameraArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::cli::load_with_time_scale(&args.config, args.time_scale)?;
    if let CameraCommand::Capture { frames, .. } = &args.command {
        if !(1..=MAX_FRAMES).contains(frames) {
            return Err(CliError::Input(format!(
                "--frames: {frames} frames; one capture takes 1 to {MAX_FRAMES}"
            )));
        }
    }
    let mut devices = Devices::build(&loaded.config)?;
    if devices.camera.is_none() {
        return Err(CliError::Input(format!(
            "{}: devices.camera.kind is `{}`: this rig has no camera to open",
            args.config.display(),
            loaded.config.devices.camera.kind
        )));
    }
    let result = match devices.reopen(Role::Camera).await {
        Err(e) => Err(e),
        Ok(()) => match &args.command {
            CameraCommand::Info => Ok(info_report(&devices)),
            CameraCommand::Capture { frames, out } => {
                capture(&mut devices, &loaded, *frames, out.as_deref()).await
            }
        },
    };
    Ok(crate::device_report::finish(result, args.json, print_text))
}

fn intrinsics_json(i: &Intrinsics) -> serde_json::Value {
    serde_json::json!({
        "width": i.width, "height": i.height, "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy,
    })
}

fn info_report(devices: &Devices) -> serde_json::Value {
    let Some(c) = devices.camera.as_ref() else {
        return serde_json::json!({"ok": false});
    };
    let info = c.info();
    let cal = c.calibration();
    serde_json::json!({
        "ok": true,
        "camera": {
            "kind": info.kind,
            "model": info.model,
            "serial": info.serial,
            "firmware": info.firmware,
            "mode": c.mode().to_string(),
            "modes": c.modes().iter().map(ToString::to_string).collect::<Vec<_>>(),
            "depth": intrinsics_json(&cal.depth.intrinsics),
            "color": cal.color.as_ref().map(|s| intrinsics_json(&s.intrinsics)),
            "notes": c.notes(),
        }
    })
}

fn frame_summary(f: &DepthFrame) -> serde_json::Value {
    let mut valid: Vec<u16> = f.depth.iter().copied().filter(|d| *d > 0).collect();
    valid.sort_unstable();
    let median_mm = valid
        .get(valid.len() / 2)
        .map(|d| f64::from(*d) * f.depth_unit_mm);
    serde_json::json!({
        "acquired_at": f.acquired_at.to_rfc3339(),
        "width": f.intrinsics.width,
        "height": f.intrinsics.height,
        "valid_fraction": valid.len() as f64 / f.depth.len().max(1) as f64,
        "median_depth_mm": median_mm,
        "color": f.color.is_some(),
        "ir": f.ir.is_some(),
    })
}

async fn capture(
    devices: &mut Devices,
    loaded: &LoadedConfig,
    frames: u32,
    out: Option<&Path>,
) -> Result<serde_json::Value, DeviceError> {
    let limit = devices.deadlines.camera;
    let mut taken = Vec::new();
    for _ in 0..frames {
        let Some(c) = devices.camera.as_mut() else {
            break;
        };
        let device = format!("camera ({})", c.info().kind);
        taken.push(within(device, "capturing", limit, c.capture()).await?);
    }
    let mut report = info_report(devices);
    report["frames"] = taken.iter().map(frame_summary).collect();
    if let Some(path) = out {
        let written = record(devices, loaded, &taken, path)
            .await
            .map_err(|e| DeviceError::new("recorder", "writing the frames", ErrorKind::Other, e))?;
        report["mcap"] = written.display().to_string().into();
    }
    Ok(report)
}

/// Writes the frames to `path` as a scan records them: the static transforms first,
/// then each frame with its calibration.
async fn record(
    devices: &Devices,
    loaded: &LoadedConfig,
    frames: &[DepthFrame],
    path: &Path,
) -> Result<PathBuf, String> {
    let (Some(camera), Some(first)) = (devices.camera.as_ref(), frames.first()) else {
        return Err("no frames to record".into());
    };
    let file = DeviceRecording::create(
        path,
        loaded,
        first.acquired_at,
        "vinescan camera capture: depth frames, camera only",
        &[camera.info()],
    )
    .await?;
    let ctx = file.context("camera");
    let depth_to_color = camera.calibration().depth_to_color;
    let fail = |e: crate::recorder::RecorderError| e.to_string();
    file.emit(Capture::StaticTransforms {
        at: first.acquired_at,
        camera_mount_mm: loaded.config.devices.camera.mount_mm,
        depth_to_color: &depth_to_color,
    })
    .await
    .map_err(fail)?;
    for (index, frame) in (0u32..).zip(frames) {
        file.emit(Capture::Depth {
            frame,
            ctx: &ctx,
            index,
        })
        .await
        .map_err(fail)?;
    }
    file.finish(
        devices.clock.now(),
        &[("depth_frames", frames.len() as u64)],
        "depth frames (vinescan camera capture)",
    )
    .await
}

fn print_text(report: &serde_json::Value) {
    let c = &report["camera"];
    let s = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => "-".into(),
        other => other.to_string(),
    };
    println!("camera    {} ({})", s(&c["model"]), s(&c["kind"]));
    println!("serial    {}", s(&c["serial"]));
    println!("firmware  {}", s(&c["firmware"]));
    println!("mode      {}", s(&c["mode"]));
    if let Some(modes) = c["modes"].as_array() {
        let all: Vec<String> = modes.iter().map(s).collect();
        println!("modes     {}", all.join(", "));
    }
    let d = &c["depth"];
    println!(
        "depth     {}x{}, fx {:.1} fy {:.1} px, centre ({:.1}, {:.1})",
        s(&d["width"]),
        s(&d["height"]),
        d["fx"].as_f64().unwrap_or(f64::NAN),
        d["fy"].as_f64().unwrap_or(f64::NAN),
        d["cx"].as_f64().unwrap_or(f64::NAN),
        d["cy"].as_f64().unwrap_or(f64::NAN)
    );
    println!(
        "colour    {}",
        if c["color"].is_null() { "none" } else { "yes" }
    );
    if let Some(notes) = c["notes"].as_array() {
        for n in notes {
            println!("note      {}", s(n));
        }
    }
    if let Some(frames) = report["frames"].as_array() {
        for (i, f) in frames.iter().enumerate() {
            println!(
                "frame {i}   {} valid, median {} mm",
                f["valid_fraction"]
                    .as_f64()
                    .map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
                f["median_depth_mm"]
                    .as_f64()
                    .map_or("-".into(), |v| format!("{v:.0}"))
            );
        }
    }
    if let Some(m) = report["mcap"].as_str() {
        println!("wrote     {m}");
    }
}
