//! The simple acoustic echo model behind [`crate::SimDaq`]
//! (`sim.world.echo_model = "simple"`; the default, physical model of the thesis's array
//! is `crate::array_echo`). It is about 20 times faster and keeps the scatterers, gains
//! and coupling levels the array model shares.
//!
//! Every reflector of the scene adds to ADC channel `c` (microphone ring `c + 1`, radius
//! `r` from [`MIC_RING_RADII_MM`]) a copy of the transmitted waveform delayed by
//! `τ = (d_tx + d_rx)/c_air` and scaled by
//! `G · reflectivity · beam(θ) · 10^(−α·(d_tx + d_rx)/20) / (d_tx · d_rx)`.
//!
//! Assumptions:
//! - The transmitter is a point at the array centre: `d_tx = |p|`.
//! - A ring receives as if all its microphones sat at the ring's RMS distance from the
//!   reflector, `d_rx = √(ρ² + r² + z²) = √(d_tx² + r²)` (`ρ` the reflector's distance
//!   from the array axis). Exact on axis, where near-field beamforming matters; the
//!   smearing of off-axis echoes across a ring is not modelled.
//! - Beam pattern: one Gaussian in the off-axis angle θ for TX and RX combined, the same
//!   for every ring, with a 3.3° full width at −3 dB (the thesis's measured combined
//!   beamwidth); no sidelobes. Reflectors below −60 dB of it are culled.
//! - Air absorption over the whole path by ISO 9613-1 ([`air_absorption_db_m`]) at
//!   [`ABSORPTION_REFERENCE_HZ`] for the world's *true* temperature and the simulated
//!   humidity (50 %, as the simulated sensor reads; 1.98 dB/m at 20 °C, the thesis's
//!   figure), the same at every frequency of the chirp; speed of sound from the same
//!   temperature with [`speed_of_sound_m_s`].
//! - A berry is a point reflector at its specular point (the surface point nearest the
//!   array) with reflectivity `radius / 8 mm`; a leaf is 7 diffuse points (its centre and
//!   6 points at 0.6 of its radius) of reflectivity `0.8 · |n_z| · (radius / 60 mm)²`
//!   each. No shadowing, no multiple reflections, no transducer band-pass.
//! - Gain `G` ([`ECHO_GAIN_COUNTS_MM2`]): a single 8 mm berry on axis at 1100 mm gives
//!   ≈ 300 counts peak for a full-scale chirp (≈ 270 at the default 0.9 amplitude); the
//!   whole bunch a few hundred to about two thousand counts, against 20 counts of noise.
//! - Direct coupling: each ring hears the chirp after the ring-radius path with
//!   [`COUPLING_COUNTS`]·√(15 mm / r) counts, plus 40 kHz transducer ringing starting
//!   with the transmission, [`RINGING_COUNTS`]·√(15 mm / r) decaying with a 0.5 ms time
//!   constant, below the noise by ≈ 3 ms (the ≈ 500 mm dead zone).
//! - ADC noise: white, approximately Gaussian (sum of four uniforms, tails cut at
//!   ±3.46 σ), `world.adc_noise_counts` RMS, new for every recording.
//!
//! Speed: echoes are added from a polyphase table of the waveform oversampled 32 times
//! at the ADC rate (≈ 0.03 samples of delay resolution) over their own ≈ 340-sample
//! support only; the berries and the coupling are cached per gantry position, table and
//! temperature (within 0.005 °C), so a recording costs the leaves, the noise and the
//! quantisation.

use crate::geometry::{self, Vec3};
use crate::world::Snapshot;
use rand::rngs::SmallRng;
use rand::{RngCore, SeedableRng};
use vinescan_protocol::acoustics::{air_absorption_db_m, speed_of_sound_m_s, MIC_RING_RADII_MM};
use vinescan_protocol::waveform::Waveform;

