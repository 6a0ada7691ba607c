//! The array echo model behind [`crate::SimDaq`] (`sim.world.echo_model = "array"`):
//! every transducer → scatterer → microphone path of the thesis's array
//! ([`crate::array`] for the geometry and its assumptions).
//!
//! For a point scatterer at `p` with reflectivity `ρ`, ADC channel `m` (microphone ring
//! `m + 1`) records, in the frequency domain,
//!
//! `Y_m(f) = G·ρ·W(f)·H(f)·T(f)·R_m(f)`, with
//! `T(f) = (1/160)·Σ_i D(θ_i, f)·e^{−α(f)·d_i}·e^{−iω(d_i/c + δ_ring(i))}/d_i` and
//! `R_m(f) = (1/n_m)·Σ_{j ∈ ring m} e^{−α(f)·d_j}·e^{−iω·d_j/c}/d_j`,
//!
//! `W` the DAC waveform's spectrum, `H` the transducer model ([`transducer_response`],
//! exact, on transmit only), `d_i`, `d_j` the element–scatterer distances, `θ_i` the
//! angle off the transducer's axis, `D` the piston directivity, `α(f)` ISO 9613-1 air
//! absorption ([`air_absorption_db_m`]) at every frequency for the world's true
//! temperature and the simulated humidity (50 %), `c` from the same temperature
//! ([`speed_of_sound_m_s`]), `δ_ring` the per-ring transmit delays (0: focused at
//! infinity, as in the thesis). Because absorption and spreading factor per leg, the sum
//! over all 160 × 204 pairs is exactly the product of the two sums. Delays are exact
//! (phases, never rounded to samples). Assumptions:
//! - Every transducer is driven by the mean of the DAC channels (the thesis drives half
//!   the rings from each channel with the same signal).
//! - The microphones of a ring are wired in parallel, so the channel is their mean.
//! - The overall gain `G` ([`ARRAY_ECHO_GAIN_COUNTS_MM2`]) is calibrated so that a
//!   single 8 mm berry on axis at 1100 mm gives the simple model's ≈ 300 counts peak for
//!   the default full-scale chirp (tested), i.e. it is an assumption, not a measurement.
//! - Scatterers are the simple model's ([`crate::echo`]): a berry is a point at its
//!   specular point (reflectivity `radius / 8 mm`), a leaf seven diffuse points; the
//!   reflectivity does not depend on frequency or on the TX/RX angles.
//! - Shadowing: a berry's echo is multiplied by `v²`, `v` the fraction of 17 straight
//!   lines from points of the array aperture (its centre and 8 points on each of the
//!   37.5 mm and 75 mm circles) to the berry's specular point that miss every leaf disc
//!   (leaves opaque, at their positions at the first recording of a gantry point: the
//!   fan's sway changes the shadow little and is not followed). Leaves are not shadowed,
//!   berries do not shadow each other, no multiple reflections.
//! - Direct coupling, from the geometry: every transducer → microphone pair along the
//!   array face (θ = 90° directivity, spreading and absorption over the in-plane
//!   distance, at least 10 mm, a transducer's face), band-passed like the echoes; the
//!   strongest channel is scaled to [`COUPLING_COUNTS`] peak for a full-scale chirp
//!   (ring 10, whose microphones interleave with the transducer ring at the same
//!   radius; ring 1 gets about a fifth of it) and the others keep their geometric
//!   ratios, so the coupling never clips. Added to it, as in the simple model, the
//!   transducers' structural ringing at 40 kHz (through the board, not the air:
//!   [`RINGING_COUNTS`]·√(15 mm / r), 0.5 ms decay), which with the coupling blinds the
//!   first ≈ 500 mm (tested). The coupling is recomputed when the temperature moves by
//!   0.5 °C. Elements may overlap where a transducer and a microphone ring share a
//!   radius: the model ignores element size except in the directivity and that 10 mm.
//! - Noise: white, approximately Gaussian, `world.adc_noise_counts` RMS; then 16-bit
//!   quantisation with clipping at the ADC's codes (−32768, 32767).
//!
//! Speed: the spectra are evaluated only over the band where `|W·H|` exceeds 10⁻³ of its
//! peak. Per scatterer the slowly varying part `T·R_m·e^{+iωτ₀}` (bulk delay `τ₀`
//! removed) is computed on a coarse frequency grid, spaced so that the residual phase
//! (the spread of the element delays around `τ₀`) moves by at most 0.2 rad between
//! points, and interpolated linearly in between (≈ 0.5 % error); the bulk delay is
//! applied exactly per bin. The berries' spectra and the coupling are cached per
//! gantry position and temperature (within 0.005 °C) as in the simple model; a
//! recording costs the leaves, one inverse FFT per two channels, the noise and the
//! quantisation.

