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
//!   (leaves opaque; at their rest positions by default, or where they are at each
//!   recording with `sim.world.shadows = "swaying"`: [`ShadowMotion`] says why the
//!   default). Leaves are not shadowed, berries do not shadow each other, no multiple
//!   reflections.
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
//! Speed (≈ 5–7 ms per 12 × 4500-sample recording of the default scene on two cores,
//! ≈ 9.5 ms on one, release build; `bench_sim`): a group of scatterers (the berries of a gantry point, the leaves of a
//! recording) is synthesised in the shortest power-of-two frame of the record that holds
//! all its echoes with margins (2048 samples for the default scene), and its spectra are
//! evaluated only over the band where `|W·H|` exceeds −50 dB of its peak (≈ 30–70 kHz
//! for the default chirp; the rest is below a count). Per scatterer the slowly varying
//! part `T·R_m·e^{+iωτ₀}` (bulk delay `τ₀` removed) is summed over the elements on a
//! coarse frequency grid, spaced so that the residual phase (the spread of the element
//! delays around `τ₀`) moves by at most 0.7 rad between points, and interpolated with
//! 4-point Lagrange weights in between (≤ 1 % of the echo's peak against the exact
//! pair sum, tested); the directivity is interpolated quadratically in frequency, the
//! absorption's per-element excess to first order; the bulk delay is applied exactly
//! per bin. Each berry's unshadowed spectrum and the coupling are cached per gantry
//! position and temperature (within 0.005 °C) as in the simple model; a recording
//! costs the leaves, one inverse FFT per two channels, the noise and the quantisation,
//! and with swaying shadows the shadow test and the berries whose shadow changed since
//! the last recording (their spectra times the change, added to the last sum, one
//! inverse FFT more); with shadows at rest the point's first berry echo is reused. A group's
//! scatterers are summed in two fixed halves, the second on a thread of its own.

