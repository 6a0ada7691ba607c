//! # vinescan-simulator
//!
//! Simulated devices implementing the [`vinescan_drivers`] traits, all looking at one
//! shared [`World`]: the DAQ's echoes and the camera's depth frames depend on where the
//! simulated gantry has put the vine and on whether the simulated fan blows. Every device
//! stamps its data with one [`SimClock`], which advances by the full simulated duration of
//! every wait while the real sleeps are scaled by `sim.time_scale` (0 = no sleeping).
//!
//! | device | trait | stands in for |
//! |---|---|---|
//! | [`SimDaq`] | [`vinescan_drivers::Daq`] | DT9836; echoes from the array ([`array`], `array_echo`) or the simple [`echo`] model |
//! | [`SimGantry`] | [`vinescan_drivers::Gantry`] | GRBL 1.1 gantry, trapezoidal moves played by a task |
//! | [`SimCamera`] | [`vinescan_drivers::DepthCamera`] | depth camera, ray-cast in [`render`] |
//! | [`SimEnv`] | [`vinescan_drivers::EnvSensor`] | thermometer/hygrometer |
//! | [`SimFan`] | [`vinescan_drivers::Fan`] | the foliage fan |
//!
//! Emulators of real devices, for their drivers' tests: [`GrblEmulator`] (GRBL 1.1 on a
//! pseudo-terminal), [`Dt9836Emulator`] (the DT9836 board behind `vinescan-dt9836`'s USB
//! traits, its records the same as [`SimDaq`]'s) and [`temper`] (a TEMPerHUM stick
//! behind the TEMPer driver's HID seam).
//!
//! Each module lists its device's differences from the real one and the assumptions of
//! the model. Sim-only controls carry a `sim_` prefix (`sim_fail_next`, `sim_alarm`, …);
//! `sim.faults` in the config fails the `nth` call (from 0) of a device's main operation
//! once, or each call at random from a seed, with one vocabulary of faults for every
//! device ([`faults`]: transfer error, timeout, short read, frame drop, alarm,
//! disconnect, sensor missing, hang).
//!
//! ```
//! use vinescan_drivers::{AcquisitionSetup, Daq, Gantry};
//! use vinescan_protocol::capture::Position;
//! use vinescan_protocol::config::Config;
//! use vinescan_simulator::SimRig;
//!
//! let mut cfg = Config::with_rig("sim");
//! cfg.sim.time_scale = 0.0;
//! let mut rig = SimRig::from_config(&cfg)?;
//! let rt = tokio::runtime::Builder::new_current_thread().enable_time().build()?;
//! let frame = rt.block_on(async {
//!     rig.gantry.move_to(Position::new(700.0, 700.0), 3000.0).await?;
//!     rig.daq.configure(&AcquisitionSetup::from_config(&cfg.acquisition)).await?;
//!     let w = cfg.acquisition.chirp.to_waveform(2, cfg.acquisition.dac_volts_per_count());
//!     rig.daq.load_waveform(&w).await?;
//!     rig.daq.acquire().await
//! })?;
//! assert_eq!(frame.samples.len(), 12 * 4500);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod array;
mod array_echo;
pub mod bunch;
mod camera;
pub mod camera_model;
mod clock;
mod daq;
pub mod dt9836;
pub mod echo;
pub mod emulator_faults;
mod env;
mod error;
mod fan;
pub mod faults;
mod fft;
mod gantry;
mod geometry;
pub mod grbl;
mod point_echo;
mod profile;
pub mod render;
mod scene;
pub mod temper;
mod world;

pub use bunch::{BunchFrame, BunchScene, BunchSpec, TrueBerry};
pub use camera::{SimCamera, FRAME_PERIOD};
pub use camera_model::{CameraModel, Lighting, Optics, SimCameraSettings};
pub use clock::SimClock;
pub use daq::{
    SimDaq, ADC_CHANNELS, BOARD_CLOCK_HZ, DAC_CHANNELS, MAX_ADC_RATE_HZ, MAX_DAC_RATE_HZ,
};
pub use dt9836::{Dt9836Emulator, Dt9836EmulatorConfig, Dt9836Fault};
pub use emulator_faults::{CountedFault, EmulatorFault};
pub use env::SimEnv;
pub use error::SimError;
pub use fan::{SimFan, SPIN_TIME};
pub use gantry::{trapezoid_move_time, SimGantry, MOTION_STEP, RESOLUTION_MM};
pub use geometry::Vec3;
pub use grbl::{GrblEmulator, GrblEmulatorConfig, GrblFault};
pub use point_echo::PointEcho;
pub use scene::{Berry, Leaf, Scene};
pub use temper::{
    TemperEmulator, TemperEmulatorConfig, TemperEmulatorHandle, TemperFault, TemperFaultPlan,
};
pub use world::{lock as lock_world, SharedWorld, Snapshot, World};

use std::sync::{Arc, Mutex};
use vinescan_protocol::config::Config;