use crate::array::{
    piston_directivity, ArrayGeometry, MIC_RING_COUNTS, TRANSDUCER_APERTURE_RADIUS_MM,
    TX_RING_RADII_MM,
};
use crate::echo::{
    berry_reflectors, cheap_gaussian, interpolate_mean, leaf_reflectors, quantise, Reflector,
    COUPLING_COUNTS, RINGING_COUNTS,
};
use crate::fft::{cmul, Fft, C64};
use crate::geometry::{self, Vec3};
use crate::world::Snapshot;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use std::f64::consts::TAU;
use vinescan_protocol::acoustics::{
    air_absorption_db_m, speed_of_sound_m_s, transducer_response, MIC_RING_RADII_MM,
};
use vinescan_protocol::waveform::Waveform;

/// Echo gain `G`, counts · mm², for a unit-amplitude transmission (assumption,
/// calibrated against the simple model; module docs).
pub const ARRAY_ECHO_GAIN_COUNTS_MM2: f64 = 4.3e9;
/// Spectra are kept where `|W·H|` exceeds this fraction of its peak.
const BAND_THRESHOLD: f64 = 1e-3;
/// Largest residual phase step between coarse frequency points, rad.
const MAX_PHASE_STEP_RAD: f64 = 0.2;
/// Largest coarse step, bins.
const MAX_STRIDE: usize = 32;
const TEMPERATURE_TOLERANCE_C: f64 = 0.005;
const COUPLING_TEMPERATURE_TOLERANCE_C: f64 = 0.5;
const MIN_COUPLING_DISTANCE_MM: f64 = 10.0;
const RINGING_TAU_S: f64 = 0.5e-3;
const RINGING_HZ: f64 = 40_000.0;
/// Aperture points for the shadow test: the centre and 8 on each circle.
const SHADOW_CIRCLES_MM: [f64; 2] = [37.5, 75.0];
const SHADOW_POINTS_PER_CIRCLE: usize = 8;

/// The waveform's spectrum over the band, and the FFT.
#[derive(Debug)]
struct Spectral {
    source: Waveform,
    fft: Fft,
    k_lo: usize,
    /// `W(f)·H(f)` per band bin, from `k_lo`.
    base: Vec<C64>,
    /// Peak of the waveform, full-scale units.
    peak: f64,
}

impl Spectral {
    fn new(w: &Waveform, fs: f64, samples: usize) -> Spectral {
        let len = (w.duration_s() * fs).ceil() as usize + 1;
        let fft = Fft::new(samples + len + 512);
        let n = fft.len();
        let mut x = vec![[0.0, 0.0]; n];
        let mut peak = 0.0f64;
        for (i, v) in x.iter_mut().enumerate().take(len.min(n)) {
            let t = i as f64 / fs;
            let s = match &w.chirp {
                Some(c) => c.amplitude * c.value_at(t),
                None => interpolate_mean(w, t),
            };
            peak = peak.max(s.abs());
            v[0] = s;
        }
        fft.run(&mut x, false);
        let wh: Vec<C64> = (0..=n / 2)
            .map(|k| cmul(x[k], transducer_response(k as f64 * fs / n as f64)))
            .collect();
        let top = wh.iter().fold(0.0f64, |m, v| m.max(v[0].hypot(v[1])));
        let keep = |v: &C64| v[0].hypot(v[1]) > BAND_THRESHOLD * top;
        let k_lo = wh.iter().position(keep).unwrap_or(1).max(1);
        let k_hi = wh
            .iter()
            .rposition(keep)
            .unwrap_or(k_lo)
            .max(k_lo)
            .min(n / 2 - 1);
        Spectral {
            source: w.clone(),
            fft,
            k_lo,
            base: wh[k_lo..=k_hi].to_vec(),
            peak,
        }
    }

    fn bins(&self) -> usize {
        self.base.len()
    }
}