/// Echo gain `G`, counts · mm², for a unit-amplitude transmission (assumption).
pub const ECHO_GAIN_COUNTS_MM2: f64 = 6.0e8;
/// Direct-coupling chirp amplitude on ring 1 for a full-scale chirp, counts (assumption).
pub const COUPLING_COUNTS: f64 = 8000.0;
/// Initial 40 kHz ringing amplitude on ring 1 for a full-scale chirp, counts (assumption).
pub const RINGING_COUNTS: f64 = 3000.0;
/// Combined TX/RX full beamwidth at −3 dB, degrees (thesis ch. 5 §3).
pub const BEAMWIDTH_DEG: f64 = 3.3;
/// The one frequency air absorption is evaluated at, Hz (thesis ch. 5 §4: 60 kHz).
pub const ABSORPTION_REFERENCE_HZ: f64 = 60_000.0;

const OVERSAMPLE: usize = 32;
const RINGING_TAU_S: f64 = 0.5e-3;
const RINGING_HZ: f64 = 40_000.0;
/// Beam gains below this (−60 dB) are culled.
const BEAM_CULL: f64 = 1e-3;
const BERRY_REFERENCE_RADIUS_MM: f64 = 8.0;
const LEAF_FACET_REFLECTIVITY: f64 = 0.8;
const LEAF_REFERENCE_RADIUS_MM: f64 = 60.0;
/// How far the air temperature may move before a cached echo is made again, °C.
pub(crate) const TEMPERATURE_TOLERANCE_C: f64 = 0.005;

/// One point reflector, rig frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Reflector {
    pub(crate) pos: Vec3,
    pub(crate) reflectivity: f64,
}

/// The transmitted waveform, oversampled, in polyphase layout: `phases[p][j]` is the
/// waveform at `(j·K + p) / (K·fs)` seconds, so a copy delayed by a fractional number of
/// ADC samples is one contiguous slice.
#[derive(Debug)]
struct WaveTable {
    source: Waveform,
    phases: Vec<Vec<f32>>,
    peak: f64,
}

impl WaveTable {
    fn new(w: &Waveform, fs: f64) -> WaveTable {
        let fine = fs * OVERSAMPLE as f64;
        let len = (w.duration_s() * fine).ceil() as usize + 1;
        let value = |t: f64| -> f64 {
            match &w.chirp {
                Some(c) => c.amplitude * c.value_at(t),
                None => interpolate_mean(w, t),
            }
        };
        let fine_samples: Vec<f64> = (0..len).map(|i| value(i as f64 / fine)).collect();
        let peak = fine_samples.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let phases = (0..OVERSAMPLE)
            .map(|p| {
                fine_samples
                    .iter()
                    .skip(p)
                    .step_by(OVERSAMPLE)
                    .map(|&v| v as f32)
                    .collect()
            })
            .collect();
        WaveTable {
            source: w.clone(),
            phases,
            peak,
        }
    }

    /// Adds `amp ×` the waveform delayed by `tau_s` to `out` (sampled at `fs`).
    fn add_delayed(&self, out: &mut [f32], fs: f64, tau_s: f64, amp: f64) {
        let off = (tau_s * fs * OVERSAMPLE as f64).round().max(0.0) as usize;
        let n0 = off.div_ceil(OVERSAMPLE);
        let p = n0 * OVERSAMPLE - off;
        if n0 >= out.len() {
            return;
        }
        let sub = &self.phases[p];
        let amp = amp as f32;
        for (o, s) in out[n0..].iter_mut().zip(sub) {
            *o += amp * s;
        }
    }
}

