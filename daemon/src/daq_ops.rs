//! `vinescan daq`: the DAQ alone, for bring-up and checks. `info` opens the board and
//! says what it is; `acquire` makes one recording as a scan would (same setup, same
//! waveform, same deadlines) and can write it to MCAP the way a scan records it.

use crate::cli::{CliError, DaqArgs, DaqCommand};
use crate::config_file::LoadedConfig;
use crate::devices::{Devices, Role};
use crate::recorder::Recorder;
use crate::sinks::{Capture, Sinks};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vinescan_drivers::{AcquisitionSetup, DaqCapabilities, DeviceError, DeviceInfo};
use vinescan_protocol::capture::{AcousticFrame, Position};
use vinescan_protocol::convert::{self, CaptureContext};
use vinescan_protocol::plan::ScanPoint;

/// Runs `vinescan daq`. Exit 0 when done, 2 for a setup the board cannot make, 1 for a
/// device that fails.
pub async fn run(args: DaqArgs) -> Result<ExitCode, CliError> {
    let mut loaded = crate::config_file::load(&args.config).map_err(CliError::Config)?;
    if let Some(t) = args.time_scale {
        loaded.config.sim.time_scale = t;
    }
    if let Some(p) = &args.usb_trace {
        crate::cli::set_usb_trace(&mut loaded.config, p)?;
    }
    loaded.config.validate().map_err(|e| {
        CliError::Input(format!(
            "{} (with command-line overrides): {e}",
            args.config.display()
        ))
    })?;
    let mut devices = Devices::build(&loaded.config)?;
    let opened = devices.reopen(Role::Daq).await;
    let result = match (&args.command, opened) {
        (_, Err(e)) => Err(e),
        (DaqCommand::Info, Ok(())) => Ok(info_report(
            &devices.daq.info(),
            &devices.daq.capabilities(),
        )),
        (DaqCommand::Acquire { out }, Ok(())) => {
            acquire(&mut devices, &loaded, out.as_deref()).await
        }
    };
    let _ = devices.daq.close().await;
    match result {
        Ok(report) => {
            if args.json {
                println!("{report}");
            } else {
                print_text(&report);
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({"ok": false, "error": e.to_string(), "kind": e.kind.name()})
                );
            } else {
                eprintln!("error: {e}");
            }
            Ok(if e.kind == vinescan_drivers::ErrorKind::InvalidArgument {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            })
        }
    }
}

fn info_report(info: &DeviceInfo, caps: &DaqCapabilities) -> serde_json::Value {
    serde_json::json!({
        "ok": true,
        "daq": {
            "kind": info.kind,
            "model": info.model,
            "serial": info.serial,
            "firmware": info.firmware,
            "adc_channels": caps.adc_channels,
            "dac_channels": caps.dac_channels,
            "max_adc_rate_hz": caps.max_adc_rate_hz,
            "max_dac_rate_hz": caps.max_dac_rate_hz,
            "base_clock_hz": caps.base_clock_hz,
        }
    })
}

async fn acquire(
    devices: &mut Devices,
    loaded: &LoadedConfig,
    out: Option<&Path>,
) -> Result<serde_json::Value, DeviceError> {
    let a = &loaded.config.acquisition;
    let setup = AcquisitionSetup::from_config(a);
    let waveform = crate::engine::waveform_of(a);
    devices.prepare_daq(&setup, &waveform).await?;
    let device = format!("daq ({})", devices.daq.info().kind);
    let limit = devices.deadlines.acquire;
    let frame = crate::devices::within(device, "acquiring", limit, devices.daq.acquire()).await?;
    let mut report = serde_json::json!({
        "ok": true,
        "daq": info_report(&devices.daq.info(), &devices.daq.capabilities())["daq"],
        "recording": frame_summary(&frame),
    });
    if let Some(path) = out {
        match record(devices, loaded, &frame, &waveform, path).await {
            Ok(written) => report["mcap"] = written.display().to_string().into(),
            Err(e) => {
                return Err(DeviceError::new(
                    "recorder",
                    "writing the recording",
                    vinescan_drivers::ErrorKind::Other,
                    e,
                ))
            }
        }
    }
    Ok(report)
}

fn frame_summary(f: &AcousticFrame) -> serde_json::Value {
    let channels: Vec<serde_json::Value> = (0..f.channel_count)
        .filter_map(|c| f.channel(c))
        .map(|s| {
            let peak = s.iter().map(|v| i32::from(*v).abs()).max().unwrap_or(0);
            let rms = (s.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>()
                / s.len().max(1) as f64)
                .sqrt();
            serde_json::json!({"peak_counts": peak, "rms_counts": (rms * 10.0).round() / 10.0})
        })
        .collect();
    serde_json::json!({
        "acquired_at": f.acquired_at.to_rfc3339(),
        "sample_rate_hz": f.sample_rate_hz,
        "channels": f.channel_count,
        "samples_per_channel": f.samples_per_channel,
        "volts_per_count": f.volts_per_count,
        "per_channel": channels,
    })
}