use crate::array::{
    piston_directivity, ArrayGeometry, MIC_RING_COUNTS, TRANSDUCER_APERTURE_RADIUS_MM,
    TX_RING_RADII_MM,
};
use crate::echo::{
    berry_reflectors, cheap_gaussian, interpolate_mean, leaf_reflectors, quantise, Reflector,
    StaticEcho, COUPLING_COUNTS, RINGING_COUNTS, TEMPERATURE_TOLERANCE_C,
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
use vinescan_protocol::config::ShadowMotion;
use vinescan_protocol::waveform::Waveform;

/// Echo gain `G`, counts · mm², for a unit-amplitude transmission (assumption,
/// calibrated against the simple model; module docs).
pub const ARRAY_ECHO_GAIN_COUNTS_MM2: f64 = 4.3e9;
/// Spectra are kept where `|W·H|` exceeds this fraction of its peak.
const BAND_THRESHOLD: f64 = 3e-3;
/// Largest residual phase step between coarse frequency points, rad.
const MAX_PHASE_STEP_RAD: f64 = 0.7;
/// Largest coarse step, bins.
const MAX_STRIDE: usize = 32;
/// Margins of a frame before the earliest and after the latest echo, s.
const FRAME_PRE_S: f64 = 0.5e-3;
const FRAME_POST_S: f64 = 1.5e-3;
/// Scatterers in the second half of a group from which it is summed on a thread of
/// its own (below, the thread costs more than it saves).
const MIN_PARALLEL_SCATTERERS: usize = 8;
/// Shortest frame, samples.
const MIN_FRAME: usize = 1024;
const COUPLING_TEMPERATURE_TOLERANCE_C: f64 = 0.5;
const MIN_COUPLING_DISTANCE_MM: f64 = 10.0;
const RINGING_TAU_S: f64 = 0.5e-3;
const RINGING_HZ: f64 = 40_000.0;
/// Aperture points for the shadow test: the centre and 8 on each circle.
const SHADOW_CIRCLES_MM: [f64; 2] = [37.5, 75.0];
const SHADOW_POINTS_PER_CIRCLE: usize = 8;

/// The waveform's spectrum over the band for one FFT length, with the medium.
#[derive(Debug)]
struct Band {
    fft: Fft,
    k_lo: usize,
    /// `W(f)·H(f)` per band bin, from `k_lo`.
    base: Vec<C64>,
    /// Temperature of `c_mm_s` and `alpha_np_mm`, °C.
    temperature_c: f64,
    /// Speed of sound, mm/s.
    c_mm_s: f64,
    /// Absorption per bin from `k_lo`, nepers per mm (the band plus a coarse step).
    alpha_np_mm: Vec<f64>,
}

/// The waveform sampled at the ADC rate, full-scale units, and its peak.
fn sampled_waveform(w: &Waveform, fs: f64) -> (Vec<f64>, f64) {
    let len = (w.duration_s() * fs).ceil() as usize + 1;
    let x: Vec<f64> = (0..len)
        .map(|i| {
            let t = i as f64 / fs;
            match &w.chirp {
                Some(c) => c.amplitude * c.value_at(t),
                None => interpolate_mean(w, t),
            }
        })
        .collect();
    let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    (x, peak)
}

impl Band {
    fn new(wave: &[f64], fs: f64, n: usize, temperature_c: f64) -> Band {
        let fft = Fft::new(n);
        let n = fft.len();
        let mut x = vec![[0.0, 0.0]; n];
        for (v, s) in x.iter_mut().zip(wave) {
            v[0] = *s;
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
        let mut band = Band {
            fft,
            k_lo,
            base: wh[k_lo..=k_hi].to_vec(),
            temperature_c: f64::NAN,
            c_mm_s: 0.0,
            alpha_np_mm: Vec::new(),
        };
        band.set_temperature(fs, temperature_c);
        band
    }

    fn set_temperature(&mut self, fs: f64, temperature_c: f64) {
        let n = self.fft.len();
        self.alpha_np_mm = (0..self.bins() + 4 * MAX_STRIDE + 4)
            .map(|b| {
                let f = (self.k_lo + b) as f64 * fs / n as f64;
                air_absorption_db_m(f, temperature_c, crate::env::RELATIVE_HUMIDITY_PCT)
                    / 1000.0
                    / 20.0
                    * std::f64::consts::LN_10
            })
            .collect();
        self.c_mm_s = speed_of_sound_m_s(temperature_c) * 1000.0;
        self.temperature_c = temperature_c;
    }

    fn bins(&self) -> usize {
        self.base.len()
    }

    fn len(&self) -> usize {
        self.fft.len()
    }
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
    /// `(distance mm, sin θ, delay s)` per transducer.
    tx: Vec<[f64; 3]>,
    /// `(distance mm, delay s, ring)` per microphone of a recorded ring.
    rx: Vec<(f64, f64, usize)>,
    t: Vec<C64>,
    r: Vec<C64>,
    k: Vec<C64>,
    ph: Vec<C64>,
    wq: Vec<f64>,
    aq: Vec<f64>,
    el: Vec<Elem>,
    weights: Vec<[f64; 4]>,
}

/// One element's running phasor and amplitude for the coarse sums.
#[derive(Debug, Clone, Copy)]
struct Elem {
    ph: C64,
    step: C64,
    /// Amplitude `poly[0] + q·poly[1] + q²·poly[2]`.
    poly: [f64; 3],
    /// Distance minus the mean distance, mm.
    dd: f64,
}

/// Where a group of scatterers is synthesised: samples `n0..n0 + n` of the record,
/// with the band `band` of the model (of length `n`).
#[derive(Debug, Clone, Copy)]
struct Frame {
    n0: usize,
    n: usize,
    band: usize,
}

/// The berries of one gantry position: their reflectors and each one's band spectra,
/// unshadowed, in one frame (none without berries).
#[derive(Debug)]
struct BerrySpectra {
    reflectors: Vec<Reflector>,
    frame: Option<Frame>,
    /// Berry-major, then channel-major band spectra.
    spectra: Vec<C64>,
    /// Each berry's gain (squared visibility) at the last recording, 0 before the first.
    gains: Vec<f64>,
    /// `Σ gains[b]·spectra[b]`.
    sum: Vec<C64>,
    /// The echo with the rest shadows, once a recording has made it (counts).
    at_rest: Option<Vec<f32>>,
}

/// The leaves of `snap` as opaque discs, rig frame: where they are at that moment, or
/// at rest (`snap.shadows`).
fn leaf_discs(snap: &Snapshot) -> Vec<Disc> {
    let [dx, dy] = snap.vine_offset_mm;
    snap.scene
        .leaves
        .iter()
        .zip(&snap.leaf_centres_mm)
        .map(|(l, c)| Disc {
            centre: match snap.shadows {
                ShadowMotion::Swaying => *c,
                ShadowMotion::Rest => [l.centre_mm[0] + dx, l.centre_mm[1] + dy, l.centre_mm[2]],
            },
            normal: l.normal,
            radius_mm: l.radius_mm,
        })
        .collect()
}

/// What the per-scatterer sum needs of the model.
#[derive(Debug, Clone, Copy)]
struct Array<'a> {
    geom: &'a ArrayGeometry,
    tx_ring_delays_s: &'a [f64; TX_RING_RADII_MM.len()],
    channels: usize,
    fs: f64,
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
    source: Option<Waveform>,
    wave: Vec<f64>,
    peak: f64,
    /// Bands by FFT length; the first is the whole record's.
    bands: Vec<Band>,
    coupling: Option<Coupling>,
    cache: Option<StaticEcho<BerrySpectra>>,
    /// Work buffers of the two halves of a group of scatterers.
    scratch: [Scratch; 2],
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
            source: None,
            wave: Vec::new(),
            peak: 0.0,
            bands: Vec::new(),
            coupling: None,
            cache: None,
            scratch: Default::default(),
        }
    }

    /// Sets the per-ring transmit delays, s (ring 1 first; 0 = focused at infinity).
    #[cfg(test)]
    pub(crate) fn set_tx_ring_delays_s(&mut self, delays: [f64; TX_RING_RADII_MM.len()]) {
        self.tx_ring_delays_s = delays;
        self.cache = None;
    }

    /// The FFT length of the whole record.
    fn full_len(&self) -> usize {
        (self.samples + self.wave.len() + 512).next_power_of_two()
    }

    /// Makes the waveform and the whole-record band current.
    pub(crate) fn prepare(&mut self, waveform: &Waveform, temperature_c: f64) {
        if self.source.as_ref() != Some(waveform) {
            let (wave, peak) = sampled_waveform(waveform, self.fs);
            self.wave = wave;
            self.peak = peak;
            self.source = Some(waveform.clone());
            self.bands.clear();
            self.coupling = None;
            self.cache = None;
        }
        let full = self.full_len();
        self.band_index(full, temperature_c);
    }

    /// The band of FFT length `n` at `temperature_c`, made or updated as needed.
    fn band_index(&mut self, n: usize, temperature_c: f64) -> usize {
        let i = match self.bands.iter().position(|b| b.len() == n) {
            Some(i) => i,
            None => {
                self.bands
                    .push(Band::new(&self.wave, self.fs, n, temperature_c));
                self.bands.len() - 1
            }
        };
        let b = &mut self.bands[i];
        if (b.temperature_c - temperature_c).abs() > TEMPERATURE_TOLERANCE_C {
            b.set_temperature(self.fs, temperature_c);
        }
        i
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
        // The berries' unshadowed spectra, cached per gantry position and temperature;
        // their shadows, from where the leaves are at this recording.
        if StaticEcho::stale(self.cache.as_ref(), snap) {
            let berries = self.berry_spectra(snap);
            self.cache = Some(StaticEcho::new(snap, berries));
        }
        let mut out = self.shadowed_berries(snap);
        let leaves = leaf_reflectors(snap);
        self.add_reflectors(&mut out, &leaves, snap.temperature_c);
        if let Some(c) = &self.coupling {
            for (o, v) in out.iter_mut().zip(&c.samples) {
                *o += v;
            }
        }
        out
    }

    /// The cached berries' echo (counts, channel-major), each shadowed by the leaves
    /// where they are in `snap`. The band spectrum is the last recording's, updated by
    /// the berries whose shadow changed; with shadows at rest, nothing changes within a
    /// point, so its first recording's echo serves the rest.
    fn shadowed_berries(&mut self, snap: &Snapshot) -> Vec<f32> {
        let mut out = vec![0.0; self.channels * self.samples];
        let Some(cache) = self.cache.as_mut() else {
            return out;
        };
        let berries = &mut cache.samples;
        let Some(frame) = berries.frame else {
            return out;
        };
        let at_rest = snap.shadows == ShadowMotion::Rest;
        if at_rest {
            if let Some(echo) = &berries.at_rest {
                return echo.clone();
            }
        }
        let discs = leaf_discs(snap);
        let aperture = shadow_aperture();
        let size = berries.spectra.len() / berries.reflectors.len().max(1);
        for (b, (r, block)) in berries
            .reflectors
            .iter()
            .zip(berries.spectra.chunks_exact(size))
            .enumerate()
        {
            let gain = visibility(r.pos, &discs, &aperture).powi(2);
            let change = gain - berries.gains[b];
            if change != 0.0 {
                for (o, v) in berries.sum.iter_mut().zip(block) {
                    o[0] += change * v[0];
                    o[1] += change * v[1];
                }
                berries.gains[b] = gain;
            }
        }
        let sum = std::mem::take(&mut berries.sum);
        self.add_frame(&mut out, frame, &sum);
        if let Some(cache) = self.cache.as_mut() {
            cache.samples.sum = sum;
            cache.samples.at_rest = at_rest.then(|| out.clone());
        }
        out
    }

    /// The berries of `snap`, each one's echo spectrum unshadowed.
    fn berry_spectra(&mut self, snap: &Snapshot) -> BerrySpectra {
        let reflectors: Vec<Reflector> = berry_reflectors(snap)
            .into_iter()
            .filter(|b| b.pos[2] > 0.0)
            .collect();
        let refl: Vec<&Reflector> = reflectors.iter().collect();
        let frame = self.frame_for(&refl, snap.temperature_c);
        let spectra = match frame {
            Some(f) => self.spectra(f, &refl, true),
            None => Vec::new(),
        };
        let size = spectra.len() / reflectors.len().max(1);
        BerrySpectra {
            gains: vec![0.0; reflectors.len()],
            reflectors,
            frame,
            spectra,
            sum: vec![[0.0, 0.0]; size],
            at_rest: None,
        }
    }

    /// Adds the echoes of `refl` to `out` (counts, channel-major), computed in the
    /// shortest power-of-two frame of the record that holds them all.
    pub(crate) fn add_reflectors(
        &mut self,
        out: &mut [f32],
        refl: &[Reflector],
        temperature_c: f64,
    ) {
        let refl: Vec<&Reflector> = refl.iter().filter(|r| r.pos[2] > 0.0).collect();
        if let Some(frame) = self.frame_for(&refl, temperature_c) {
            let spectrum = self.spectra(frame, &refl, false);
            self.add_frame(out, frame, &spectrum);
        }
    }

    /// The shortest power-of-two frame of the record that holds the echoes of `refl`
    /// (none without reflectors or a waveform), its band made current.
    fn frame_for(&mut self, refl: &[&Reflector], temperature_c: f64) -> Option<Frame> {
        if refl.is_empty() || self.wave.is_empty() {
            return None;
        }
        let c = speed_of_sound_m_s(temperature_c) * 1000.0;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in refl {
            let t = 2.0 * geometry::norm(r.pos) / c;
            lo = lo.min(t);
            hi = hi.max(t);
        }
        // The elements' spread around the centre's delay (≤ 2 × 75 mm), the
        // waveform, and the transducer's ring-down plus the band edges' leakage.
        let aperture = 2.0 * TX_RING_RADII_MM[TX_RING_RADII_MM.len() - 1] / c;
        let max_delay = self
            .tx_ring_delays_s
            .iter()
            .fold(0.0f64, |a, d| a.max(d.abs()));
        let start_s = lo - aperture - max_delay - FRAME_PRE_S;
        let end_s = hi + aperture + max_delay + self.wave.len() as f64 / self.fs + FRAME_POST_S;
        let full = self.full_len();
        let mut n0 = (start_s * self.fs).floor().max(0.0) as usize;
        let want = ((end_s * self.fs).ceil() as usize).saturating_sub(n0);
        let mut n = want.max(MIN_FRAME).next_power_of_two();
        if n >= full || n0 >= self.samples {
            n = full;
            n0 = 0;
        }
        let band = self.band_index(n, temperature_c);
        Some(Frame { n0, n, band })
    }

    /// The band spectra (channel-major) of `refl` in `frame`: their sum, or with
    /// `each` one after another. The reflectors are taken in two fixed halves, the
    /// second on a thread of its own when it is large enough; the result does not
    /// depend on whether it got one.
    fn spectra(&mut self, frame: Frame, refl: &[&Reflector], each: bool) -> Vec<C64> {
        let array = Array {
            geom: &self.geom,
            tx_ring_delays_s: &self.tx_ring_delays_s,
            channels: self.channels,
            fs: self.fs,
        };
        let band = &self.bands[frame.band];
        let t0 = frame.n0 as f64 / self.fs;
        let size = self.channels * band.bins();
        let sum = |scratch: &mut Scratch, part: &[&Reflector]| {
            let mut spectra = vec![[0.0, 0.0]; if each { part.len() * size } else { size }];
            for (i, r) in part.iter().enumerate() {
                let at = if each { i * size } else { 0 };
                add_scatterer(
                    array,
                    band,
                    scratch,
                    &mut spectra[at..at + size],
                    r.pos,
                    r.reflectivity,
                    t0,
                );
            }
            spectra
        };
        let (first, second) = refl.split_at(refl.len().div_ceil(2));
        let [scratch_a, scratch_b] = &mut self.scratch;
        let (mut a, b) = if second.len() >= MIN_PARALLEL_SCATTERERS {
            std::thread::scope(|scope| {
                let worker = std::thread::Builder::new()
                    .name("sim-echo".into())
                    .spawn_scoped(scope, || sum(scratch_b, second));
                let a = sum(scratch_a, first);
                let b = worker.ok().and_then(|handle| handle.join().ok());
                // No thread (or it died): the same half here, with fresh buffers.
                let b = b.unwrap_or_else(|| sum(&mut Scratch::default(), second));
                (a, b)
            })
        } else {
            (sum(scratch_a, first), sum(scratch_b, second))
        };
        if each {
            a.extend_from_slice(&b);
        } else {
            for (x, y) in a.iter_mut().zip(&b) {
                x[0] += y[0];
                x[1] += y[1];
            }
        }
        a
    }

    /// Adds the band spectra `spectrum` (channel-major) of `frame` to `out` (counts,
    /// channel-major).
    fn add_frame(&self, out: &mut [f32], frame: Frame, spectrum: &[C64]) {
        let Some(band) = self.bands.get(frame.band) else {
            return;
        };
        let n = frame.n;
        let time = to_time(band, self.channels, spectrum);
        for ch in 0..self.channels {
            let row = &mut out[ch * self.samples..(ch + 1) * self.samples];
            let src = &time[ch * n..(ch + 1) * n];
            for (o, v) in row.iter_mut().skip(frame.n0).zip(src) {
                *o += v;
            }
        }
    }

    /// Direct coupling plus ringing, counts, channel-major.
    fn coupling_samples(&self) -> Vec<f32> {
        let Some(band) = self.bands.first() else {
            return vec![0.0; self.channels * self.samples];
        };
        let nb = band.bins();
        let n = band.len();
        let dw = TAU * self.fs / n as f64;
        let c = band.c_mm_s;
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
        let nq = (nb - 1).div_ceil(stride) + 4;
        let chans = self.channels;
        let mut k = vec![[0.0, 0.0]; chans * nq];
        let wq: Vec<f64> = (0..nq)
            .map(|q| (band.k_lo as f64 + q as f64 * stride as f64 - stride as f64) * dw)
            .collect();
        let aq: Vec<f64> = (0..nq)
            .map(|q| {
                band.alpha_np_mm[(q * stride)
                    .saturating_sub(stride)
                    .min(band.alpha_np_mm.len() - 1)]
            })
            .collect();
        let dq: Vec<f64> = wq
            .iter()
            .map(|w| piston_directivity(w.abs() / c, TRANSDUCER_APERTURE_RADIUS_MM, 1.0))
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
        let mut ph = vec![[0.0, 0.0]; nb];
        bulk_phasors(&mut ph, band.k_lo, dw, tau0);
        let mut weights = Vec::new();
        lagrange_weights(stride, &mut weights);
        for m in 0..chans {
            interpolate_into(
                &k[m * nq..(m + 1) * nq],
                &weights,
                &ph,
                &mut spectrum[m * nb..(m + 1) * nb],
            );
        }
        let frame = to_time(band, chans, &spectrum);
        let mut out = vec![0.0f32; chans * self.samples];
        for m in 0..chans {
            for (o, v) in out[m * self.samples..(m + 1) * self.samples]
                .iter_mut()
                .zip(&frame[m * n..(m + 1) * n])
            {
                *o = *v;
            }
        }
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
        let scale = COUPLING_COUNTS * self.peak / top;
        // Nothing of the direct path is left after its longest delay, the waveform and
        // 12 of the transducer's ringing time constants (≈ 1 ms): cut the leakage of
        // the band-limited spectrum there.
        let ringdown = 12.0 * 2.0 * vinescan_protocol::acoustics::TRANSDUCER_Q
            / (TAU * vinescan_protocol::acoustics::TRANSDUCER_RESONANCE_HZ);
        let end =
            ((dmax / c + self.wave.len() as f64 / self.fs + ringdown) * self.fs).ceil() as usize;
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
            let a0 = RINGING_COUNTS * self.peak * (15.0 / MIC_RING_RADII_MM[m]).sqrt();
            for (i, o) in row.iter_mut().enumerate().take(ring_len) {
                let t = i as f64 / self.fs;
                *o += (a0 * (-t / RINGING_TAU_S).exp() * (TAU * RINGING_HZ * t).sin()) as f32;
            }
        }
        out
    }
}

