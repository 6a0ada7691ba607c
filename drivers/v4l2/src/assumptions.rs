//! What the driver takes for granted where V4L2 and the cameras' documents are silent.
//! Each item awaits a run on a real camera (none was at hand when this was written).
//!
//! 1. **Intrinsics.** V4L2 carries none. Without `fx`, `fy`, `cx`, `cy` in the config,
//!    the depth stream is taken for an ideal pinhole with the common `hfov_deg` and
//!    `vfov_deg` as full fields of view and the principal point at the image centre
//!    ([`vinescan_protocol::capture::Intrinsics::from_fov`]), with no distortion. A
//!    D415's real principal point is off centre by a few pixels: take the maker's
//!    calibration (`rs-enumerate-devices -c`) for measurements.
//! 2. **Depth unit.** V4L2 carries no depth scale either: `depth_unit_mm` must match the
//!    camera's setting (D4xx default 1 mm, L515 0.25 mm). A `Z16` count of 0 is no
//!    measurement.
//! 3. **Confidence.** Without a confidence stream, a pixel with depth gets 255 and one
//!    without 0; the RealSense confidence node (L515) is not read.
//! 4. **Stale frames.** `linuxvideo` does not pass on a buffer's kernel timestamp, so a
//!    frame is judged by arrival: buffers filled before the capture began are flushed,
//!    and a frame arriving within one frame period of the start is taken to have been
//!    under exposure at the call and is dropped. This holds while exposure is no longer
//!    than the frame period (the UVC streaming rule) and transfer latency stays under a
//!    period.
//! 5. **Exposure time stamp.** A frame is stamped one frame period before its arrival
//!    (the readout of the previous period), clamped to the call; the true exposure
//!    midpoint may differ by a fraction of a period plus USB latency.
//! 6. **IR pairing.** Depth and IR nodes stream independently; the IR frame is the first
//!    fresh one on its node, not the one of the same sensor exposure.
//! 7. **Stride.** `bytesperline` as answered by `VIDIOC_S_FMT`; 0 is read as packed
//!    rows. Pixels are little-endian.
//! 8. **Rates.** The configured `fps` must be among the rates the node lists for the
//!    mode (fractional rates compare within 1 %); a node that lists none takes what
//!    `VIDIOC_S_PARM` answers, and a different answer is refused.
//! 9. **Well-known controls.** `exposure` stands for the first of the device's
//!    `Exposure`, `Exposure (Absolute)`, `Exposure Time, Absolute`; `laser_power` for
//!    `Laser Power`. Names and units (UVC exposure: 100 µs steps; RealSense: µs) are the
//!    device's.
