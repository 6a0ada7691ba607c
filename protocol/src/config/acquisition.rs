//! `[acquisition]`: one DAQ acquisition fires the chirp on every DAC channel and records
//! every ADC channel synchronously.

use super::bounds::{self, FloatRange};
use super::ConfigError;
use crate::waveform::Chirp;
use serde::{Deserialize, Serialize};

/// Sample rates the daemon accepts (ADC and DAC), Hz; the board decides which it can make.
pub const SAMPLE_RATE_HZ: FloatRange = FloatRange::closed(1.0, 10_000_000.0, "Hz");
/// Input and output ranges, ±V.
pub const RANGE_V: FloatRange = FloatRange::above(0.0, 100.0, "V");
/// Most samples per channel of one record.
pub const MAX_SAMPLES_PER_CHANNEL: usize = 1_000_000;
/// Most ADC channels.
pub const MAX_ADC_CHANNELS: usize = 64;
/// Most DAC channels.
pub const MAX_DAC_CHANNELS: usize = 16;
/// Largest record, bytes of 16-bit samples over all channels.
pub const MAX_RECORD_BYTES: usize = 64 << 20;
/// Chirp frequencies, Hz.
pub const CHIRP_HZ: FloatRange = FloatRange::closed(1.0, 1_000_000.0, "Hz");
/// Chirp durations, s.
pub const CHIRP_DURATION_S: FloatRange = FloatRange::above(0.0, 1.0, "s");
/// Chirp amplitude, fraction of DAC full scale.
pub const AMPLITUDE: FloatRange = FloatRange::above(0.0, 1.0, "of full scale");

/// `[acquisition]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcquisitionConfig {
    /// ADC sample rate, Hz (1 to 10⁷; 225 kHz = 36 MHz / 160).
    #[serde(default = "default_adc_rate")]
    pub adc_sample_rate_hz: f64,
    /// Samples recorded per channel (1 to 10⁶; 4500 = 20 ms at 225 kHz).
    #[serde(default = "default_samples")]
    pub samples_per_channel: usize,
    /// ADC channels (1 to 64; one per microphone ring).
    #[serde(default = "default_adc_channels")]
    pub adc_channels: usize,
    /// DAC channels driven with the chirp (1 to 16; half the transducer rings each).
    #[serde(default = "default_dac_channels")]
    pub dac_channels: usize,
    /// ADC input range, ±V (above 0, at most 100).
    #[serde(default = "default_range")]
    pub adc_range_v: f64,
    /// DAC output range, ±V (above 0, at most 100).
    #[serde(default = "default_range")]
    pub dac_range_v: f64,
    /// The transmit chirp.
    #[serde(default)]
    pub chirp: Chirp,
}

fn default_adc_rate() -> f64 {
    225_000.0
}
fn default_samples() -> usize {
    4500
}
fn default_adc_channels() -> usize {
    12
}
fn default_dac_channels() -> usize {
    2
}
fn default_range() -> f64 {
    10.0
}

impl Default for AcquisitionConfig {
    fn default() -> Self {
        Self {
            adc_sample_rate_hz: default_adc_rate(),
            samples_per_channel: default_samples(),
            adc_channels: default_adc_channels(),
            dac_channels: default_dac_channels(),
            adc_range_v: default_range(),
            dac_range_v: default_range(),
            chirp: Chirp::default(),
        }
    }
}

impl AcquisitionConfig {
    /// Volts per ADC count for the configured range (16-bit, two's complement).
    pub fn adc_volts_per_count(&self) -> f64 {
        self.adc_range_v / 32768.0
    }

    /// Volts per DAC count for the configured range.
    pub fn dac_volts_per_count(&self) -> f64 {
        self.dac_range_v / 32768.0
    }

    /// Duration of one record, s.
    pub fn record_duration_s(&self) -> f64 {
        self.samples_per_channel as f64 / self.adc_sample_rate_hz
    }

    /// Bytes of one record's samples (16 bits each, every channel).
    pub fn record_bytes(&self) -> u64 {
        (self.samples_per_channel * self.adc_channels * 2) as u64
    }

    /// Checks rates, shapes, ranges and the chirp; the chirp must fit in the record.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float(
            "acquisition.adc_sample_rate_hz",
            self.adc_sample_rate_hz,
            SAMPLE_RATE_HZ,
        )?;
        bounds::float("acquisition.adc_range_v", self.adc_range_v, RANGE_V)?;
        bounds::float("acquisition.dac_range_v", self.dac_range_v, RANGE_V)?;
        bounds::int(
            "acquisition.samples_per_channel",
            self.samples_per_channel,
            1,
            MAX_SAMPLES_PER_CHANNEL,
        )?;
        bounds::int(
            "acquisition.adc_channels",
            self.adc_channels,
            1,
            MAX_ADC_CHANNELS,
        )?;
        bounds::int(
            "acquisition.dac_channels",
            self.dac_channels,
            1,
            MAX_DAC_CHANNELS,
        )?;
        let bytes = self.record_bytes();
        if bytes > MAX_RECORD_BYTES as u64 {
            return Err(ConfigError::new(
                "acquisition.samples_per_channel",
                format!(
                    "{} channels × {} samples make {bytes} bytes per record; at most {MAX_RECORD_BYTES}",
                    self.adc_channels, self.samples_per_channel
                ),
            ));
        }
        let ch = &self.chirp;
        bounds::float("acquisition.chirp.start_hz", ch.start_hz, CHIRP_HZ)?;
        bounds::float("acquisition.chirp.end_hz", ch.end_hz, CHIRP_HZ)?;
        bounds::float(
            "acquisition.chirp.duration_s",
            ch.duration_s,
            CHIRP_DURATION_S,
        )?;
        bounds::float(
            "acquisition.chirp.sample_rate_hz",
            ch.sample_rate_hz,
            SAMPLE_RATE_HZ,
        )?;
        bounds::float("acquisition.chirp.amplitude", ch.amplitude, AMPLITUDE)?;
        let nyquist = ch.sample_rate_hz / 2.0;
        if ch.start_hz.max(ch.end_hz) >= nyquist {
            return Err(ConfigError::new(
                "acquisition.chirp",
                format!("frequencies must stay below the DAC Nyquist frequency {nyquist} Hz"),
            ));
        }
        if ch.is_empty() {
            return Err(ConfigError::new(
                "acquisition.chirp.duration_s",
                format!(
                    "{} s at {} Hz gives no DAC sample",
                    ch.duration_s, ch.sample_rate_hz
                ),
            ));
        }
        let dac_bytes = ch.len() * self.dac_channels * 2;
        if dac_bytes > MAX_RECORD_BYTES {
            return Err(ConfigError::new(
                "acquisition.chirp.duration_s",
                format!("the waveform would be {dac_bytes} bytes; at most {MAX_RECORD_BYTES}"),
            ));
        }
        let record_s = self.record_duration_s();
        if ch.duration_s >= record_s {
            return Err(ConfigError::new(
                "acquisition.chirp.duration_s",
                format!(
                    "{} s does not fit in the {record_s} s record",
                    ch.duration_s
                ),
            ));
        }
        Ok(())
    }
}
