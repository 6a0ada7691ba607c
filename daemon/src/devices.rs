//! The rig's devices as trait objects, chosen by `kind` in the config, with the
//! deadline of every call.

use crate::drivers::{
    CameraDriver, DaqDriver, Drivers, Emulators, EnvDriver, FanDriver, GantryDriver,
};
use crate::motion::SafeGantry;
use anyhow::Context;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{
    AcquisitionSetup, Clock, Daq, DepthCamera, DeviceError, DeviceInfo, EnvSensor, ErrorKind, Fan,
};
use vinescan_dt9836::transport::UsbBus;
use vinescan_protocol::config::Config;
use vinescan_protocol::waveform::Waveform;
use vinescan_simulator::dt9836::Dt9836Emulator;
use vinescan_simulator::{GrblEmulator, SimCameraSettings, SimClock, SimRig};

/// A device's role in the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The DAQ.
    Daq,
    /// The gantry.
    Gantry,
    /// The depth camera.
    Camera,
    /// The environment sensor.
    Env,
    /// The fan.
    Fan,
}

/// The real-time deadline of every device call (config seconds, times the simulator's
/// time scale when it is above 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deadlines {
    /// One acquisition.
    pub acquire: Duration,
    /// Opening, configuring and loading the DAQ.
    pub daq_setup: Duration,
    /// One depth capture.
    pub camera: Duration,
    /// One temperature reading.
    pub env: Duration,
    /// Switching the fan.
    pub fan: Duration,
    /// One gantry move or homing cycle.
    pub gantry_move: Duration,
    /// Every other gantry call (status, hold, unlock, open).
    pub gantry_command: Duration,
}

impl Deadlines {
    /// The deadlines `cfg` sets. Every value is in range (validated), so the
    /// conversions cannot fail.
    pub fn from_config(cfg: &Config) -> Self {
        let scale = cfg.sim.time_scale.max(1.0);
        let d = |s: f64| Duration::try_from_secs_f64(s * scale).unwrap_or(Duration::MAX);
        let dev = &cfg.devices;
        Self {
            acquire: d(dev.daq.timeout_s),
            daq_setup: d(dev.daq.setup_timeout_s),
            camera: d(dev.camera.timeout_s),
            env: d(dev.env.timeout_s),
            fan: d(dev.fan.timeout_s),
            gantry_move: d(dev.gantry.move_timeout_s),
            gantry_command: d(dev.gantry.command_timeout_s),
        }
    }
}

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
    /// The deadline of every call.
    pub deadlines: Deadlines,
    /// `devices.env.fallback_temperature_c`: the temperature a failed reading is
    /// replaced by, if any.
    pub env_fallback_c: Option<f64>,
    /// Emulators serving this rig's real drivers (`[emulators]`), stopped when the
    /// devices are dropped (after the drivers, declared before).
    emulators: Vec<RunningEmulator>,
}

/// An emulator started for this rig.
#[derive(Debug)]
pub enum RunningEmulator {
    /// The GRBL 1.1 controller on its pseudo-terminal.
    Grbl(GrblEmulator),
    /// The DT9836 board behind the USB transport the `dt9836` driver uses.
    Dt9836(Dt9836Emulator),
    /// The TEMPerHUM stick behind the HID transport the `temper` driver uses.
    Temper(vinescan_simulator::TemperEmulatorHandle),
}

/// Awaits a device call for at most `limit`; past it, a `timeout` error naming the
/// device and the action.
pub async fn within<T>(
    device: String,
    action: &str,
    limit: Duration,
    fut: impl std::future::Future<Output = Result<T, DeviceError>>,
) -> Result<T, DeviceError> {
    match tokio::time::timeout(limit, fut).await {
        Ok(r) => r,
        Err(_) => Err(DeviceError::new(
            device,
            action,
            ErrorKind::Timeout,
            format!("no answer within {limit:?}"),
        )),
    }
}

fn name(info: &DeviceInfo) -> String {
    format!("{} ({})", info.role, info.kind)
}

