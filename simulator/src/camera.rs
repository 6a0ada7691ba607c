//! The simulated depth camera: a pinhole depth + confidence + colour camera fixed on the
//! rig at `devices.camera.mount_mm`, looking along +z at the vine (see [`crate::render`]
//! for what it draws and the assumptions behind it).
//!
//! Its error character comes from a [`CameraModel`] (`devices.camera.model`, default
//! `ideal`) under a [`crate::Lighting`] (`devices.camera.lighting`), see
//! [`crate::camera_model`]. A model other than `ideal` brings its sensor's resolution and
//! fields of view: `devices.camera.width`/`height`/`hfov_deg`/`vfov_deg` must then be
//! either left at their defaults (640 × 480, 58.5 × 46.6°, which cannot be told from
//! the same values written out) or equal to the model's; anything else is a config
//! error naming the key.
//!
//! Differences from a real device:
//! - No streaming: each `capture` renders one frame on demand, stamped at the clock's
//!   current time; the clock then advances by one frame period (1/30 s, scaled sleep).
//! - One mode (the configured size, 30 frames/s, 1 mm depth); ideal pinhole intrinsics
//!   from the configured fields of view (`Distortion::None`), colour registered to depth
//!   (identity extrinsics, same resolution).
//! - `ideal`: no missing data, multipath, sunlight or IR shadowing; noise is white. The
//!   other models' simplifications are listed in [`crate::camera_model`].
//! - Failed calls take no simulated time.

use crate::camera_model::{self, CameraModel, SimCameraSettings};
use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::render;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, DepthCamera, DeviceError, DeviceInfo, ErrorKind};
use vinescan_protocol::capture::{
    CameraCalibration, CameraMode, ColorImage, DepthFormat, DepthFrame, Distortion, Extrinsics,
    Intrinsics, IrImage, StreamCalibration,
};
use vinescan_protocol::config::CameraConfig;

/// One frame period at 30 frames/s.
pub const FRAME_PERIOD: Duration = Duration::from_nanos(33_333_333);

const DEVICE: &str = "camera (sim)";

/// The configured size and FOV must be the defaults or the model's (module docs).
fn check_optics(
    cfg: &CameraConfig,
    model: CameraModel,
    o: &camera_model::Optics,
) -> Result<(), SimError> {
    let d = CameraConfig::default();
    let ints = [
        ("width", cfg.width, d.width, o.width),
        ("height", cfg.height, d.height, o.height),
    ];
    for (key, got, default, want) in ints {
        if got != default && got != want {
            return Err(mismatch(key, model, f64::from(got), f64::from(want)));
        }
    }
    let floats = [
        ("hfov_deg", cfg.hfov_deg, d.hfov_deg, o.hfov_deg),
        ("vfov_deg", cfg.vfov_deg, d.vfov_deg, o.vfov_deg),
    ];
    for (key, got, default, want) in floats {
        if got != default && got != want {
            return Err(mismatch(key, model, got, want));
        }
    }
    Ok(())
}

fn mismatch(key: &str, model: CameraModel, got: f64, want: f64) -> SimError {
    SimError::Config {
        key: format!("devices.camera.{key}"),
        reason: format!(
            "{got} differs from the `{}` model's {want}: with devices.camera.model set the \
             sensor's own size and field of view are used; remove the key or set it to {want}",
            model.name()
        ),
    }
}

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
    settings: SimCameraSettings,
}

impl SimCamera {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        cfg: &CameraConfig,
        settings: SimCameraSettings,
        seed: u64,
        faults: FaultInjector,
    ) -> Result<Self, SimError> {
        let position_mm = cfg.mount_mm;
        let intrinsics = match settings.model.optics() {
            None => Intrinsics::from_fov(cfg.width, cfg.height, cfg.hfov_deg, cfg.vfov_deg),
            Some(o) => {
                check_optics(cfg, settings.model, &o)?;
                Intrinsics::from_fov(o.width, o.height, o.hfov_deg, o.vfov_deg)
            }
        };
        Ok(Self {
            world,
            clock,
            intrinsics,
            color: cfg.color,
            position_mm,
            rng: SmallRng::seed_from_u64(seed),
            connected: true,
            faults,
            settings,
        })
    }

    /// The camera model and lighting this camera imitates.
    pub fn settings(&self) -> SimCameraSettings {
        self.settings
    }

    /// Where the camera is in the rig frame, mm.
    pub fn position_mm(&self) -> [f64; 3] {
        self.position_mm
    }

    /// The depth bias added to berries, mm (the model's, [`CameraModel::berry_bias_mm`]).
    pub fn berry_depth_bias_mm(&self) -> f64 {
        self.settings.model.berry_bias_mm()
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
            model: match self.settings.model {
                CameraModel::Ideal => format!(
                    "simulated depth camera {}x{}",
                    self.intrinsics.width, self.intrinsics.height
                ),
                m => format!(
                    "simulated {} depth camera {}x{} ({:?} lighting)",
                    m.name(),
                    self.intrinsics.width,
                    self.intrinsics.height,
                    self.settings.lighting
                ),
            },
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
        self.faults.gate(&mut self.connected).await.map_err(wrap)?;
        let acquired_at = self.clock.now();
        let snapshot = world::lock(&self.world).snapshot(acquired_at);
        let raster = render::raster(&snapshot, &self.intrinsics, self.position_mm);
        let (depth, confidence) =
            camera_model::apply(self.settings, &raster, &self.intrinsics, &mut self.rng);
        let rgb = self.color.then(|| render::shade(&raster));
        let ir = self.settings.ir.then(|| IrImage {
            width: self.intrinsics.width,
            height: self.intrinsics.height,
            mono16: camera_model::infrared(&raster),
        });
        self.clock.advance(FRAME_PERIOD).await;
        Ok(DepthFrame {
            acquired_at,
            intrinsics: self.intrinsics,
            distortion: Distortion::None,
            depth,
            depth_unit_mm: 1.0,
            confidence,
            color: rgb.map(|rgb| ColorImage {
                intrinsics: self.intrinsics,
                distortion: Distortion::None,
                rgb,
            }),
            ir,
            depth_to_color: Extrinsics::IDENTITY,
        })
    }
}
