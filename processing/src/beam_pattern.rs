//! The beam-pattern experiment (thesis ch. 5 Fig. 14): a point reflector swept laterally
//! at one depth, each position recorded once and put through the scan pipeline
//! ([`PointProcessor`]) in each mode, far field, near-field RX and near-field RX + TX
//! compensation, so the pattern is the one the scan volumes are made with, not a
//! separate formula. The recordings come from the caller (`vinescan beam-pattern` takes
//! them from the simulator's array model).
//!
//! # The metric
//! - **Response** at lateral offset `x`: the value of the pipeline's mean-RMS profile
//!   ([`PointProfile::mean_rms`]) in the depth bin whose centre is nearest the sweep's
//!   depth `z`, for one recording of the reflector at `(x, 0, z)`: the RMS over that
//!   bin's window (`processing.window_samples`) of the beamformed (focused on axis at
//!   the bin's depth), notched, matched-filtered signal. This is the voxel at `(0, z)`
//!   seeing a reflector `x` off the axis, i.e. a lateral cut through the point spread
//!   function of the scan volume. Because the bin is a range gate, reflectors far off
//!   the axis (`√(x² + z²) − z` beyond half a bin, `x` ≳ 84 mm at 700 mm with 10 mm
//!   bins) are attenuated by the gate as well as by the beam, as in the scan volume.
//! - **Pattern**: `20·log10(response / max response)`, dB.
//! - **−3 dB beamwidth**: the distance between the −3 dB crossings nearest the peak on
//!   either side, linearly interpolated in dB between the sweep's samples; `None` when
//!   the pattern does not fall to −3 dB on both sides within the sweep.
//! - **Main lobe**: from the peak outwards on each side, as long as the response does
//!   not rise (up to its first local minimum). **Peak sidelobe level**: the largest
//!   pattern value outside the main lobe within the sweep, dB (≤ 0); `None` when the
//!   main lobe fills the sweep on both sides.

use crate::pipeline::{transmit_reference, PointProcessor, PointProfile, PointSignals};
use crate::ProcessError;
use vinescan_protocol::config::{ProcessingConfig, ProcessingMode};
use vinescan_protocol::waveform::Waveform;

/// The three modes of the experiment, in the order of the thesis's Fig. 14.
pub const MODES: [ProcessingMode; 3] = [
    ProcessingMode::Far,
    ProcessingMode::Near,
    ProcessingMode::NearTx,
];

/// What the recordings are and where the reflector goes.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSetup {
    /// Depth of the reflector, mm (inside the processing range).
    pub depth_mm: f64,
    /// Lateral offsets swept, mm, increasing.
    pub offsets_mm: Vec<f64>,
    /// ADC rate, Hz.
    pub sample_rate_hz: f64,
    /// Ring channels per recording.
    pub channel_count: usize,
    /// Samples per channel.
    pub samples_per_channel: usize,
    /// Air temperature the processing assumes, °C.
    pub temperature_c: f64,
}

/// One mode's pattern and its figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Pattern {
    /// The processing mode.
    pub mode: ProcessingMode,
    /// Lateral offsets, mm (the setup's).
    pub offsets_mm: Vec<f64>,
    /// Pattern per offset, dB relative to its maximum.
    pub pattern_db: Vec<f64>,
    /// −3 dB beamwidth, mm (module docs).
    pub beamwidth_mm: Option<f64>,
    /// Peak sidelobe level, dB (module docs).
    pub peak_sidelobe_db: Option<f64>,
}

/// The sweep's result.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamPattern {
    /// Centre of the depth bin read, mm.
    pub bin_centre_mm: f64,
    /// One pattern per mode of [`MODES`].
    pub patterns: Vec<Pattern>,
}

