//! `vinescan daq`: the DAQ alone, for bring-up and checks. `info` opens the board and
//! says what it is; `acquire` makes one recording as a scan would (same setup, same
//! waveform, same deadlines) and can write it to MCAP the way a scan records it.

use crate::cli::{CliError, DaqArgs, DaqCommand};
use crate::config_file::LoadedConfig;
use crate::device_recording::DeviceRecording;
use crate::devices::{Devices, Role};
use crate::sinks::Capture;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vinescan_drivers::{AcquisitionSetup, DaqCapabilities, DeviceError, DeviceInfo};
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::convert;

/// Runs `vinescan daq`. Exit 0 when done, 2 for a setup the board cannot make, 1 for a
/// device that fails.
pub async fn run(args: DaqArgs) -> Result<ExitCode, CliError> {
    let mut loaded = crate::cli::load_with_time_scale(&args.config, args.time_scale)?;
    if let Some(p) = &args.usb_trace {
        crate::cli::set_usb_trace(&mut loaded.config, p)?;
    }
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
    Ok(crate::device_report::finish(result, args.json, print_text))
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

/// Writes the one recording to `path` (an `.mcap` file) as a scan records it.
async fn record(
    devices: &Devices,
    loaded: &LoadedConfig,
    frame: &AcousticFrame,
    waveform: &vinescan_protocol::waveform::Waveform,
    path: &Path,
) -> Result<PathBuf, String> {
    let file = DeviceRecording::create(
        path,
        loaded,
        frame.acquired_at,
        "vinescan daq acquire: one recording, DAQ only; the temperature is \
         sim.world.temperature_c",
        &[devices.daq.info()],
    )
    .await?;
    let ctx = file.context("daq");
    file.emit(Capture::Recording {
        frame,
        ctx: &ctx,
        index: 0,
        air: convert::Air {
            temperature_c: loaded.config.sim.world.temperature_c,
            relative_humidity_pct: None,
        },
        waveform: &convert::waveform(waveform),
    })
    .await
    .map_err(|e| e.to_string())?;
    file.finish(
        devices.clock.now(),
        &[("recordings", 1)],
        "one recording (vinescan daq acquire)",
    )
    .await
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
