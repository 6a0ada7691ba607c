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

#[cfg(test)]
mod tests {
    use super::*;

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
