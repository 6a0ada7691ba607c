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
