//! Validation of the array echo model against first principles.

use super::*;
use crate::scene::{Berry, Leaf, Scene};
use std::sync::Arc;
use vinescan_protocol::acoustics::transducer_gain;
use vinescan_protocol::config::ShadowMotion;
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::waveform::Chirp;

const FS: f64 = 225_000.0;
const SAMPLES: usize = 4500;
const T_C: f64 = 23.0;

fn chirp() -> Waveform {
    Chirp::default().to_waveform(2, 10.0 / 32768.0)
}

fn model(noise: f64) -> ArrayEchoModel {
    ArrayEchoModel::new(FS, SAMPLES, 12, noise, 3)
}

fn snapshot(berries: Vec<Berry>, leaves: Vec<Leaf>) -> Snapshot {
    let leaf_centres_mm = leaves.iter().map(|l| l.centre_mm).collect();
    Snapshot {
        at: Timestamp(0),
        scene: Arc::new(Scene {
            berries,
            leaves,
            bunch_radius_mm: 0.0,
            bunch_height_mm: 0.0,
        }),
        vine_offset_mm: [0.0, 0.0],
        leaf_centres_mm,
        fan_on: false,
        temperature_c: T_C,
        shadows: ShadowMotion::Swaying,
    }
}

/// The echo of one scatterer alone, counts, channel-major, noiseless (the model's own
/// path: a short frame around the echo).
fn echo(m: &mut ArrayEchoModel, w: &Waveform, pos: Vec3, reflectivity: f64) -> Vec<f32> {
    m.prepare(w, T_C);
    let mut out = vec![0.0; m.channels * SAMPLES];
    m.add_reflectors(&mut out, &[Reflector { pos, reflectivity }], T_C);
    out
}

/// Whole-record band spectra to counts, cropped to the record.
fn record_from_spectrum(m: &ArrayEchoModel, spectrum: &[C64]) -> Vec<f32> {
    let band = &m.bands[0];
    let frame = to_time(band, m.channels, spectrum);
    (0..m.channels)
        .flat_map(|ch| {
            frame[ch * band.len()..ch * band.len() + SAMPLES]
                .iter()
                .copied()
        })
        .collect()
}

fn channel(x: &[f32], m: usize) -> &[f32] {
    &x[m * SAMPLES..(m + 1) * SAMPLES]
}

/// Largest sample-by-sample difference of `a` and `b`.
fn max_difference(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |e, (x, y)| e.max(f64::from((x - y).abs())))
}

fn peak(x: &[f32]) -> f64 {
    x.iter().fold(0.0f64, |a, v| a.max(f64::from(v.abs())))
}

/// The same echo summed over every one of the 160 × 204 element pairs at every bin,
/// with the exact directivity and absorption of each leg.
fn brute_force(m: &ArrayEchoModel, pos: Vec3) -> Vec<C64> {
    let sp = &m.bands[0];
    let n = sp.len() as f64;
    let nb = sp.bins();
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let mut out = vec![[0.0, 0.0]; m.channels * nb];
    let tx: Vec<(f64, f64)> = m
        .geom
        .tx
        .iter()
        .map(|e| {
            let d = geometry::norm(geometry::sub(pos, e.pos));
            (d, (1.0 - (pos[2] / d).powi(2)).sqrt())
        })
        .collect();
    for b in 0..nb {
        let f = (sp.k_lo + b) as f64 * FS / n;
        let w = TAU * f;
        let alpha = air_absorption_db_m(f, T_C, crate::env::RELATIVE_HUMIDITY_PCT) / 20_000.0
            * std::f64::consts::LN_10;
        for &(dt, sin_t) in &tx {
            let dir = piston_directivity(w / c, TRANSDUCER_APERTURE_RADIUS_MM, sin_t);
            for e in &m.geom.mics {
                let dr = geometry::norm(geometry::sub(pos, e.pos));
                let amp = dir * (-alpha * (dt + dr)).exp()
                    / (dt * dr)
                    / (160.0 * MIC_RING_COUNTS[e.ring] as f64);
                let (s, co) = (-w * (dt + dr) / c).sin_cos();
                let o = &mut out[e.ring * nb + b];
                o[0] += amp * co;
                o[1] += amp * s;
            }
        }
    }
    out
}

#[test]
fn array_model_matches_a_brute_force_sum_over_every_element_pair() {
    let w = chirp();
    for pos in [
        [0.0, 0.0, 1100.0],
        [90.0, -60.0, 800.0],
        [-250.0, 180.0, 950.0],
    ] {
        let mut m = model(0.0);
        let fast = echo(&mut m, &w, pos, 1.0);
        let slow = record_from_spectrum(&m, &brute_force(&m, pos));
        for ch in 0..12 {
            let (a, b) = (channel(&fast, ch), channel(&slow, ch));
            let p = peak(b);
            assert!(p > 0.01, "{pos:?} ring {}: peak {p}", ch + 1);
            let err = max_difference(a, b);
            assert!(
                err < 0.01 * p,
                "{pos:?} ring {}: error {err} of {p}",
                ch + 1
            );
        }
    }
}