/// Speed of sound and absorption for one temperature.
#[derive(Debug)]
struct Medium {
    temperature_c: f64,
    /// mm/s.
    c_mm_s: f64,
    /// Absorption per bin from `k_lo`, nepers per mm (covers the band plus a stride).
    alpha_np_mm: Vec<f64>,
}

impl Medium {
    fn new(sp: &Spectral, fs: f64, temperature_c: f64) -> Medium {
        let n = sp.fft.len();
        let alpha_np_mm = (0..sp.bins() + MAX_STRIDE + 1)
            .map(|b| {
                let f = (sp.k_lo + b) as f64 * fs / n as f64;
                air_absorption_db_m(f, temperature_c, crate::env::RELATIVE_HUMIDITY_PCT)
                    / 1000.0
                    / 20.0
                    * std::f64::consts::LN_10
            })
            .collect();
        Medium {
            temperature_c,
            c_mm_s: speed_of_sound_m_s(temperature_c) * 1000.0,
            alpha_np_mm,
        }
    }
}

/// Berries' spectrum for one gantry position and temperature.
#[derive(Debug)]
struct StaticSpectrum {
    vine_offset_mm: [f64; 2],
    temperature_c: f64,
    spectrum: Vec<C64>,
}

/// Direct coupling and ringing, time domain, for one temperature.
#[derive(Debug)]
struct Coupling {
    temperature_c: f64,
    samples: Vec<f32>,
}

/// Per-scatterer work buffers.
#[derive(Debug, Default)]
struct Scratch {
    /// `(distance mm, sin²θ, delay s)` per transducer.
    tx: Vec<[f64; 3]>,
    /// `(distance mm, delay s, ring)` per microphone of a recorded ring.
    rx: Vec<(f64, f64, usize)>,
    t: Vec<C64>,
    r: Vec<C64>,
    k: Vec<C64>,
    ph: Vec<C64>,
    wq: Vec<f64>,
    aq: Vec<f64>,
}

/// Synthesises recordings with the array; owned by one [`crate::SimDaq`].
#[derive(Debug)]
pub(crate) struct ArrayEchoModel {
    fs: f64,
    samples: usize,
    channels: usize,
    noise_counts: f64,
    rng: SmallRng,
    geom: ArrayGeometry,
    tx_ring_delays_s: [f64; TX_RING_RADII_MM.len()],
    spectral: Option<Spectral>,
    medium: Option<Medium>,
    coupling: Option<Coupling>,
    cache: Option<StaticSpectrum>,
    scratch: Scratch,
}

impl ArrayEchoModel {
    pub(crate) fn new(
        fs: f64,
        samples: usize,
        channels: usize,
        noise_counts: f64,
        seed: u64,
    ) -> Self {
        Self {
            fs,
            samples,
            channels: channels.min(MIC_RING_RADII_MM.len()),
            noise_counts,
            rng: SmallRng::seed_from_u64(seed),
            geom: ArrayGeometry::thesis(),
            tx_ring_delays_s: [0.0; TX_RING_RADII_MM.len()],
            spectral: None,
            medium: None,
            coupling: None,
            cache: None,
            scratch: Scratch::default(),
        }
    }

    /// Sets the per-ring transmit delays, s (ring 1 first; 0 = focused at infinity).
    #[cfg_attr(not(test), allow(dead_code))]
    pub(crate) fn set_tx_ring_delays_s(&mut self, delays: [f64; TX_RING_RADII_MM.len()]) {
        self.tx_ring_delays_s = delays;
        self.cache = None;
    }

    /// Makes the waveform tables and the medium current.
    fn prepare(&mut self, waveform: &Waveform, temperature_c: f64) {
        if self.spectral.as_ref().is_none_or(|s| s.source != *waveform) {
            self.spectral = Some(Spectral::new(waveform, self.fs, self.samples));
            self.medium = None;
            self.coupling = None;
            self.cache = None;
        }
        let Some(sp) = self.spectral.as_ref() else {
            return;
        };
        if self
            .medium
            .as_ref()
            .is_none_or(|m| (m.temperature_c - temperature_c).abs() > TEMPERATURE_TOLERANCE_C)
        {
            self.medium = Some(Medium::new(sp, self.fs, temperature_c));
        }
    }

