//! The DAC transmit waveform: a windowed linear chirp (thesis ch. 5 eq. 1).

use crate::capture::AcousticFrame;
use serde::{Deserialize, Serialize};

/// Window applied to the chirp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Window {
    /// Hamming window (the thesis's choice).
    #[default]
    Hamming,
    /// Hann window.
    Hann,
    /// No window.
    Rectangular,
}

impl Window {
    /// The window's name as written in configs and messages.
    pub fn name(self) -> &'static str {
        match self {
            Window::Hamming => "hamming",
            Window::Hann => "hann",
            Window::Rectangular => "rectangular",
        }
    }

    /// Window weight of sample `n` of `len` (symmetric).
    pub fn weight(self, n: usize, len: usize) -> f64 {
        if len < 2 {
            return 1.0;
        }
        let x = 2.0 * std::f64::consts::PI * n as f64 / (len - 1) as f64;
        match self {
            Window::Hamming => 0.54 - 0.46 * x.cos(),
            Window::Hann => 0.5 - 0.5 * x.cos(),
            Window::Rectangular => 1.0,
        }
    }
}

/// A linear chirp `y[n] = W[n] · A · sin(2π(f0·t + (B/2)·t²/τ))`, `B = f1 − f0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chirp {
    /// Start frequency f0, Hz.
    pub start_hz: f64,
    /// End frequency f1, Hz.
    pub end_hz: f64,
    /// Duration τ, s.
    pub duration_s: f64,
    /// DAC sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Window W.
    #[serde(default)]
    pub window: Window,
    /// Peak amplitude A as a fraction of DAC full scale, (0, 1].
    pub amplitude: f64,
}

impl Default for Chirp {
    /// The thesis's chirp: 45 → 60 kHz, 1.5 ms, Hamming, at the DAC's 500 kHz.
    fn default() -> Self {
        Self {
            start_hz: 45_000.0,
            end_hz: 60_000.0,
            duration_s: 1.5e-3,
            sample_rate_hz: 500_000.0,
            window: Window::Hamming,
            amplitude: 0.9,
        }
    }
}

impl Chirp {
    /// Number of DAC samples, `round(τ · fs)`.
    pub fn len(&self) -> usize {
        (self.duration_s * self.sample_rate_hz).round().max(0.0) as usize
    }

    /// Whether the chirp has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The unwindowed, unit-amplitude chirp at time `t_s` after its start (0 outside it).
    pub fn carrier(&self, t_s: f64) -> f64 {
        if !(0.0..self.duration_s).contains(&t_s) {
            return 0.0;
        }
        let b = self.end_hz - self.start_hz;
        let phase = self.start_hz * t_s + 0.5 * b * t_s * t_s / self.duration_s;
        (2.0 * std::f64::consts::PI * phase).sin()
    }

    /// The windowed chirp at continuous time `t_s`, unit amplitude (0 outside it). The
    /// window is evaluated continuously so delayed copies can be sampled at any rate.
    pub fn value_at(&self, t_s: f64) -> f64 {
        if !(0.0..self.duration_s).contains(&t_s) {
            return 0.0;
        }
        let w = match self.window {
            Window::Rectangular => 1.0,
            Window::Hamming | Window::Hann => {
                let x = 2.0 * std::f64::consts::PI * t_s / self.duration_s;
                if self.window == Window::Hamming {
                    0.54 - 0.46 * x.cos()
                } else {
                    0.5 - 0.5 * x.cos()
                }
            }
        };
        w * self.carrier(t_s)
    }

    /// The chirp sampled at its DAC rate, as f64 in [-amplitude, amplitude].
    pub fn samples(&self) -> Vec<f64> {
        let n = self.len();
        (0..n)
            .map(|i| {
                let t = i as f64 / self.sample_rate_hz;
                self.amplitude * self.window.weight(i, n) * self.carrier(t)
            })
            .collect()
    }

