//! The per-point acoustic pipeline (thesis ch. 5 §4, app. 1 §IV–V; FACTS "Acoustic
//! processing"): one point's recordings (R recordings × M ring channels × N samples) into
//! one depth profile of RMS values and one of variance.
//!
//! # The algorithm, and why it is fast
//! Every step before the RMS window is linear and time-invariant, so they commute:
//! receive beamforming (per ring a fractional advance `Δ_m(z)`), the 40 kHz notch, the
//! cross-correlation with the band-passed transmit waveform `h`, and the transmit
//! compensation (the template `h_z[n] = (1/T)·Σ_k h[n − dn_k(z)]` over the transducer
//! rings). Correlating with `h` delayed by `d` is the correlation with `h` read `d`
//! later, so for focus depth `z`
//!
//! `c_z[n] = (1/M)·Σ_m (1/T)·Σ_k u_m[n + Δ_m(z) + dn_k(z)]`, `u_m = x_m ⋆ h'`,
//!
//! with `h' = notch(transducer(h))`. So each channel is correlated **once** (planned,
//! reused FFTs of a span that covers only the depth range, two real channels packed
//! into one complex FFT), and each depth bin then needs `c_z` only inside its own RMS
//! window (26 samples): a short per-(depth, ring) FIR of fractional-delay taps
//! (a Lanczos-4 kernel; the `T` transmit delays folded into the same taps), never the
//! whole beamformed signal per depth. Far field is the plain channel mean: one FFT per
//! recording pair. The mean over recordings commutes with all of it too, so the mean
//! profile is the mean of the per-recording correlated signals.
//!
//! # Assumptions (documented, not in the thesis)
//! - Sample 0 of a recording is the start of the transmission (the DAQ is triggered by
//!   the DAC), and all transducers fire together (no configured per-ring TX delays).
//! - `h` is the fired chirp at the ADC rate passed once through the transducer model
//!   ([`TransducerFilter`]), i.e. "band-passed like the transducers".
//! - The notch is an RBJ biquad notch at 40 kHz with Q = [`NOTCH_Q`] (the thesis gives
//!   no design); folded into `h'`, which equals notching the beamformed signal.
//! - Depth bin `i` is the RMS window of `W` samples centred on the round trip to the
//!   bin centre `z_i` (`n = 2·z_i/c·fs`); the 50 % overlap is what 10 mm bins give with
//!   26 samples at 225 kHz (13 samples ≈ 10 mm), reported, not enforced.
//! - In `near-tx` each depth's template `h_z` is scaled to the energy of `h`
//!   (`‖h‖/‖h_z‖`): without it the matched filter's gain would fall at near depths,
//!   where the transducer rings' delays spread the template most, and the occupancy
//!   threshold (a fraction of the scan's maximum) would be biased in depth. With it,
//!   correlating with `h_z` never gives a smaller peak than with `h` (Cauchy–Schwarz).
//! - The speed of sound is [`speed_of_sound_m_s`] of the point's temperature (the CLI
//!   passes the mean over the point's recordings), rounded to 0.01 m/s.
//! - Variance, [`VarianceMethod::Correlated`]: per voxel
//!   `q = mean_n var_r c_{r,z}[n] / mean_n mean_r c_{r,z}[n]²` in [0, 1], the fraction of
//!   the echo power that changes between recordings. [`VarianceMethod::Thesis`]: σ²[n]
//!   over the recordings beamformed with the thesis's time-domain rounded delays
//!   `round(Δ_m(z)·fs)` (depths with the same rounded delays share one σ²), then
//!   correlated, transmit-compensated and RMS-windowed like the mean.

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;
use vinescan_protocol::acoustics::{
    speed_of_sound_m_s, Biquad, TransducerFilter, MIC_RING_RADII_MM, TRANSDUCER_RESONANCE_HZ,
    TX_RING_RADII_MM,
};
use vinescan_protocol::config::{ProcessingConfig, ProcessingMode, VarianceMethod};
use vinescan_protocol::waveform::Waveform;

use crate::beamforming::ring_delay_s;

/// Quality factor of the 40 kHz notch (bandwidth f₀/Q = 5 kHz; an assumption).
pub const NOTCH_Q: f64 = 8.0;
/// Half-width of the fractional-delay kernel, samples (8 taps).
const KERNEL_HALF: i64 = 4;
/// Samples of ringing kept after the chirp in the reference (≈ 6 time constants of the
/// transducer model at 225 kHz).
const REFERENCE_TAIL_S: f64 = 0.6e-3;

/// The RBJ notch biquad at 40 kHz (the transducers' resonance), Q = [`NOTCH_Q`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Notch(Biquad);

impl Notch {
    /// The notch at sample rate `fs_hz` (the frequency clamped below Nyquist).
    pub fn new(fs_hz: f64) -> Self {
        let fs = fs_hz.max(1.0);
        let f0 = TRANSDUCER_RESONANCE_HZ.min(0.49 * fs);
        let w0 = 2.0 * std::f64::consts::PI * f0 / fs;
        let alpha = w0.sin() / (2.0 * NOTCH_Q);
        let c = -2.0 * w0.cos();
        Self(Biquad::new([1.0, c, 1.0], [1.0 + alpha, c, 1.0 - alpha]))
    }

