//! [`Openni2Camera`]: the [`DepthCamera`] over the device thread.

use crate::config::Openni2Config;
use crate::device::{self, DeviceThread, Opened, Request};
use crate::error::Openni2Error;
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;
use vinescan_drivers::{Clock, DepthCamera, DeviceError, DeviceInfo};
use vinescan_protocol::capture::{
    CameraCalibration, CameraMode, ColorImage, DepthFormat, DepthFrame, Distortion, Extrinsics,
    Intrinsics, IrImage, StreamCalibration,
};
use vinescan_protocol::config::CameraConfig;

const DEVICE: &str = "camera (openni2)";

/// A depth camera through OpenNI2 (`[devices.camera] kind = "openni2"`).
pub struct Openni2Camera {
    common: CameraConfig,
    cfg: Openni2Config,
    clock: Arc<dyn Clock>,
    thread: Option<DeviceThread>,
    opened: Option<Opened>,
    last_delivery: Option<Duration>,
}

impl std::fmt::Debug for Openni2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Openni2Camera")
            .field("cfg", &self.cfg)
            .field("opened", &self.opened)
            .finish_non_exhaustive()
    }
}

impl Openni2Camera {
    /// A camera with the daemon's `[devices.camera]` keys `common` and the driver's
    /// `cfg`, stamping frames with `clock` (nothing is opened yet).
    pub fn new(common: CameraConfig, cfg: Openni2Config, clock: Arc<dyn Clock>) -> Self {
        Self {
            common,
            cfg,
            clock,
            thread: None,
            opened: None,
            last_delivery: None,
        }
    }

    /// The device's URI, while open.
    pub fn uri(&self) -> Option<&str> {
        self.opened.as_ref().map(|o| o.uri.as_str())
    }

    /// The driver's own cost of the last capture: from OpenNI2 saying its depth frame
    /// was ready to the frame handed back (reading, converting, the hop from the device
    /// thread), not the wait for the frame.
    pub fn last_delivery(&self) -> Option<Duration> {
        self.last_delivery
    }

    /// Whether frames carry an infrared image.
    pub fn has_ir(&self) -> bool {
        self.opened.as_ref().is_some_and(|o| o.ir.is_some())
    }

    /// Opens the device the config names and starts its streams, bounded by
    /// `open_timeout_s`. A camera already open is closed first.
    ///
    /// Cancel safety: cancel-safe; a cancelled open leaves the camera closed (the
    /// device thread closes the device when it finishes opening).
    pub async fn open_device(&mut self) -> Result<(), Openni2Error> {
        self.close().await;
        self.cfg
            .validate(self.common.color)
            .map_err(|e| Openni2Error::Invalid(format!("config: {e}")))?;
        let limit = self.cfg.open_timeout();
        let (thread, opened) = device::spawn(&self.common, &self.cfg, Arc::clone(&self.clock))?;
        let answer = tokio::time::timeout(limit, opened).await;
        match answer {
            Ok(Ok(Ok(o))) => {
                self.thread = Some(thread);
                self.opened = Some(o);
                Ok(())
            }
            Ok(Ok(Err(e))) => Err(e),
            Ok(Err(_)) => Err(thread.gone()),
            Err(_) => Err(Openni2Error::Call {
                action: format!("opening {}", self.cfg.device_name()),
                reason: format!("no answer within {limit:?}"),
            }),
        }
    }

    /// Stops the streams and closes the device, waiting up to `open_timeout_s` for
    /// the device thread to finish.
    pub async fn close(&mut self) {
        self.opened = None;
        let Some(join) = self.thread.take().and_then(DeviceThread::close) else {
            return;
        };
        let limit = self.cfg.open_timeout();
        let _ = tokio::time::timeout(limit, tokio::task::spawn_blocking(move || join.join())).await;
    }

