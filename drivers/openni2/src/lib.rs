//! # vinescan-openni2
//!
//! A depth camera driver over OpenNI2 (`[devices.camera] kind = "openni2"`): Kinect V1,
//! Asus Xtion and Orbbec-class structured-light cameras, and Debian's software device
//! `Dummy`. [`Openni2Camera`] implements [`vinescan_drivers::DepthCamera`] through the
//! `openni2` crate and Debian's `libOpenNI2` (package `libopenni2-dev` to build,
//! `libopenni2-0` to run).
//!
//! - **A device thread.** OpenNI2's handles are neither `Send` nor async: one OS
//!   thread per open camera owns the device and its streams and serves capture
//!   requests; every request has a deadline on both sides (`frame_timeout_s` in the
//!   thread, a backstop on the async side, the daemon's `timeout_s` around both).
//! - **Modes.** The depth mode is `devices.camera.width`/`height` at `fps` in
//!   `depth_unit`; a mode the device lacks is an error listing the modes it has.
//!   Colour (RGB888) and infrared (16- or 8-bit grey) are optional streams.
//! - **Which frame.** A capture returns frames exposed after the call began
//!   ([`assumptions`]).
//! - **Panics.** The `openni2` wrapper panics on values it does not know (a new pixel
//!   format); the device thread catches that and the camera reports the thread
//!   stopped, naming the panic.
//!
//! On the `Dummy` device (320 × 240 depth and colour at 30 frames/s):
//!
//! ```no_run
//! use std::sync::Arc;
//! use vinescan_drivers::{DepthCamera, SystemClock};
//! use vinescan_openni2::{Openni2Camera, Openni2Config};
//! use vinescan_protocol::config::CameraConfig;
//!
//! let common = CameraConfig { width: 320, height: 240, ..CameraConfig::default() };
//! let cfg = Openni2Config { uri: Some("Dummy".into()), ..Openni2Config::default() };
//! let mut camera = Openni2Camera::new(common, cfg, Arc::new(SystemClock::new()));
//! let rt = tokio::runtime::Runtime::new()?;
//! let frame = rt.block_on(async {
//!     camera.open().await?;
//!     camera.capture().await
//! })?;
//! assert_eq!(frame.depth.len(), 320 * 240);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod assumptions;
mod camera;
pub mod config;
mod device;
pub mod error;
pub mod modes;
pub mod pixels;

pub use camera::Openni2Camera;
pub use config::{DepthUnit, Openni2Config};
pub use error::Openni2Error;

/// The URIs of the devices OpenNI2 finds (`Dummy`, its software device, is never
/// listed but always opens).
pub fn device_uris() -> Result<Vec<String>, Openni2Error> {
    device::list_uris()
}

/// The OpenNI2 library's version, e.g. `2.2.0.33`.
pub fn library_version() -> String {
    device::library_version()
}