impl Devices {
    /// Builds the devices the config names and opens each one under its deadline.
    pub async fn open(cfg: &Config) -> anyhow::Result<Self> {
        let mut devices = Self::build(cfg)?;
        for role in [Role::Daq, Role::Gantry, Role::Camera, Role::Env, Role::Fan] {
            devices
                .reopen(role)
                .await
                .with_context(|| format!("opening the {role:?} device").to_lowercase())?;
        }
        Ok(devices)
    }

    /// Builds the devices the config names (every `kind = "sim"` device shares one
    /// simulated world) and starts the emulators `[emulators]` asks for, opening
    /// nothing: [`Devices::reopen`] opens a role.
    pub fn build(cfg: &Config) -> anyhow::Result<Self> {
        let d = &cfg.devices;
        let drivers = Drivers::from_config(cfg).context("choosing the drivers")?;
        let emulators = Emulators::from_config(cfg).context("reading [emulators]")?;
        let camera_settings = match &drivers.camera {
            CameraDriver::Sim(s) => *s,
            _ => SimCameraSettings::default(),
        };
        crate::drivers::check_time_scale(cfg, &drivers, &emulators)?;
        // Real devices keep real time; a rig of simulated and emulated ones runs on
        // simulated time at sim.time_scale.
        let clock = if drivers.real_devices(&emulators).is_empty() {
            SimClock::starting_now(cfg.sim.time_scale)
        } else {
            SimClock::real_time()
        };
        let sim = SimRig::on_clock(cfg, camera_settings, Arc::new(clock))
            .context("building the simulated rig from [sim] and [devices]")?;
        let world = sim.world();
        let daq_seed = sim.daq.sim_seed();
        let mut emulated = Vec::new();
        if let Some(e) = &emulators.grbl {
            let started = GrblEmulator::start(e, sim.world(), sim.clock.clone())
                .with_context(|| format!("starting the GRBL emulator on {}", e.pty.display()))?;
            emulated.push(RunningEmulator::Grbl(started));
        }
        let clock: Arc<dyn Clock> = sim.clock.clone();
        let deadlines = Deadlines::from_config(cfg);
        let gantry: Box<dyn vinescan_drivers::Gantry> = match drivers.gantry {
            GantryDriver::Sim => Box::new(sim.gantry),
            GantryDriver::Grbl(c) => Box::new(vinescan_grbl::GrblGantry::new(*c)),
        };
        let gantry = SafeGantry::new(
            gantry,
            d.gantry.envelope,
            deadlines.gantry_move,
            deadlines.gantry_command,
        );
        let camera: Option<Box<dyn DepthCamera>> = match drivers.camera {
            CameraDriver::Sim(_) => Some(Box::new(sim.camera)),
            CameraDriver::V4l2(c) => Some(Box::new(vinescan_v4l2::V4l2Camera::new(
                *c,
                vinescan_v4l2::CameraGeometry::from_config(&d.camera),
                clock.clone(),
            ))),
            #[cfg(feature = "openni2")]
            CameraDriver::Openni2(c) => Some(Box::new(vinescan_openni2::Openni2Camera::new(
                d.camera.clone(),
                *c,
                clock.clone(),
            ))),
            CameraDriver::None => None,
        };
        let fan: Option<Box<dyn Fan>> = match drivers.fan {
            FanDriver::Sim => Some(Box::new(sim.fan)),
            FanDriver::None => None,
        };
        let daq: Box<dyn Daq> = match drivers.daq {
            DaqDriver::Sim => Box::new(sim.daq),
            DaqDriver::Dt9836(c) => {
                let bus: Arc<dyn UsbBus> = match &emulators.dt9836 {
                    Some(e) => {
                        let board = Dt9836Emulator::new(
                            e.clone(),
                            Arc::clone(&world),
                            sim.clock.clone(),
                            daq_seed,
                        )
                        .context("starting the DT9836 emulator")?;
                        let bus = board.bus();
                        emulated.push(RunningEmulator::Dt9836(board));
                        bus
                    }
                    None => Arc::new(vinescan_dt9836::usb_nusb::NusbBus::new()),
                };
                let bus: Arc<dyn UsbBus> = match &c.usb_trace {
                    Some(path) => {
                        let trace = vinescan_dt9836::usbmon::UsbTrace::create(path)
                            .context("opening the USB trace (devices.daq.usb_trace)")?;
                        Arc::new(vinescan_dt9836::usbmon::TracedBus::new(bus, trace))
                    }
                    None => bus,
                };
                Box::new(vinescan_dt9836::Dt9836Daq::new(*c, bus, clock.clone()))
            }
        };
        let env: Box<dyn EnvSensor> = match drivers.env {
            EnvDriver::Sim => Box::new(sim.env),
            EnvDriver::Temper(c) => {
                let transport: Box<dyn vinescan_temper::HidTransport> = match &emulators.temper {
                    Some(e) => {
                        let stick = vinescan_simulator::TemperEmulator::new(
                            Arc::clone(&world),
                            sim.clock.clone(),
                            e.clone(),
                        );
                        emulated.push(RunningEmulator::Temper(stick.handle()));
                        Box::new(stick)
                    }
                    None => Box::new(vinescan_temper::HidapiTransport::new()),
                };
                Box::new(vinescan_temper::TemperSensor::new(
                    *c,
                    transport,
                    clock.clone(),
                ))
            }
        };
        Ok(Self {
            daq,
            gantry,
            camera,
            env,
            fan,
            clock,
            deadlines,
            env_fallback_c: d.env.fallback_temperature_c,
            emulators: emulated,
        })
    }

