//! The simulated DAQ, a stand-in for the Data Translation DT9836.
//!
//! [`SimDaq::capabilities`] are the board's: both converters run from a 36 MHz clock
//! over an integer divisor (225 kHz = /160, 500 kHz = /72), the ADC at up to 225 kHz on
//! 1–12 channels, the DAC at up to 500 kHz on 1–2 channels, ±10 V ranges; `configure`
//! refuses anything else. [`Daq::acquire`] returns a synthetic recording of the loaded
//! waveform from the shared world (`sim.world.echo_model`: [`crate::echo`] for the
//! simple model, `crate::array_echo` for the array), stamped with the
//! simulated clock at sample 0, and advances the clock by the record duration.
//!
//! Lifecycle as on the board: `open` gives an unconfigured board; an injected
//! `disconnected` fault drops the board (every call fails with `disconnected` until it is
//! opened again, and it has forgotten its setup and waveform, like a re-enumerated
//! DT9836).
//!
//! Differences from the real device:
//! - No USB, no FIFOs: overflow and underflow never happen unless injected.
//! - The recording is computed, not streamed: a cancelled `acquire` loses nothing but
//!   the simulated time, which has already advanced.
//! - Only the mean of the DAC channels is transmitted (the simple model puts all
//!   transducer rings at one point at the array centre), and the ADC clips only on
//!   extreme settings.
//! - Assumption: one ±10 V range on both converters (DT9836.md names a "2 V range"
//!   control bit whose effect is not public).
//! - Failed calls (injected or invalid) take no simulated time.

use crate::clock::SimClock;
use crate::echo::Echo;
use crate::faults::{FaultInjector, Injection};
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{
    AcquisitionSetup, Clock, Daq, DaqCapabilities, DeviceError, DeviceInfo, DriverError, ErrorKind,
};
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::config::EchoModelKind;
use vinescan_protocol::waveform::Waveform;

/// The board's numbers are the DT9836 driver's ([`vinescan_dt9836::daq`]): the
/// simulator stands in for that board.
pub use vinescan_dt9836::daq::{
    BOARD_CLOCK_HZ, DAC_CHANNELS, MAX_ADC_RATE_HZ, MAX_DAC_RATE_HZ, MAX_SAMPLES_PER_CHANNEL,
    RANGE_V,
};
/// ADC channels of the board.
pub const ADC_CHANNELS: usize = vinescan_dt9836::stream::MAX_CHANNELS;

const DEVICE: &str = "daq (sim)";

/// What the DT9836 can do: the driver's [`vinescan_dt9836::daq::capabilities`].
pub fn board_capabilities() -> DaqCapabilities {
    vinescan_dt9836::daq::capabilities()
}

/// A simulated DT9836 sharing the rig's world and clock.
#[derive(Debug)]
pub struct SimDaq {
    world: SharedWorld,
    clock: Arc<SimClock>,
    seed: u64,
    noise_counts: f64,
    echo_model: EchoModelKind,
    connected: bool,
    setup: Option<AcquisitionSetup>,
    model: Option<Echo>,
    waveform: Option<Waveform>,
    faults: FaultInjector,
}