/// Mean over the waveform's channels, linearly interpolated, at `t` s, in full-scale
/// units (the fallback when the waveform carries no [`vinescan_protocol::waveform::Chirp`]).
pub(crate) fn interpolate_mean(w: &Waveform, t: f64) -> f64 {
    let n = w.samples_per_channel;
    let ch = w.channel_count.max(1);
    let x = t * w.sample_rate_hz;
    if x.is_nan() || x < 0.0 || n == 0 {
        return 0.0;
    }
    let i = x.floor() as usize;
    let frac = x - i as f64;
    let at = |k: usize| -> f64 {
        if k >= n {
            return 0.0;
        }
        (0..ch)
            .map(|c| w.samples.get(c * n + k).map_or(0.0, |&s| f64::from(s)))
            .sum::<f64>()
            / ch as f64
            / f64::from(i16::MAX)
    };
    at(i) * (1.0 - frac) + at(i + 1) * frac
}

/// The echo model `sim.world.echo_model` picks, for [`crate::SimDaq`] and the DT9836
/// emulator alike.
#[derive(Debug)]
pub(crate) enum Echo {
    Simple(Box<EchoModel>),
    Array(Box<crate::array_echo::ArrayEchoModel>),
}

impl Echo {
    pub(crate) fn new(
        kind: vinescan_protocol::config::EchoModelKind,
        fs: f64,
        samples: usize,
        channels: usize,
        noise_counts: f64,
        seed: u64,
    ) -> Echo {
        use vinescan_protocol::config::EchoModelKind;
        match kind {
            EchoModelKind::Simple => Echo::Simple(Box::new(EchoModel::new(
                fs,
                samples,
                channels,
                noise_counts,
                seed,
            ))),
            EchoModelKind::Array => Echo::Array(Box::new(crate::array_echo::ArrayEchoModel::new(
                fs,
                samples,
                channels,
                noise_counts,
                seed,
            ))),
        }
    }

    /// One recording of every channel, counts, channel-major.
    pub(crate) fn synthesize(&mut self, snap: &Snapshot, waveform: &Waveform) -> Vec<i16> {
        match self {
            Echo::Simple(m) => m.synthesize(snap, waveform),
            Echo::Array(m) => m.synthesize(snap, waveform),
        }
    }
}

/// The part of a recording that does not change between the recordings of a point (the
/// berries, and for this model the coupling), cached for one gantry position and
/// temperature; both echo models keep one.
#[derive(Debug)]
pub(crate) struct StaticEcho<T = Vec<f32>> {
    vine_offset_mm: [f64; 2],
    temperature_c: f64,
    /// What is cached: counts, channel-major, unless the model keeps something else.
    pub(crate) samples: T,
}

impl<T> StaticEcho<T> {
    /// The cache for `snap`'s gantry position and temperature.
    pub(crate) fn new(snap: &Snapshot, samples: T) -> Self {
        Self {
            vine_offset_mm: snap.vine_offset_mm,
            temperature_c: snap.temperature_c,
            samples,
        }
    }

    /// Whether `cache` holds nothing for `snap` (another position, or a temperature
    /// beyond [`TEMPERATURE_TOLERANCE_C`]).
    pub(crate) fn stale(cache: Option<&Self>, snap: &Snapshot) -> bool {
        cache.is_none_or(|s| {
            s.vine_offset_mm != snap.vine_offset_mm
                || (s.temperature_c - snap.temperature_c).abs() > TEMPERATURE_TOLERANCE_C
        })
    }
}

/// Synthesises recordings; owned by one [`crate::SimDaq`].
#[derive(Debug)]
pub(crate) struct EchoModel {
    fs: f64,
    samples: usize,
    channels: usize,
    noise_counts: f64,
    rng: SmallRng,
    table: Option<WaveTable>,
    cache: Option<StaticEcho>,
    sigma_rad: f64,
}

impl EchoModel {
    pub(crate) fn new(
        fs: f64,
        samples: usize,
        channels: usize,
        noise_counts: f64,
        seed: u64,
    ) -> Self {
        let half = (BEAMWIDTH_DEG / 2.0).to_radians();
        // amplitude exp(−θ²/2σ²) = 1/√2 at the half width.
        let sigma_rad = half / std::f64::consts::LN_2.sqrt();
        Self {
            fs,
            samples,
            channels: channels.min(MIC_RING_RADII_MM.len()),
            noise_counts,
            rng: SmallRng::seed_from_u64(seed),
            table: None,
            cache: None,
            sigma_rad,
        }
    }