/// `ph[b] = e^{−i·(k_lo + b)·dw·τ}`.
fn bulk_phasors(ph: &mut [C64], k_lo: usize, dw: f64, tau: f64) {
    let (si, co) = (-(k_lo as f64) * dw * tau).sin_cos();
    let mut p = [co, si];
    let (si, co) = (-dw * tau).sin_cos();
    let step = [co, si];
    for v in ph.iter_mut() {
        *v = p;
        p = cmul(p, step);
    }
}

/// The 4-point Lagrange weights for the bins `j = 0..stride` of a coarse step: points
/// `q, q+1, q+2, q+3` sit at `u = −1, 0, 1, 2`, bin `q·stride + j` at `u = j/stride`.
fn lagrange_weights(stride: usize, out: &mut Vec<[f64; 4]>) {
    out.clear();
    let inv = 1.0 / stride as f64;
    for j in 0..stride {
        let u = j as f64 * inv;
        out.push([
            -u * (u - 1.0) * (u - 2.0) / 6.0,
            (u + 1.0) * (u - 1.0) * (u - 2.0) / 2.0,
            -(u + 1.0) * u * (u - 2.0) / 2.0,
            (u + 1.0) * u * (u - 1.0) / 6.0,
        ]);
    }
}

/// `acc[b] += K(b)·ph[b]`, `K` interpolated with `weights` ([`lagrange_weights`]) from
/// the coarse values `kq[q]` at bin `(q − 1)·stride` (one guard point below the band,
/// two above).
fn interpolate_into(kq: &[C64], weights: &[[f64; 4]], ph: &[C64], acc: &mut [C64]) {
    let stride = weights.len().max(1);
    for (q, (chunk, pchunk)) in acc.chunks_mut(stride).zip(ph.chunks(stride)).enumerate() {
        let (a, b, c, d) = (kq[q], kq[q + 1], kq[q + 2], kq[q + 3]);
        for ((o, p), w) in chunk.iter_mut().zip(pchunk).zip(weights) {
            let k = [
                w[0] * a[0] + w[1] * b[0] + w[2] * c[0] + w[3] * d[0],
                w[0] * a[1] + w[1] * b[1] + w[2] * c[1] + w[3] * d[1],
            ];
            o[0] += k[0] * p[0] - k[1] * p[1];
            o[1] += k[0] * p[1] + k[1] * p[0];
        }
    }
}

