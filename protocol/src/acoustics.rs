//! Acoustic constants and formulas shared by the simulator, the engine and processing.

/// Speed of sound in air, m/s, from the air temperature in °C (thesis ch. 5 §4):
/// `c = 331.5 · √(1 + T/273)`.
///
/// Note: the thesis quotes 344.8 m/s at 23 °C, but its own formula gives 345.2 m/s there
/// (0.1 % apart). We implement the formula as written and record the temperature with
/// every recording, so the value can be recomputed with another model offline.
///
/// ```
/// let c = vinescan_protocol::acoustics::speed_of_sound_m_s(23.0);
/// assert!((c - 345.18).abs() < 0.01);
/// ```
pub fn speed_of_sound_m_s(temperature_c: f64) -> f64 {
    331.5 * (1.0 + temperature_c / 273.0).sqrt()
}

/// Relative humidity assumed where a sensor has none, percent: the mean conditions of
/// ISO 9613-1's worked value the thesis quotes (ch. 5 §4). An assumption, recorded as such:
/// a recording says whether its humidity was measured.
pub const ASSUMED_RELATIVE_HUMIDITY_PCT: f64 = 50.0;

/// Standard atmospheric pressure, kPa (ISO 9613-1's reference).
pub const STANDARD_PRESSURE_KPA: f64 = 101.325;

/// Atmospheric absorption of sound in air, dB/m, at `frequency_hz`, air temperature
/// `temperature_c` and relative humidity `relative_humidity_pct`, at standard pressure:
/// the pure-tone formula of ISO 9613-1 (oxygen and nitrogen relaxation plus the classical
/// and rotational loss), as the thesis uses it (≈ 1.98 dB/m at 60 kHz, 20 °C, 50 % RH).
///
/// ```
/// let a = vinescan_protocol::acoustics::air_absorption_db_m(60_000.0, 20.0, 50.0);
/// assert!((a - 1.98).abs() < 0.05);
/// ```
pub fn air_absorption_db_m(
    frequency_hz: f64,
    temperature_c: f64,
    relative_humidity_pct: f64,
) -> f64 {
    // ISO 9613-1, eqs. (3)-(5) and Annex B for the molar concentration of water vapour.
    const T0: f64 = 293.15; // reference temperature, K
    const T01: f64 = 273.16; // triple-point isotherm, K
    let pa_pr = STANDARD_PRESSURE_KPA / 101.325;
    let t = temperature_c + 273.15;
    let c = -6.8346 * (T01 / t).powf(1.261) + 4.6151;
    let psat_pr = 10f64.powf(c);
    let h = relative_humidity_pct * psat_pr / pa_pr; // molar concentration, %
    let fr_o = pa_pr * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h));
    let tt = t / T0;
    let fr_n =
        pa_pr * tt.powf(-0.5) * (9.0 + 280.0 * h * (-4.170 * (tt.powf(-1.0 / 3.0) - 1.0)).exp());
    let f2 = frequency_hz * frequency_hz;
    8.686
        * f2
        * (1.84e-11 / pa_pr * tt.sqrt()
            + tt.powf(-2.5)
                * (0.01275 * (-2239.1 / t).exp() / (fr_o + f2 / fr_o)
                    + 0.1068 * (-3352.0 / t).exp() / (fr_n + f2 / fr_n)))
}

/// One-way range in millimetres of an echo arriving `t_s` after transmission
/// (`d = t · c / 2`).
pub fn echo_range_mm(t_s: f64, speed_of_sound_m_s: f64) -> f64 {
    t_s * speed_of_sound_m_s / 2.0 * 1000.0
}

/// Microphone ring radii, millimetres, rings 1–12 (thesis ch. 5 Table 1). ADC channel
/// `c` records ring `c + 1`.
pub const MIC_RING_RADII_MM: [f64; 12] = [
    15.0, 20.3, 25.7, 31.0, 36.4, 41.8, 47.3, 52.8, 58.3, 63.8, 69.4, 75.0,
];

/// Transducer ring radii, millimetres, rings 1–10 (thesis ch. 5 Table 1).
pub const TX_RING_RADII_MM: [f64; 10] = [9.0, 31.0, 36.4, 41.8, 47.3, 52.8, 58.3, 63.8, 69.4, 75.0];

/// Resonance of the array's transducers (Murata MA40H1S-R), Hz.
pub const TRANSDUCER_RESONANCE_HZ: f64 = 40_000.0;