    /// The chirp as one DAC channel of signed 16-bit counts (full scale = ±32767).
    pub fn to_waveform(&self, dac_channels: usize, volts_per_count: f64) -> Waveform {
        let one: Vec<i16> = self
            .samples()
            .iter()
            .map(|v| (v * f64::from(i16::MAX)).round().clamp(-32768.0, 32767.0) as i16)
            .collect();
        let mut samples = Vec::with_capacity(one.len() * dac_channels);
        for _ in 0..dac_channels {
            samples.extend_from_slice(&one);
        }
        Waveform {
            sample_rate_hz: self.sample_rate_hz,
            channel_count: dac_channels,
            samples_per_channel: one.len(),
            volts_per_count,
            samples,
            chirp: Some(*self),
        }
    }
}

/// A DAC waveform: what one acquisition transmits, every DAC channel in lock-step.
#[derive(Debug, Clone, PartialEq)]
pub struct Waveform {
    /// DAC sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Number of DAC channels driven.
    pub channel_count: usize,
    /// Samples per channel.
    pub samples_per_channel: usize,
    /// Volts per DAC count.
    pub volts_per_count: f64,
    /// Samples, channel-major.
    pub samples: Vec<i16>,
    /// The chirp the samples were generated from, if any.
    pub chirp: Option<Chirp>,
}

impl Waveform {
    /// Duration of the waveform, s.
    pub fn duration_s(&self) -> f64 {
        self.samples_per_channel as f64 / self.sample_rate_hz
    }
}

/// Checks that an acquisition's frame has the shape that was asked for.
pub fn frame_has_shape(frame: &AcousticFrame, channels: usize, samples: usize) -> bool {
    frame.channel_count == channels
        && frame.samples_per_channel == samples
        && frame.samples.len() == channels * samples
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_chirp_has_750_samples_at_500khz() {
        let c = Chirp::default();
        assert_eq!(c.len(), 750);
        let w = c.to_waveform(2, 10.0 / 32768.0);
        assert_eq!(w.samples.len(), 1500);
        assert!((w.duration_s() - 1.5e-3).abs() < 1e-12);
    }

    #[test]
    fn hamming_window_tapers_the_ends() {
        let s = Chirp::default().samples();
        let peak = s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak <= 0.9 + 1e-12 && peak > 0.85, "peak {peak}");
        assert!(s[0].abs() < 0.1 * 0.9);
        assert!(s[749].abs() < 0.1 * 0.9);
    }

    #[test]
    fn instantaneous_frequency_sweeps_from_start_to_end() {
        // Count zero crossings in the first and last 0.2 ms: f ≈ crossings / (2·T).
        let c = Chirp {
            window: Window::Rectangular,
            ..Chirp::default()
        };
        let fs = 10e6;
        let crossings = |t0: f64, t1: f64| {
            let n0 = (t0 * fs) as usize;
            let n1 = (t1 * fs) as usize;
            (n0..n1)
                .filter(|&i| {
                    let a = c.carrier(i as f64 / fs);
                    let b = c.carrier((i + 1) as f64 / fs);
                    a.signum() != b.signum()
                })
                .count() as f64
                / (2.0 * (t1 - t0))
        };
        let f_start = crossings(0.0, 0.1e-3);
        let f_end = crossings(1.4e-3, 1.499e-3);
        assert!((f_start - 45_500.0).abs() < 1_500.0, "f_start {f_start}");
        assert!((f_end - 59_500.0).abs() < 1_500.0, "f_end {f_end}");
    }

    #[test]
    fn continuous_value_matches_sampled_chirp() {
        let c = Chirp::default();
        let s = c.samples();
        for i in [10usize, 100, 375, 600] {
            let t = i as f64 / c.sample_rate_hz;
            // Sampled window is symmetric over len-1, continuous over τ: close, not equal.
            assert!((c.amplitude * c.value_at(t) - s[i]).abs() < 0.01);
        }
    }
}
