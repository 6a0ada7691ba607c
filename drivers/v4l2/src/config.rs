//! `[devices.camera]` keys of the V4L2 driver (`kind = "v4l2"`): the table minus the
//! common keys the daemon reads itself (`kind`, `width`, `height`, `hfov_deg`,
//! `vfov_deg`, `color`, `timeout_s`, `mount_mm`; see [`CameraGeometry`]).
//!
//! ```toml
//! [devices.camera]
//! kind = "v4l2"
//! width = 848              # common keys: the mode asked of the device
//! height = 480
//! hfov_deg = 65.0          # used for the intrinsics unless fx, fy, cx, cy are given
//! vfov_deg = 40.0
//! color = false            # the v4l2 driver streams no colour
//! path = "/dev/video0"     # the depth node (Z16)
//! ir_path = "/dev/video2"  # optional: the IR node (Y8 or Y16)
//! fps = 30
//! format = "Z16"
//! depth_unit_mm = 1.0      # RealSense D4xx: 1 mm; L515: 0.25 mm
//! open_timeout_s = 5.0
//! frame_timeout_s = 1.0
//! [devices.camera.controls]
//! exposure = 8500          # well-known key, or the device's own control name
//! laser_power = 150
//! ```

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;
use vinescan_protocol::capture::{DepthFormat, Intrinsics};
use vinescan_protocol::config::bounds::{self, FloatRange};
use vinescan_protocol::config::{CameraConfig, ConfigError};

/// Prefix of every key in messages.
pub const KEY: &str = "devices.camera";

/// Frame rates, frames per second.
pub const FPS: (u32, u32) = (1, 300);
/// Millimetres per depth count.
pub const DEPTH_UNIT_MM: FloatRange = FloatRange::above(0.0, 100.0, "mm");
/// Deadline of opening a node and starting its stream, s.
pub const OPEN_TIMEOUT_S: FloatRange = FloatRange::closed(0.1, 60.0, "s");
/// Deadline of one frame (from asking to the buffer's arrival), s.
pub const FRAME_TIMEOUT_S: FloatRange = FloatRange::closed(0.01, 10.0, "s");
/// Focal lengths, px.
pub const FOCAL_PX: FloatRange = FloatRange::above(0.0, 100_000.0, "px");
/// Names of the depth pixel formats this driver decodes (16-bit little-endian depth).
pub const DEPTH_FORMATS: [&str; 2] = ["Z16", "Y16"];
/// Controls: the longest accepted name.
pub const CONTROL_NAME_MAX: usize = 64;