/// The lag (samples, fractional) that best aligns `b` on `a`, by band-limited
/// cross-correlation.
fn lag_samples(a: &[f32], b: &[f32]) -> f64 {
    let fft = Fft::new(2 * SAMPLES);
    let n = fft.len();
    let spec = |x: &[f32]| {
        let mut z = vec![[0.0, 0.0]; n];
        for (zi, v) in z.iter_mut().zip(x) {
            zi[0] = f64::from(*v);
        }
        fft.run(&mut z, false);
        z
    };
    let (sa, sb) = (spec(a), spec(b));
    let corr = |lag: f64| -> f64 {
        (1..n / 2)
            .map(|k| {
                let x = cmul(sb[k], [sa[k][0], -sa[k][1]]);
                let ph = TAU * k as f64 / n as f64 * lag;
                x[0] * ph.cos() - x[1] * ph.sin()
            })
            .sum()
    };
    let mut best = (0.0, f64::NEG_INFINITY);
    for i in -300..=300 {
        let lag = f64::from(i) * 0.01;
        let v = corr(lag);
        if v > best.1 {
            best = (lag, v);
        }
    }
    best.0
}

#[test]
fn a_point_reflector_on_axis_reaches_outer_rings_later() {
    let w = chirp();
    let mut m = model(0.0);
    let z = 1000.0;
    let x = echo(&mut m, &w, [0.0, 0.0, z], 1.0);
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let dt = |r: f64| ((r * r + z * z).sqrt() - z) / c;
    for (ch, r) in MIC_RING_RADII_MM.iter().enumerate().skip(1) {
        let want = (dt(*r) - dt(MIC_RING_RADII_MM[0])) * FS;
        let got = lag_samples(channel(&x, 0), channel(&x, ch));
        assert!(
            (got - want).abs() < 0.02,
            "ring {}: {got} samples, want {want}",
            ch + 1
        );
    }
}

/// A 4 ms Hann-windowed tone at `f`, full scale 0.9.
fn tone(f: f64) -> Waveform {
    let rate = 500_000.0;
    let len = 2000;
    let samples = (0..len)
        .map(|i| {
            let t = i as f64 / rate;
            let win = (std::f64::consts::PI * i as f64 / len as f64).sin().powi(2);
            (0.9 * 32767.0 * win * (TAU * f * t).sin()) as i16
        })
        .collect();
    Waveform {
        sample_rate_hz: rate,
        channel_count: 1,
        samples_per_channel: len,
        volts_per_count: 10.0 / 32768.0,
        samples,
        chirp: None,
    }
}

/// `|Σ_i Σ_j|` over every transducer and ring-1 microphone at one frequency: spreading,
/// absorption, directivity and phases, without the transducer response.
fn propagation(f: f64, pos: Vec3) -> f64 {
    let g = ArrayGeometry::thesis();
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let w = TAU * f;
    let alpha = air_absorption_db_m(f, T_C, crate::env::RELATIVE_HUMIDITY_PCT) / 20_000.0
        * std::f64::consts::LN_10;
    let mut sum = [0.0, 0.0];
    for t in &g.tx {
        let dt = geometry::norm(geometry::sub(pos, t.pos));
        let sin_t = (1.0 - (pos[2] / dt).powi(2)).sqrt();
        let dir = piston_directivity(w / c, TRANSDUCER_APERTURE_RADIUS_MM, sin_t);
        for m in g.mics.iter().filter(|m| m.ring == 0) {
            let dr = geometry::norm(geometry::sub(pos, m.pos));
            let amp = dir * (-alpha * (dt + dr)).exp() / (dt * dr);
            let (s, co) = (-w * (dt + dr) / c).sin_cos();
            sum[0] += amp * co;
            sum[1] += amp * s;
        }
    }
    sum[0].hypot(sum[1])
}

