//! `vinescan beam-pattern`: the thesis's beam-pattern experiment (ch. 5 Fig. 14) on the
//! simulator. A point reflector is swept laterally at `--depth-mm` in front of the
//! simulated array ([`vinescan_simulator::PointEcho`], the array echo model of the
//! scans, alone: no coupling, no noise), each position is recorded once (16-bit, no
//! clipping) and processed by the scan pipeline in far-field, near-field RX and
//! near-field RX + TX compensation mode ([`vinescan_processing::beam_pattern`], where
//! the metric is defined); the −3 dB beamwidth and the peak sidelobe level of each are
//! printed, as JSON with `--json`, and `--png` draws the three patterns.
//!
//! The transmission is a tone (`--freq-khz`, default 60 kHz as in Fig. 14: the
//! config's chirp duration, window and amplitude at one frequency) or the config's
//! chirp (`--chirp`). Acquisition, processing parameters and the air temperature come
//! from `--config` (`[acquisition]`, `[processing]`, `sim.world.temperature_c`).
//!
//! The PNG has no text (the plotting library would need system fonts for it): dB on
//! the vertical axis from 0 at the top to −40 at the bottom, grey lines every 10 dB;
//! lateral offset horizontally over the sweep, grey lines every 20 mm and a darker
//! one at 0; far field red, near-field RX blue, RX + TX compensation green.

use crate::cli::CliError;
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use vinescan_processing::beam_pattern::{self, BeamPattern, SweepSetup};
use vinescan_protocol::config::ProcessingMode;
use vinescan_protocol::waveform::{Chirp, Waveform};
use vinescan_simulator::PointEcho;

/// `vinescan beam-pattern`.
#[derive(Debug, Args, Clone)]
pub struct BeamPatternArgs {
    /// Configuration file (`[acquisition]`, `[processing]`, `sim.world.temperature_c`).
    #[arg(long, short, default_value = "configs/sim.toml")]
    pub config: PathBuf,
    /// Depth of the reflector, mm (inside the processing range, 500 to 1400 by
    /// default).
    #[arg(long, default_value_t = 700.0)]
    pub depth_mm: f64,
    /// Transmit a tone at this frequency, kHz (20 to 100; default 60).
    #[arg(long, conflicts_with = "chirp")]
    pub freq_khz: Option<f64>,
    /// Transmit the config's chirp instead of a tone.
    #[arg(long)]
    pub chirp: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Draw the three patterns into this PNG file.
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<PathBuf>,
}

/// Lateral half-span of the sweep as a fraction of the depth.
const SPAN_PER_DEPTH: f64 = 0.25;
/// Sweep step, mm.
const STEP_MM: f64 = 1.0;
/// Peak of the on-axis echo in the recordings, counts (well inside 16 bits).
const ON_AXIS_PEAK_COUNTS: f64 = 8000.0;
/// Tone frequencies accepted, kHz.
const FREQ_KHZ: (f64, f64) = (20.0, 100.0);
/// JSON key per mode.
fn key(mode: ProcessingMode) -> &'static str {
    match mode {
        ProcessingMode::Far => "far_field",
        ProcessingMode::Near => "rx_near",
        ProcessingMode::NearTx => "rx_near_tx_comp",
    }
}