/// The V4L2 driver's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct V4l2Config {
    /// The depth node (default `/dev/video0`). RealSense cameras expose several nodes:
    /// `v4l2-ctl --list-formats -d /dev/videoN` shows which one offers `Z16`; a udev
    /// symlink (`/dev/v4l/by-id/…`) survives re-plugging.
    #[serde(default = "default_path")]
    pub path: PathBuf,
    /// The IR node (offering `Y8` or `Y16` at the depth's width and height), if IR
    /// images are wanted.
    #[serde(default)]
    pub ir_path: Option<PathBuf>,
    /// Frames per second asked of the device (1 to 300; default 30). The device must
    /// list this rate for the mode.
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Depth pixel format, as V4L2 names it: `Z16` (default) or `Y16` (both 16-bit
    /// little-endian depth counts).
    #[serde(default = "default_format")]
    pub format: String,
    /// Millimetres per depth count (0 excluded to 100; default 1): RealSense D4xx 1.0,
    /// L515 0.25. V4L2 does not carry it, so it must match the device's setting.
    #[serde(default = "default_depth_unit_mm")]
    pub depth_unit_mm: f64,
    /// Controls set at open, by name: `exposure` and `laser_power` (well-known keys,
    /// matched to the device's `Exposure (Absolute)`, `Exposure Time, Absolute`,
    /// `Laser Power`) or any control name as the device reports it (`v4l2-ctl -L`),
    /// compared without case and punctuation (`white_balance_automatic` matches
    /// `White Balance, Automatic`). Values must lie in the control's range.
    #[serde(default)]
    pub controls: BTreeMap<String, i64>,
    /// Focal length along x, px. V4L2 carries no intrinsics: give all four of `fx`,
    /// `fy`, `cx`, `cy` (from the maker's calibration) or none, and the driver takes an
    /// ideal pinhole from the common `hfov_deg`/`vfov_deg`.
    #[serde(default)]
    pub fx: Option<f64>,
    /// Focal length along y, px.
    #[serde(default)]
    pub fy: Option<f64>,
    /// Principal point x, px (0 to width).
    #[serde(default)]
    pub cx: Option<f64>,
    /// Principal point y, px (0 to height).
    #[serde(default)]
    pub cy: Option<f64>,
    /// Deadline of opening each node, setting its controls and starting its stream, s
    /// (0.1 to 60; default 5). The daemon also bounds the whole `open` by the common
    /// `timeout_s`, so the shorter of the two ends a hung open.
    #[serde(default = "default_open_timeout_s")]
    pub open_timeout_s: f64,
    /// Deadline of one frame's arrival, s (0.01 to 10; default 1). A capture usually
    /// takes one or two frame periods (it drops the frame under exposure at the call)
    /// and looks at most at four frames, so with a common `timeout_s` below four times
    /// this, the daemon's deadline is the one that ends a stalled capture.
    #[serde(default = "default_frame_timeout_s")]
    pub frame_timeout_s: f64,
}

fn default_path() -> PathBuf {
    PathBuf::from("/dev/video0")
}
fn default_fps() -> u32 {
    30
}
fn default_format() -> String {
    "Z16".into()
}
fn default_depth_unit_mm() -> f64 {
    1.0
}
fn default_open_timeout_s() -> f64 {
    5.0
}
fn default_frame_timeout_s() -> f64 {
    1.0
}

impl Default for V4l2Config {
    fn default() -> Self {
        Self {
            path: default_path(),
            ir_path: None,
            fps: default_fps(),
            format: default_format(),
            depth_unit_mm: default_depth_unit_mm(),
            controls: BTreeMap::new(),
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            open_timeout_s: default_open_timeout_s(),
            frame_timeout_s: default_frame_timeout_s(),
        }
    }
}

/// The common `[devices.camera]` keys the driver needs: the mode's size and the fields
/// of view (for the intrinsics when none are given).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraGeometry {
    /// Depth width, px.
    pub width: u32,
    /// Depth height, px.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Vertical field of view, degrees.
    pub vfov_deg: f64,
}

impl CameraGeometry {
    /// The geometry of a (validated) `[devices.camera]` table.
    pub fn from_config(c: &CameraConfig) -> Self {
        Self {
            width: c.width,
            height: c.height,
            hfov_deg: c.hfov_deg,
            vfov_deg: c.vfov_deg,
        }
    }
}

