//! [`V4l2Camera`]: the [`DepthCamera`] over a [`VideoBackend`], its streams on a thread
//! of its own.

use crate::config::{CameraGeometry, V4l2Config};
use crate::decode;
use crate::device::VideoBackend;
use crate::error::V4l2Error;
use crate::worker::{self, Opened, Worker};
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, DepthCamera, DeviceError, DeviceInfo};
use vinescan_protocol::capture::{
    CameraCalibration, CameraMode, DepthFrame, Distortion, Extrinsics, StreamCalibration,
};

/// Added to every deadline the driver waits on its thread, beyond the device's own
/// (`open_timeout_s`, `frame_timeout_s`), for the thread's own work.
pub const DEADLINE_GRACE: Duration = Duration::from_millis(500);

/// The driver kind in configs and [`DeviceInfo`].
pub const KIND: &str = "v4l2";

/// A V4L2 depth camera (`[devices.camera] kind = "v4l2"`): `Z16` depth from one node,
/// optionally IR from a second.
pub struct V4l2Camera {
    cfg: V4l2Config,
    geometry: CameraGeometry,
    backend: Arc<dyn VideoBackend>,
    clock: Arc<dyn Clock>,
    worker: Option<Worker>,
    opened: Option<Opened>,
    calibration: CameraCalibration,
}

impl std::fmt::Debug for V4l2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Camera")
            .field("path", &self.cfg.path)
            .field("open", &self.worker.is_some())
            .finish()
    }
}

impl V4l2Camera {
    /// A camera on the real V4L2 nodes the config names (nothing is opened yet).
    pub fn new(cfg: V4l2Config, geometry: CameraGeometry, clock: Arc<dyn Clock>) -> Self {
        Self::with_backend(
            cfg,
            geometry,
            Arc::new(crate::LinuxVideoBackend::new()),
            clock,
        )
    }

    /// A camera on another backend (a [`crate::fake::FakeBackend`] in tests).
    pub fn with_backend(
        cfg: V4l2Config,
        geometry: CameraGeometry,
        backend: Arc<dyn VideoBackend>,
        clock: Arc<dyn Clock>,
    ) -> Self {
        let calibration = CameraCalibration {
            depth: StreamCalibration {
                intrinsics: cfg.intrinsics(&geometry),
                distortion: Distortion::None,
            },
            color: None,
            depth_to_color: Extrinsics::IDENTITY,
        };
        Self {
            cfg,
            geometry,
            backend,
            clock,
            worker: None,
            opened: None,
            calibration,
        }
    }

    /// The IR node's pixel format, once open with one.
    pub fn ir_format(&self) -> Option<crate::FourCc> {
        self.opened.as_ref().and_then(|o| o.ir_format)
    }

    fn name(&self) -> String {
        format!("camera ({KIND} {})", self.cfg.path.display())
    }

    fn err(&self, action: &str, e: V4l2Error) -> DeviceError {
        DeviceError::from_driver(self.name(), action, e)
    }

    fn configured_mode(&self) -> CameraMode {
        CameraMode {
            width: self.geometry.width,
            height: self.geometry.height,
            fps: self.cfg.fps,
            format: self.cfg.depth_format(),
        }
    }

    fn close(&mut self) {
        self.worker = None;
    }

    async fn capture_inner(&mut self) -> Result<DepthFrame, V4l2Error> {
        let called = self.clock.now();
        let worker = self.worker.as_ref().ok_or(V4l2Error::NotOpen)?;
        let rx = match worker.capture(called) {
            Ok(rx) => rx,
            Err(e) => {
                self.close();
                return Err(e);
            }
        };
        // At most FRAMES_MAX frames of `frame_timeout` each, twice: a cancelled capture
        // may still be finishing on the thread before this one starts.
        let deadline = self
            .cfg
            .frame_timeout()
            .saturating_mul(2 * worker::FRAMES_MAX)
            .saturating_add(DEADLINE_GRACE);
        let got = match tokio::time::timeout(deadline, rx).await {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(V4l2Error::WorkerGone),
            Err(_) => Err(V4l2Error::Timeout {
                path: self.cfg.path.display().to_string(),
                action: "capturing (the camera's thread did not answer)".into(),
                waited: deadline,
            }),
        };
        let c = match got {
            Ok(c) => c,
            Err(e) => {
                // The thread ends after a failure; forget it so `open` starts anew.
                self.close();
                return Err(e);
            }
        };
        let k = self.calibration.depth.intrinsics;
        Ok(DepthFrame {
            acquired_at: c.acquired_at,
            intrinsics: k,
            distortion: self.calibration.depth.distortion,
            confidence: decode::confidence_from_depth(&c.depth),
            depth: c.depth,
            depth_unit_mm: self.cfg.depth_unit_mm,
            color: None,
            ir: c.ir,
            depth_to_color: self.calibration.depth_to_color,
        })
    }
}

