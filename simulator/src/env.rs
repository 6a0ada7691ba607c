//! The simulated environment sensor: reads the world's true air temperature (which
//! drifts slowly, see [`crate::world`]) with a little noise, and a relative humidity.
//!
//! Assumptions / differences from a real sensor: read noise 0.02 °C RMS; relative
//! humidity 50 % with 0.3 % RMS noise; a reading takes 10 ms of simulated time; no
//! self-heating, lag or calibration offset. Failed calls take no simulated time.

use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, DeviceError, DeviceInfo, EnvSensor, ErrorKind};
use vinescan_protocol::capture::EnvReading;

/// Simulated time one reading takes.
pub const READ_TIME: Duration = Duration::from_millis(10);
/// RMS read noise of the temperature, °C.
pub const TEMPERATURE_NOISE_C: f64 = 0.02;
/// Mean relative humidity, %.
pub const RELATIVE_HUMIDITY_PCT: f64 = 50.0;

/// A simulated thermometer/hygrometer in the rig's world.
#[derive(Debug)]
pub struct SimEnv {
    world: SharedWorld,
    clock: Arc<SimClock>,
    rng: SmallRng,
    connected: bool,
    faults: FaultInjector,
}

impl SimEnv {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        seed: u64,
        faults: FaultInjector,
    ) -> Self {
        Self {
            world,
            clock,
            rng: SmallRng::seed_from_u64(seed),
            connected: true,
            faults,
        }
    }

    /// Makes the next [`EnvSensor::read`] fail with `kind` (once).
    pub fn sim_fail_next(&mut self, kind: ErrorKind) {
        self.faults.fail_next(kind);
    }

    /// Reads attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_reads(&self) -> u64 {
        self.faults.calls()
    }

    /// The world this sensor measures.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }
}

#[async_trait]
impl EnvSensor for SimEnv {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "env".into(),
            kind: "sim".into(),
            model: "simulated temperature/humidity sensor".into(),
            serial: Some("SIM-ENV-1".into()),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.connected = true;
        Ok(())
    }

    async fn read(&mut self) -> Result<EnvReading, DeviceError> {
        let wrap = |e: SimError| DeviceError::from_driver("env (sim)", "reading temperature", e);
        self.faults.gate(&mut self.connected).await.map_err(wrap)?;
        let acquired_at = self.clock.now();
        let t = world::lock(&self.world).true_temperature_c(acquired_at);
        let nt: f64 = StandardNormal.sample(&mut self.rng);
        let nh: f64 = StandardNormal.sample(&mut self.rng);
        self.clock.advance(READ_TIME).await;
        Ok(EnvReading {
            acquired_at,
            temperature_c: t + TEMPERATURE_NOISE_C * nt,
            relative_humidity_pct: Some(RELATIVE_HUMIDITY_PCT + 0.3 * nh),
        })
    }
}