    /// Filters `x` in place, from rest.
    pub fn apply(&self, x: &mut [f64]) {
        self.0.apply(x);
    }
}

/// The correlation reference `h'` at the ADC rate `fs`: the fired waveform (its chirp
/// evaluated exactly when recorded, else its DAC samples linearly resampled, normalised
/// to full scale), followed by [`REFERENCE_TAIL_S`] of silence, passed through the
/// transducer model and, when `notch`, the [`Notch`]. Empty for an empty waveform or a
/// bad rate.
pub fn transmit_reference(waveform: &Waveform, fs: f64, notch: bool) -> Vec<f64> {
    if !(fs.is_finite() && fs > 0.0) {
        return Vec::new();
    }
    let mut h: Vec<f64> = if let Some(chirp) = waveform.chirp {
        let n = (chirp.duration_s * fs).ceil().max(0.0) as usize;
        (0..n)
            .map(|i| chirp.amplitude * chirp.value_at(i as f64 / fs))
            .collect()
    } else {
        let len = waveform.samples_per_channel;
        let src = waveform.samples.get(..len).unwrap_or(&[]);
        if src.is_empty() || !(waveform.sample_rate_hz.is_finite() && waveform.sample_rate_hz > 0.0)
        {
            return Vec::new();
        }
        let n = (waveform.duration_s() * fs).ceil() as usize;
        (0..n)
            .map(|i| {
                let p = i as f64 / fs * waveform.sample_rate_hz;
                let k = p.floor() as usize;
                let f = p - k as f64;
                let a = src.get(k).copied().map_or(0.0, f64::from);
                let b = src.get(k + 1).copied().map_or(0.0, f64::from);
                (a + f * (b - a)) / f64::from(i16::MAX)
            })
            .collect()
    };
    if h.is_empty() {
        return h;
    }
    h.extend(std::iter::repeat_n(
        0.0,
        (REFERENCE_TAIL_S * fs).ceil() as usize,
    ));
    TransducerFilter::new(fs).apply(&mut h);
    if notch {
        Notch::new(fs).apply(&mut h);
    }
    h
}

/// The Lanczos-4 interpolation kernel.
fn lanczos(x: f64) -> f64 {
    let a = KERNEL_HALF as f64;
    if x.abs() < 1e-12 {
        return 1.0;
    }
    if x.abs() >= a {
        return 0.0;
    }
    let px = std::f64::consts::PI * x;
    a * px.sin() * (px / a).sin() / (px * px)
}

/// Why a point cannot be processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProcessError {
    /// No recordings.
    #[error("no recordings")]
    NoRecordings,
    /// A recording's shape differs from the point's.
    #[error("recording {index}: {reason}")]
    Malformed {
        /// Index of the recording at the point.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The point's parameters are unusable.
    #[error("{0}")]
    Invalid(String),
}

/// One point's recordings, as the pipeline needs them.
#[derive(Debug, Clone, Copy)]
pub struct PointSignals<'a> {
    /// ADC rate, Hz.
    pub sample_rate_hz: f64,
    /// Channels per recording (ring `c + 1` on channel `c`).
    pub channel_count: usize,
    /// Samples per channel.
    pub samples_per_channel: usize,
    /// Volts per count.
    pub volts_per_count: f64,
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// The recordings, each channel-major `channel_count × samples_per_channel`.
    pub recordings: &'a [&'a [i16]],
}

/// One point's depth profiles, one value per depth bin.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointProfile {
    /// RMS of the mean correlated signal per bin (the mean volume's voxels), V.
    pub mean_rms: Vec<f64>,
    /// The variance volume's voxels: [`VarianceMethod::Correlated`]: the fraction `q`
    /// in [0, 1]; [`VarianceMethod::Thesis`]: the RMS of the processed σ², V².
    pub variance: Vec<f64>,
    /// The speed of sound used, m/s.
    pub speed_of_sound_m_s: f64,
}

/// Per-depth fractional-delay taps for `channels` channels.
#[derive(Debug, Default)]
struct Taps {
    /// Per depth: (offset into `taps`, taps per channel `J`).
    index: Vec<(usize, usize)>,
    /// `[depth][channel][j]`, tap `j` reading sample `n + j − (KERNEL_HALF − 1)`.
    taps: Vec<f64>,
}

impl Taps {
    /// Taps for `delays(depth, channel)`, a list of delays (samples, ≥ 0) averaged.
    fn build(depths: usize, channels: usize, delays: impl Fn(usize, usize) -> Vec<f64>) -> Self {
        let mut t = Taps::default();
        for i in 0..depths {
            let per: Vec<Vec<f64>> = (0..channels).map(|m| delays(i, m)).collect();
            let max_d = per
                .iter()
                .flatten()
                .fold(0.0_f64, |a, &d| a.max(d))
                .max(0.0);
            let j_len = max_d.floor() as usize + 2 * KERNEL_HALF as usize;
            t.index.push((t.taps.len(), j_len));
            for ds in &per {
                let start = t.taps.len();
                t.taps.resize(start + j_len, 0.0);
                let w = 1.0 / ds.len().max(1) as f64;
                for &d in ds {
                    for (j, tap) in t.taps[start..].iter_mut().enumerate() {
                        let offset = j as f64 - (KERNEL_HALF - 1) as f64;
                        *tap += w * lanczos(offset - d);
                    }
                }
            }
        }
        t
    }
}

