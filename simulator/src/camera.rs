//! The simulated depth camera: a pinhole depth + confidence + colour camera fixed on the
//! rig at `devices.camera.mount_mm`, looking along +z at the vine (see [`crate::render`]
//! for what it draws and the assumptions behind it).
//!
//! Differences from a real device:
//! - No streaming: each `capture` renders one frame on demand, stamped at the clock's
//!   current time; the clock then advances by one frame period (1/30 s, scaled sleep).
//! - One mode (the configured size, 30 frames/s, 1 mm depth); ideal pinhole intrinsics
//!   from the configured fields of view (`Distortion::None`), colour registered to depth
//!   (identity extrinsics, same resolution).
//! - No missing-data patterns, multipath, sunlight or IR shadowing; noise is white.
//! - Failed calls take no simulated time.

use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::render::{self, BERRY_DEPTH_BIAS_MM};
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, DepthCamera, DeviceError, DeviceInfo, DriverError, ErrorKind};
use vinescan_protocol::capture::{
    CameraCalibration, CameraMode, ColorImage, DepthFormat, DepthFrame, Distortion, Extrinsics,
    Intrinsics, StreamCalibration,
};
use vinescan_protocol::config::CameraConfig;

/// One frame period at 30 frames/s.
pub const FRAME_PERIOD: Duration = Duration::from_nanos(33_333_333);

const DEVICE: &str = "camera (sim)";

/// A simulated depth camera looking at the rig's world.
#[derive(Debug)]
pub struct SimCamera {
    world: SharedWorld,
    clock: Arc<SimClock>,
    intrinsics: Intrinsics,
    color: bool,
    position_mm: [f64; 3],
    rng: SmallRng,
    connected: bool,
    faults: FaultInjector,
}

impl SimCamera {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        cfg: &CameraConfig,
        seed: u64,
        faults: FaultInjector,
    ) -> Self {
        let position_mm = cfg.mount_mm;
        Self {
            world,
            clock,
            intrinsics: Intrinsics::from_fov(cfg.width, cfg.height, cfg.hfov_deg, cfg.vfov_deg),
            color: cfg.color,
            position_mm,
            rng: SmallRng::seed_from_u64(seed),
            connected: true,
            faults,
        }
    }

    /// Where the camera is in the rig frame, mm.
    pub fn position_mm(&self) -> [f64; 3] {
        self.position_mm
    }

    /// The depth bias added to berries, mm.
    pub fn berry_depth_bias_mm(&self) -> f64 {
        BERRY_DEPTH_BIAS_MM
    }

    /// Makes the next [`DepthCamera::capture`] fail with `kind` (once).
    pub fn sim_fail_next(&mut self, kind: ErrorKind) {
        self.faults.fail_next(kind);
    }

    /// Captures attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_captures(&self) -> u64 {
        self.faults.calls()
    }

    /// The world this camera looks at.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }
}

#[async_trait]
impl DepthCamera for SimCamera {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "camera".into(),
            kind: "sim".into(),
            model: format!(
                "simulated depth camera {}x{}",
                self.intrinsics.width, self.intrinsics.height
            ),
            serial: Some("SIM-CAMERA-1".into()),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.connected = true;
        Ok(())
    }

    fn modes(&self) -> Vec<CameraMode> {
        vec![self.mode()]
    }

    fn mode(&self) -> CameraMode {
        CameraMode {
            width: self.intrinsics.width,
            height: self.intrinsics.height,
            fps: 30,
            format: DepthFormat::Z16Millimetres,
        }
    }

    fn calibration(&self) -> CameraCalibration {
        let ideal = StreamCalibration {
            intrinsics: self.intrinsics,
            distortion: Distortion::None,
        };
        CameraCalibration {
            depth: ideal,
            color: self.color.then_some(ideal),
            depth_to_color: Extrinsics::IDENTITY,
        }
    }

    async fn capture(&mut self) -> Result<DepthFrame, DeviceError> {
        let wrap = |e: SimError| DeviceError::from_driver(DEVICE, "capturing depth frame", e);
        if !self.connected {
            return Err(wrap(SimError::Disconnected));
        }
        if let Err(e) = self.faults.check() {
            self.connected = e.kind() != ErrorKind::Disconnected;
            return Err(wrap(e));
        }
        let acquired_at = self.clock.now();
        let snapshot = world::lock(&self.world).snapshot(acquired_at);
        let r = render::render(
            &snapshot,
            &self.intrinsics,
            self.position_mm,
            self.color,
            &mut self.rng,
        );
        self.clock.advance(FRAME_PERIOD).await;
        Ok(DepthFrame {
            acquired_at,
            intrinsics: self.intrinsics,
            distortion: Distortion::None,
            depth: r.depth,
            depth_unit_mm: 1.0,
            confidence: r.confidence,
            color: r.rgb.map(|rgb| ColorImage {
                intrinsics: self.intrinsics,
                distortion: Distortion::None,
                rgb,
            }),
            depth_to_color: Extrinsics::IDENTITY,
        })
    }
}