impl V4l2Config {
    /// Checks every value, naming the key (`devices.camera.fps`, …). `geometry` bounds
    /// the principal point.
    pub fn validate(&self, geometry: &CameraGeometry) -> Result<(), ConfigError> {
        for (k, p) in [
            ("path", Some(&self.path)),
            ("ir_path", self.ir_path.as_ref()),
        ] {
            if p.is_some_and(|p| p.as_os_str().is_empty()) {
                return Err(ConfigError::new(
                    format!("{KEY}.{k}"),
                    "must name a device node, e.g. /dev/video0",
                ));
            }
        }
        if self.ir_path.as_ref() == Some(&self.path) {
            return Err(ConfigError::new(
                format!("{KEY}.ir_path"),
                "must be another node than `path` (the depth node)",
            ));
        }
        bounds::int(&format!("{KEY}.fps"), self.fps, FPS.0, FPS.1)?;
        if !DEPTH_FORMATS.contains(&self.format.as_str()) {
            return Err(ConfigError::new(
                format!("{KEY}.format"),
                format!(
                    "must be one of {} (16-bit depth), got {:?}",
                    DEPTH_FORMATS.join(", "),
                    self.format
                ),
            ));
        }
        bounds::float(
            &format!("{KEY}.depth_unit_mm"),
            self.depth_unit_mm,
            DEPTH_UNIT_MM,
        )?;
        for (name, value) in &self.controls {
            let key = format!("{KEY}.controls.{name}");
            if crate::controls::normalise(name).is_empty() || name.len() > CONTROL_NAME_MAX {
                return Err(ConfigError::new(
                    key,
                    format!(
                        "must be a control name (letters or digits, at most {CONTROL_NAME_MAX} \
                         characters)"
                    ),
                ));
            }
            bounds::int(&key, *value, i64::from(i32::MIN), i64::from(i32::MAX))?;
        }
        self.validate_intrinsics(geometry)?;
        bounds::float(
            &format!("{KEY}.open_timeout_s"),
            self.open_timeout_s,
            OPEN_TIMEOUT_S,
        )?;
        bounds::float(
            &format!("{KEY}.frame_timeout_s"),
            self.frame_timeout_s,
            FRAME_TIMEOUT_S,
        )?;
        Ok(())
    }

    fn validate_intrinsics(&self, g: &CameraGeometry) -> Result<(), ConfigError> {
        let given = [self.fx, self.fy, self.cx, self.cy];
        let n = given.iter().filter(|v| v.is_some()).count();
        if n != 0 && n != 4 {
            let missing: Vec<&str> = ["fx", "fy", "cx", "cy"]
                .into_iter()
                .zip(given)
                .filter(|(_, v)| v.is_none())
                .map(|(k, _)| k)
                .collect();
            return Err(ConfigError::new(
                format!("{KEY}.{}", missing.first().copied().unwrap_or("fx")),
                format!(
                    "give all of fx, fy, cx, cy or none (then the intrinsics come from \
                     hfov_deg and vfov_deg); missing {}",
                    missing.join(", ")
                ),
            ));
        }
        if let Some(fx) = self.fx {
            bounds::float(&format!("{KEY}.fx"), fx, FOCAL_PX)?;
        }
        if let Some(fy) = self.fy {
            bounds::float(&format!("{KEY}.fy"), fy, FOCAL_PX)?;
        }
        if let Some(cx) = self.cx {
            let r = FloatRange::closed(0.0, f64::from(g.width), "px");
            bounds::float(&format!("{KEY}.cx"), cx, r)?;
        }
        if let Some(cy) = self.cy {
            let r = FloatRange::closed(0.0, f64::from(g.height), "px");
            bounds::float(&format!("{KEY}.cy"), cy, r)?;
        }
        Ok(())
    }

    /// The depth intrinsics: the configured ones, or an ideal pinhole from the fields of
    /// view (principal point at the centre).
    pub fn intrinsics(&self, g: &CameraGeometry) -> Intrinsics {
        match (self.fx, self.fy, self.cx, self.cy) {
            (Some(fx), Some(fy), Some(cx), Some(cy)) => Intrinsics {
                width: g.width,
                height: g.height,
                fx,
                fy,
                cx,
                cy,
            },
            _ => Intrinsics::from_fov(g.width, g.height, g.hfov_deg, g.vfov_deg),
        }
    }

    /// How the modes name the depth layout: millimetres when `depth_unit_mm` is 1.
    pub fn depth_format(&self) -> DepthFormat {
        if self.depth_unit_mm == 1.0 {
            DepthFormat::Z16Millimetres
        } else {
            DepthFormat::Z16Scaled
        }
    }

    /// `open_timeout_s` as a duration.
    pub fn open_timeout(&self) -> Duration {
        secs(self.open_timeout_s)
    }

    /// `frame_timeout_s` as a duration.
    pub fn frame_timeout(&self) -> Duration {
        secs(self.frame_timeout_s)
    }
}

/// A duration from validated seconds (never panics: out of range becomes 1 s).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(1))
}

#[cfg(test)]
#[path = "config_tests.rs"]
mod tests;
