//! RMS windowing of a processed signal into depth bins (thesis app. 1 §V): window 26
//! samples, 50 % overlap, so at 225 kHz consecutive windows are 13 samples ≈ 10 mm of
//! range apart (89 bins over 500–1400 mm).

use vinescan_protocol::acoustics::echo_range_mm;

/// Hop between window starts, samples: `round(window·(1 − overlap))`, at least 1.
fn hop(window: usize, overlap: f64) -> usize {
    let o = if overlap.is_finite() {
        overlap.clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((window as f64 * (1.0 - o)).round() as usize).max(1)
}

/// RMS of `signal` over windows of `window` samples overlapping by `overlap` (a fraction
/// in [0, 1); the thesis uses 26 and 0.5): window `i` covers samples
/// `i·hop .. i·hop + window`, `hop = round(window·(1 − overlap))` (at least 1), and only
/// whole windows are returned. Empty for `window == 0` or a signal shorter than a window.
pub fn rms_windows(signal: &[f64], window: usize, overlap: f64) -> Vec<f64> {
    if window == 0 || signal.len() < window {
        return Vec::new();
    }
    let h = hop(window, overlap);
    (0..=(signal.len() - window) / h)
        .map(|i| {
            let w = &signal[i * h..i * h + window];
            (w.iter().map(|v| v * v).sum::<f64>() / window as f64).sqrt()
        })
        .collect()
}

/// Range, mm, of the centre of window `index` of [`rms_windows`] with the same `window`
/// and `overlap`, for a signal whose sample 0 is the transmission at `fs` Hz (`d = t·c/2`,
/// `c` in m/s).
pub fn rms_window_centre_range_mm(
    index: usize,
    window: usize,
    overlap: f64,
    fs: f64,
    c_m_s: f64,
) -> f64 {
    let centre = (index * hop(window, overlap)) as f64 + (window as f64 - 1.0) / 2.0;
    echo_range_mm(centre / fs, c_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_windows_are_ten_millimetres_apart() {
        let a = rms_window_centre_range_mm(0, 26, 0.5, 225_000.0, 345.0);
        let b = rms_window_centre_range_mm(1, 26, 0.5, 225_000.0, 345.0);
        assert!(((b - a) - 9.97).abs() < 0.01, "{}", b - a);
    }

    #[test]
    fn rms_of_constant_and_counts_of_windows() {
        let s = vec![-3.0; 4500];
        let r = rms_windows(&s, 26, 0.5);
        // (4500 − 26) / 13 + 1 = 345 whole windows.
        assert_eq!(r.len(), 345);
        assert!(r.iter().all(|v| (v - 3.0).abs() < 1e-12));
        assert!(rms_windows(&s, 0, 0.5).is_empty());
        assert!(rms_windows(&s[..10], 26, 0.5).is_empty());
        assert_eq!(rms_windows(&s, 26, 0.0).len(), 173);
    }

    #[test]
    fn rms_of_a_sine_is_amplitude_over_root_two() {
        let s: Vec<f64> = (0..2600)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 26.0).sin())
            .collect();
        let r = rms_windows(&s, 26, 0.5);
        assert!(r
            .iter()
            .all(|v| (v - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9));
    }
}