#[async_trait]
impl DepthCamera for V4l2Camera {
    fn info(&self) -> DeviceInfo {
        match &self.opened {
            Some(o) => DeviceInfo {
                role: "camera".into(),
                kind: KIND.into(),
                model: if o.info.card.is_empty() {
                    format!("V4L2 camera ({})", o.info.driver)
                } else {
                    o.info.card.clone()
                },
                serial: (!o.info.bus.is_empty()).then(|| o.info.bus.clone()),
                firmware: (!o.info.driver.is_empty())
                    .then(|| format!("kernel driver {}", o.info.driver)),
            },
            None => DeviceInfo {
                role: "camera".into(),
                kind: KIND.into(),
                model: format!("V4L2 camera at {}", self.cfg.path.display()),
                serial: None,
                firmware: None,
            },
        }
    }

    /// What V4L2 does not tell and the driver assumed (see [`crate::assumptions`]).
    fn notes(&self) -> Vec<String> {
        let mut n = Vec::new();
        if self.cfg.fx.is_some() {
            n.push(
                "intrinsics from the config's fx, fy, cx, cy (V4L2 carries none); no distortion"
                    .into(),
            );
        } else {
            n.push(format!(
                "intrinsics of an ideal pinhole from hfov_deg {} and vfov_deg {} (V4L2 carries \
                 none; give fx, fy, cx, cy for measurements); no distortion",
                self.geometry.hfov_deg, self.geometry.vfov_deg
            ));
        }
        n.push(format!(
            "depth unit {} mm from the config (V4L2 carries no depth scale)",
            self.cfg.depth_unit_mm
        ));
        n.push("confidence 255 where there is depth, 0 where there is none (no confidence stream is read)".into());
        n.push(
            "a frame is the first to arrive more than one frame period after the capture \
             began, stamped one period before its arrival (no kernel timestamps)"
                .into(),
        );
        if self.cfg.ir_path.is_some() {
            n.push("IR paired with depth by arrival, not by hardware sync".into());
        }
        n
    }

    fn modes(&self) -> Vec<CameraMode> {
        match &self.opened {
            Some(o) => o.modes.clone(),
            None => vec![self.configured_mode()],
        }
    }

    fn mode(&self) -> CameraMode {
        match &self.opened {
            Some(o) => o.mode,
            None => self.configured_mode(),
        }
    }

    fn calibration(&self) -> CameraCalibration {
        self.calibration
    }

    /// Opens the depth node (and the IR node), sets the controls, negotiates the mode
    /// and starts streaming, on the camera's thread, within `open_timeout_s` per node.
    /// An open camera is closed and opened anew.
    ///
    /// Cancel safety: cancel-safe; a cancelled open leaves the camera closed (its
    /// thread closes the nodes when it finishes).
    async fn open(&mut self) -> Result<(), DeviceError> {
        self.close();
        let nodes = if self.cfg.ir_path.is_some() { 2 } else { 1 };
        let deadline = self
            .cfg
            .open_timeout()
            .saturating_mul(nodes)
            .saturating_add(DEADLINE_GRACE);
        let (w, rx) = worker::spawn(
            Arc::clone(&self.backend),
            self.cfg.clone(),
            self.geometry,
            Arc::clone(&self.clock),
        )
        .map_err(|e| self.err("opening", e))?;
        let opened = match tokio::time::timeout(deadline, rx).await {
            Ok(Ok(Ok(o))) => o,
            Ok(Ok(Err(e))) => return Err(self.err("opening", e)),
            Ok(Err(_)) => return Err(self.err("opening", V4l2Error::WorkerGone)),
            Err(_) => {
                return Err(self.err(
                    "opening",
                    V4l2Error::Timeout {
                        path: self.cfg.path.display().to_string(),
                        action: "opening and starting the stream".into(),
                        waited: deadline,
                    },
                ))
            }
        };
        self.opened = Some(opened);
        self.worker = Some(w);
        Ok(())
    }

    /// Flushes the buffers filled before the call, then waits for the first frame
    /// that began after it (see the crate docs), decodes it and stamps it.
    ///
    /// Cancel safety: cancel-safe; the frame of a cancelled capture is discarded by
    /// the next one's flush.
    async fn capture(&mut self) -> Result<DepthFrame, DeviceError> {
        let r = self.capture_inner().await;
        r.map_err(|e| self.err("capturing", e))
    }
}
