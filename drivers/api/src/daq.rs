//! The DAQ: configure once, load the waveform once, then transmit and record in one
//! synchronous act per acquisition.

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
    /// Whether `w` can be fired under this setup: its rate is the DAC's, it has 1 to
    /// `dac_channels` channels, as many samples as its shape says, and it is no longer
    /// than the record. The reason, in words, if not.
    pub fn check_waveform(&self, w: &Waveform) -> Result<(), String> {
        if (w.sample_rate_hz - self.dac_sample_rate_hz).abs() > 1e-9 * self.dac_sample_rate_hz {
            return Err(format!(
                "waveform at {} Hz, DAC configured for {} Hz",
                w.sample_rate_hz, self.dac_sample_rate_hz
            ));
        }
        if w.channel_count == 0 || w.channel_count > self.dac_channels {
            return Err(format!(
                "waveform has {} channels, DAC configured for {}",
                w.channel_count, self.dac_channels
            ));
        }
        if w.samples.len() != w.channel_count * w.samples_per_channel {
            return Err(format!(
                "waveform has {} samples, expected {} × {}",
                w.samples.len(),
                w.channel_count,
                w.samples_per_channel
            ));
        }
        let record_s = self.samples_per_channel as f64 / self.adc_sample_rate_hz;
        if w.duration_s() > record_s {
            return Err(format!(
                "waveform of {} s is longer than the {record_s} s record",
                w.duration_s()
            ));
        }
        Ok(())
    }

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

/// What a board can do, so that a setup can be checked before anything is opened or
/// moved.
#[derive(Debug, Clone, PartialEq)]
pub struct DaqCapabilities {
    /// The clock every rate is derived from, Hz: a rate must be this clock over an
    /// integer. `None` for boards that make any rate up to their maximum.
    pub base_clock_hz: Option<f64>,
    /// Highest ADC rate, Hz.
    pub max_adc_rate_hz: f64,
    /// Highest DAC rate, Hz.
    pub max_dac_rate_hz: f64,
    /// ADC channels on the board.
    pub adc_channels: usize,
    /// DAC channels on the board.
    pub dac_channels: usize,
    /// Input ranges the board has, ±V.
    pub adc_ranges_v: Vec<f64>,
    /// Output ranges the board has, ±V.
    pub dac_ranges_v: Vec<f64>,
    /// Most samples per channel of one record.
    pub max_samples_per_channel: usize,
}

fn check_rate(converter: &str, rate: f64, max: f64, base: Option<f64>) -> Result<(), String> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(format!(
            "{converter} rate {rate} Hz must be a positive number"
        ));
    }
    if rate > max {
        return Err(format!(
            "{converter} rate {rate} Hz is above the board's {max} Hz"
        ));
    }
    if let Some(clock) = base {
        let divisor = clock / rate;
        if (divisor - divisor.round()).abs() > 1e-6 * divisor {
            let lo = clock / divisor.ceil();
            let hi = clock / divisor.floor();
            return Err(format!(
                "{converter} rate {rate} Hz is not the board's {} MHz clock over an integer \
                 ({} MHz / {divisor:.3}); the nearest rates are {lo:.3} Hz and {hi:.3} Hz",
                clock / 1e6,
                clock / 1e6
            ));
        }
    }
    Ok(())
}

fn check_range(converter: &str, v: f64, ranges: &[f64]) -> Result<(), String> {
    if ranges
        .iter()
        .any(|r| (r - v).abs() <= 1e-9 * r.abs().max(1.0))
    {
        Ok(())
    } else {
        Err(format!(
            "{converter} range ±{v} V is not one the board has ({})",
            ranges
                .iter()
                .map(|r| format!("±{r} V"))
                .collect::<Vec<_>>()
                .join(", ")
        ))
    }
}