/// Quality factor of the transducer model: a second-order resonator at 40 kHz whose
/// response is about −20 dB at 25 and 60 kHz, as the thesis states (FACTS.md). A single
/// resonator cannot be exactly −20 dB at both (Q = 10.2 puts 25 kHz there, Q = 11.9
/// 60 kHz): Q = 11 is their geometric mean, −20.6 dB at 25 kHz and −19.3 dB at 60 kHz
/// (an assumption; the datasheet's curve is not in the sources). Its impulse response
/// rings at 40 kHz with an amplitude time constant 2Q/ω₀ ≈ 88 µs.
pub const TRANSDUCER_Q: f64 = 11.0;

/// Gain of the transducer model at `f_hz` (1 at resonance), the analogue resonator's
/// `1 / √(1 + Q²(f/f₀ − f₀/f)²)`.
pub fn transducer_gain(f_hz: f64) -> f64 {
    if !(f_hz > 0.0 && f_hz.is_finite()) {
        return 0.0;
    }
    let x = f_hz / TRANSDUCER_RESONANCE_HZ - TRANSDUCER_RESONANCE_HZ / f_hz;
    1.0 / (1.0 + (TRANSDUCER_Q * x).powi(2)).sqrt()
}

/// The transducer model's complex response `[re, im]` at `f_hz`:
/// `1 / (1 + jQ(f/f₀ − f₀/f))` (magnitude [`transducer_gain`]; 0 at 0 Hz).
pub fn transducer_response(f_hz: f64) -> [f64; 2] {
    let f = f_hz.abs();
    if !(f > 0.0 && f.is_finite()) {
        return [0.0, 0.0];
    }
    let q = TRANSDUCER_Q * (f / TRANSDUCER_RESONANCE_HZ - TRANSDUCER_RESONANCE_HZ / f);
    let d = 1.0 + q * q;
    // Negative frequencies carry the conjugate (a real filter).
    let im = -q / d;
    [1.0 / d, if f_hz < 0.0 { -im } else { im }]
}

/// The transducer model as a digital filter at sample rate `fs_hz`: the band-pass
/// biquad (bilinear transform, 0 dB at resonance, bandwidth pre-compensated for the
/// transform's warping; R. Bristow-Johnson's cookbook form) of
/// [`TRANSDUCER_RESONANCE_HZ`] and [`TRANSDUCER_Q`]. Its magnitude follows
/// [`transducer_gain`] to within 1.5 dB over 25–60 kHz at 225 and 500 kHz sampling
/// (tested; the bilinear transform's warping at 60 kHz for 225 kHz sampling). For the
/// exact response apply [`transducer_response`] in the frequency domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransducerFilter(Biquad);

/// A second-order IIR filter (direct form I), coefficients normalised by `a0`: the
/// one filter loop of the transducer model and the processing's notch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    b: [f64; 3],
    a1: f64,
    a2: f64,
}

impl Biquad {
    /// The filter `(b0 + b1 z⁻¹ + b2 z⁻²) / (a0 + a1 z⁻¹ + a2 z⁻²)`.
    pub fn new(b: [f64; 3], a: [f64; 3]) -> Self {
        Self {
            b: b.map(|v| v / a[0]),
            a1: a[1] / a[0],
            a2: a[2] / a[0],
        }
    }

    /// Filters `x` in place, from rest.
    pub fn apply(&self, x: &mut [f64]) {
        let [b0, b1, b2] = self.b;
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        for v in x.iter_mut() {
            let x0 = *v;
            let y0 = b0 * x0 + b1 * x1 + b2 * x2 - self.a1 * y1 - self.a2 * y2;
            x2 = x1;
            x1 = x0;
            y2 = y1;
            y1 = y0;
            *v = y0;
        }
    }
}

impl TransducerFilter {
    /// The filter at `fs_hz` (above twice the resonance; otherwise the resonance is
    /// clamped just below Nyquist).
    pub fn new(fs_hz: f64) -> Self {
        let f0 = TRANSDUCER_RESONANCE_HZ.min(0.49 * fs_hz.max(1.0));
        let w0 = 2.0 * std::f64::consts::PI * f0 / fs_hz.max(1.0);
        // The cookbook's bandwidth form: the digital filter keeps the analogue
        // resonator's bandwidth despite the bilinear transform's warping.
        let alpha = w0.sin() * ((1.0 / (2.0 * TRANSDUCER_Q)).asinh() * w0 / w0.sin()).sinh();
        Self(Biquad::new(
            [alpha, 0.0, -alpha],
            [1.0 + alpha, -2.0 * w0.cos(), 1.0 - alpha],
        ))
    }