#[test]
fn the_transducer_band_pass_sets_the_echo_of_a_tone() {
    let pos = [0.0, 0.0, 1100.0];
    // Output over input amplitude at the tone's frequency (lock-in over the record).
    let lockin = |x: &mut dyn Iterator<Item = f64>, f: f64| {
        let mut s = [0.0, 0.0];
        for (n, v) in x.enumerate() {
            let (si, co) = (-TAU * f * n as f64 / FS).sin_cos();
            s[0] += v * co;
            s[1] += v * si;
        }
        s[0].hypot(s[1])
    };
    let amp = |f: f64| {
        let w = tone(f);
        let out = echo(&mut model(0.0), &w, pos, 1.0);
        let input = lockin(
            &mut (0..SAMPLES).map(|n| interpolate_mean(&w, n as f64 / FS)),
            f,
        );
        lockin(&mut channel(&out, 0).iter().map(|&v| f64::from(v)), f) / input
    };
    let (a40, a60) = (amp(40_000.0), amp(60_000.0));
    // The propagation differs too (absorption; at 1.1 m the array is in its own near
    // field, so the transmit sum is less coherent at 60 kHz): take it from the pair sum.
    let want = transducer_gain(60_000.0) * propagation(60_000.0, pos)
        / (transducer_gain(40_000.0) * propagation(40_000.0, pos));
    let got = a60 / a40;
    let db = |g: f64| 20.0 * g.log10();
    // The transducer alone is −19.3 dB; within 0.1 dB (the tone's own bandwidth).
    assert!(
        (db(got) - db(want)).abs() < 0.1,
        "{} dB vs {} dB",
        db(got),
        db(want)
    );
}

#[test]
fn a_single_berry_gives_the_simple_models_level() {
    let p = peak(channel(
        &echo(&mut model(0.0), &chirp(), [0.0, 0.0, 1092.0], 1.0),
        0,
    ));
    assert!((230.0..310.0).contains(&p), "{p} counts");
}

#[test]
fn leaves_shadow_berries_behind_them() {
    let target = [0.0, 0.0, 1100.0];
    let disc = |x: f64, r: f64| Disc {
        centre: [x, 0.0, 600.0],
        normal: [0.0, 0.0, -1.0],
        radius_mm: r,
    };
    let ap = shadow_aperture();
    assert_eq!(ap.len(), 17);
    assert_eq!(visibility(target, &[], &ap), 1.0);
    assert_eq!(visibility(target, &[disc(0.0, 200.0)], &ap), 0.0);
    assert_eq!(visibility(target, &[disc(400.0, 100.0)], &ap), 1.0);
    let half = visibility(target, &[disc(60.0, 60.0)], &ap);
    assert!(half > 0.2 && half < 0.8, "{half}");

    // End to end: the berry's echo (≈ 1092 mm), with and without a leaf at 600 mm.
    let w = chirp();
    let berry = Berry {
        centre_mm: target,
        radius_mm: 8.0,
    };
    let leaf = |x: f64| Leaf::still([x, 0.0, 600.0], [0.0, 0.0, -1.0], 60.0);
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let n0 = (2.0 * 1092.0 / c * FS) as usize - 20;
    let level = |leaves: Vec<Leaf>| {
        let x = model(0.0).noiseless(&snapshot(vec![berry], leaves), &w);
        peak(&channel(&x, 0)[n0..n0 + 400])
    };
    let open = level(vec![]);
    let partly = level(vec![leaf(60.0)]);
    let hidden = level(vec![leaf(0.0)]);
    let aside = level(vec![leaf(400.0)]);
    assert!(open > 100.0, "{open}");
    assert!(
        partly < 0.8 * open && partly > 0.05 * open,
        "{partly} of {open}"
    );
    assert!(hidden < 0.02 * open, "{hidden} of {open}");
    assert!((aside / open - 1.0).abs() < 0.05, "{aside} of {open}");
}

#[test]
fn a_swaying_leaf_shadows_a_berry_where_it_is_at_each_recording() {
    // One gantry position, so the berries' spectra stay cached; the leaf moves from
    // beside the berry's line of sight to right across it, and back.
    let w = chirp();
    let berry = Berry {
        centre_mm: [0.0, 0.0, 1100.0],
        radius_mm: 8.0,
    };
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let n0 = (2.0 * 1092.0 / c * FS) as usize - 20;
    let aside = snapshot(
        vec![berry],
        vec![Leaf::still([400.0, 0.0, 600.0], [0.0, 0.0, -1.0], 60.0)],
    );
    let mut across = aside.clone();
    across.leaf_centres_mm = vec![[0.0, 0.0, 600.0]];
    let mut m = model(0.0);
    let mut level = |snap: &Snapshot| peak(&channel(&m.noiseless(snap, &w), 0)[n0..n0 + 400]);
    let (open, hidden, again) = (level(&aside), level(&across), level(&aside));
    assert!(open > 100.0, "{open}");
    assert!(hidden < 0.02 * open, "{hidden} of {open}");
    assert!((again / open - 1.0).abs() < 1e-6, "{again} vs {open}");
    // Each the same as a fresh model's.
    let fresh = peak(&channel(&model(0.0).noiseless(&across, &w), 0)[n0..n0 + 400]);
    assert!((fresh - hidden).abs() < 1e-3 * open, "{fresh} vs {hidden}");
    // With shadows at rest (the default), the swayed leaf shadows nothing.
    let rest = Snapshot {
        shadows: ShadowMotion::Rest,
        ..across
    };
    let still = peak(&channel(&model(0.0).noiseless(&rest, &w), 0)[n0..n0 + 400]);
    // (within the moved leaf's own echo leaking into the window)
    assert!((still / open - 1.0).abs() < 1e-2, "{still} vs {open}");
    // At rest the point's first echo is kept: the next recordings give it again.
    let mut m = model(0.0);
    let first = m.noiseless(&rest, &w);
    assert_eq!(m.noiseless(&rest, &w), first);
    assert_eq!(
        m.noiseless(
            &Snapshot {
                at: Timestamp(5),
                ..rest.clone()
            },
            &w
        ),
        first
    );
}

