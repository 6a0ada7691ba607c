//! What the driver assumes where OpenNI2 says nothing, in one place.
//!
//! - **Confidence.** OpenNI2 has no per-pixel confidence: a pixel with depth gets 255,
//!   one without (0) gets 0.
//! - **Exposure after the call.** OpenNI2 streams continuously and says only when a
//!   frame is ready, not when it was exposed. A capture drops every frame buffered
//!   before the call and takes each stream's first frame that became ready at least
//!   one frame period after the call began: a frame ready sooner was, at least in
//!   part, exposed before the call (while the gantry may still have been moving). A
//!   capture therefore takes between one and two frame periods (33–67 ms at 30 fps).
//! - **Timestamps.** `acquired_at` is the rig clock's reading when the depth frame
//!   became ready to the driver; the device's own frame timestamps (a free-running
//!   microsecond counter, synthetic on `Dummy`) are not used.
//! - **Colour and infrared timing.** Each is the first frame of its own stream taken
//!   by the same rule, not a frame the device exposed together with the depth frame,
//!   unless the device honours OpenNI2's depth–colour sync (asked for when colour is
//!   on; not every device has it).
//! - **Intrinsics.** An ideal pinhole from each stream's fields of view as OpenNI2
//!   reports them (no distortion: OpenNI2 reports none); a stream that reports no
//!   field of view (the `Dummy` device) uses `devices.camera.hfov_deg`/`vfov_deg`, and
//!   `vinescan camera info` says so.
//! - **Depth to colour.** Without registration the transform is the configured
//!   `depth_to_color_mm` with no rotation; OpenNI2 does not report it.
//! - **Infrared.** 16-bit grey if the sensor offers it at the depth mode's size and
//!   rate, else 8-bit widened by × 257. It is written in the depth camera's frame.