impl SimDaq {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        seed: u64,
        faults: FaultInjector,
    ) -> Self {
        let (noise_counts, echo_model) = {
            let w = world::lock(&world);
            (w.config().adc_noise_counts, w.config().echo_model)
        };
        Self {
            world,
            clock,
            seed,
            noise_counts,
            echo_model,
            connected: true,
            setup: None,
            model: None,
            waveform: None,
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

    /// Pulls the cable: every call fails with `disconnected` until [`Daq::open`], and the
    /// board forgets its setup and waveform.
    pub fn sim_disconnect(&mut self) {
        self.connected = false;
        self.forget();
    }

    /// Acquisitions attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_acquisitions(&self) -> u64 {
        self.faults.calls()
    }

    /// The seed of this DAQ's noise: a [`crate::dt9836::Dt9836Emulator`] given the
    /// same seed records the same samples.
    pub fn sim_seed(&self) -> u64 {
        self.seed
    }

    /// The world this DAQ records.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }

    fn forget(&mut self) {
        self.setup = None;
        self.model = None;
        self.waveform = None;
    }

    fn check_connected(&self) -> Result<(), SimError> {
        if self.connected {
            Ok(())
        } else {
            Err(SimError::Disconnected)
        }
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

    fn capabilities(&self) -> DaqCapabilities {
        board_capabilities()
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.connected = true;
        self.forget();
        Ok(())
    }

    async fn reset(&mut self) -> Result<(), DeviceError> {
        self.check_connected()
            .map_err(|e| DeviceError::from_driver(DEVICE, "resetting", e))?;
        self.forget();
        Ok(())
    }

    async fn close(&mut self) -> Result<(), DeviceError> {
        self.connected = false;
        self.forget();
        Ok(())
    }

    async fn configure(&mut self, setup: &AcquisitionSetup) -> Result<(), DeviceError> {
        let action = "configuring acquisition";
        let wrap = |e: SimError| DeviceError::from_driver(DEVICE, action, e);
        self.check_connected().map_err(wrap)?;
        // A failed configure leaves the board unconfigured, as the trait says.
        self.forget();
        self.capabilities()
            .check(setup)
            .map_err(|(_, reason)| wrap(SimError::InvalidArgument(reason)))?;
        self.model = Some(Echo::new(
            self.echo_model,
            setup.adc_sample_rate_hz,
            setup.samples_per_channel,
            setup.adc_channels,
            self.noise_counts,
            self.seed,
        ));
        self.setup = Some(setup.clone());
        Ok(())
    }

    async fn load_waveform(&mut self, waveform: &Waveform) -> Result<(), DeviceError> {
        let wrap = |e: SimError| DeviceError::from_driver(DEVICE, "loading the waveform", e);
        self.check_connected().map_err(wrap)?;
        self.waveform = None;
        let Some(setup) = self.setup.as_ref() else {
            return Err(wrap(SimError::NotConfigured));
        };
        setup
            .check_waveform(waveform)
            .map_err(|reason| wrap(SimError::InvalidArgument(reason)))?;
        self.waveform = Some(waveform.clone());
        Ok(())
    }

    async fn acquire(&mut self) -> Result<AcousticFrame, DeviceError> {
        let action = "acquiring recording";
        let wrap = |e: SimError| DeviceError::from_driver(DEVICE, action, e);
        self.check_connected().map_err(wrap)?;
        let short = match self.faults.check() {
            Injection::None => false,
            Injection::ShortRead => true,
            Injection::Hang => return crate::faults::hang().await,
            Injection::Fail(e) => {
                if e.kind() == ErrorKind::Disconnected {
                    self.sim_disconnect();
                }
                return Err(wrap(e));
            }
        };
        let (Some(setup), Some(model), Some(waveform)) = (
            self.setup.as_ref(),
            self.model.as_mut(),
            self.waveform.as_ref(),
        ) else {
            return Err(wrap(SimError::NotConfigured));
        };
        let acquired_at = self.clock.now();
        let snapshot = world::lock(&self.world).snapshot(acquired_at);
        let mut samples = model.synthesize(&snapshot, waveform);
        if short {
            // An injected short read: the stream ended halfway, as a lost packet would
            // leave it; the frame still claims its full shape.
            samples.truncate(samples.len() / 2);
        }
        let frame = AcousticFrame {
            acquired_at,
            sample_rate_hz: setup.adc_sample_rate_hz,
            channel_count: setup.adc_channels,
            samples_per_channel: setup.samples_per_channel,
            volts_per_count: setup.adc_range_v / 32768.0,
            samples,
        };
        let record = Duration::try_from_secs_f64(
            setup.samples_per_channel as f64 / setup.adc_sample_rate_hz,
        )
        .unwrap_or(Duration::ZERO);
        self.clock.advance(record).await;
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn caps() -> DaqCapabilities {
        board_capabilities()
    }

    fn setup(adc: f64) -> AcquisitionSetup {
        AcquisitionSetup {
            adc_sample_rate_hz: adc,
            samples_per_channel: 4500,
            adc_channels: 12,
            adc_range_v: 10.0,
            dac_sample_rate_hz: 500_000.0,
            dac_channels: 2,
            dac_range_v: 10.0,
        }
    }

    #[test]
    fn rates_must_be_the_board_clock_over_an_integer() {
        assert!(caps().check(&setup(225_000.0)).is_ok());
        assert!(caps().check(&setup(100_000.0)).is_ok());
        let (key, why) = caps().check(&setup(202_000.0)).unwrap_err();
        assert_eq!(key, "acquisition.adc_sample_rate_hz");
        assert!(why.contains("202000") && why.contains("nearest"), "{why}");
        assert!(caps().check(&setup(250_000.0)).is_err());
        assert!(caps().check(&setup(f64::NAN)).is_err());
    }
}