/// Runs `vinescan beam-pattern`: 0 on success, 2 for bad flags or config, 1 when the
/// PNG cannot be written.
pub fn run(args: BeamPatternArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::config_file::load(&args.config).map_err(CliError::Config)?;
    let cfg = loaded.config;
    let processing = cfg.processing.clone();
    let (lo, hi) = (processing.range_min_mm, processing.range_max_mm);
    if !(args.depth_mm.is_finite() && (lo..=hi).contains(&args.depth_mm)) {
        return Err(CliError::Input(format!(
            "--depth-mm: {} is outside the processing range {lo} to {hi} mm",
            args.depth_mm
        )));
    }
    let acq = &cfg.acquisition;
    let mut chirp = acq.chirp;
    let label = if args.chirp {
        format!(
            "chirp {} to {} kHz",
            chirp.start_hz / 1000.0,
            chirp.end_hz / 1000.0
        )
    } else {
        let f = args.freq_khz.unwrap_or(60.0);
        if !(f.is_finite() && (FREQ_KHZ.0..=FREQ_KHZ.1).contains(&f)) {
            return Err(CliError::Input(format!(
                "--freq-khz: {f} is outside {} to {} kHz",
                FREQ_KHZ.0, FREQ_KHZ.1
            )));
        }
        chirp = Chirp {
            start_hz: f * 1000.0,
            end_hz: f * 1000.0,
            ..chirp
        };
        format!("tone {f} kHz")
    };
    let waveform = chirp.to_waveform(acq.dac_channels, acq.dac_volts_per_count());
    let started = Instant::now();
    let result = measure(&cfg, &waveform, args.depth_mm)?;
    let elapsed = started.elapsed().as_secs_f64();
    if let Some(path) = &args.png {
        draw_png(path, &result).map_err(|e| {
            CliError::Other(anyhow::anyhow!(
                "writing the beam pattern to {}: {e}",
                path.display()
            ))
        })?;
    }
    let json = to_json(&result, args.depth_mm, &label, elapsed);
    if args.json {
        println!("{json}");
    } else {
        println!(
            "beam pattern at {} mm (bin centred at {} mm), {label}:",
            args.depth_mm, result.bin_centre_mm
        );
        for p in &result.patterns {
            let f = |v: Option<f64>, unit: &str| {
                v.map_or("not within the sweep".to_string(), |v| {
                    format!("{v:.1} {unit}")
                })
            };
            println!(
                "  {:<16} -3 dB beamwidth {}, peak sidelobe {}",
                key(p.mode),
                f(p.beamwidth_mm, "mm"),
                f(p.peak_sidelobe_db, "dB")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The sweep on the simulated array for `cfg` (see the module docs).
pub fn measure(
    cfg: &vinescan_protocol::config::Config,
    waveform: &Waveform,
    depth_mm: f64,
) -> Result<BeamPattern, CliError> {
    let acq = &cfg.acquisition;
    let fs = acq.adc_sample_rate_hz;
    let samples = acq.samples_per_channel;
    let temperature_c = cfg.sim.world.temperature_c;
    let mut echo = PointEcho::new(
        fs,
        samples,
        acq.adc_channels,
        waveform.clone(),
        temperature_c,
    );
    let channels = echo.channels();
    let on_axis = echo.echo_counts([0.0, 0.0, depth_mm], 1.0);
    let peak = on_axis
        .iter()
        .fold(0.0f64, |a, v| a.max(f64::from(v.abs())));
    if peak <= 0.0 || !peak.is_finite() {
        return Err(CliError::Input(format!(
            "no echo from a reflector at {depth_mm} mm with this waveform"
        )));
    }
    let gain = ON_AXIS_PEAK_COUNTS / peak;
    let half = (SPAN_PER_DEPTH * depth_mm / STEP_MM).round() as i64;
    let setup = SweepSetup {
        depth_mm,
        offsets_mm: (-half..=half).map(|i| i as f64 * STEP_MM).collect(),
        sample_rate_hz: fs,
        channel_count: channels,
        samples_per_channel: samples,
        temperature_c,
    };
    beam_pattern::sweep(&cfg.processing, waveform, &setup, |x| {
        echo.echo_counts([x, 0.0, depth_mm], gain)
            .iter()
            .map(|&v| v.round().clamp(-32768.0, 32767.0) as i16)
            .collect()
    })
    .map_err(|e| CliError::Input(format!("beam pattern: {e}")))
}

/// The JSON report: one object per mode under its key.
pub fn to_json(
    r: &BeamPattern,
    depth_mm: f64,
    waveform: &str,
    elapsed_s: f64,
) -> serde_json::Value {
    let mut v = serde_json::json!({
        "depth_mm": depth_mm,
        "bin_centre_mm": r.bin_centre_mm,
        "waveform": waveform,
        "sweep_mm": {
            "from": r.patterns.first().and_then(|p| p.offsets_mm.first()),
            "to": r.patterns.first().and_then(|p| p.offsets_mm.last()),
            "step": STEP_MM,
        },
        "elapsed_s": elapsed_s,
    });
    for p in &r.patterns {
        v[key(p.mode)] = serde_json::json!({
            "beamwidth_mm": p.beamwidth_mm,
            "peak_sidelobe_db": p.peak_sidelobe_db,
        });
    }
    v
}

/// Draws the patterns (module docs for the layout).
fn draw_png(path: &Path, r: &BeamPattern) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let Some(first) = r.patterns.first() else {
        return Ok(());
    };
    let (x0, x1) = match (first.offsets_mm.first(), first.offsets_mm.last()) {
        (Some(&a), Some(&b)) if b > a => (a, b),
        _ => return Ok(()),
    };
    const FLOOR_DB: f64 = -40.0;
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let area = root.margin(20, 20, 20, 20);
    let mut chart = ChartBuilder::on(&area).build_cartesian_2d(x0..x1, FLOOR_DB..0.0)?;
    let grey = RGBColor(210, 210, 210);
    for k in 1..4 {
        let y = -10.0 * f64::from(k);
        chart.draw_series(LineSeries::new([(x0, y), (x1, y)], grey))?;
    }
    let mut x = (x0 / 20.0).ceil() * 20.0;
    while x <= x1 {
        let colour = if x == 0.0 {
            RGBColor(120, 120, 120)
        } else {
            grey
        };
        chart.draw_series(LineSeries::new([(x, FLOOR_DB), (x, 0.0)], colour))?;
        x += 20.0;
    }
    for p in &r.patterns {
        let colour = match p.mode {
            ProcessingMode::Far => RED,
            ProcessingMode::Near => BLUE,
            ProcessingMode::NearTx => GREEN,
        };
        chart.draw_series(LineSeries::new(
            p.offsets_mm
                .iter()
                .zip(&p.pattern_db)
                .map(|(&x, &db)| (x, db.max(FLOOR_DB))),
            colour.stroke_width(2),
        ))?;
    }
    root.present()?;
    Ok(())
}