    /// One recording of every channel, counts, channel-major.
    pub(crate) fn synthesize(&mut self, snap: &Snapshot, waveform: &Waveform) -> Vec<i16> {
        let signal = self.noiseless(snap, waveform);
        let sigma = self.noise_counts as f32;
        signal
            .iter()
            .map(|&v| quantise(v + sigma * cheap_gaussian(&mut self.rng)))
            .collect()
    }

    /// The recording before noise and quantisation.
    fn noiseless(&mut self, snap: &Snapshot, waveform: &Waveform) -> Vec<f32> {
        self.prepare(waveform, snap.temperature_c);
        let stale_coupling = self.coupling.as_ref().is_none_or(|c| {
            (c.temperature_c - snap.temperature_c).abs() > COUPLING_TEMPERATURE_TOLERANCE_C
        });
        if stale_coupling {
            let samples = self.coupling_samples();
            self.coupling = Some(Coupling {
                temperature_c: snap.temperature_c,
                samples,
            });
        }
        let stale = self.cache.as_ref().is_none_or(|s| {
            s.vine_offset_mm != snap.vine_offset_mm
                || (s.temperature_c - snap.temperature_c).abs() > TEMPERATURE_TOLERANCE_C
        });
        if stale {
            let spectrum = self.berry_spectrum(snap);
            self.cache = Some(StaticSpectrum {
                vine_offset_mm: snap.vine_offset_mm,
                temperature_c: snap.temperature_c,
                spectrum,
            });
        }
        let mut spectrum = match &self.cache {
            Some(s) => s.spectrum.clone(),
            None => vec![[0.0, 0.0]; self.channels * self.bins()],
        };
        for r in leaf_reflectors(snap) {
            self.add_scatterer(&mut spectrum, r.pos, r.reflectivity);
        }
        let mut out = self.to_time(&spectrum);
        if let Some(c) = &self.coupling {
            for (o, v) in out.iter_mut().zip(&c.samples) {
                *o += v;
            }
        }
        out
    }

    fn bins(&self) -> usize {
        self.spectral.as_ref().map_or(0, Spectral::bins)
    }

    /// The berries of `snap`, shadowed by its leaves, as a band spectrum.
    fn berry_spectrum(&mut self, snap: &Snapshot) -> Vec<C64> {
        let mut spectrum = vec![[0.0, 0.0]; self.channels * self.bins()];
        let discs: Vec<Disc> = snap
            .scene
            .leaves
            .iter()
            .zip(&snap.leaf_centres_mm)
            .map(|(l, c)| Disc {
                centre: *c,
                normal: l.normal,
                radius_mm: l.radius_mm,
            })
            .collect();
        let berries: Vec<Reflector> = berry_reflectors(snap);
        for b in berries {
            let v = visibility(b.pos, &discs);
            if v > 0.0 {
                self.add_scatterer(&mut spectrum, b.pos, b.reflectivity * v * v);
            }
        }
        spectrum
    }