/// A whole simulated rig: one device per role, one world, one clock.
#[derive(Debug)]
pub struct SimRig {
    /// The DAQ.
    pub daq: SimDaq,
    /// The gantry carrying the vine.
    pub gantry: SimGantry,
    /// The depth camera.
    pub camera: SimCamera,
    /// The environment sensor.
    pub env: SimEnv,
    /// The foliage fan.
    pub fan: SimFan,
    /// The clock every device stamps its data with.
    pub clock: Arc<SimClock>,
}

/// SplitMix64 step: independent-looking seeds per device from one `sim.seed`.
fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed.wrapping_add(stream.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn check_sim_config(cfg: &Config) -> Result<(), SimError> {
    let bad = |key: &str, reason: String| SimError::Config {
        key: key.into(),
        reason,
    };
    let ts = cfg.sim.time_scale;
    if !(ts.is_finite() && ts >= 0.0) {
        return Err(bad(
            "sim.time_scale",
            format!("must be zero or positive (got {ts})"),
        ));
    }
    let w = &cfg.sim.world;
    for (key, v) in [
        ("sim.world.vine_distance_mm", w.vine_distance_mm),
        ("sim.world.berry_radius_mm", w.berry_radius_mm),
        ("sim.world.leaf_radius_mm", w.leaf_radius_mm),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(key, format!("must be a positive number (got {v})")));
        }
    }
    for (key, v) in [
        ("sim.world.adc_noise_counts", w.adc_noise_counts),
        ("sim.world.fan_sway_mm", w.fan_sway_mm),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(key, format!("must be zero or positive (got {v})")));
        }
    }
    Ok(())
}

impl SimRig {
    /// Builds the rig `cfg` describes: the world from `[sim]` (scene from `sim.seed`), the
    /// clock starting now, the devices from `[devices]`, the faults of `sim.faults`.
    /// Fails on a `[sim]` value it cannot use, e.g. a fault `kind` that is not an
    /// [`vinescan_drivers::ErrorKind`] name (the error names the key).
    pub fn from_config(cfg: &Config) -> Result<SimRig, SimError> {
        Self::with_camera_settings(cfg, SimCameraSettings::default())
    }

    /// As [`SimRig::from_config`], the camera imitating `camera` (the sim camera's
    /// driver keys `devices.camera.model` and `.lighting`, which the daemon parses).
    /// Fails if the configured camera size or FOV contradicts the model's (the error
    /// names the key; see [`SimCamera`]).
    pub fn with_camera_settings(
        cfg: &Config,
        camera: SimCameraSettings,
    ) -> Result<SimRig, SimError> {
        Self::on_clock(
            cfg,
            camera,
            Arc::new(SimClock::starting_now(cfg.sim.time_scale)),
        )
    }

    /// As [`SimRig::with_camera_settings`], on `clock` (a [`SimClock::real_time`] one for
    /// a rig with devices that are really there).
    pub fn on_clock(
        cfg: &Config,
        camera: SimCameraSettings,
        clock: Arc<SimClock>,
    ) -> Result<SimRig, SimError> {
        check_sim_config(cfg)?;
        let faults = |role: &'static str| faults::FaultInjector::from_config(role, &cfg.sim.faults);
        let (f_daq, f_gantry, f_camera, f_env, f_fan) = (
            faults("daq")?,
            faults("gantry")?,
            faults("camera")?,
            faults("env")?,
            faults("fan")?,
        );
        let seed = cfg.sim.seed;
        let world: SharedWorld = Arc::new(Mutex::new(World::new(
            &cfg.sim.world,
            seed,
            vinescan_drivers::Clock::now(clock.as_ref()),
        )));
        let g = &cfg.devices.gantry;
        Ok(SimRig {
            daq: SimDaq::new(
                Arc::clone(&world),
                Arc::clone(&clock),
                derive_seed(seed, 1),
                f_daq,
            ),
            gantry: SimGantry::new(
                Arc::clone(&world),
                Arc::clone(&clock),
                g.envelope,
                g.feed_rate_mm_min,
                g.acceleration_mm_s2,
                f_gantry,
            ),
            camera: SimCamera::new(
                Arc::clone(&world),
                Arc::clone(&clock),
                &cfg.devices.camera,
                camera,
                derive_seed(seed, 2),
                f_camera,
            )?,
            env: SimEnv::new(
                Arc::clone(&world),
                Arc::clone(&clock),
                derive_seed(seed, 3),
                f_env,
            ),
            fan: SimFan::new(world, Arc::clone(&clock), f_fan),
            clock,
        })
    }

    /// The world the devices share.
    pub fn world(&self) -> SharedWorld {
        self.daq.sim_world()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn devices_cross_tasks() {
        assert_send::<SimDaq>();
        assert_send::<SimGantry>();
        assert_send::<SimCamera>();
        assert_send::<SimEnv>();
        assert_send::<SimFan>();
        assert_send::<SimRig>();
        assert_send_sync::<SimGantry>();
        assert_send_sync::<SimClock>();
        assert_send_sync::<SimError>();
    }

    #[test]
    fn derived_seeds_differ() {
        assert_ne!(derive_seed(1, 1), derive_seed(1, 2));
        assert_ne!(derive_seed(1, 1), derive_seed(2, 1));
    }
}