/// Adds one point scatterer's echo to `acc` (channel-major band spectra of `band`,
/// time measured from `t0_s`).
#[allow(clippy::too_many_arguments)]
fn add_scatterer(
    array: Array<'_>,
    band: &Band,
    s: &mut Scratch,
    acc: &mut [C64],
    pos: Vec3,
    reflectivity: f64,
    t0_s: f64,
) {
    if pos[2] <= 0.0 || reflectivity == 0.0 {
        return;
    }
    let nb = band.bins();
    let n = band.len();
    let dw = TAU * array.fs / n as f64;
    let c = band.c_mm_s;
    let minmax = |v: &mut (f64, f64), x: f64| {
        v.0 = v.0.min(x);
        v.1 = v.1.max(x);
    };
    s.tx.clear();
    let mut tr = (f64::INFINITY, f64::NEG_INFINITY);
    let mut dsum_t = 0.0;
    for e in &array.geom.tx {
        let d = geometry::norm(geometry::sub(pos, e.pos));
        let cos = pos[2] / d;
        let tau = d / c + array.tx_ring_delays_s[e.ring];
        minmax(&mut tr, tau);
        dsum_t += d;
        s.tx.push([d, (1.0 - cos * cos).max(0.0).sqrt(), tau]);
    }
    s.rx.clear();
    let mut rr = (f64::INFINITY, f64::NEG_INFINITY);
    let mut dsum_r = 0.0;
    for e in array.geom.mics.iter().filter(|e| e.ring < array.channels) {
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
    // Coarse points at bins (q − 1)·stride from k_lo: one guard below, two above.
    let nq = (nb - 1) / stride + 4;
    let chans = array.channels;
    s.wq.clear();
    s.aq.clear();
    for q in 0..nq {
        s.wq.push((band.k_lo as f64 + (q as f64 - 1.0) * stride as f64) * dw);
        let b = (q * stride).saturating_sub(stride);
        s.aq.push(band.alpha_np_mm[b.min(band.alpha_np_mm.len() - 1)]);
    }
    // Per element: the phasor at the first coarse point, its step, and the amplitude
    // as a polynomial in q (the directivity is quadratic in frequency through its
    // values at the first, middle and last coarse points) over the distance, and the
    // distance's excess over the mean (for the absorption's first-order term).
    let a_mm = TRANSDUCER_APERTURE_RADIUS_MM;
    let (qm, qb) = (((nq - 1) / 2) as f64, (nq - 1) as f64);
    let (wa, wm, wb) = (s.wq[0].abs(), s.wq[(nq - 1) / 2], s.wq[nq - 1]);
    s.el.clear();
    for &[d, sin_t, tau] in &s.tx {
        let delta = tau - tau0_t;
        let (si, co) = (-s.wq[0] * delta).sin_cos();
        let (ssi, sco) = (-(stride as f64) * dw * delta).sin_cos();
        let inv_d = 1.0 / d;
        let da = piston_directivity(wa / c, a_mm, sin_t) * inv_d;
        let dm = piston_directivity(wm / c, a_mm, sin_t) * inv_d;
        let db = piston_directivity(wb / c, a_mm, sin_t) * inv_d;
        // Newton form through (0, da), (qm, dm), (qb, db), expanded in q.
        let f1 = (dm - da) / qm;
        let f2 = ((db - dm) / (qb - qm) - f1) / qb;
        s.el.push(Elem {
            ph: [co, si],
            step: [sco, ssi],
            poly: [da, f1 - f2 * qm, f2],
            dd: d - dbar_t,
        });
    }
    s.t.clear();
    s.t.resize(nq, [0.0, 0.0]);
    for q in 0..nq {
        let x = q as f64;
        let aq = s.aq[q];
        let mut acc = [0.0, 0.0];
        for e in s.el.iter_mut() {
            let amp = (e.poly[0] + x * (e.poly[1] + x * e.poly[2])) * (1.0 - aq * e.dd);
            acc[0] += amp * e.ph[0];
            acc[1] += amp * e.ph[1];
            e.ph = cmul(e.ph, e.step);
        }
        s.t[q] = acc;
    }
    // Coarse receive sums, per ring (the microphones are ordered by ring).
    s.el.clear();
    for &(d, tau, _) in &s.rx {
        let delta = tau - tau0_r;
        let (si, co) = (-s.wq[0] * delta).sin_cos();
        let (ssi, sco) = (-(stride as f64) * dw * delta).sin_cos();
        s.el.push(Elem {
            ph: [co, si],
            step: [sco, ssi],
            poly: [1.0 / d, 0.0, 0.0],
            dd: d - dbar_r,
        });
    }
    s.r.clear();
    s.r.resize(chans * nq, [0.0, 0.0]);
    for q in 0..nq {
        let aq = s.aq[q];
        let mut start = 0;
        for (m, &count) in MIC_RING_COUNTS.iter().enumerate().take(chans) {
            let mut acc = [0.0, 0.0];
            for e in s.el[start..start + count].iter_mut() {
                let amp = e.poly[0] * (1.0 - aq * e.dd);
                acc[0] += amp * e.ph[0];
                acc[1] += amp * e.ph[1];
                e.ph = cmul(e.ph, e.step);
            }
            s.r[m * nq + q] = acc;
            start += count;
        }
    }
    // K̃_m = ρ · T̃ · R̃_m · mean-distance absorption / element counts.
    s.k.clear();
    s.k.resize(chans * nq, [0.0, 0.0]);
    let n_tx = s.tx.len() as f64;
    // The coarse frequencies are no longer needed: reuse their buffer for the
    // mean-distance absorption.
    for q in 0..nq {
        s.wq[q] = (-s.aq[q] * (dbar_t + dbar_r)).exp();
    }
    for (m, &count) in MIC_RING_COUNTS.iter().enumerate().take(chans) {
        let g = reflectivity / (n_tx * count as f64);
        for q in 0..nq {
            let a = g * s.wq[q];
            let v = cmul(s.t[q], s.r[m * nq + q]);
            s.k[m * nq + q] = [a * v[0], a * v[1]];
        }
    }
    // Bulk delay, exact per bin.
    s.ph.resize(nb, [0.0, 0.0]);
    bulk_phasors(&mut s.ph, band.k_lo, dw, tau0_t + tau0_r - t0_s);
    lagrange_weights(stride, &mut s.weights);
    for m in 0..chans {
        interpolate_into(
            &s.k[m * nq..(m + 1) * nq],
            &s.weights,
            &s.ph,
            &mut acc[m * nb..(m + 1) * nb],
        );
    }
}

/// Band spectra (channel-major) to counts over the band's frame, channel-major, two
/// channels per inverse FFT.
fn to_time(band: &Band, channels: usize, spectrum: &[C64]) -> Vec<f32> {
    let n = band.len();
    let nb = band.bins();
    let mut out = vec![0.0f32; channels * n];
    let gain = ARRAY_ECHO_GAIN_COUNTS_MM2 / n as f64;
    let mut z = vec![[0.0, 0.0]; n];
    for pair in (0..channels).step_by(2) {
        z.iter_mut().for_each(|v| *v = [0.0, 0.0]);
        let a = &spectrum[pair * nb..(pair + 1) * nb];
        let b = (pair + 1 < channels).then(|| &spectrum[(pair + 1) * nb..(pair + 2) * nb]);
        for i in 0..nb {
            let k = band.k_lo + i;
            let ya = cmul(a[i], band.base[i]);
            let yb = b.map_or([0.0, 0.0], |b| cmul(b[i], band.base[i]));
            // Z = Ya + i·Yb at +f, conj(Ya) + i·conj(Yb) at −f.
            z[k] = [ya[0] - yb[1], ya[1] + yb[0]];
            z[n - k] = [ya[0] + yb[1], -ya[1] + yb[0]];
        }
        band.fft.run(&mut z, true);
        for (i, v) in z.iter().enumerate() {
            out[pair * n + i] = (gain * v[0]) as f32;
            if pair + 1 < channels {
                out[(pair + 1) * n + i] = (gain * v[1]) as f32;
            }
        }
    }
    out
}

/// A leaf as an opaque disc, rig frame.
#[derive(Debug, Clone, Copy)]
struct Disc {
    centre: Vec3,
    normal: Vec3,
    radius_mm: f64,
}

/// The points of the array's aperture the shadow test starts from: the centre and
/// [`SHADOW_POINTS_PER_CIRCLE`] on each of [`SHADOW_CIRCLES_MM`].
fn shadow_aperture() -> Vec<Vec3> {
    let mut points = vec![[0.0, 0.0, 0.0]];
    for r in SHADOW_CIRCLES_MM {
        for j in 0..SHADOW_POINTS_PER_CIRCLE {
            let a = TAU * j as f64 / SHADOW_POINTS_PER_CIRCLE as f64;
            points.push([r * a.cos(), r * a.sin(), 0.0]);
        }
    }
    points
}

/// Fraction of the lines from the aperture `points` ([`shadow_aperture`]) to `target`
/// that miss every disc.
fn visibility(target: Vec3, discs: &[Disc], points: &[Vec3]) -> f64 {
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