    /// Adds one point scatterer's echo to `acc` (channel-major band spectra).
    fn add_scatterer(&mut self, acc: &mut [C64], pos: Vec3, reflectivity: f64) {
        let (Some(sp), Some(med)) = (self.spectral.as_ref(), self.medium.as_ref()) else {
            return;
        };
        if pos[2] <= 0.0 || reflectivity == 0.0 {
            return;
        }
        let nb = sp.bins();
        let n = sp.fft.len();
        let dw = TAU * self.fs / n as f64;
        let c = med.c_mm_s;
        let s = &mut self.scratch;
        let minmax = |v: &mut (f64, f64), x: f64| {
            v.0 = v.0.min(x);
            v.1 = v.1.max(x);
        };
        s.tx.clear();
        let mut tr = (f64::INFINITY, f64::NEG_INFINITY);
        let mut dsum_t = 0.0;
        for e in &self.geom.tx {
            let d = geometry::norm(geometry::sub(pos, e.pos));
            let cos = pos[2] / d;
            let tau = d / c + self.tx_ring_delays_s[e.ring];
            minmax(&mut tr, tau);
            dsum_t += d;
            s.tx.push([d, (1.0 - cos * cos).max(0.0), tau]);
        }
        s.rx.clear();
        let mut rr = (f64::INFINITY, f64::NEG_INFINITY);
        let mut dsum_r = 0.0;
        for e in self.geom.mics.iter().filter(|e| e.ring < self.channels) {
            let d = geometry::norm(geometry::sub(pos, e.pos));
            let tau = d / c;
            minmax(&mut rr, tau);
            dsum_r += d;
            s.rx.push((d, tau, e.ring));
        }
        if s.rx.is_empty() {
            return;
        }
        let dbar_t = dsum_t / s.tx.len() as f64;
        let dbar_r = dsum_r / s.rx.len() as f64;
        let (tau0_t, tau0_r) = ((tr.0 + tr.1) / 2.0, (rr.0 + rr.1) / 2.0);
        let spread = (tr.1 - tr.0) / 2.0 + (rr.1 - rr.0) / 2.0;
        let stride = if spread * dw > 0.0 {
            ((MAX_PHASE_STEP_RAD / (spread * dw)).floor() as usize).clamp(1, MAX_STRIDE)
        } else {
            MAX_STRIDE
        };
        let nq = (nb - 1).div_ceil(stride) + 1;
        let chans = self.channels;
        s.wq.clear();
        s.aq.clear();
        for q in 0..nq {
            s.wq.push((sp.k_lo + q * stride) as f64 * dw);
            s.aq.push(med.alpha_np_mm[(q * stride).min(med.alpha_np_mm.len() - 1)]);
        }
        // Coarse transmit sum.
        s.t.clear();
        s.t.resize(nq, [0.0, 0.0]);
        let a_mm = TRANSDUCER_APERTURE_RADIUS_MM;
        for &[d, sin2, tau] in &s.tx {
            let delta = tau - tau0_t;
            let sin_t = sin2.sqrt();
            let (si, co) = (-s.wq[0] * delta).sin_cos();
            let mut ph = [co, si];
            let (si, co) = (-(stride as f64) * dw * delta).sin_cos();
            let step = [co, si];
            let dd = d - dbar_t;
            for q in 0..nq {
                let k = s.wq[q] / c;
                let amp = piston_directivity(k, a_mm, sin_t) * (1.0 - s.aq[q] * dd) / d;
                s.t[q][0] += amp * ph[0];
                s.t[q][1] += amp * ph[1];
                ph = cmul(ph, step);
            }
        }
        // Coarse receive sums, per ring.
        s.r.clear();
        s.r.resize(chans * nq, [0.0, 0.0]);
        for &(d, tau, ring) in &s.rx {
            let delta = tau - tau0_r;
            let (si, co) = (-s.wq[0] * delta).sin_cos();
            let mut ph = [co, si];
            let (si, co) = (-(stride as f64) * dw * delta).sin_cos();
            let step = [co, si];
            let dd = d - dbar_r;
            let row = &mut s.r[ring * nq..(ring + 1) * nq];
            for (q, v) in row.iter_mut().enumerate() {
                let amp = (1.0 - s.aq[q] * dd) / d;
                v[0] += amp * ph[0];
                v[1] += amp * ph[1];
                ph = cmul(ph, step);
            }
        }
        // K̃_m = ρ · T̃ · R̃_m · mean-distance absorption / counts.
        s.k.clear();
        s.k.resize(chans * nq, [0.0, 0.0]);
        let n_tx = s.tx.len() as f64;
        for m in 0..chans {
            let g = reflectivity / (n_tx * MIC_RING_COUNTS[m] as f64);
            for q in 0..nq {
                let a = g * (-s.aq[q] * (dbar_t + dbar_r)).exp();
                let v = cmul(s.t[q], s.r[m * nq + q]);
                s.k[m * nq + q] = [a * v[0], a * v[1]];
            }
        }
        // Bulk delay, exact per bin.
        let tau0 = tau0_t + tau0_r;
        s.ph.clear();
        let (si, co) = (-((sp.k_lo) as f64) * dw * tau0).sin_cos();
        let mut ph = [co, si];
        let (si, co) = (-dw * tau0).sin_cos();
        let step = [co, si];
        for _ in 0..nb {
            s.ph.push(ph);
            ph = cmul(ph, step);
        }
        let inv = 1.0 / stride as f64;
        for m in 0..chans {
            let kq = &s.k[m * nq..(m + 1) * nq];
            let row = &mut acc[m * nb..(m + 1) * nb];
            for (b, (o, p)) in row.iter_mut().zip(&s.ph).enumerate() {
                let q = b / stride;
                let f = (b - q * stride) as f64 * inv;
                let k0 = kq[q];
                let k1 = kq[(q + 1).min(nq - 1)];
                let k = [k0[0] + f * (k1[0] - k0[0]), k0[1] + f * (k1[1] - k0[1])];
                let v = cmul(k, *p);
                o[0] += v[0];
                o[1] += v[1];
            }
        }
    }