    /// One recording of every channel, counts, channel-major.
    pub(crate) fn synthesize(&mut self, snap: &Snapshot, waveform: &Waveform) -> Vec<i16> {
        if self.table.as_ref().is_none_or(|t| t.source != *waveform) {
            self.table = Some(WaveTable::new(waveform, self.fs));
            self.cache = None;
        }
        let Some(table) = self.table.as_ref() else {
            return vec![0; self.channels * self.samples];
        };
        let c = speed_of_sound_m_s(snap.temperature_c);
        if StaticEcho::stale(self.cache.as_ref(), snap) {
            let mut samples = vec![0.0f32; self.channels * self.samples];
            let berries = berry_reflectors(snap);
            self.add_reflectors(table, &mut samples, &berries, c, snap.temperature_c);
            self.add_coupling(table, &mut samples, c);
            self.cache = Some(StaticEcho::new(snap, samples));
        }
        let mut out = match &self.cache {
            Some(s) => s.samples.clone(),
            None => vec![0.0f32; self.channels * self.samples],
        };
        let leaves = leaf_reflectors(snap);
        self.add_reflectors(table, &mut out, &leaves, c, snap.temperature_c);
        let sigma = self.noise_counts as f32;
        out.iter()
            .map(|&v| {
                let n = cheap_gaussian(&mut self.rng);
                quantise(v + sigma * n)
            })
            .collect()
    }

    fn add_reflectors(
        &self,
        table: &WaveTable,
        out: &mut [f32],
        refl: &[Reflector],
        c_m_s: f64,
        temperature_c: f64,
    ) {
        let two_sigma2 = 2.0 * self.sigma_rad * self.sigma_rad;
        let db_m = air_absorption_db_m(
            ABSORPTION_REFERENCE_HZ,
            temperature_c,
            crate::env::RELATIVE_HUMIDITY_PCT,
        );
        let alpha = db_m / 1000.0 / 20.0 * std::f64::consts::LN_10; // per mm, natural log
        for r in refl {
            let [x, y, z] = r.pos;
            if z <= 0.0 {
                continue;
            }
            let theta = (x * x + y * y).sqrt().atan2(z);
            let beam = (-theta * theta / two_sigma2).exp();
            if beam < BEAM_CULL {
                continue;
            }
            let d_tx = geometry::norm(r.pos);
            for (ch, ring) in MIC_RING_RADII_MM.iter().enumerate().take(self.channels) {
                let d_rx = (d_tx * d_tx + ring * ring).sqrt();
                let path = d_tx + d_rx;
                let amp = ECHO_GAIN_COUNTS_MM2 * r.reflectivity * beam * (-alpha * path).exp()
                    / (d_tx * d_rx);
                let tau = path / 1000.0 / c_m_s;
                let row = &mut out[ch * self.samples..(ch + 1) * self.samples];
                table.add_delayed(row, self.fs, tau, amp);
            }
        }
    }

    fn add_coupling(&self, table: &WaveTable, out: &mut [f32], c_m_s: f64) {
        let ring_len = ((RINGING_TAU_S * (RINGING_COUNTS * 2.0).ln()) * self.fs).ceil() as usize;
        for (ch, ring) in MIC_RING_RADII_MM.iter().enumerate().take(self.channels) {
            let near = (15.0 / ring).sqrt();
            let row = &mut out[ch * self.samples..(ch + 1) * self.samples];
            table.add_delayed(row, self.fs, ring / 1000.0 / c_m_s, COUPLING_COUNTS * near);
            let a0 = RINGING_COUNTS * near * table.peak;
            for (n, o) in row.iter_mut().enumerate().take(ring_len) {
                let t = n as f64 / self.fs;
                *o += (a0
                    * (-t / RINGING_TAU_S).exp()
                    * (std::f64::consts::TAU * RINGING_HZ * t).sin()) as f32;
            }
        }
    }
}

