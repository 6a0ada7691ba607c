//! Matched filtering of a received signal with the transmit chirp and ranging of the
//! strongest echo (thesis ch. 5 §4: `r[n] = Σ_k μ[k]·h[k − n]`, `d = t·c/2`).

use vinescan_protocol::acoustics::echo_range_mm;
use vinescan_protocol::waveform::Chirp;

/// The transmit chirp sampled at the ADC rate `fs` Hz (thesis ch. 5 eq. 1), unit
/// amplitude, via [`Chirp::value_at`]: `h[i] = W(t)·sin(2π(f0·t + (B/2)·t²/τ))` at
/// `t = i/fs` for `i = 0 .. ceil(τ·fs)`. This is the reference `h` of [`matched_filter`];
/// the thesis also band-passes it like the transducers, which is not done here. Empty for
/// a non-positive or non-finite `fs`.
pub fn resample_reference(chirp: &Chirp, fs: f64) -> Vec<f64> {
    if !(fs.is_finite() && fs > 0.0 && chirp.duration_s.is_finite() && chirp.duration_s > 0.0) {
        return Vec::new();
    }
    let n = (chirp.duration_s * fs).ceil() as usize;
    (0..n).map(|i| chirp.value_at(i as f64 / fs)).collect()
}

/// Cross-correlation of `signal` with `reference` at non-negative lags (thesis ch. 5 §4):
/// `r[n] = Σ_k s[k + n]·h[k]`, `n = 0 .. signal.len()`, with `s` taken as 0 past its end.
/// An echo that is `h` delayed by `D` samples peaks at `r[D]`, so the index of `r` is
/// the round-trip delay in samples. Direct time-domain evaluation, `O(N·M)`
/// (4500 × 338 ≈ 1.5 M multiply-adds for one default recording).
pub fn matched_filter(signal: &[f64], reference: &[f64]) -> Vec<f64> {
    let n = signal.len();
    (0..n)
        .map(|lag| {
            let s = &signal[lag..];
            s.iter().zip(reference).map(|(a, b)| a * b).sum()
        })
        .collect()
}

/// Half-length of the FIR Hilbert transformer used by [`envelope`] (63 taps).
const HILBERT_HALF: usize = 31;

/// The envelope `√(x² + H{x}²)` of a band-pass signal, `H` a Hamming-windowed 63-tap FIR
/// Hilbert transformer (`h[k] = 2/(πk)` for odd `k`), accurate for the chirp band at the
/// ADC rate (45–60 kHz at 225 kHz); the first and last 31 samples see zero padding.
pub fn envelope(x: &[f64]) -> Vec<f64> {
    let l = HILBERT_HALF as i64;
    let taps: Vec<(i64, f64)> = (-l..=l)
        .filter(|k| k % 2 != 0)
        .map(|k| {
            let w = 0.54 + 0.46 * (std::f64::consts::PI * k as f64 / (l + 1) as f64).cos();
            (k, w * 2.0 / (std::f64::consts::PI * k as f64))
        })
        .collect();
    let n = x.len() as i64;
    (0..n)
        .map(|i| {
            let mut q = 0.0;
            for &(k, h) in &taps {
                let j = i - k;
                if (0..n).contains(&j) {
                    q += h * x[j as usize];
                }
            }
            let p = x[i as usize];
            (p * p + q * q).sqrt()
        })
        .collect()
}