impl Taps {
    /// Multiplies depth `i`'s taps (`channels` rows) by `s`.
    fn scale_depth(&mut self, i: usize, channels: usize, s: f64) {
        let (t0, j_len) = self.index[i];
        self.taps[t0..t0 + channels * j_len]
            .iter_mut()
            .for_each(|t| *t *= s);
    }
}

/// The geometry of one speed of sound: window starts, the span, the taps.
#[derive(Debug)]
struct Geometry {
    c_m_s: f64,
    /// Absolute sample of each depth window's first sample.
    starts: Vec<i64>,
    /// Absolute sample of `u[0]`.
    s0: i64,
    /// Samples of `u` needed.
    u_len: usize,
    /// Input samples per channel correlated (`u_len + L − 1`).
    span: usize,
    /// Channels of `u` (1 for far field, the averaged channels).
    channels: usize,
    /// RX (+TX) taps per depth and channel.
    taps: Taps,
    /// Thesis σ² path: rounded RX delays per depth, group index per depth.
    groups: Vec<Vec<i64>>,
    group_of: Vec<usize>,
    /// Thesis σ² path: TX-only taps (one channel).
    tx_taps: Taps,
}

/// A reusable processor: FFT plans, the reference's spectrum and every buffer, built for
/// one recording shape and reused point after point (no allocation per point once warm,
/// except when the speed of sound changes).
pub struct PointProcessor {
    cfg: ProcessingConfig,
    fs: f64,
    channels: usize,
    n: usize,
    reference_len: usize,
    reference: Vec<f64>,
    fft_len: usize,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
    href: Vec<Complex<f64>>,
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    geometry: Option<Geometry>,
    /// `[channel][span]` input in volts.
    x: Vec<f64>,
    /// `[channel][u_len]` correlated channels.
    u: Vec<f64>,
    /// `[recording][depth][W]` focused correlated windows.
    c: Vec<f64>,
    /// Thesis path: beamformed recordings `[recording][span]` and σ².
    y: Vec<f64>,
    var: Vec<f64>,
}

impl std::fmt::Debug for PointProcessor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointProcessor")
            .field("mode", &self.cfg.mode)
            .field("fs", &self.fs)
            .field("channels", &self.channels)
            .field("n", &self.n)
            .field("fft_len", &self.fft_len)
            .finish()
    }
}

impl PointProcessor {
    /// A processor for recordings of `channels × n` samples at `fs` Hz, correlated with
    /// `reference` (from [`transmit_reference`] with `cfg.notch`).
    pub fn new(
        cfg: &ProcessingConfig,
        fs: f64,
        channels: usize,
        n: usize,
        reference: Vec<f64>,
    ) -> Result<Self, ProcessError> {
        if !(fs.is_finite() && fs > 0.0) {
            return Err(ProcessError::Invalid(format!("sample rate {fs} Hz")));
        }
        if channels == 0 || n == 0 {
            return Err(ProcessError::Invalid(format!(
                "{channels} channels × {n} samples"
            )));
        }
        if reference.is_empty() {
            return Err(ProcessError::Invalid("empty transmit reference".into()));
        }
        if cfg.bin_count() == 0 {
            return Err(ProcessError::Invalid("no depth bins".into()));
        }
        let mut planner = FftPlanner::new();
        let dummy = planner.plan_fft_forward(1);
        Ok(Self {
            cfg: cfg.clone(),
            fs,
            channels,
            n,
            reference_len: reference.len(),
            reference,
            fft_len: 0,
            fwd: dummy.clone(),
            inv: dummy,
            href: Vec::new(),
            buf: Vec::new(),
            scratch: Vec::new(),
            geometry: None,
            x: Vec::new(),
            u: Vec::new(),
            c: Vec::new(),
            y: Vec::new(),
            var: Vec::new(),
        })
    }

    /// Rings used: the channels that have a ring radius.
    fn rings(&self) -> usize {
        self.channels.min(MIC_RING_RADII_MM.len())
    }

