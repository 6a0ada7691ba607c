//! The depth camera.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;
use vinescan_protocol::capture::{CameraCalibration, CameraMode, DepthFrame, Intrinsics};

/// A depth camera with per-pixel confidence and optional colour (Kinect via OpenNI2, ToF
/// via V4L2 on the lab rig).
#[async_trait]
pub trait DepthCamera: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// The video modes the camera can stream.
    fn modes(&self) -> Vec<CameraMode>;

    /// The mode it streams (one of [`DepthCamera::modes`]).
    fn mode(&self) -> CameraMode;

    /// Intrinsics and distortion of the depth and colour streams, and the transform
    /// between them, for the current mode. Every frame carries the same.
    fn calibration(&self) -> CameraCalibration;

    /// What the driver had to assume about this device (a field of view it does not
    /// report, no distortion…), in sentences, for `vinescan camera info`. Empty by
    /// default.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }

    /// Intrinsics of the depth stream.
    fn intrinsics(&self) -> Intrinsics {
        self.calibration().depth.intrinsics
    }

    /// Opens the camera and starts its streams, or re-opens it after a disconnect.
    ///
    /// Cancel safety: cancel-safe.
    async fn open(&mut self) -> Result<(), DeviceError>;

    /// Captures one frame, timestamped at exposure on the rig clock. The frame was
    /// exposed after the call began: a driver that streams discards frames buffered
    /// before it (taken while the gantry moved), so `acquired_at` is never earlier
    /// than the clock's reading at the call.
    ///
    /// Cancel safety: cancel-safe; a cancelled capture is discarded.
    async fn capture(&mut self) -> Result<DepthFrame, DeviceError>;
}
