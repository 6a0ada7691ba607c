//! # vinescan-v4l2
//!
//! A depth-camera driver over Video4Linux2 (`[devices.camera] kind = "v4l2"`): RealSense
//! D4xx/L515 and other UVC depth cameras that expose `Z16` depth on one node and often
//! IR (`Y8`/`Y16`) on another. [`V4l2Camera`] implements
//! [`vinescan_drivers::DepthCamera`] over a [`VideoBackend`], the real one being
//! [`LinuxVideoBackend`].
//!
//! On the fake D415 of [`fake`] (what the tests use):
//!
//! ```
//! use std::sync::Arc;
//! use vinescan_drivers::{DepthCamera, SystemClock};
//! use vinescan_v4l2::fake::FakeBackend;
//! use vinescan_v4l2::{CameraGeometry, V4l2Camera, V4l2Config};
//!
//! let geometry = CameraGeometry { width: 64, height: 48, hfov_deg: 65.0, vfov_deg: 40.0 };
//! let cfg = V4l2Config { fps: 90, ..V4l2Config::default() };
//! cfg.validate(&geometry)?;
//! let backend = Arc::new(FakeBackend::d415("/dev/video0", "/dev/video2"));
//! let mut cam = V4l2Camera::with_backend(cfg, geometry, backend, Arc::new(SystemClock::new()));
//! let rt = tokio::runtime::Builder::new_current_thread().enable_time().build()?;
//! let frame = rt.block_on(async {
//!     cam.open().await?;
//!     cam.capture().await
//! })?;
//! assert_eq!(frame.depth.len(), 64 * 48);
//! assert_eq!(cam.info().model, "Intel(R) RealSense(TM) Depth Ca");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! On a real camera:
//!
//! ```no_run
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! use std::sync::Arc;
//! use vinescan_drivers::{DepthCamera, SystemClock};
//! use vinescan_v4l2::{CameraGeometry, V4l2Camera, V4l2Config};
//!
//! let geometry = CameraGeometry { width: 848, height: 480, hfov_deg: 65.0, vfov_deg: 40.0 };
//! let mut cfg = V4l2Config::default(); // /dev/video0, Z16, 30 fps, 1 mm
//! cfg.controls.insert("laser_power".into(), 150);
//! cfg.validate(&geometry)?;
//! let mut cam = V4l2Camera::new(cfg, geometry, Arc::new(SystemClock::new()));
//! cam.open().await?;
//! let f = cam.capture().await?;
//! println!("{} px, centre {} mm", f.depth.len(), f.depth[f.depth.len() / 2]);
//! # Ok(())
//! # }
//! ```
//!
//! ## Why `linuxvideo`
//! - **Build**: [`linuxvideo`](https://docs.rs/linuxvideo) is pure Rust (its ioctl
//!   structs are written out by hand over `libc`; dependencies `libc`, `bitflags`, `log`,
//!   `uoctl`). The `v4l` crate (libv4l-rs) generates its bindings with `bindgen` at build
//!   time, so every machine and CI runner would need libclang and the kernel headers;
//!   with `linuxvideo` the daemon builds anywhere Rust does, and no cargo feature is
//!   needed to keep a build without system libraries.
//! - **Maintenance**: `linuxvideo` 0.3.5 (0BSD) is recent (2025, libc 0.2.172) and small
//!   (~3,700 lines) enough to read; `v4l` 0.14 is older and larger.
//! - **Z16**: pixel formats are plain fourccs (`PixelFormat::from_fourcc(*b"Z16 ")`), so
//!   depth and IR formats need no support of their own; format, frame-size and
//!   frame-interval enumeration, `S_FMT` with the answered `bytesperline`, `S_PARM`.
//! - **mmap streaming**: `REQBUFS`/`QUERYBUF`/mmap/`QBUF`/`DQBUF`/`STREAMON` behind
//!   `ReadStream`; the fd is exposed, so `poll(2)` (through `rustix`, safe) bounds each
//!   wait. Controls by `QUERYCTRL` enumeration and `S_CTRL`.
//! - **Its limits, and what the driver does about them**: it requests two mmap buffers
//!   (not configurable, so this driver has no `buffers` key); it does not hand out a
//!   buffer's kernel timestamp or sequence number (so stale frames are told by a flush
//!   and arrival time, see *Behaviour*); it asserts on some device answers it does not
//!   expect, so every call runs under `catch_unwind` on the camera's thread and a panic
//!   becomes [`V4l2Error::Library`], never a crash of the daemon. An own ioctl layer
//!   would lift the first two but needs `unsafe` (forbidden in this workspace) and
//!   layouts tested on hardware we do not have here; the [`VideoBackend`] seam keeps
//!   that swap local.
//!
//! ## Setup
//! - The daemon's user needs read-write access to the nodes: membership of the `video`
//!   group (Debian's default for `/dev/video*`).
//! - `v4l2-ctl --list-devices` (package `v4l-utils`) lists the nodes; `v4l2-ctl
//!   --list-formats-ext -d /dev/videoN` shows which offers `Z16` and at which modes;
//!   `v4l2-ctl -L -d /dev/videoN` the controls and their ranges.
//! - RealSense: the kernel's `uvcvideo` knows the D4xx formats from Linux 5.0 on; the
//!   depth node is usually the first of the camera's nodes, IR the third.
//!
//! ## Layout
//! - [`config`]: [`V4l2Config`], the driver's keys of `[devices.camera]`, bounded by
//!   [`V4l2Config::validate`].
//! - [`device`]: the seam ([`VideoBackend`], [`VideoNode`], [`VideoStream`]).
//! - [`format`]: fourccs and negotiation (what is asked against what is offered).
//! - [`controls`]: configured controls matched to the device's by name.
//! - [`decode`]: buffers to images (stride, short buffers, IR), pure.
//! - [`fake`]: a D415-like fake camera behind the seam.
//! - [`assumptions`]: what the code takes for granted, in one place.
//! - `linuxvideo_backend`, `worker` (the camera's thread), `camera`, `error`.
//!
//! ## Behaviour
//! - `open` opens the depth node, checks it streams video captures, checks it offers
//!   `format` at the common `width`×`height` and `fps` (else the error lists every
//!   format, size and rate it offers), sets the `controls`, sets the format and rate
//!   and refuses a device that adjusted them, maps the buffers and starts streaming;
//!   then the same for `ir_path` (`Y16`, else `Y8`). A missing node is "no such device
//!   /dev/video0 (is the camera plugged in? …)" (`disconnected`).
//! - `capture` flushes every buffer already filled (taken before the call: while the
//!   gantry moved), then drops a frame that arrives less than one frame period after
//!   the capture began (it was being exposed at the call) and corrupt buffers, and
//!   takes the next. It is stamped on the rig clock one frame period before its
//!   arrival, and never earlier than the call. Depth is decoded honouring the stride;
//!   `depth_unit_mm` is the configured one; confidence is 255 where depth > 0 and 0
//!   where it is 0 (V4L2 carries none); colour is `None` (no colour node is read). With
//!   `ir_path`, the frame's `ir` is the first fresh IR frame after the depth frame
//!   (paired by arrival, not by hardware sync); without, `ir` is `None`.
//! - Every device call runs on the camera's own thread; the async side waits under a
//!   deadline (`open_timeout_s` per node; eight `frame_timeout_s` per capture, room
//!   for a cancelled one still finishing, plus [`DEADLINE_GRACE`]). After a failure or an overrun deadline the camera is closed;
//!   `open` starts again.
//! - Intrinsics: `fx`, `fy`, `cx`, `cy` if configured, else an ideal pinhole from
//!   `hfov_deg`/`vfov_deg`; no distortion.

pub mod assumptions;
mod camera;
pub mod config;
pub mod controls;
pub mod decode;
pub mod device;
mod error;
pub mod fake;
pub mod format;
mod linuxvideo_backend;
mod worker;

pub use camera::{V4l2Camera, DEADLINE_GRACE, KIND};
pub use config::{CameraGeometry, V4l2Config};
pub use device::{VideoBackend, VideoNode, VideoStream};
pub use error::V4l2Error;
pub use format::FourCc;
pub use linuxvideo_backend::LinuxVideoBackend;

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn handles_cross_tasks() {
        assert_send_sync::<V4l2Camera>();
        assert_send_sync::<V4l2Error>();
        assert_send_sync::<LinuxVideoBackend>();
        assert_send_sync::<fake::FakeBackend>();
    }
}
