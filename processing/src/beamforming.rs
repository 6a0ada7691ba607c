//! Receive beamforming of the 12 microphone-ring channels (thesis ch. 5 §4; app. 1 §IV).
//!
//! All microphones of a ring are wired in parallel into one ADC channel, so the array can
//! only be steered along its axis: focusing at depth `z` means aligning the rings in time.
//! An on-axis echo from depth `z` reaches ring `m` (radius `r_m`) later than the array
//! centre by `Δt_m(z) = (√(r_m² + z²) − z)/c`; aligning the rings means *advancing* each
//! channel by its `Δt_m`. Without delays (the plain average) the array is focused at
//! infinity: the thesis's "far-field" processing.

use vinescan_protocol::capture::AcousticFrame;

/// The far-field sum (thesis ch. 5 §4, "no delays = far-field"): the element-wise mean
/// over every channel of `frame`, in volts. Length `frame.samples_per_channel`; empty if
/// the frame has no channels.
pub fn far_field_sum(frame: &AcousticFrame) -> Vec<f64> {
    let n = frame.samples_per_channel;
    let mut out = vec![0.0; n];
    let mut used = 0usize;
    for c in 0..frame.channel_count {
        if let Some(ch) = frame.channel(c) {
            for (o, &s) in out.iter_mut().zip(ch) {
                *o += f64::from(s);
            }
            used += 1;
        }
    }
    if used == 0 {
        return Vec::new();
    }
    let scale = frame.volts_per_count / used as f64;
    out.iter_mut().for_each(|v| *v *= scale);
    out
}

/// The extra delay, s, with which an on-axis echo from depth `z_mm` reaches a microphone
/// ring of radius `ring_radius_mm` compared with the array centre (thesis ch. 5 §4):
/// `Δt_m(z) = (√(r_m² + z²) − z)/c`, `c` in m/s.
pub fn ring_delay_s(ring_radius_mm: f64, z_mm: f64, c_m_s: f64) -> f64 {
    ((ring_radius_mm * ring_radius_mm + z_mm * z_mm).sqrt() - z_mm) / 1000.0 / c_m_s
}