/// Runs the sweep: `record(x)` gives the recording (channel-major, counts) of the
/// reflector at lateral offset `x` mm; `cfg` gives every processing parameter but the
/// mode, `waveform` the transmitted waveform. Fails when the depth is outside the
/// processing range, the sweep is empty, or a recording does not fit the setup.
pub fn sweep(
    cfg: &ProcessingConfig,
    waveform: &Waveform,
    setup: &SweepSetup,
    mut record: impl FnMut(f64) -> Vec<i16>,
) -> Result<BeamPattern, ProcessError> {
    if setup.offsets_mm.is_empty() {
        return Err(ProcessError::Invalid("no lateral offsets to sweep".into()));
    }
    if !(setup.depth_mm >= cfg.range_min_mm && setup.depth_mm <= cfg.range_max_mm) {
        return Err(ProcessError::Invalid(format!(
            "depth {} mm is outside the processing range {} to {} mm",
            setup.depth_mm, cfg.range_min_mm, cfg.range_max_mm
        )));
    }
    let bin = (0..cfg.bin_count())
        .min_by(|&a, &b| {
            (cfg.bin_centre_mm(a) - setup.depth_mm)
                .abs()
                .total_cmp(&(cfg.bin_centre_mm(b) - setup.depth_mm).abs())
        })
        .ok_or_else(|| ProcessError::Invalid("no depth bins".into()))?;
    let fs = setup.sample_rate_hz;
    let reference = transmit_reference(waveform, fs, cfg.notch);
    let mut processors = MODES
        .iter()
        .map(|&mode| {
            let c = ProcessingConfig {
                mode,
                ..cfg.clone()
            };
            PointProcessor::new(
                &c,
                fs,
                setup.channel_count,
                setup.samples_per_channel,
                reference.clone(),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut responses = vec![Vec::with_capacity(setup.offsets_mm.len()); MODES.len()];
    for &x in &setup.offsets_mm {
        let rec = record(x);
        let recordings = [rec.as_slice()];
        let point = PointSignals {
            sample_rate_hz: fs,
            channel_count: setup.channel_count,
            samples_per_channel: setup.samples_per_channel,
            volts_per_count: 1.0,
            temperature_c: setup.temperature_c,
            recordings: &recordings,
        };
        for (p, out) in processors.iter_mut().zip(responses.iter_mut()) {
            let PointProfile { mean_rms, .. } = p.process(&point)?;
            out.push(mean_rms.get(bin).copied().unwrap_or(0.0));
        }
    }
    let patterns = MODES
        .iter()
        .zip(responses)
        .map(|(&mode, r)| pattern(mode, &setup.offsets_mm, &r))
        .collect();
    Ok(BeamPattern {
        bin_centre_mm: cfg.bin_centre_mm(bin),
        patterns,
    })
}

/// The pattern and its figures from the responses (module docs).
pub fn pattern(mode: ProcessingMode, offsets_mm: &[f64], response: &[f64]) -> Pattern {
    let top = response.iter().fold(0.0f64, |a, &v| a.max(v));
    let pattern_db: Vec<f64> = response
        .iter()
        .map(|&v| {
            if top > 0.0 && v > 0.0 {
                20.0 * (v / top).log10()
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    let (beamwidth_mm, peak_sidelobe_db) = figures(offsets_mm, &pattern_db);
    Pattern {
        mode,
        offsets_mm: offsets_mm.to_vec(),
        pattern_db,
        beamwidth_mm,
        peak_sidelobe_db,
    }
}

/// −3 dB width and peak sidelobe of a pattern in dB over increasing offsets.
fn figures(x: &[f64], db: &[f64]) -> (Option<f64>, Option<f64>) {
    let n = db.len().min(x.len());
    let Some(peak) = (0..n).max_by(|&a, &b| db[a].total_cmp(&db[b])) else {
        return (None, None);
    };
    // The −3 dB crossing walking from the peak by `step` (±1).
    let crossing = |step: isize| -> Option<f64> {
        let mut i = peak as isize;
        loop {
            let j = i + step;
            if j < 0 || j as usize >= n {
                return None;
            }
            let (a, b) = (db[i as usize], db[j as usize]);
            if b <= -3.0 {
                let t = if b.is_finite() && a > b {
                    (a + 3.0) / (a - b)
                } else {
                    1.0
                };
                let (xa, xb) = (x[i as usize], x[j as usize]);
                return Some(xa + t * (xb - xa));
            }
            i = j;
        }
    };
    let width = match (crossing(-1), crossing(1)) {
        (Some(l), Some(r)) => Some(r - l),
        _ => None,
    };
    // The main lobe: from the peak while the pattern does not rise.
    let mut lo = peak;
    while lo > 0 && db[lo - 1] <= db[lo] {
        lo -= 1;
    }
    let mut hi = peak;
    while hi + 1 < n && db[hi + 1] <= db[hi] {
        hi += 1;
    }
    let side = (0..lo)
        .chain(hi + 1..n)
        .map(|i| db[i])
        .filter(|v| v.is_finite())
        .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))));
    (width, side)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offsets() -> Vec<f64> {
        (-100..=100).map(f64::from).collect()
    }

    #[test]
    fn figures_of_a_known_pattern() {
        // A sinc² amplitude pattern: −3 dB full width 0.886·λ-ish: for sinc(x/10)
        // (sin(πu)/(πu), u = x/10) the half-power points are at u = ±0.4429, so the
        // width is 8.86 mm; the first sidelobe is −13.26 dB.
        let x = offsets();
        let r: Vec<f64> = x
            .iter()
            .map(|&v| {
                let u = std::f64::consts::PI * v / 10.0;
                if u == 0.0 {
                    1.0
                } else {
                    (u.sin() / u).abs()
                }
            })
            .collect();
        let p = pattern(ProcessingMode::Far, &x, &r);
        let w = p.beamwidth_mm.expect("width");
        assert!((w - 8.86).abs() < 0.3, "{w}");
        let s = p.peak_sidelobe_db.expect("sidelobe");
        assert!((s + 13.26).abs() < 0.3, "{s}");
        assert_eq!(p.pattern_db[100], 0.0);
    }

    #[test]
    fn a_pattern_wider_than_the_sweep_has_no_width_or_sidelobe() {
        let x = offsets();
        let r: Vec<f64> = x.iter().map(|&v| 1.0 - v.abs() / 1000.0).collect();
        let p = pattern(ProcessingMode::Near, &x, &r);
        assert_eq!(p.beamwidth_mm, None);
        assert_eq!(p.peak_sidelobe_db, None);
    }

    #[test]
    fn sweep_rejects_a_depth_outside_the_range_and_an_empty_sweep() {
        let cfg = ProcessingConfig::default();
        let w = vinescan_protocol::waveform::Chirp::default().to_waveform(2, 1.0);
        let mut setup = SweepSetup {
            depth_mm: 300.0,
            offsets_mm: vec![0.0],
            sample_rate_hz: 225_000.0,
            channel_count: 12,
            samples_per_channel: 4500,
            temperature_c: 23.0,
        };
        let e = sweep(&cfg, &w, &setup, |_| vec![0; 12 * 4500]).unwrap_err();
        assert!(e.to_string().contains("depth 300 mm"), "{e}");
        setup.depth_mm = 700.0;
        setup.offsets_mm.clear();
        assert!(sweep(&cfg, &w, &setup, |_| vec![0; 12 * 4500]).is_err());
        setup.offsets_mm = vec![0.0];
        let e = sweep(&cfg, &w, &setup, |_| vec![0; 5]).unwrap_err();
        assert!(e.to_string().contains("recording 0"), "{e}");
    }
}