    /// Opens (or re-opens after a disconnect) the device of `role`, under its deadline.
    /// A DAQ comes back unconfigured: call [`Devices::prepare_daq`] after it.
    pub async fn reopen(&mut self, role: Role) -> Result<(), DeviceError> {
        let dl = self.deadlines;
        match role {
            Role::Daq => {
                within(
                    name(&self.daq.info()),
                    "opening",
                    dl.daq_setup,
                    self.daq.open(),
                )
                .await
            }
            Role::Gantry => self.gantry.open().await,
            Role::Camera => match self.camera.as_mut() {
                Some(c) => within(name(&c.info()), "opening", dl.camera, c.open()).await,
                None => Ok(()),
            },
            Role::Env => within(name(&self.env.info()), "opening", dl.env, self.env.open()).await,
            Role::Fan => match self.fan.as_mut() {
                Some(f) => within(name(&f.info()), "opening", dl.fan, f.open()).await,
                None => Ok(()),
            },
        }
    }

    /// Configures the DAQ and loads the waveform, under the setup deadline. A setup the
    /// board cannot make is refused before the board is asked, naming the
    /// `[acquisition]` key.
    pub async fn prepare_daq(
        &mut self,
        setup: &AcquisitionSetup,
        waveform: &Waveform,
    ) -> Result<(), DeviceError> {
        let device = name(&self.daq.info());
        if let Err((key, reason)) = self.daq.capabilities().check(setup) {
            return Err(DeviceError::new(
                device,
                "checking the acquisition setup",
                ErrorKind::InvalidArgument,
                format!("{key}: {reason}"),
            ));
        }
        let limit = self.deadlines.daq_setup;
        within(
            device.clone(),
            "configuring",
            limit,
            self.daq.configure(setup),
        )
        .await?;
        within(
            device,
            "loading the waveform",
            limit,
            self.daq.load_waveform(waveform),
        )
        .await
    }

    /// The emulators started for this rig.
    pub fn emulators(&self) -> &[RunningEmulator] {
        &self.emulators
    }

    /// The GRBL emulator, if this rig runs one.
    pub fn grbl_emulator(&self) -> Option<&GrblEmulator> {
        self.emulators.iter().find_map(|e| match e {
            RunningEmulator::Grbl(g) => Some(g),
            _ => None,
        })
    }

    /// The DT9836 emulator, if this rig runs one.
    pub fn dt9836_emulator(&self) -> Option<&Dt9836Emulator> {
        self.emulators.iter().find_map(|e| match e {
            RunningEmulator::Dt9836(d) => Some(d),
            _ => None,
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
