//! The simulated foliage fan: switching it makes the world's leaves sway with
//! `world.fan_sway_mm` (on) or almost not at all (off).
//!
//! Differences from the real relay-driven fan: switching takes a fixed [`SPIN_TIME`]
//! (2 s, both ways) of simulated time, after which the airflow is fully on or off at
//! once (no ramp, no gusts). Failed calls take no simulated time and change nothing.

use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{DeviceError, DeviceInfo, ErrorKind, Fan};

/// Simulated time for the airflow to establish or stop.
pub const SPIN_TIME: Duration = Duration::from_secs(2);

/// A simulated fan blowing on the rig's world.
#[derive(Debug)]
pub struct SimFan {
    world: SharedWorld,
    clock: Arc<SimClock>,
    connected: bool,
    faults: FaultInjector,
}

impl SimFan {
    pub(crate) fn new(world: SharedWorld, clock: Arc<SimClock>, faults: FaultInjector) -> Self {
        Self {
            world,
            clock,
            connected: true,
            faults,
        }
    }

    /// Whether the fan runs.
    pub fn running(&self) -> bool {
        world::lock(&self.world).fan_running()
    }

    /// Makes the next [`Fan::set_running`] fail with `kind` (once).
    pub fn sim_fail_next(&mut self, kind: ErrorKind) {
        self.faults.fail_next(kind);
    }

    /// Switch calls attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_switches(&self) -> u64 {
        self.faults.calls()
    }

    /// The world this fan blows on.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }
}

#[async_trait]
impl Fan for SimFan {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "fan".into(),
            kind: "sim".into(),
            model: "simulated foliage fan".into(),
            serial: Some("SIM-FAN-1".into()),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.connected = true;
        world::lock(&self.world).set_fan_running(false);
        Ok(())
    }

    async fn set_running(&mut self, on: bool) -> Result<(), DeviceError> {
        let action = if on { "starting fan" } else { "stopping fan" };
        let wrap = |e: SimError| DeviceError::from_driver("fan (sim)", action, e);
        self.faults.gate(&mut self.connected).await.map_err(wrap)?;
        // The state is set first so a cancelled switch leaves the fan in its new state.
        world::lock(&self.world).set_fan_running(on);
        self.clock.advance(SPIN_TIME).await;
        Ok(())
    }
}