#[test]
fn coupling_blinds_the_first_half_metre_only() {
    let w = chirp();
    let x = model(0.0).noiseless(&snapshot(vec![], vec![]), &w);
    let c = speed_of_sound_m_s(T_C) * 1000.0;
    let n500 = (2.0 * 500.0 / c * FS) as usize;
    for ch in 0..12 {
        let row = channel(&x, ch);
        assert!(peak(&row[..n500]) > 500.0, "ring {}", ch + 1);
        assert!(
            peak(&row[n500..]) < 20.0,
            "ring {}: {}",
            ch + 1,
            peak(&row[n500..])
        );
    }
    let peaks: Vec<f64> = (0..12).map(|ch| peak(channel(&x, ch))).collect();
    eprintln!("coupling peaks, counts: {peaks:.0?}");
    assert!(peaks.iter().all(|&p| p < 32767.0), "{peaks:?}");
    let top = peaks.iter().fold(0.0f64, |a, &p| a.max(p));
    assert!((top / (COUPLING_COUNTS * 0.9) - 1.0).abs() < 0.05, "{top}");
}

#[test]
fn noise_has_the_configured_rms_and_the_adc_clips() {
    let w = chirp();
    let snap = snapshot(vec![], vec![]);
    let x = model(20.0).synthesize(&snap, &w);
    let tail: Vec<f64> = (0..12)
        .flat_map(|ch| x[ch * SAMPLES + 2000..(ch + 1) * SAMPLES].iter())
        .map(|&v| f64::from(v))
        .collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    let rms = (tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    assert!((rms - 20.0).abs() < 0.5, "{rms}");
    assert!(mean.abs() < 0.5, "{mean}");

    assert_eq!(quantise(1e9), 32767);
    assert_eq!(quantise(-1e9), -32768);
    assert_eq!(quantise(12.5), 13);
    assert_eq!(quantise(-12.4), -12);
    let loud = model(1e5).synthesize(&snap, &w);
    let clipped = loud.iter().filter(|&&v| v == 32767 || v == -32768).count();
    assert!(clipped > loud.len() / 2, "{clipped} of {}", loud.len());
}

#[test]
fn transmit_ring_delays_delay_the_echo() {
    let w = chirp();
    let pos = [20.0, 10.0, 900.0];
    let plain = echo(&mut model(0.0), &w, pos, 1.0);
    let mut m = model(0.0);
    m.set_tx_ring_delays_s([10e-6; 10]);
    let late = echo(&mut m, &w, pos, 1.0);
    let got = lag_samples(channel(&plain, 3), channel(&late, 3));
    assert!((got - 10e-6 * FS).abs() < 0.02, "{got}");
}

#[test]
fn a_group_summed_in_two_halves_equals_its_scatterers_one_by_one() {
    // Enough scatterers for the second half to get a thread of its own.
    let w = chirp();
    let refl: Vec<Reflector> = (0..2 * MIN_PARALLEL_SCATTERERS + 3)
        .map(|i| {
            let a = i as f64 * 0.9;
            Reflector {
                pos: [120.0 * a.cos(), 90.0 * a.sin(), 600.0 + 17.0 * i as f64],
                reflectivity: 0.5 + 0.05 * i as f64,
            }
        })
        .collect();
    let mut m = model(0.0);
    m.prepare(&w, T_C);
    let mut group = vec![0.0; m.channels * SAMPLES];
    m.add_reflectors(&mut group, &refl, T_C);
    let mut single = vec![0.0; m.channels * SAMPLES];
    for r in &refl {
        m.add_reflectors(&mut single, std::slice::from_ref(r), T_C);
    }
    for ch in 0..12 {
        let (a, b) = (channel(&group, ch), channel(&single, ch));
        let p = peak(b);
        assert!(p > 1.0, "ring {}: peak {p}", ch + 1);
        let err = max_difference(a, b);
        assert!(err < 0.01 * p, "ring {}: error {err} of {p}", ch + 1);
    }
    // And the same group again gives the same record, bit for bit.
    let mut again = vec![0.0; m.channels * SAMPLES];
    m.add_reflectors(&mut again, &refl, T_C);
    assert_eq!(group, again);
}
