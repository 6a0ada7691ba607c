//! # vinescan-temper
//!
//! A driver for the PCsensor TEMPerHUM USB thermometer/hygrometer (white stick, USB
//! ids 413d:2107, firmware `TEMPerX_V3.1`; `[devices.env] kind = "temper"`):
//! [`TemperSensor`] implements [`vinescan_drivers::EnvSensor`] over a [`HidTransport`],
//! the real one being [`HidapiTransport`] (feature `hidapi`, on by default).
//!
//! On the emulator (`vinescan-simulator`), which answers with the simulated world's
//! air temperature:
//!
//! ```
//! use std::sync::{Arc, Mutex};
//! use vinescan_drivers::EnvSensor;
//! use vinescan_protocol::config::Config;
//! use vinescan_simulator::{SimClock, TemperEmulator, TemperEmulatorConfig, World};
//! use vinescan_temper::{TemperConfig, TemperSensor};
//!
//! let cfg = Config::with_rig("sim");
//! let clock = Arc::new(SimClock::starting_now(0.0));
//! let world = Arc::new(Mutex::new(World::new(&cfg.sim.world, 1, clock.start())));
//! let emulator = TemperEmulator::new(world, Arc::clone(&clock), TemperEmulatorConfig::default());
//! let mut sensor = TemperSensor::new(TemperConfig::default(), Box::new(emulator), clock);
//! let rt = tokio::runtime::Builder::new_current_thread().enable_time().build()?;
//! let reading = rt.block_on(async {
//!     sensor.open().await?;
//!     sensor.read().await
//! })?;
//! assert!((reading.temperature_c - cfg.sim.world.temperature_c).abs() < 1.0);
//! assert_eq!(sensor.info().firmware.as_deref(), Some("TEMPerX_V3.1"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! On a real stick:
//!
//! ```no_run
//! # #[cfg(feature = "hidapi")]
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! use std::sync::Arc;
//! use vinescan_drivers::{EnvSensor, SystemClock};
//! use vinescan_temper::{TemperConfig, TemperSensor};
//!
//! let mut cfg = TemperConfig::default(); // 413d:2107, interface 1
//! cfg.temperature_offset_c = -0.4; // against a reference thermometer
//! cfg.validate()?;
//! let mut sensor = TemperSensor::with_hidapi(cfg, Arc::new(SystemClock::new()));
//! sensor.open().await?; // finds the stick, reads its firmware name
//! let r = sensor.read().await?;
//! println!("{} °C, {:?} %RH", r.temperature_c, r.relative_humidity_pct);
//! # Ok(())
//! # }
//! ```
//!
//! ## Setup
//! The stick shows up as two HID interfaces: 0 is a keyboard (it types readings when
//! its button is pressed: leave it off), 1 answers the queries. The daemon's user needs
//! read-write access to its `/dev/hidraw*` node: install `configs/99-vinescan.rules` in
//! `/etc/udev/rules.d/` (group `plugdev`, mode 0660) and re-plug the stick. Building
//! the `hidapi` feature needs `pkg-config` and `libudev-dev`. The tests need no
//! hardware: they run the emulator of `vinescan-simulator`.
//!
//! ## Layout
//! - [`config`]: [`TemperConfig`], the `[devices.env]` keys of this driver, bounded by
//!   [`TemperConfig::validate`].
//! - [`report`]: the queries and the parsing of the replies (pure, no I/O), both ways.
//! - [`assumptions`]: the sources, and what the code takes for granted where they are
//!   silent or disagree, in one place.
//! - [`transport`]: the HID seam, [`HidTransport`], every call with its deadline.
//! - `hidapi_transport`: [`HidapiTransport`], hidapi on tokio's blocking pool.
//! - `sensor`: [`TemperSensor`].
//! - `error`: [`TemperError`], mapped to the shared [`vinescan_drivers::ErrorKind`].
//!
//! ## Behaviour
//! - `open` finds the stick by vendor/product id and interface (and `serial` or
//!   `path` if set), asks its firmware name and refuses firmwares whose layout is not
//!   known (`unsupported`), so a stick of another TEMPer generation under the same ids
//!   never reports wrong values silently.
//! - `read` drains stale reports, sends the reading query, decodes the first reply,
//!   adds the calibration offsets and stamps it with the clock it was given.
//! - No reply within `read_timeout_s` is `timeout`; a report of the wrong layout is
//!   `protocol`; a value outside the stick's range or marked absent is
//!   `device_fault`; an unplugged stick is `disconnected` and closes the sensor.

//!
//! ## Still to come
//! - The daemon's registry (`daemon/src/drivers.rs`) does not know `kind = "temper"`
//!   yet, nor `[emulators.temper]` ([`TemperConfig`] and the simulator's
//!   `TemperEmulatorConfig` are ready for it). The workspace dependency has
//!   `default-features = false` (the simulator's); the daemon must ask for
//!   `features = ["hidapi"]`.
//! - Every item of [`assumptions`] awaits a run with a real stick (`cargo test -p
//!   vinescan-temper --features hardware-tests` reads one); in particular readings
//!   below 0 °C and the firmware names of sticks bought today.
//! - The external probe of a TEMPer2 (the second report) is discarded, not read.

pub mod assumptions;
pub mod config;
mod error;
#[cfg(feature = "hidapi")]
mod hidapi_transport;
pub mod report;
mod sensor;
pub mod transport;

pub use config::TemperConfig;
pub use error::{TemperError, UDEV_RULES};
#[cfg(feature = "hidapi")]
pub use hidapi_transport::HidapiTransport;
pub use sensor::{TemperSensor, DEADLINE_GRACE, MODEL};
pub use transport::{HidDeviceInfo, HidTarget, HidTransport};

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn handles_cross_tasks() {
        assert_send_sync::<TemperSensor>();
        assert_send_sync::<TemperError>();
        assert_send_sync::<Box<dyn HidTransport>>();
        #[cfg(feature = "hidapi")]
        assert_send_sync::<HidapiTransport>();
    }
}