/// Writes the one recording to `path` (an `.mcap` file), with the scan's header
/// metadata and the config attached; the gantry is not read, so the recording's
/// position is the rig origin and the metadata says so.
async fn record(
    devices: &Devices,
    loaded: &LoadedConfig,
    frame: &AcousticFrame,
    waveform: &vinescan_protocol::waveform::Waveform,
    path: &Path,
) -> Result<PathBuf, String> {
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
    let started = frame.acquired_at;
    let meta = |k: &str, v: String| (k.to_string(), v);
    let written = async {
        recorder
            .metadata(
                "vinescan",
                BTreeMap::from([
                    meta("version", env!("CARGO_PKG_VERSION").into()),
                    meta("scan_id", id.into()),
                    meta("rig", loaded.config.rig.name.clone()),
                    meta("started_at", started.to_rfc3339()),
                    meta("config_path", loaded.path.display().to_string()),
                    meta("schema_package", "vinescan.v1".into()),
                    meta(
                        "made_by",
                        "vinescan daq acquire: one recording, DAQ only; the gantry was not \
                         read (position = rig origin) and the temperature is \
                         sim.world.temperature_c"
                            .into(),
                    ),
                ]),
            )
            .await?;
        let info = devices.daq.info();
        recorder
            .metadata(
                "devices",
                BTreeMap::from([meta(
                    &info.role,
                    serde_json::to_string(&info).unwrap_or_default(),
                )]),
            )
            .await?;
        recorder
            .attach(
                "config.toml",
                "application/toml",
                started,
                loaded.text.clone().into_bytes(),
            )
            .await?;
        let ctx = CaptureContext {
            scan_id: id.into(),
            phase: "daq".into(),
            phase_index: 0,
            point: ScanPoint {
                index: 0,
                grid_x: 0,
                grid_y: 0,
                position: Position::new(0.0, 0.0),
            },
            gantry_position: Position::new(0.0, 0.0),
        };
        let sinks = Sinks {
            recorder: &recorder,
            live: Vec::new(),
        };
        sinks
            .emit(Capture::Recording {
                frame,
                ctx: &ctx,
                index: 0,
                air: convert::Air {
                    temperature_c: loaded.config.sim.world.temperature_c,
                    relative_humidity_pct: None,
                },
                waveform: &convert::waveform(waveform),
            })
            .await?;
        recorder
            .metadata(
                "scan_outcome",
                BTreeMap::from([
                    meta("state", "finished".into()),
                    meta("points_done", "1".into()),
                    meta("recordings", "1".into()),
                    meta("depth_frames", "0".into()),
                    meta("live_dropped", "0".into()),
                    meta("message", "one recording (vinescan daq acquire)".into()),
                    meta("ended_at", devices.clock.now().to_rfc3339()),
                ]),
            )
            .await
    }
    .await;
    match written {
        Ok(()) => recorder
            .finish()
            .await
            .map(|s| s.path)
            .map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    }
}

fn print_text(report: &serde_json::Value) {
    let d = &report["daq"];
    let s = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => "-".into(),
        other => other.to_string(),
    };
    println!("DAQ       {} ({})", s(&d["model"]), s(&d["kind"]));
    println!("serial    {}", s(&d["serial"]));
    println!("firmware  {}", s(&d["firmware"]));
    println!(
        "channels  {} A/D up to {} Hz, {} D/A up to {} Hz",
        s(&d["adc_channels"]),
        s(&d["max_adc_rate_hz"]),
        s(&d["dac_channels"]),
        s(&d["max_dac_rate_hz"])
    );
    let r = &report["recording"];
    if !r.is_null() {
        println!(
            "recorded  {} channels × {} samples at {} Hz, sample 0 at {}",
            s(&r["channels"]),
            s(&r["samples_per_channel"]),
            s(&r["sample_rate_hz"]),
            s(&r["acquired_at"])
        );
        if let Some(chs) = r["per_channel"].as_array() {
            let peaks: Vec<String> = chs.iter().map(|c| s(&c["peak_counts"])).collect();
            println!("peak      {} counts", peaks.join(" "));
        }
    }
    if let Some(m) = report["mcap"].as_str() {
        println!("wrote     {m}");
    }
}