/// An approximately standard normal sample from one `u64`: the sum of four 16-bit
/// uniforms (Irwin–Hall, n = 4), centred and scaled to unit variance. Its tails stop at
/// ±3.46 σ, which is immaterial for ADC noise and several times cheaper than a ziggurat.
pub(crate) fn cheap_gaussian(rng: &mut SmallRng) -> f32 {
    let r = rng.next_u64();
    let s = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
    // Each term has variance (65536² − 1)/12; four of them ≈ 65536²/3.
    (s as f32 - 131_070.0) * (1.732_050_8 / 65_536.0)
}

/// The berries of `snap` as point reflectors at their specular points (rig frame).
pub(crate) fn berry_reflectors(snap: &Snapshot) -> Vec<Reflector> {
    snap.scene
        .berries
        .iter()
        .map(|b| {
            let centre = snap.to_rig(b.centre_mm);
            let d = geometry::norm(centre);
            let pos = if d > b.radius_mm {
                geometry::scale(centre, 1.0 - b.radius_mm / d)
            } else {
                centre
            };
            Reflector {
                pos,
                reflectivity: b.radius_mm / BERRY_REFERENCE_RADIUS_MM,
            }
        })
        .collect()
}

/// Rounds to the nearest count (half away from zero) and clips to the 16-bit ADC's
/// codes, −32768 to 32767.
pub(crate) fn quantise(x: f32) -> i16 {
    // Round half away from zero with a truncating cast (f32::round is a libm call on
    // baseline x86-64); `as` saturates, then clamp to the ADC range.
    let r = (x + 0.5f32.copysign(x)) as i32;
    r.clamp(-32768, 32767) as i16
}

/// The leaves of `snap` as point reflectors.
pub(crate) fn leaf_reflectors(snap: &Snapshot) -> Vec<Reflector> {
    let mut out = Vec::with_capacity(snap.scene.leaves.len() * 7);
    for (leaf, centre) in snap.scene.leaves.iter().zip(&snap.leaf_centres_mm) {
        let reflectivity = LEAF_FACET_REFLECTIVITY
            * leaf.normal[2].abs()
            * (leaf.radius_mm / LEAF_REFERENCE_RADIUS_MM).powi(2);
        let (u, v) = leaf.plane_basis();
        out.push(Reflector {
            pos: *centre,
            reflectivity,
        });
        for k in 0..6 {
            let a = k as f64 * std::f64::consts::TAU / 6.0;
            let d = geometry::add(geometry::scale(u, a.cos()), geometry::scale(v, a.sin()));
            out.push(Reflector {
                pos: geometry::add(*centre, geometry::scale(d, 0.6 * leaf.radius_mm)),
                reflectivity,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cheap_gaussian_has_unit_variance_and_zero_mean() {
        let mut rng = SmallRng::seed_from_u64(5);
        let n = 200_000;
        let xs: Vec<f64> = (0..n)
            .map(|_| f64::from(cheap_gaussian(&mut rng)))
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
    }

    #[test]
    fn delayed_copy_lands_at_its_fractional_delay() {
        let chirp = vinescan_protocol::waveform::Chirp::default();
        let w = chirp.to_waveform(2, 10.0 / 32768.0);
        let fs = 225_000.0;
        let t = WaveTable::new(&w, fs);
        let mut out = vec![0.0f32; 4500];
        let tau = 1000.37 / fs;
        t.add_delayed(&mut out, fs, tau, 1.0);
        for (n, v) in out.iter().enumerate() {
            let expect = chirp.amplitude * chirp.value_at(n as f64 / fs - tau);
            assert!(
                (f64::from(*v) - expect).abs() < 0.01,
                "sample {n}: {v} vs {expect}"
            );
        }
    }
}