    /// Band spectra (channel-major) to counts, channel-major, two channels per inverse
    /// FFT.
    fn to_time(&self, spectrum: &[C64]) -> Vec<f32> {
        let mut out = vec![0.0f32; self.channels * self.samples];
        let Some(sp) = self.spectral.as_ref() else {
            return out;
        };
        let n = sp.fft.len();
        let nb = sp.bins();
        let gain = ARRAY_ECHO_GAIN_COUNTS_MM2 / n as f64;
        let mut z = vec![[0.0, 0.0]; n];
        for pair in (0..self.channels).step_by(2) {
            z.iter_mut().for_each(|v| *v = [0.0, 0.0]);
            let a = &spectrum[pair * nb..(pair + 1) * nb];
            let b = (pair + 1 < self.channels).then(|| &spectrum[(pair + 1) * nb..(pair + 2) * nb]);
            for i in 0..nb {
                let k = sp.k_lo + i;
                let ya = cmul(a[i], sp.base[i]);
                let yb = b.map_or([0.0, 0.0], |b| cmul(b[i], sp.base[i]));
                // Z = Ya + i·Yb at +f, conj(Ya) + i·conj(Yb) at −f.
                z[k] = [ya[0] - yb[1], ya[1] + yb[0]];
                z[n - k] = [ya[0] + yb[1], -ya[1] + yb[0]];
            }
            sp.fft.run(&mut z, true);
            for (i, v) in z.iter().enumerate().take(self.samples) {
                out[pair * self.samples + i] = (gain * v[0]) as f32;
                if pair + 1 < self.channels {
                    out[(pair + 1) * self.samples + i] = (gain * v[1]) as f32;
                }
            }
        }
        out
    }