    fn prepare(&mut self, c_m_s: f64) {
        if self
            .geometry
            .as_ref()
            .is_some_and(|g| g.c_m_s.to_bits() == c_m_s.to_bits())
        {
            return;
        }
        let cfg = &self.cfg;
        let fs = self.fs;
        let w = cfg.window_samples as i64;
        let bins = cfg.bin_count();
        let rings = self.rings();
        let mode = cfg.mode;
        let samples = |s: f64| s * fs;
        let rx = |i: usize, m: usize| {
            samples(ring_delay_s(
                MIC_RING_RADII_MM[m],
                cfg.bin_centre_mm(i),
                c_m_s,
            ))
        };
        let tx = |i: usize| -> Vec<f64> {
            TX_RING_RADII_MM
                .iter()
                .map(|&r| samples(ring_delay_s(r, cfg.bin_centre_mm(i), c_m_s)))
                .collect()
        };
        let (channels, taps) = match mode {
            ProcessingMode::Far => (1, Taps::build(bins, 1, |_, _| vec![0.0])),
            ProcessingMode::Near => (rings, Taps::build(bins, rings, |i, m| vec![rx(i, m)])),
            ProcessingMode::NearTx => (
                rings,
                Taps::build(bins, rings, |i, m| {
                    let d = rx(i, m);
                    tx(i).into_iter().map(|t| t + d).collect()
                }),
            ),
        };
        let mut taps = taps;
        let mut tx_taps = match mode {
            ProcessingMode::NearTx => Taps::build(bins, 1, |i, _| tx(i)),
            _ => Taps::build(bins, 1, |_, _| vec![0.0]),
        };
        if mode == ProcessingMode::NearTx {
            // Scale each depth's template h_z to the energy of h (see the module docs).
            let energy = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>();
            let e_h = energy(&self.reference);
            for i in 0..bins {
                let (t0, j_len) = tx_taps.index[i];
                let g = &tx_taps.taps[t0..t0 + j_len];
                let mut hz = vec![0.0; self.reference.len() + j_len - 1];
                for (k, &hv) in self.reference.iter().enumerate() {
                    for (j, &gv) in g.iter().enumerate() {
                        hz[k + j] += hv * gv;
                    }
                }
                let e_z = energy(&hz);
                if e_z > 0.0 && e_h > 0.0 {
                    let s = (e_h / e_z).sqrt();
                    tx_taps.scale_depth(i, 1, s);
                    taps.scale_depth(i, channels, s);
                }
            }
        }
        let starts: Vec<i64> = (0..bins)
            .map(|i| {
                let centre = 2.0 * cfg.bin_centre_mm(i) / 1000.0 / c_m_s * fs;
                (centre - (w as f64 - 1.0) / 2.0).round() as i64
            })
            .collect();
        let lo = 1 - KERNEL_HALF;
        let s0 = starts.iter().map(|s| s + lo).min().unwrap_or(0);
        let end = starts
            .iter()
            .zip(taps.index.iter().zip(&tx_taps.index))
            .map(|(s, ((_, j), (_, jt)))| s + lo + w + (*j.max(jt) as i64))
            .max()
            .unwrap_or(0);
        let u_len = (end - s0).max(1) as usize;
        let span = u_len + self.reference_len - 1;
        // Thesis σ² path groups: rounded RX delays per depth.
        let mut groups: Vec<Vec<i64>> = Vec::new();
        let mut group_of = Vec::with_capacity(bins);
        for i in 0..bins {
            let v: Vec<i64> = match mode {
                ProcessingMode::Far => vec![0; rings],
                _ => (0..rings).map(|m| rx(i, m).round() as i64).collect(),
            };
            let g = match groups.iter().position(|g| *g == v) {
                Some(g) => g,
                None => {
                    groups.push(v);
                    groups.len() - 1
                }
            };
            group_of.push(g);
        }
        let max_rounded = groups.iter().flatten().copied().max().unwrap_or(0).max(0) as usize;
        let fft_len = (span + max_rounded).next_power_of_two();
        if fft_len != self.fft_len {
            let mut planner = FftPlanner::new();
            self.fwd = planner.plan_fft_forward(fft_len);
            self.inv = planner.plan_fft_inverse(fft_len);
            self.fft_len = fft_len;
            let mut h: Vec<Complex<f64>> = self
                .reference
                .iter()
                .map(|&v| Complex::new(v, 0.0))
                .collect();
            h.resize(fft_len, Complex::new(0.0, 0.0));
            self.scratch = vec![
                Complex::new(0.0, 0.0);
                self.fwd
                    .get_inplace_scratch_len()
                    .max(self.inv.get_inplace_scratch_len())
            ];
            self.fwd.process_with_scratch(&mut h, &mut self.scratch);
            let scale = 1.0 / fft_len as f64;
            self.href = h.iter().map(|v| v.conj() * scale).collect();
            self.buf = vec![Complex::new(0.0, 0.0); fft_len];
        }
        self.geometry = Some(Geometry {
            c_m_s,
            starts,
            s0,
            u_len,
            span,
            channels,
            taps,
            groups,
            group_of,
            tx_taps,
        });
    }

