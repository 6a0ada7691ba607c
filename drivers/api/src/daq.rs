//! The DAQ: transmit and record in one synchronous act.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::config::AcquisitionConfig;
use vinescan_protocol::waveform::Waveform;

/// How the DAQ is programmed before a scan.
#[derive(Debug, Clone, PartialEq)]
pub struct AcquisitionSetup {
    /// ADC sample rate, Hz.
    pub adc_sample_rate_hz: f64,
    /// Samples per ADC channel per acquisition.
    pub samples_per_channel: usize,
    /// ADC channels, all recorded simultaneously.
    pub adc_channels: usize,
    /// ADC range, ±V.
    pub adc_range_v: f64,
    /// DAC sample rate, Hz.
    pub dac_sample_rate_hz: f64,
    /// DAC channels.
    pub dac_channels: usize,
    /// DAC range, ±V.
    pub dac_range_v: f64,
}

impl AcquisitionSetup {
    /// The setup an `[acquisition]` table asks for.
    pub fn from_config(a: &AcquisitionConfig) -> Self {
        Self {
            adc_sample_rate_hz: a.adc_sample_rate_hz,
            samples_per_channel: a.samples_per_channel,
            adc_channels: a.adc_channels,
            adc_range_v: a.adc_range_v,
            dac_sample_rate_hz: a.chirp.sample_rate_hz,
            dac_channels: a.dac_channels,
            dac_range_v: a.dac_range_v,
        }
    }
}

/// A data-acquisition board with synchronised DAC and ADC (the DT9836 on the lab rig).
#[async_trait]
pub trait Daq: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// Programs channels, rates and ranges. Fails with `invalid_argument` for a setup the
    /// board cannot make exactly (e.g. a rate that is not its clock over an integer).
    ///
    /// Cancel safety: not cancel-safe; a cancelled configure leaves the board
    /// unconfigured and must be repeated.
    async fn configure(&mut self, setup: &AcquisitionSetup) -> Result<(), DeviceError>;

    /// Fires `waveform` on the DAC channels and records every ADC channel, started by one
    /// trigger, so that ADC sample 0 is simultaneous with DAC sample 0. Returns once the
    /// whole record is in; its timestamp is the time of sample 0 on the rig clock. A FIFO
    /// overflow or underflow fails the recording (`device_fault`), never returns a
    /// partial one.
    ///
    /// Cancel safety: not cancel-safe; a cancelled acquisition is lost, and the next call
    /// starts a new one.
    async fn acquire(&mut self, waveform: &Waveform) -> Result<AcousticFrame, DeviceError>;
}
