//! The simulated DAQ, a stand-in for the Data Translation DT9836.
//!
//! [`SimDaq::configure`] checks a setup the way the board would: both converters run
//! from a 36 MHz clock over an integer divisor (225 kHz = /160, 500 kHz = /72), the ADC
//! at up to 225 kHz on 1–12 channels, the DAC at up to 500 kHz on 1–2 channels, ranges
//! up to ±10 V. [`SimDaq::acquire`] returns a synthetic recording from the shared world
//! (see [`crate::echo`] for the model), stamped with the simulated clock at sample 0,
//! and advances the clock by the record duration.
//!
//! Differences from the real device:
//! - No USB, no FIFOs: overflow and underflow never happen unless injected.
//! - The recording is computed, not streamed: a cancelled `acquire` loses nothing but
//!   the simulated time, which has already advanced.
//! - Only the mean of the DAC channels is transmitted (all transducer rings at one point
//!   at the array centre), and the ADC never clips except on extreme settings.
//! - Samples per channel are limited to 2²⁰ (a simulator memory guard).
//! - Failed calls (injected or invalid) take no simulated time.

use crate::clock::SimClock;
use crate::echo::EchoModel;
use crate::faults::FaultInjector;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{AcquisitionSetup, Clock, Daq, DeviceError, DeviceInfo, ErrorKind};
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::waveform::Waveform;

/// The DT9836 board clock, Hz.
pub const BOARD_CLOCK_HZ: f64 = 36_000_000.0;
/// Highest ADC rate per channel, Hz.
pub const MAX_ADC_RATE_HZ: f64 = 225_000.0;
/// Highest DAC rate, Hz.
pub const MAX_DAC_RATE_HZ: f64 = 500_000.0;
/// ADC channels of the board.
pub const ADC_CHANNELS: usize = 12;
/// DAC channels of the board.
pub const DAC_CHANNELS: usize = 2;
/// Largest input or output range, ±V.
pub const MAX_RANGE_V: f64 = 10.0;
/// Largest record the simulator accepts, samples per channel.
pub const MAX_SAMPLES_PER_CHANNEL: usize = 1 << 20;

const DEVICE: &str = "daq (sim)";

/// A simulated DT9836 sharing the rig's world and clock.
#[derive(Debug)]
pub struct SimDaq {
    world: SharedWorld,
    clock: Arc<SimClock>,
    seed: u64,
    noise_counts: f64,
    setup: Option<AcquisitionSetup>,
    model: Option<EchoModel>,
    faults: FaultInjector,
}

/// Checks that `rate_hz` is the board clock over an integer and at most `max_hz`.
fn check_rate(converter: &'static str, rate_hz: f64, max_hz: f64) -> Result<(), SimError> {
    let err = |reason: String| SimError::InvalidRate {
        converter,
        rate_hz,
        reason,
    };
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(err("must be a positive number".into()));
    }
    if rate_hz > max_hz {
        return Err(err(format!("above the DT9836's {max_hz} Hz")));
    }
    let divisor = BOARD_CLOCK_HZ / rate_hz;
    if (divisor - divisor.round()).abs() > 1e-6 * divisor {
        let lo = BOARD_CLOCK_HZ / divisor.ceil();
        let hi = BOARD_CLOCK_HZ / divisor.floor();
        return Err(err(format!(
            "not 36 MHz over an integer (36 MHz / {divisor:.3}); nearest rates {lo:.3} Hz and {hi:.3} Hz"
        )));
    }
    Ok(())
}

fn check_channels(converter: &'static str, requested: usize, max: usize) -> Result<(), SimError> {
    if requested == 0 || requested > max {
        return Err(SimError::ChannelCount {
            converter,
            requested,
            max,
        });
    }
    Ok(())
}

fn check_range(what: &str, v: f64) -> Result<(), SimError> {
    if !(v.is_finite() && v > 0.0 && v <= MAX_RANGE_V) {
        return Err(SimError::InvalidArgument(format!(
            "{what} range ±{v} V: the board has up to ±{MAX_RANGE_V} V"
        )));
    }
    Ok(())
}