/// Time-domain delay-and-sum receive beamforming focused at depth `z_mm` (thesis ch. 5
/// §4, app. 1 §IV): channel `m` of `frame` (ring radius `ring_radii_mm[m]`) is advanced
/// by `Δn_m = round(Δt_m(z)·fs)` samples ([`ring_delay_s`]) and the aligned channels are
/// averaged, in volts: `y[n] = (1/M)·Σ_m x_m[n + Δn_m]`, samples past the end taken as 0.
///
/// Only the first `min(frame.channel_count, ring_radii_mm.len())` channels are used
/// (`M`); with no channel the result is empty. With all radii 0 this is
/// [`far_field_sum`].
pub fn delay_and_sum(
    frame: &AcousticFrame,
    z_mm: f64,
    c_m_s: f64,
    ring_radii_mm: &[f64],
) -> Vec<f64> {
    let n = frame.samples_per_channel;
    let m = frame.channel_count.min(ring_radii_mm.len());
    if m == 0 {
        return Vec::new();
    }
    let mut out = vec![0.0; n];
    for (c, &r) in ring_radii_mm.iter().enumerate().take(m) {
        let Some(ch) = frame.channel(c) else { continue };
        let dn = (ring_delay_s(r, z_mm, c_m_s) * frame.sample_rate_hz).round();
        // Negative advances (a non-physical radius or depth) are delays; handle both.
        let dn = if dn.is_finite() { dn as i64 } else { 0 };
        for (i, o) in out.iter_mut().enumerate() {
            let j = i as i64 + dn;
            if (0..n as i64).contains(&j) {
                *o += f64::from(ch[j as usize]);
            }
        }
    }
    let scale = frame.volts_per_count / m as f64;
    out.iter_mut().for_each(|v| *v *= scale);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::correlation::{matched_filter, resample_reference};
    use vinescan_protocol::acoustics::MIC_RING_RADII_MM;
    use vinescan_protocol::time::Timestamp;
    use vinescan_protocol::waveform::Chirp;

    const FS: f64 = 225_000.0;
    const C: f64 = 345.0;

    /// A frame with an on-axis point reflector at `z_mm`: TX at the array centre, ring
    /// `m` hears the echo after `(z + √(r_m² + z²))/c`.
    fn point_reflector_frame(z_mm: f64) -> AcousticFrame {
        let chirp = Chirp::default();
        let n = 4500;
        let mut samples = vec![0i16; 12 * n];
        for (m, r) in MIC_RING_RADII_MM.iter().enumerate() {
            let tau = (z_mm + (r * r + z_mm * z_mm).sqrt()) / 1000.0 / C;
            for i in 0..n {
                let t = i as f64 / FS - tau;
                samples[m * n + i] = (3000.0 * chirp.value_at(t)).round() as i16;
            }
        }
        AcousticFrame {
            acquired_at: Timestamp(0),
            sample_rate_hz: FS,
            channel_count: 12,
            samples_per_channel: n,
            volts_per_count: 10.0 / 32768.0,
            samples,
        }
    }

    fn peak_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }

    #[test]
    fn far_field_sum_is_the_channel_mean_in_volts() {
        let mut f = point_reflector_frame(700.0);
        f.samples
            .iter_mut()
            .enumerate()
            .for_each(|(i, s)| *s = if i < 4500 { 100 } else { 300 });
        let y = far_field_sum(&f);
        assert_eq!(y.len(), 4500);
        let expect = (100.0 + 11.0 * 300.0) / 12.0 * f.volts_per_count;
        assert!((y[17] - expect).abs() < 1e-12);
    }

    #[test]
    fn ring_delay_grows_with_radius_and_vanishes_far_away() {
        let near = ring_delay_s(75.0, 700.0, C);
        assert!(
            (near - ((75.0f64.powi(2) + 700.0f64.powi(2)).sqrt() - 700.0) / 1000.0 / C).abs()
                < 1e-15
        );
        assert!(ring_delay_s(15.0, 700.0, C) < near);
        assert!(ring_delay_s(75.0, 1e9, C) < 1e-9);
    }

    #[test]
    fn beamforming_at_the_reflector_depth_beats_the_far_field_sum() {
        // Thesis ch. 5 §4: outer rings hear an on-axis echo later; advancing them by
        // Δt_m aligns them. Check the sign with a synthetic point reflector at 700 mm.
        let f = point_reflector_frame(700.0);
        let h = resample_reference(&Chirp::default(), FS);
        let focused = peak_abs(&matched_filter(
            &delay_and_sum(&f, 700.0, C, &MIC_RING_RADII_MM),
            &h,
        ));
        let far = peak_abs(&matched_filter(&far_field_sum(&f), &h));
        assert!(focused > 1.1 * far, "focused {focused} far-field {far}");
        // Delaying instead of advancing (the wrong sign) is worse than either.
        let neg: Vec<f64> = MIC_RING_RADII_MM.iter().map(|_| 0.0).collect();
        let zero = peak_abs(&matched_filter(&delay_and_sum(&f, 700.0, C, &neg), &h));
        assert!(
            (zero - far).abs() < 1e-9 * far.max(1.0),
            "zero radii = far field"
        );
        let mut wrong = f.clone();
        // Mirror the ring delays: shift each channel later by 2·Δn_m instead of aligning.
        for (m, r) in MIC_RING_RADII_MM.iter().enumerate() {
            let dn = (ring_delay_s(*r, 700.0, C) * FS).round() as usize * 2;
            let ch: Vec<i16> = f.channel(m).expect("test value").to_vec();
            for i in 0..4500 {
                wrong.samples[m * 4500 + i] = if i >= dn { ch[i - dn] } else { 0 };
            }
        }
        let wrong_peak = peak_abs(&matched_filter(
            &delay_and_sum(&wrong, 700.0, C, &MIC_RING_RADII_MM),
            &h,
        ));
        assert!(
            wrong_peak < focused,
            "wrong sign {wrong_peak} focused {focused}"
        );
    }

    #[test]
    fn delay_and_sum_handles_degenerate_inputs() {
        let f = point_reflector_frame(700.0);
        assert!(delay_and_sum(&f, 700.0, C, &[]).is_empty());
        let mut empty = f.clone();
        empty.channel_count = 0;
        empty.samples.clear();
        assert!(far_field_sum(&empty).is_empty());
    }
}