    /// Processes one point: see the module docs. Checks every recording's shape first.
    pub fn process(&mut self, point: &PointSignals<'_>) -> Result<PointProfile, ProcessError> {
        if point.recordings.is_empty() {
            return Err(ProcessError::NoRecordings);
        }
        if point.channel_count != self.channels
            || point.samples_per_channel != self.n
            || point.sample_rate_hz.to_bits() != self.fs.to_bits()
        {
            return Err(ProcessError::Invalid(format!(
                "{} channels × {} samples at {} Hz, the processor is for {} × {} at {} Hz",
                point.channel_count,
                point.samples_per_channel,
                point.sample_rate_hz,
                self.channels,
                self.n,
                self.fs
            )));
        }
        let want = self.channels * self.n;
        for (index, r) in point.recordings.iter().enumerate() {
            if r.len() != want {
                return Err(ProcessError::Malformed {
                    index,
                    reason: format!("{} samples, expected {want}", r.len()),
                });
            }
        }
        if !(point.volts_per_count.is_finite() && point.volts_per_count > 0.0) {
            return Err(ProcessError::Invalid(format!(
                "volts per count {}",
                point.volts_per_count
            )));
        }
        // Rounded to 0.01 m/s so that points whose temperatures differ by noise share
        // one geometry (the taps are rebuilt when c changes): at 1400 mm that moves a
        // window by at most 0.05 samples.
        let c = (speed_of_sound_m_s(point.temperature_c) * 100.0).round() / 100.0;
        if !(c.is_finite() && c > 100.0) {
            return Err(ProcessError::Invalid(format!(
                "temperature {} °C",
                point.temperature_c
            )));
        }
        self.prepare(c);
        let Some(g) = self.geometry.take() else {
            return Err(ProcessError::Invalid("no geometry".into()));
        };
        let out = self.run(&g, point);
        self.geometry = Some(g);
        Ok(out)
    }