    /// Captures one frame set ([`crate::assumptions`] for which frames are taken).
    ///
    /// Cancel safety: cancel-safe; a cancelled capture's frames are dropped.
    pub async fn capture_frame(&mut self) -> Result<DepthFrame, Openni2Error> {
        let (Some(thread), Some(o)) = (&self.thread, &self.opened) else {
            return Err(Openni2Error::NotOpen);
        };
        let (tx, rx) = oneshot::channel();
        thread.send(Request::Capture(tx))?;
        // The thread bounds each frame by frame_timeout_s from one frame period after
        // the call; this is only a backstop for a thread stuck inside OpenNI2.
        let limit = self
            .cfg
            .frame_timeout()
            .saturating_mul(2)
            .saturating_add(Duration::from_secs(1));
        let c = match tokio::time::timeout(limit, rx).await {
            Ok(Ok(r)) => r?,
            Ok(Err(_)) => return Err(thread.gone()),
            Err(_) => {
                return Err(Openni2Error::NoFrame {
                    stream: "depth",
                    waited: limit,
                })
            }
        };
        let cal = o.calibration;
        let frame = DepthFrame {
            acquired_at: c.acquired_at,
            intrinsics: cal.depth.intrinsics,
            distortion: cal.depth.distortion,
            depth: c.depth,
            depth_unit_mm: o.depth_unit_mm,
            confidence: c.confidence,
            color: match (c.rgb, cal.color) {
                (Some(rgb), Some(k)) => Some(ColorImage {
                    intrinsics: k.intrinsics,
                    distortion: k.distortion,
                    rgb,
                }),
                _ => None,
            },
            ir: match (c.ir, o.ir) {
                (Some(mono16), Some(m)) => Some(IrImage {
                    width: m.width,
                    height: m.height,
                    mono16,
                }),
                _ => None,
            },
            depth_to_color: cal.depth_to_color,
        };
        self.last_delivery = Some(c.ready_at.elapsed());
        Ok(frame)
    }

    /// The mode the config asks for (what [`DepthCamera::mode`] says before open).
    fn configured_mode(&self) -> CameraMode {
        CameraMode {
            width: self.common.width,
            height: self.common.height,
            fps: self.cfg.fps,
            format: match self.cfg.depth_unit {
                crate::DepthUnit::Millimetre => DepthFormat::Z16Millimetres,
                crate::DepthUnit::HundredMicrometres => DepthFormat::Z16Scaled,
            },
        }
    }
}

#[async_trait]
impl DepthCamera for Openni2Camera {
    fn info(&self) -> DeviceInfo {
        let (model, serial, firmware) = match &self.opened {
            Some(o) => (
                format!("{} ({})", o.model, o.uri),
                o.serial.clone(),
                Some(o.firmware.clone()),
            ),
            None => (
                format!("OpenNI2 device {} (not open)", self.cfg.device_name()),
                None,
                None,
            ),
        };
        DeviceInfo {
            role: "camera".into(),
            kind: "openni2".into(),
            model,
            serial,
            firmware,
        }
    }

    fn notes(&self) -> Vec<String> {
        self.opened
            .as_ref()
            .map_or_else(Vec::new, |o| o.notes.clone())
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
        match &self.opened {
            Some(o) => o.calibration,
            None => {
                let c = &self.common;
                CameraCalibration {
                    depth: StreamCalibration {
                        intrinsics: Intrinsics::from_fov(c.width, c.height, c.hfov_deg, c.vfov_deg),
                        distortion: Distortion::None,
                    },
                    color: None,
                    depth_to_color: Extrinsics::IDENTITY,
                }
            }
        }
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.open_device()
            .await
            .map_err(|e| DeviceError::from_driver(DEVICE, "opening", e))
    }

    async fn capture(&mut self) -> Result<DepthFrame, DeviceError> {
        self.capture_frame()
            .await
            .map_err(|e| DeviceError::from_driver(DEVICE, "capturing a frame", e))
    }
}