impl SimDaq {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        seed: u64,
        faults: FaultInjector,
    ) -> Self {
        let noise_counts = world::lock(&world).config().adc_noise_counts;
        Self {
            world,
            clock,
            seed,
            noise_counts,
            setup: None,
            model: None,
            faults,
        }
    }

    /// The setup of the last successful [`Daq::configure`], if any.
    pub fn setup(&self) -> Option<&AcquisitionSetup> {
        self.setup.as_ref()
    }

    /// Makes the next [`Daq::acquire`] fail with `kind` (once).
    pub fn sim_fail_next(&mut self, kind: ErrorKind) {
        self.faults.fail_next(kind);
    }

    /// Acquisitions attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_acquisitions(&self) -> u64 {
        self.faults.calls()
    }

    /// The world this DAQ records.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }

    fn validate(setup: &AcquisitionSetup) -> Result<(), SimError> {
        check_rate("ADC", setup.adc_sample_rate_hz, MAX_ADC_RATE_HZ)?;
        check_rate("DAC", setup.dac_sample_rate_hz, MAX_DAC_RATE_HZ)?;
        check_channels("ADC", setup.adc_channels, ADC_CHANNELS)?;
        check_channels("DAC", setup.dac_channels, DAC_CHANNELS)?;
        check_range("ADC", setup.adc_range_v)?;
        check_range("DAC", setup.dac_range_v)?;
        if setup.samples_per_channel == 0 || setup.samples_per_channel > MAX_SAMPLES_PER_CHANNEL {
            return Err(SimError::InvalidArgument(format!(
                "{} samples per channel: must be 1 to {MAX_SAMPLES_PER_CHANNEL}",
                setup.samples_per_channel
            )));
        }
        Ok(())
    }

    fn check_waveform(setup: &AcquisitionSetup, w: &Waveform) -> Result<(), SimError> {
        if (w.sample_rate_hz - setup.dac_sample_rate_hz).abs() > 1e-9 * setup.dac_sample_rate_hz {
            return Err(SimError::InvalidArgument(format!(
                "waveform at {} Hz, DAC configured for {} Hz",
                w.sample_rate_hz, setup.dac_sample_rate_hz
            )));
        }
        if w.channel_count == 0 || w.channel_count > setup.dac_channels {
            return Err(SimError::InvalidArgument(format!(
                "waveform has {} channels, DAC configured for {}",
                w.channel_count, setup.dac_channels
            )));
        }
        if w.samples.len() != w.channel_count * w.samples_per_channel {
            return Err(SimError::InvalidArgument(format!(
                "waveform has {} samples, expected {} × {}",
                w.samples.len(),
                w.channel_count,
                w.samples_per_channel
            )));
        }
        let record_s = setup.samples_per_channel as f64 / setup.adc_sample_rate_hz;
        if w.duration_s() > record_s {
            return Err(SimError::InvalidArgument(format!(
                "waveform of {} s is longer than the {record_s} s record",
                w.duration_s()
            )));
        }
        Ok(())
    }
}

#[async_trait]
impl Daq for SimDaq {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "daq".into(),
            kind: "sim".into(),
            model: "simulated DT9836".into(),
            serial: Some(format!("SIM-DAQ-{:08X}", self.seed as u32)),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    async fn configure(&mut self, setup: &AcquisitionSetup) -> Result<(), DeviceError> {
        let action = "configuring acquisition";
        // A failed configure leaves the board unconfigured, as the trait says.
        self.setup = None;
        self.model = None;
        Self::validate(setup).map_err(|e| DeviceError::from_driver(DEVICE, action, e))?;
        self.model = Some(EchoModel::new(
            setup.adc_sample_rate_hz,
            setup.samples_per_channel,
            setup.adc_channels,
            self.noise_counts,
            self.seed,
        ));
        self.setup = Some(setup.clone());
        Ok(())
    }

    async fn acquire(&mut self, waveform: &Waveform) -> Result<AcousticFrame, DeviceError> {
        let action = "acquiring recording";
        let wrap = |e: SimError| DeviceError::from_driver(DEVICE, action, e);
        self.faults.check().map_err(wrap)?;
        let (Some(setup), Some(model)) = (self.setup.as_ref(), self.model.as_mut()) else {
            return Err(wrap(SimError::NotConfigured));
        };
        Self::check_waveform(setup, waveform).map_err(wrap)?;
        let acquired_at = self.clock.now();
        let snapshot = world::lock(&self.world).snapshot(acquired_at);
        let samples = model.synthesize(&snapshot, waveform);
        let frame = AcousticFrame {
            acquired_at,
            sample_rate_hz: setup.adc_sample_rate_hz,
            channel_count: setup.adc_channels,
            samples_per_channel: setup.samples_per_channel,
            volts_per_count: setup.adc_range_v / 32768.0,
            samples,
        };
        let record =
            Duration::from_secs_f64(setup.samples_per_channel as f64 / setup.adc_sample_rate_hz);
        self.clock.advance(record).await;
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_must_be_the_board_clock_over_an_integer() {
        assert!(check_rate("ADC", 225_000.0, MAX_ADC_RATE_HZ).is_ok());
        assert!(check_rate("DAC", 500_000.0, MAX_DAC_RATE_HZ).is_ok());
        assert!(check_rate("ADC", 100_000.0, MAX_ADC_RATE_HZ).is_ok());
        let e = check_rate("ADC", 200_000.0 * 1.01, MAX_ADC_RATE_HZ).expect_err("must fail");
        assert!(e.to_string().contains("202000"), "{e}");
        assert!(check_rate("ADC", 250_000.0, MAX_ADC_RATE_HZ).is_err());
        assert!(check_rate("ADC", f64::NAN, MAX_ADC_RATE_HZ).is_err());
    }
}
