//! The rig's devices as trait objects, chosen by `kind` in the config.

use crate::motion::SafeGantry;
use anyhow::Context;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, Daq, DepthCamera, DeviceInfo, EnvSensor, Fan};
use vinescan_protocol::config::{CameraKind, Config, DaqKind, EnvKind, FanKind, GantryKind};
use vinescan_simulator::SimRig;

/// Every device of the rig, and the clock they all stamp with.
pub struct Devices {
    /// The DAQ.
    pub daq: Box<dyn Daq>,
    /// The gantry, behind the daemon's motion safety.
    pub gantry: SafeGantry,
    /// The depth camera, if the rig has one.
    pub camera: Option<Box<dyn DepthCamera>>,
    /// The temperature sensor.
    pub env: Box<dyn EnvSensor>,
    /// The fan, if the rig has one.
    pub fan: Option<Box<dyn Fan>>,
    /// The one clock.
    pub clock: Arc<dyn Clock>,
}

impl Devices {
    /// Opens the devices the config names. Every `kind = "sim"` device shares one
    /// simulated world.
    pub fn open(cfg: &Config) -> anyhow::Result<Self> {
        let d = &cfg.devices;
        // Every kind is `sim` today; real drivers add match arms here and share the
        // system clock.
        let DaqKind::Sim = d.daq.kind;
        let GantryKind::Sim = d.gantry.kind;
        let EnvKind::Sim = d.env.kind;
        let sim = SimRig::from_config(cfg).context("building the simulated rig from [sim]")?;
        let clock: Arc<dyn Clock> = sim.clock.clone();
        let gantry = SafeGantry::new(
            Box::new(sim.gantry),
            d.gantry.envelope,
            Duration::from_secs_f64(d.gantry.move_timeout_s),
        );
        let camera: Option<Box<dyn DepthCamera>> = match d.camera.kind {
            CameraKind::Sim => Some(Box::new(sim.camera)),
            CameraKind::None => None,
        };
        let fan: Option<Box<dyn Fan>> = match d.fan.kind {
            FanKind::Sim => Some(Box::new(sim.fan)),
            FanKind::None => None,
        };
        Ok(Self {
            daq: Box::new(sim.daq),
            gantry,
            camera,
            env: Box::new(sim.env),
            fan,
            clock,
        })
    }

    /// What every device says about itself.
    pub fn infos(&self) -> Vec<DeviceInfo> {
        let mut v = vec![self.daq.info(), self.gantry.info(), self.env.info()];
        if let Some(c) = &self.camera {
            v.push(c.info());
        }
        if let Some(f) = &self.fan {
            v.push(f.info());
        }
        v
    }
}