/// Range of the strongest echo in a matched-filter output `corr` (index = round-trip
/// delay in samples at `fs` Hz), ignoring everything closer than `min_range_mm` (the
/// ≈ 500 mm dead zone of direct coupling, thesis ch. 5 §3): the [`envelope`] maximum,
/// refined by parabolic interpolation, converted with `d = t·c/2` (`c` in m/s). Returns
/// `(range_mm, envelope_peak)`, or `None` if nothing lies beyond `min_range_mm` or the
/// envelope there is zero or not finite.
pub fn envelope_peak_range_mm(
    corr: &[f64],
    fs: f64,
    c_m_s: f64,
    min_range_mm: f64,
) -> Option<(f64, f64)> {
    if !(fs.is_finite() && fs > 0.0 && c_m_s.is_finite() && c_m_s > 0.0) {
        return None;
    }
    let env = envelope(corr);
    let first = (min_range_mm.max(0.0) / 1000.0 * 2.0 / c_m_s * fs).ceil();
    if !first.is_finite() || first >= env.len() as f64 {
        return None;
    }
    let first = first as usize;
    let (i, &peak) = env
        .iter()
        .enumerate()
        .skip(first)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if !(peak.is_finite() && peak > 0.0) {
        return None;
    }
    let mut pos = i as f64;
    if i > first && i + 1 < env.len() {
        let (a, b, c) = (env[i - 1], env[i], env[i + 1]);
        let denom = a - 2.0 * b + c;
        if denom < 0.0 {
            pos += (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
        }
    }
    Some((echo_range_mm(pos / fs, c_m_s), peak))
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 225_000.0;
    const C: f64 = 345.0;

    /// `reference` delayed by a fractional `delay_s`, evaluated from the chirp itself.
    fn echo(chirp: &Chirp, delay_s: f64, amp: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| amp * chirp.value_at(i as f64 / FS - delay_s))
            .collect()
    }

    #[test]
    fn reference_has_the_chirp_length_at_the_adc_rate() {
        let h = resample_reference(&Chirp::default(), FS);
        assert_eq!(h.len(), 338);
        assert!(h[0].abs() < 0.1 && h.iter().fold(0.0f64, |m, v| m.max(v.abs())) > 0.95);
        assert!(resample_reference(&Chirp::default(), 0.0).is_empty());
    }

    #[test]
    fn matched_filter_peaks_at_the_delay() {
        let chirp = Chirp::default();
        let h = resample_reference(&chirp, FS);
        let s = echo(&chirp, 1234.0 / FS, 1.0, 4500);
        let r = matched_filter(&s, &h);
        assert_eq!(r.len(), 4500);
        let (imax, _) = r
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("test value");
        assert_eq!(imax, 1234);
        // Zero-lag value of the autocorrelation is the reference energy.
        let energy: f64 = h.iter().map(|v| v * v).sum();
        assert!((r[1234] - energy).abs() < 1e-9 * energy);
    }

    #[test]
    fn envelope_of_a_tone_is_flat() {
        let x: Vec<f64> = (0..1000)
            .map(|i| 2.0 * (2.0 * std::f64::consts::PI * 52e3 * i as f64 / FS).sin())
            .collect();
        let e = envelope(&x);
        for v in &e[100..900] {
            assert!((v - 2.0).abs() < 0.05, "{v}");
        }
    }

    #[test]
    fn peak_range_is_accurate_to_a_millimetre_for_fractional_delays() {
        let chirp = Chirp::default();
        let h = resample_reference(&chirp, FS);
        for range in [612.3, 1000.0, 1100.7, 2000.2] {
            let s = echo(&chirp, 2.0 * range / 1000.0 / C, 0.3, 4500);
            let (got, peak) =
                envelope_peak_range_mm(&matched_filter(&s, &h), FS, C, 500.0).expect("test value");
            assert!((got - range).abs() < 1.0, "range {range} got {got}");
            assert!(peak > 0.0);
        }
    }

    #[test]
    fn dead_zone_is_ignored() {
        let chirp = Chirp::default();
        let h = resample_reference(&chirp, FS);
        let mut s = echo(&chirp, 0.0, 10.0, 4500); // coupling at zero delay, strong
        let far = echo(&chirp, 2.0 * 0.9 / C, 0.1, 4500); // weak echo at 900 mm
        s.iter_mut().zip(&far).for_each(|(a, b)| *a += b);
        let (got, _) =
            envelope_peak_range_mm(&matched_filter(&s, &h), FS, C, 500.0).expect("test value");
        assert!((got - 900.0).abs() < 2.0, "{got}");
        assert_eq!(envelope_peak_range_mm(&[], FS, C, 500.0), None);
        assert_eq!(envelope_peak_range_mm(&[0.0; 100], FS, C, 0.0), None);
        assert_eq!(envelope_peak_range_mm(&s, FS, C, 1e6), None);
    }
}