impl DaqCapabilities {
    /// Whether the board can make `setup` exactly; the reason if not, naming the
    /// `[acquisition]` key at fault.
    pub fn check(&self, setup: &AcquisitionSetup) -> Result<(), (&'static str, String)> {
        check_rate(
            "ADC",
            setup.adc_sample_rate_hz,
            self.max_adc_rate_hz,
            self.base_clock_hz,
        )
        .map_err(|r| ("acquisition.adc_sample_rate_hz", r))?;
        check_rate(
            "DAC",
            setup.dac_sample_rate_hz,
            self.max_dac_rate_hz,
            self.base_clock_hz,
        )
        .map_err(|r| ("acquisition.chirp.sample_rate_hz", r))?;
        if setup.adc_channels == 0 || setup.adc_channels > self.adc_channels {
            return Err((
                "acquisition.adc_channels",
                format!(
                    "{} ADC channels: the board has 1 to {}",
                    setup.adc_channels, self.adc_channels
                ),
            ));
        }
        if setup.dac_channels == 0 || setup.dac_channels > self.dac_channels {
            return Err((
                "acquisition.dac_channels",
                format!(
                    "{} DAC channels: the board has 1 to {}",
                    setup.dac_channels, self.dac_channels
                ),
            ));
        }
        check_range("ADC", setup.adc_range_v, &self.adc_ranges_v)
            .map_err(|r| ("acquisition.adc_range_v", r))?;
        check_range("DAC", setup.dac_range_v, &self.dac_ranges_v)
            .map_err(|r| ("acquisition.dac_range_v", r))?;
        if setup.samples_per_channel == 0
            || setup.samples_per_channel > self.max_samples_per_channel
        {
            return Err((
                "acquisition.samples_per_channel",
                format!(
                    "{} samples per channel: the board records 1 to {}",
                    setup.samples_per_channel, self.max_samples_per_channel
                ),
            ));
        }
        Ok(())
    }
}

/// A data-acquisition board with synchronised DAC and ADC (the DT9836 on the lab rig).
///
/// Lifecycle: [`Daq::open`] (find the board, load its firmware, reset it), then
/// [`Daq::configure`] and [`Daq::load_waveform`] once per scan, then any number of
/// [`Daq::acquire`]. After a disconnect the board must be opened, configured and given
/// its waveform again: a re-enumerated board remembers nothing.
#[async_trait]
pub trait Daq: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// What the board can do.
    fn capabilities(&self) -> DaqCapabilities;

    /// Opens the board, or re-opens it after a disconnect: afterwards it is connected,
    /// idle and unconfigured.
    ///
    /// Cancel safety: cancel-safe; a cancelled open leaves the board closed.
    async fn open(&mut self) -> Result<(), DeviceError>;

    /// Stops whatever the board is doing and forgets its setup and waveform, without
    /// re-enumerating it.
    ///
    /// Cancel safety: cancel-safe; call it again.
    async fn reset(&mut self) -> Result<(), DeviceError>;

    /// Releases the board. Idempotent.
    async fn close(&mut self) -> Result<(), DeviceError>;

    /// Programs channels, rates and ranges. Fails with `invalid_argument` for a setup the
    /// board cannot make exactly (see [`DaqCapabilities::check`]). Forgets any loaded
    /// waveform.
    ///
    /// Cancel safety: not cancel-safe; a cancelled configure leaves the board
    /// unconfigured and must be repeated.
    async fn configure(&mut self, setup: &AcquisitionSetup) -> Result<(), DeviceError>;

    /// Loads the DAC waveform every later acquisition fires. Fails with
    /// `invalid_argument` for a waveform that does not match the setup.
    ///
    /// Cancel safety: not cancel-safe; a cancelled load leaves no waveform loaded.
    async fn load_waveform(&mut self, waveform: &Waveform) -> Result<(), DeviceError>;

    /// Fires the loaded waveform on the DAC channels and records every ADC channel,
    /// started by one trigger, so that ADC sample 0 is simultaneous with DAC sample 0.
    /// Returns once the whole record is in; its timestamp is the time of sample 0 on the
    /// rig clock. A FIFO overflow or underflow fails the recording (`device_fault`),
    /// never returns a partial one.
    ///
    /// Cancel safety: a cancelled acquisition is lost, and leaves the board configured
    /// with its waveform loaded: the next call stops anything still running, discards
    /// it, and records anew.
    async fn acquire(&mut self) -> Result<AcousticFrame, DeviceError>;
}