    /// Fills `self.x` from recording `rec` (volts; averaged over the rings in far mode).
    fn load(&mut self, g: &Geometry, rec: &[i16], vpc: f64) {
        let rings = self.rings();
        let n = self.n as i64;
        self.x.clear();
        self.x.resize(g.channels * g.span, 0.0);
        // Overlap of [s0, s0 + span) with [0, n).
        let a = g.s0.max(0);
        let b = (g.s0 + g.span as i64).min(n);
        if b <= a {
            return;
        }
        let (off, len) = ((a - g.s0) as usize, (b - a) as usize);
        if g.channels == 1 {
            let scale = vpc / rings as f64;
            let dst = &mut self.x[off..off + len];
            for m in 0..rings {
                let src = &rec[m * self.n + a as usize..m * self.n + b as usize];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d += f64::from(s);
                }
            }
            dst.iter_mut().for_each(|d| *d *= scale);
        } else {
            let scale = vpc / rings as f64;
            for m in 0..rings {
                let src = &rec[m * self.n + a as usize..m * self.n + b as usize];
                let dst = &mut self.x[m * g.span + off..m * g.span + off + len];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d = f64::from(s) * scale;
                }
            }
        }
    }

    /// Correlates the `channels` rows of `src` (row length `row`) with `h'` into `dst`
    /// (rows of `u_len`), two rows per complex FFT.
    fn correlate_rows(&mut self, src_is_x: bool, rows: usize, row: usize, u_len: usize) {
        let mut dst = std::mem::take(&mut self.u);
        dst.clear();
        dst.resize(rows * u_len, 0.0);
        let src = if src_is_x {
            std::mem::take(&mut self.x)
        } else {
            std::mem::take(&mut self.var)
        };
        let zero = Complex::new(0.0, 0.0);
        let mut m = 0;
        while m < rows {
            let pair = m + 1 < rows;
            self.buf.iter_mut().for_each(|v| *v = zero);
            for (t, v) in self.buf.iter_mut().enumerate().take(row) {
                v.re = src[m * row + t];
                if pair {
                    v.im = src[(m + 1) * row + t];
                }
            }
            self.fwd
                .process_with_scratch(&mut self.buf, &mut self.scratch);
            for (v, h) in self.buf.iter_mut().zip(&self.href) {
                *v *= h;
            }
            self.inv
                .process_with_scratch(&mut self.buf, &mut self.scratch);
            for (q, v) in self.buf.iter().take(u_len).enumerate() {
                dst[m * u_len + q] = v.re;
                if pair {
                    dst[(m + 1) * u_len + q] = v.im;
                }
            }
            m += 2;
        }
        if src_is_x {
            self.x = src;
        } else {
            self.var = src;
        }
        self.u = dst;
    }

    /// Focuses `self.u` (rows `channels`) with `taps` into `out` (`[depth][W]`).
    fn focus(&self, g: &Geometry, taps: &Taps, channels: usize, out: &mut [f64]) {
        let w = self.cfg.window_samples;
        let lo = 1 - KERNEL_HALF;
        for (i, &(t0, j_len)) in taps.index.iter().enumerate() {
            let base = (g.starts[i] + lo - g.s0) as usize;
            let o = &mut out[i * w..(i + 1) * w];
            o.iter_mut().for_each(|v| *v = 0.0);
            for m in 0..channels {
                let tp = &taps.taps[t0 + m * j_len..t0 + (m + 1) * j_len];
                let row = &self.u[m * g.u_len + base..m * g.u_len + base + w + j_len - 1];
                // Tap-major: each tap is one contiguous multiply-add over the window,
                // which vectorises.
                for (j, &t) in tp.iter().enumerate() {
                    for (v, &a) in o.iter_mut().zip(&row[j..j + w]) {
                        *v += t * a;
                    }
                }
            }
        }
    }

    fn run(&mut self, g: &Geometry, point: &PointSignals<'_>) -> PointProfile {
        let w = self.cfg.window_samples;
        let bins = g.starts.len();
        let r_count = point.recordings.len();
        let per_rec = bins * w;
        let correlated = self.cfg.variance_method == VarianceMethod::Correlated;
        let mut c = std::mem::take(&mut self.c);
        c.clear();
        let mut mean_rms = vec![0.0; bins];
        let mut variance = vec![0.0; bins];
        if correlated {
            c.resize(r_count * per_rec, 0.0);
            for (r, rec) in point.recordings.iter().enumerate() {
                self.load(g, rec, point.volts_per_count);
                self.correlate_rows(true, g.channels, g.span, g.u_len);
                self.focus(
                    g,
                    &g.taps,
                    g.channels,
                    &mut c[r * per_rec..(r + 1) * per_rec],
                );
            }
            let inv_r = 1.0 / r_count as f64;
            for i in 0..bins {
                let (mut p_mean, mut p_var, mut p_all) = (0.0, 0.0, 0.0);
                for n in 0..w {
                    let k = i * w + n;
                    let mu = (0..r_count).map(|r| c[r * per_rec + k]).sum::<f64>() * inv_r;
                    let (mut v, mut e) = (0.0, 0.0);
                    for r in 0..r_count {
                        let s = c[r * per_rec + k];
                        v += (s - mu) * (s - mu);
                        e += s * s;
                    }
                    p_mean += mu * mu;
                    p_var += v * inv_r;
                    p_all += e * inv_r;
                }
                mean_rms[i] = (p_mean / w as f64).sqrt();
                variance[i] = if p_all > 0.0 { p_var / p_all } else { 0.0 };
            }
        } else {
            // Mean: the recordings averaged per channel, then one pass.
            c.resize(per_rec, 0.0);
            let mut acc = vec![0.0; g.channels * g.span];
            for rec in point.recordings {
                self.load(g, rec, point.volts_per_count);
                acc.iter_mut().zip(&self.x).for_each(|(a, x)| *a += x);
            }
            let inv_r = 1.0 / r_count as f64;
            acc.iter_mut().for_each(|a| *a *= inv_r);
            self.x = acc;
            self.correlate_rows(true, g.channels, g.span, g.u_len);
            self.focus(g, &g.taps, g.channels, &mut c);
            for (i, m) in mean_rms.iter_mut().enumerate() {
                *m = (c[i * w..(i + 1) * w].iter().map(|v| v * v).sum::<f64>() / w as f64).sqrt();
            }
            self.thesis_variance(g, point, &mut variance);
        }
        self.c = c;
        PointProfile {
            mean_rms,
            variance,
            speed_of_sound_m_s: g.c_m_s,
        }
    }

    /// The thesis's variance: σ²[n] of the recordings beamformed with rounded delays,
    /// per group of depths, processed like the mean.
    fn thesis_variance(&mut self, g: &Geometry, point: &PointSignals<'_>, out: &mut [f64]) {
        let w = self.cfg.window_samples;
        let rings = self.rings();
        let r_count = point.recordings.len();
        let n = self.n as i64;
        let scale = point.volts_per_count / rings as f64;
        let mut win = vec![0.0; g.starts.len() * w];
        for (gi, delays) in g.groups.iter().enumerate() {
            // Beamform every recording over the span with integer advances.
            self.y.clear();
            self.y.resize(r_count * g.span, 0.0);
            for (r, rec) in point.recordings.iter().enumerate() {
                let y = &mut self.y[r * g.span..(r + 1) * g.span];
                for (m, &d) in delays.iter().enumerate().take(rings) {
                    let ch = &rec[m * self.n..(m + 1) * self.n];
                    for (t, v) in y.iter_mut().enumerate() {
                        let s = g.s0 + t as i64 + d;
                        if (0..n).contains(&s) {
                            *v += f64::from(ch[s as usize]);
                        }
                    }
                }
                y.iter_mut().for_each(|v| *v *= scale);
            }
            let mut var = std::mem::take(&mut self.var);
            var.clear();
            var.resize(g.span, 0.0);
            let inv_r = 1.0 / r_count as f64;
            for (t, v) in var.iter_mut().enumerate() {
                let mu = (0..r_count).map(|r| self.y[r * g.span + t]).sum::<f64>() * inv_r;
                *v = (0..r_count)
                    .map(|r| (self.y[r * g.span + t] - mu).powi(2))
                    .sum::<f64>()
                    * inv_r;
            }
            self.var = var;
            self.correlate_rows(false, 1, g.span, g.u_len);
            self.focus(g, &g.tx_taps, 1, &mut win);
            for (i, o) in out.iter_mut().enumerate() {
                if g.group_of[i] == gi {
                    *o = (win[i * w..(i + 1) * w].iter().map(|v| v * v).sum::<f64>() / w as f64)
                        .sqrt();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::waveform::Chirp;

    const FS: f64 = 225_000.0;
    const N: usize = 4500;
    const TEMP_C: f64 = 20.0;

    fn waveform() -> Waveform {
        Chirp::default().to_waveform(1, 10.0 / 32768.0)
    }

    /// One recording of an on-axis point reflector at `z_mm` (plus a `shift_mm` of
    /// motion): ring `m` hears the band-passed chirp from every transducer ring `k` after
    /// `(√(r_k² + z²) + √(r_m² + z²))/c`, fractional delays exact.
    fn reflector(z_mm: f64, amp: f64) -> Vec<i16> {
        let chirp = Chirp::default();
        let c = speed_of_sound_m_s(TEMP_C);
        let filter = TransducerFilter::new(FS);
        let mut out = vec![0i16; 12 * N];
        for (m, rm) in MIC_RING_RADII_MM.iter().enumerate() {
            let mut ch = vec![0.0; N];
            for rk in TX_RING_RADII_MM {
                let tau =
                    ((rk * rk + z_mm * z_mm).sqrt() + (rm * rm + z_mm * z_mm).sqrt()) / 1000.0 / c;
                for (i, v) in ch.iter_mut().enumerate() {
                    *v += chirp.value_at(i as f64 / FS - tau) / TX_RING_RADII_MM.len() as f64;
                }
            }
            filter.apply(&mut ch);
            for (o, v) in out[m * N..(m + 1) * N].iter_mut().zip(&ch) {
                *o = (amp * v).round() as i16;
            }
        }
        out
    }

    fn process(cfg: &ProcessingConfig, recs: &[Vec<i16>]) -> PointProfile {
        let refs: Vec<&[i16]> = recs.iter().map(|r| r.as_slice()).collect();
        let h = transmit_reference(&waveform(), FS, cfg.notch);
        let mut p = PointProcessor::new(cfg, FS, 12, N, h).expect("test value");
        p.process(&PointSignals {
            sample_rate_hz: FS,
            channel_count: 12,
            samples_per_channel: N,
            volts_per_count: 10.0 / 32768.0,
            temperature_c: TEMP_C,
            recordings: &refs,
        })
        .expect("test value")
    }

    fn argmax(v: &[f64]) -> usize {
        v.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i)
    }

    fn cfg(mode: ProcessingMode) -> ProcessingConfig {
        ProcessingConfig {
            mode,
            ..ProcessingConfig::default()
        }
    }

    #[test]
    fn a_point_reflector_is_recovered_within_one_bin_in_every_mode() {
        for z in [612.0, 1003.0, 1187.0] {
            let rec = reflector(z, 8000.0);
            for mode in [
                ProcessingMode::Far,
                ProcessingMode::Near,
                ProcessingMode::NearTx,
            ] {
                for method in [VarianceMethod::Correlated, VarianceMethod::Thesis] {
                    let c = ProcessingConfig {
                        variance_method: method,
                        ..cfg(mode)
                    };
                    let p = process(&c, &[rec.clone(), rec.clone()]);
                    assert_eq!(p.mean_rms.len(), 89);
                    let got = c.bin_centre_mm(argmax(&p.mean_rms));
                    assert!(
                        (got - z).abs() <= c.bin_mm,
                        "{mode:?} {method:?}: reflector at {z} mm found at {got} mm"
                    );
                }
            }
        }
    }

    #[test]
    fn near_field_focusing_gains_over_the_far_field_sum_close_to_the_array() {
        // At 600 mm the outer rings hear the echo ≈ 3 samples late: the plain mean loses
        // coherence, focusing (advancing outer rings) recovers it. TX compensation (its
        // template at h's energy) keeps the on-axis peak: the thesis's gain from it is
        // lateral (beamwidth, sidelobes), not on axis.
        let rec = reflector(600.0, 8000.0);
        let peak = |mode| {
            let p = process(&cfg(mode), std::slice::from_ref(&rec));
            p.mean_rms.iter().fold(0.0_f64, |m, &v| m.max(v))
        };
        let (far, near, near_tx) = (
            peak(ProcessingMode::Far),
            peak(ProcessingMode::Near),
            peak(ProcessingMode::NearTx),
        );
        assert!(near > 1.05 * far, "near {near} far {far}");
        assert!(near_tx > 0.98 * near, "near-tx {near_tx} near {near}");
    }

    /// Brute force: every channel advanced by `Δ_m(z)` exactly in the frequency domain
    /// (`X_m(ω)·e^{+iωΔ_m}`), averaged, correlated in the time domain with `h'`.
    fn brute_force_rms(rec: &[i16], z: f64, cfg: &ProcessingConfig) -> f64 {
        let c = speed_of_sound_m_s(TEMP_C);
        let nfft = 8192;
        let mut planner = FftPlanner::new();
        let fwd = planner.plan_fft_forward(nfft);
        let inv = planner.plan_fft_inverse(nfft);
        let mut y = vec![0.0; N];
        for (m, rm) in MIC_RING_RADII_MM.iter().enumerate() {
            let d = ring_delay_s(*rm, z, c) * FS;
            let mut b: Vec<Complex<f64>> = rec[m * N..(m + 1) * N]
                .iter()
                .map(|&s| Complex::new(f64::from(s), 0.0))
                .collect();
            b.resize(nfft, Complex::new(0.0, 0.0));
            fwd.process(&mut b);
            for (k, v) in b.iter_mut().enumerate() {
                let f = if k <= nfft / 2 {
                    k as f64
                } else {
                    k as f64 - nfft as f64
                };
                *v *= Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * d / nfft as f64);
            }
            inv.process(&mut b);
            for (o, v) in y.iter_mut().zip(&b) {
                *o += v.re / nfft as f64 / 12.0 * 10.0 / 32768.0;
            }
        }
        let h = transmit_reference(&waveform(), FS, cfg.notch);
        let r = crate::matched_filter(&y, &h);
        let centre = 2.0 * z / 1000.0 / c * FS;
        let start = (centre - (cfg.window_samples as f64 - 1.0) / 2.0).round() as usize;
        let w = &r[start..start + cfg.window_samples];
        (w.iter().map(|v| v * v).sum::<f64>() / w.len() as f64).sqrt()
    }

    #[test]
    fn near_field_delays_match_the_formula_against_a_brute_force_beamformer() {
        let c = cfg(ProcessingMode::Near);
        let rec = reflector(700.0, 8000.0);
        let p = process(&c, std::slice::from_ref(&rec));
        for i in [10usize, 19, 20, 21, 50] {
            let z = c.bin_centre_mm(i);
            let want = brute_force_rms(&rec, z, &c);
            let got = p.mean_rms[i];
            assert!(
                (got - want).abs() <= 0.01 * want.max(1e-3 * p.mean_rms[19]),
                "bin {i} ({z} mm): pipeline {got}, brute force {want}"
            );
        }
    }

    #[test]
    fn the_notch_removes_40_khz_and_passes_the_chirp_band() {
        let gain = |f: f64| {
            let mut x: Vec<f64> = (0..20_000)
                .map(|i| (2.0 * std::f64::consts::PI * f * i as f64 / FS).sin())
                .collect();
            Notch::new(FS).apply(&mut x);
            let tail = &x[10_000..];
            (2.0 * tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt()
        };
        assert!(gain(40_000.0) < 1e-3, "{} at 40 kHz", gain(40_000.0));
        for f in [50_000.0, 55_000.0, 60_000.0] {
            assert!(gain(f) > 0.9, "{} at {f} Hz", gain(f));
        }
    }

    #[test]
    fn identical_recordings_have_zero_variance_and_moving_ones_do_not() {
        let still = reflector(1000.0, 8000.0);
        for mode in [ProcessingMode::Far, ProcessingMode::NearTx] {
            for method in [VarianceMethod::Correlated, VarianceMethod::Thesis] {
                let c = ProcessingConfig {
                    variance_method: method,
                    ..cfg(mode)
                };
                let p = process(&c, &vec![still.clone(); 5]);
                let top = argmax(&p.mean_rms);
                let scale = match method {
                    VarianceMethod::Correlated => 1.0,
                    VarianceMethod::Thesis => p.mean_rms[top].powi(2),
                };
                assert!(
                    p.variance.iter().all(|&v| v.abs() <= 1e-12 * scale),
                    "{mode:?} {method:?}: {:?}",
                    p.variance.iter().fold(0.0_f64, |m, &v| m.max(v))
                );
                // The same reflector moving by up to ± 3 cm between recordings.
                let moving: Vec<Vec<i16>> = [0.0, 30.0, -20.0, 10.0, -30.0]
                    .iter()
                    .map(|d| reflector(1000.0 + d, 8000.0))
                    .collect();
                let p = process(&c, &moving);
                let top = argmax(&p.mean_rms);
                if method == VarianceMethod::Correlated {
                    assert!(p.variance[top] > 0.3, "{mode:?}: q {}", p.variance[top]);
                } else {
                    assert!(p.variance[top] > 0.0);
                }
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors_not_guesses() {
        let c = cfg(ProcessingMode::Far);
        let h = transmit_reference(&waveform(), FS, true);
        let mut p = PointProcessor::new(&c, FS, 12, N, h.clone()).expect("test value");
        let short = vec![0i16; 100];
        let sig = |recs| PointSignals {
            sample_rate_hz: FS,
            channel_count: 12,
            samples_per_channel: N,
            volts_per_count: 1e-3,
            temperature_c: TEMP_C,
            recordings: recs,
        };
        assert_eq!(p.process(&sig(&[])), Err(ProcessError::NoRecordings));
        assert!(matches!(
            p.process(&sig(&[&short])),
            Err(ProcessError::Malformed { index: 0, .. })
        ));
        assert!(PointProcessor::new(&c, 0.0, 12, N, h.clone()).is_err());
        assert!(PointProcessor::new(&c, FS, 12, N, Vec::new()).is_err());
        // A waveform without its chirp is resampled from its DAC samples.
        let mut w = waveform();
        w.chirp = None;
        let from_samples = transmit_reference(&w, FS, true);
        assert_eq!(from_samples.len(), h.len());
        let err: f64 = from_samples
            .iter()
            .zip(&h)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.05, "{err}");
    }
}