    /// Direct coupling plus ringing, counts, channel-major.
    fn coupling_samples(&self) -> Vec<f32> {
        let (Some(sp), Some(med)) = (self.spectral.as_ref(), self.medium.as_ref()) else {
            return vec![0.0; self.channels * self.samples];
        };
        let nb = sp.bins();
        let n = sp.fft.len();
        let dw = TAU * self.fs / n as f64;
        let c = med.c_mm_s;
        // Pairs' distances; delays span 0 to ≈ 0.45 ms.
        let mut dmax: f64 = 0.0;
        let mut pairs: Vec<(f64, usize)> = Vec::new();
        for t in &self.geom.tx {
            for m in self.geom.mics.iter().filter(|e| e.ring < self.channels) {
                let d = geometry::norm(geometry::sub(t.pos, m.pos)).max(MIN_COUPLING_DISTANCE_MM);
                dmax = dmax.max(d);
                pairs.push((d, m.ring));
            }
        }
        let tau0 = dmax / c / 2.0;
        let spread = tau0;
        let stride =
            ((MAX_PHASE_STEP_RAD / (spread * dw).max(1e-12)).floor() as usize).clamp(1, MAX_STRIDE);
        let nq = (nb - 1).div_ceil(stride) + 1;
        let chans = self.channels;
        let mut k = vec![[0.0, 0.0]; chans * nq];
        let wq: Vec<f64> = (0..nq)
            .map(|q| (sp.k_lo + q * stride) as f64 * dw)
            .collect();
        let aq: Vec<f64> = (0..nq)
            .map(|q| med.alpha_np_mm[(q * stride).min(med.alpha_np_mm.len() - 1)])
            .collect();
        let dq: Vec<f64> = wq
            .iter()
            .map(|w| piston_directivity(w / c, TRANSDUCER_APERTURE_RADIUS_MM, 1.0))
            .collect();
        for &(d, ring) in &pairs {
            let delta = d / c - tau0;
            let (si, co) = (-wq[0] * delta).sin_cos();
            let mut ph = [co, si];
            let (si, co) = (-(stride as f64) * dw * delta).sin_cos();
            let step = [co, si];
            let row = &mut k[ring * nq..(ring + 1) * nq];
            for (q, v) in row.iter_mut().enumerate() {
                let amp = dq[q] * (-aq[q] * d).exp() / d;
                v[0] += amp * ph[0];
                v[1] += amp * ph[1];
                ph = cmul(ph, step);
            }
        }
        let mut spectrum = vec![[0.0, 0.0]; chans * nb];
        let (si, co) = (-(sp.k_lo as f64) * dw * tau0).sin_cos();
        let mut ph = [co, si];
        let (si, co) = (-dw * tau0).sin_cos();
        let step = [co, si];
        for b in 0..nb {
            let q = b / stride;
            let f = (b - q * stride) as f64 / stride as f64;
            for m in 0..chans {
                let k0 = k[m * nq + q];
                let k1 = k[m * nq + (q + 1).min(nq - 1)];
                let v = [k0[0] + f * (k1[0] - k0[0]), k0[1] + f * (k1[1] - k0[1])];
                spectrum[m * nb + b] = cmul(v, ph);
            }
            ph = cmul(ph, step);
        }
        let mut out = self.to_time(&spectrum);
        let peaks: Vec<f64> = (0..chans)
            .map(|m| {
                out[m * self.samples..(m + 1) * self.samples]
                    .iter()
                    .fold(0.0f64, |a, v| a.max(f64::from(v.abs())))
            })
            .collect();
        let top = peaks.iter().fold(0.0f64, |a, &p| a.max(p));
        if top <= 0.0 {
            return out;
        }
        let scale = COUPLING_COUNTS * sp.peak / top;
        // Nothing of the direct path is left after its longest delay, the waveform and
        // 12 of the transducer's ringing time constants (≈ 1 ms): cut the leakage of
        // the band-limited spectrum there.
        let ringdown = 12.0 * 2.0 * vinescan_protocol::acoustics::TRANSDUCER_Q
            / (TAU * vinescan_protocol::acoustics::TRANSDUCER_RESONANCE_HZ);
        let end = ((dmax / c + sp.source.duration_s() + ringdown) * self.fs).ceil() as usize;
        let ring_len = ((RINGING_TAU_S * (RINGING_COUNTS * 2.0).ln()) * self.fs).ceil() as usize;
        for m in 0..chans {
            let row = &mut out[m * self.samples..(m + 1) * self.samples];
            for (i, v) in row.iter_mut().enumerate() {
                *v = if i < end {
                    (f64::from(*v) * scale) as f32
                } else {
                    0.0
                };
            }
            // Structural ringing: the simple model's √(15 mm / r) law.
            let a0 = RINGING_COUNTS * sp.peak * (15.0 / MIC_RING_RADII_MM[m]).sqrt();
            for (i, o) in row.iter_mut().enumerate().take(ring_len) {
                let t = i as f64 / self.fs;
                *o += (a0 * (-t / RINGING_TAU_S).exp() * (TAU * RINGING_HZ * t).sin()) as f32;
            }
        }
        out
    }
}

/// A leaf as an opaque disc, rig frame.
#[derive(Debug, Clone, Copy)]
struct Disc {
    centre: Vec3,
    normal: Vec3,
    radius_mm: f64,
}

/// Fraction of the lines from the aperture points to `target` that miss every disc.
fn visibility(target: Vec3, discs: &[Disc]) -> f64 {
    let mut points = vec![[0.0, 0.0, 0.0]];
    for r in SHADOW_CIRCLES_MM {
        for j in 0..SHADOW_POINTS_PER_CIRCLE {
            let a = TAU * j as f64 / SHADOW_POINTS_PER_CIRCLE as f64;
            points.push([r * a.cos(), r * a.sin(), 0.0]);
        }
    }
    let clear = points
        .iter()
        .filter(|&&a| {
            let dir = geometry::sub(target, a);
            !discs.iter().any(|disc| {
                let den = geometry::dot(disc.normal, dir);
                if den.abs() < 1e-12 {
                    return false;
                }
                let t = geometry::dot(disc.normal, geometry::sub(disc.centre, a)) / den;
                if !(0.0..1.0).contains(&t) {
                    return false;
                }
                let hit = geometry::add(a, geometry::scale(dir, t));
                geometry::norm(geometry::sub(hit, disc.centre)) < disc.radius_mm
            })
        })
        .count();
    clear as f64 / points.len() as f64
}

#[cfg(test)]
mod tests;