    /// Filters `x` in place, from rest (direct form I).
    pub fn apply(&self, x: &mut [f64]) {
        self.0.apply(x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steady-state gain of the digital filter for a tone, measured.
    fn measured_gain(f: f64, fs: f64) -> f64 {
        let n = 20_000;
        let mut x: Vec<f64> = (0..n)
            .map(|i| (2.0 * std::f64::consts::PI * f * i as f64 / fs).sin())
            .collect();
        TransducerFilter::new(fs).apply(&mut x);
        let tail = &x[n / 2..];
        (2.0 * tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt()
    }

    #[test]
    fn the_transducer_is_about_minus_20_db_at_25_and_60_khz() {
        let db = |g: f64| 20.0 * g.log10();
        assert!((transducer_gain(40_000.0) - 1.0).abs() < 1e-12);
        let (g25, g60) = (db(transducer_gain(25_000.0)), db(transducer_gain(60_000.0)));
        assert!((-21.0..-19.0).contains(&g25), "{g25} dB");
        assert!((-21.0..-19.0).contains(&g60), "{g60} dB");
        for fs in [225_000.0, 500_000.0] {
            assert!((measured_gain(40_000.0, fs) - 1.0).abs() < 0.01);
            for f in [25_000.0, 45_000.0, 60_000.0] {
                let (want, got) = (db(transducer_gain(f)), db(measured_gain(f, fs)));
                assert!(
                    (want - got).abs() < 1.5,
                    "{f} Hz at {fs}: {got} dB, model {want} dB"
                );
            }
        }
        for f in [25_000.0, 40_000.0, 60_000.0] {
            let [re, im] = transducer_response(f);
            assert!(((re * re + im * im).sqrt() - transducer_gain(f)).abs() < 1e-12);
            assert_eq!(transducer_response(-f), [re, -im]);
        }
        assert_eq!(transducer_gain(0.0), 0.0);
        assert_eq!(transducer_gain(f64::NAN), 0.0);
    }

    #[test]
    fn the_transducer_rings_at_resonance() {
        let fs = 225_000.0;
        let mut x = vec![0.0; 400];
        x[0] = 1.0;
        TransducerFilter::new(fs).apply(&mut x);
        // Zero crossings of the ringing come every half period of 40 kHz.
        let crossings: Vec<usize> = (20..200).filter(|&i| x[i] * x[i + 1] < 0.0).collect();
        let period = 2.0 * (crossings[crossings.len() - 1] - crossings[0]) as f64
            / (crossings.len() - 1) as f64;
        assert!((period - fs / 40_000.0).abs() < 0.2, "{period} samples");
        // It decays with the time constant 2Q/ω₀.
        let tau = 2.0 * TRANSDUCER_Q / (2.0 * std::f64::consts::PI * 40_000.0);
        let peak = |a: usize, b: usize| x[a..b].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let (p1, p2) = (peak(20, 40), peak(120, 140));
        let want = (-(100.0 / fs) / tau).exp();
        assert!((p2 / p1 / want - 1.0).abs() < 0.15, "{} vs {want}", p2 / p1);
    }

    #[test]
    fn air_absorption_is_iso_9613_1() {
        // The thesis's figure (FACTS: ≈ 1.98 dB/m at 60 kHz, 20 °C, 50 % RH).
        let a = air_absorption_db_m(60_000.0, 20.0, 50.0);
        assert!((a - 1.98).abs() < 0.05, "{a}");
        // ISO 9613-1 Table 1: 4.66 dB/km at 1 kHz, 20 °C, 50 % RH; and it grows with
        // frequency over the chirp's band.
        let k = air_absorption_db_m(1000.0, 20.0, 50.0) * 1000.0;
        assert!((4.6..4.7).contains(&k), "{k} dB/km");
        let band: Vec<f64> = [40e3, 45e3, 50e3, 55e3, 60e3, 65e3]
            .iter()
            .map(|f| air_absorption_db_m(*f, 23.0, 50.0))
            .collect();
        assert!(band.windows(2).all(|w| w[1] > w[0]), "{band:?}");
        // Humidity matters at these frequencies: 0.78 dB/m at 10 % RH, 2.18 at 80 %.
        let (dry, wet) = (
            air_absorption_db_m(60e3, 20.0, 10.0),
            air_absorption_db_m(60e3, 20.0, 80.0),
        );
        assert!(wet > 2.0 * dry, "{dry} {wet}");
    }

    #[test]
    fn speed_of_sound_follows_the_thesis_formula() {
        assert!((speed_of_sound_m_s(23.0) - 345.18).abs() < 0.01);
        assert!((speed_of_sound_m_s(-273.0)).abs() < 1e-9);
        assert!((speed_of_sound_m_s(0.0) - 331.5).abs() < 1e-9);
    }

    #[test]
    fn echo_range_is_half_the_round_trip() {
        let c = 343.0;
        assert!((echo_range_mm(2.0 * 1.1 / c, c) - 1100.0).abs() < 1e-9);
    }
}
