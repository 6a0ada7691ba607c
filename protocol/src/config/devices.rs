//! `[devices.*]`: which driver runs each instrument (`kind`), the settings the daemon
//! enforces whatever the driver (soft limits, deadlines), and the driver's own keys
//! ([`super::driver`]).

use super::bounds::{self, FloatRange, COORDINATE_MM, DEADLINE_S};
use super::driver::{DriverKind, DriverSettings};
use super::ConfigError;
use crate::capture::Envelope;
use serde::{Deserialize, Serialize};

/// `[devices]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DevicesConfig {
    /// The DAQ (DT9836 on the real rig).
    #[serde(default)]
    pub daq: DaqConfig,
    /// The 2-axis gantry (GRBL on the real rig).
    #[serde(default)]
    pub gantry: GantryConfig,
    /// The depth camera.
    #[serde(default)]
    pub camera: CameraConfig,
    /// The air-temperature sensor.
    #[serde(default)]
    pub env: EnvConfig,
    /// The fan that agitates the foliage in phases with `fan = true`.
    #[serde(default)]
    pub fan: FanConfig,
}

impl DevicesConfig {
    /// Checks every device table.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.daq.validate()?;
        self.gantry.validate()?;
        self.camera.validate()?;
        self.env.validate()?;
        self.fan.validate()
    }
}

fn default_true() -> bool {
    true
}

/// `[devices.daq]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DaqConfig {
    /// Which driver: `"sim"` (default) or a driver this build has.
    #[serde(default)]
    pub kind: DriverKind,
    /// Deadline of one acquisition, s (0.001 to 3600): an acquisition not complete by
    /// then is a timeout fault.
    #[serde(default = "default_daq_timeout_s")]
    pub timeout_s: f64,
    /// Deadline of opening, configuring and loading the waveform, s (0.001 to 3600).
    #[serde(default = "default_setup_timeout_s")]
    pub setup_timeout_s: f64,
    /// Every other key of the table: the settings of the driver `kind` names, parsed
    /// (and unknown keys rejected) by that driver.
    #[serde(flatten)]
    pub driver: DriverSettings,
}

fn default_daq_timeout_s() -> f64 {
    2.0
}
fn default_setup_timeout_s() -> f64 {
    10.0
}

impl Default for DaqConfig {
    fn default() -> Self {
        Self {
            kind: DriverKind::sim(),
            driver: DriverSettings::new(),
            timeout_s: default_daq_timeout_s(),
            setup_timeout_s: default_setup_timeout_s(),
        }
    }
}

impl DaqConfig {
    /// Checks the deadlines.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float("devices.daq.timeout_s", self.timeout_s, DEADLINE_S)?;
        bounds::float(
            "devices.daq.setup_timeout_s",
            self.setup_timeout_s,
            DEADLINE_S,
        )?;
        Ok(())
    }
}

/// Feed rates the daemon accepts, mm/min.
pub const FEED_RATE_MM_MIN: FloatRange = FloatRange::closed(1.0, 20_000.0, "mm/min");
/// Accelerations the simulator accepts, mm/s².
pub const ACCELERATION_MM_S2: FloatRange = FloatRange::closed(1.0, 10_000.0, "mm/s²");

/// `[devices.gantry]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GantryConfig {
    /// Which driver: `"sim"` (default) or a driver this build has.
    #[serde(default)]
    pub kind: DriverKind,
    /// Feed rate for moves between points, mm/min (1 to 20000).
    #[serde(default = "default_feed")]
    pub feed_rate_mm_min: f64,
    /// Acceleration, mm/s² (1 to 10000; the simulator's motion profile, GRBL has its
    /// own `$120`).
    #[serde(default = "default_accel")]
    pub acceleration_mm_s2: f64,
    /// Soft limits the daemon enforces on every move, whatever the controller allows
    /// (each bound within ±10000 mm).
    #[serde(default)]
    pub envelope: Envelope,
    /// Home the gantry before the first move of a scan.
    #[serde(default = "default_true")]
    pub home_before_scan: bool,
    /// Deadline of one move or homing cycle, s (0.001 to 3600).
    #[serde(default = "default_move_timeout_s")]
    pub move_timeout_s: f64,
    /// Deadline of every other gantry call (status, hold, unlock), s (0.001 to 3600).
    #[serde(default = "default_command_timeout_s")]
    pub command_timeout_s: f64,
    /// Every other key of the table: the settings of the driver `kind` names, parsed
    /// (and unknown keys rejected) by that driver.
    #[serde(flatten)]
    pub driver: DriverSettings,
}

fn default_feed() -> f64 {
    3000.0
}
fn default_accel() -> f64 {
    200.0
}
fn default_move_timeout_s() -> f64 {
    120.0
}
fn default_command_timeout_s() -> f64 {
    2.0
}

impl Default for GantryConfig {
    fn default() -> Self {
        Self {
            kind: DriverKind::sim(),
            driver: DriverSettings::new(),
            feed_rate_mm_min: default_feed(),
            acceleration_mm_s2: default_accel(),
            envelope: Envelope::default(),
            home_before_scan: true,
            move_timeout_s: default_move_timeout_s(),
            command_timeout_s: default_command_timeout_s(),
        }
    }
}

impl GantryConfig {
    /// Checks feed, acceleration, deadlines and the envelope.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float(
            "devices.gantry.feed_rate_mm_min",
            self.feed_rate_mm_min,
            FEED_RATE_MM_MIN,
        )?;
        bounds::float(
            "devices.gantry.acceleration_mm_s2",
            self.acceleration_mm_s2,
            ACCELERATION_MM_S2,
        )?;
        bounds::float(
            "devices.gantry.move_timeout_s",
            self.move_timeout_s,
            DEADLINE_S,
        )?;
        bounds::float(
            "devices.gantry.command_timeout_s",
            self.command_timeout_s,
            DEADLINE_S,
        )?;
        let e = &self.envelope;
        for (key, v) in [
            ("x_min_mm", e.x_min_mm),
            ("x_max_mm", e.x_max_mm),
            ("y_min_mm", e.y_min_mm),
            ("y_max_mm", e.y_max_mm),
        ] {
            bounds::float(&format!("devices.gantry.envelope.{key}"), v, COORDINATE_MM)?;
        }
        for (axis, lo, hi) in [("x", e.x_min_mm, e.x_max_mm), ("y", e.y_min_mm, e.y_max_mm)] {
            if lo >= hi {
                return Err(ConfigError::new(
                    "devices.gantry.envelope",
                    format!("{axis}_min_mm ({lo}) must be below {axis}_max_mm ({hi})"),
                ));
            }
        }
        Ok(())
    }
}

/// Largest image side the daemon accepts, px.
pub const MAX_IMAGE_SIDE_PX: u32 = 4096;
/// Fields of view the daemon accepts, degrees.
pub const FIELD_OF_VIEW_DEG: FloatRange = FloatRange::closed(1.0, 179.0, "°");

/// `[devices.camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    /// Which driver: `"sim"` (default), `"none"` (no camera: scans take no depth frames,
    /// `scan.depth_frames_per_point` must be 0) or a driver this build has.
    #[serde(default)]
    pub kind: DriverKind,
    /// Depth image width, px (1 to 4096).
    #[serde(default = "default_width")]
    pub width: u32,
    /// Depth image height, px (1 to 4096).
    #[serde(default = "default_height")]
    pub height: u32,
    /// Horizontal field of view, degrees (1 to 179; Kinect V1: 58.5).
    #[serde(default = "default_hfov")]
    pub hfov_deg: f64,
    /// Vertical field of view, degrees (1 to 179; Kinect V1: 46.6).
    #[serde(default = "default_vfov")]
    pub vfov_deg: f64,
    /// Capture colour alongside depth.
    #[serde(default = "default_true")]
    pub color: bool,
    /// Deadline of one capture, s (0.001 to 3600).
    #[serde(default = "default_device_timeout_s")]
    pub timeout_s: f64,
    /// Where the depth camera's optical centre sits in the rig frame, mm (each ±10000;
    /// the array at the origin, x right, y up, z towards the vine). It looks along +z.
    /// Recorded as the static transform `rig` → `depth_camera`.
    #[serde(default = "default_mount")]
    pub mount_mm: [f64; 3],
    /// Every other key of the table: the settings of the driver `kind` names, parsed
    /// (and unknown keys rejected) by that driver.
    #[serde(flatten)]
    pub driver: DriverSettings,
}

fn default_mount() -> [f64; 3] {
    [0.0, 150.0, 0.0]
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_hfov() -> f64 {
    58.5
}
fn default_vfov() -> f64 {
    46.6
}
fn default_device_timeout_s() -> f64 {
    2.0
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            kind: DriverKind::sim(),
            driver: DriverSettings::new(),
            width: default_width(),
            height: default_height(),
            hfov_deg: default_hfov(),
            vfov_deg: default_vfov(),
            color: true,
            timeout_s: default_device_timeout_s(),
            mount_mm: default_mount(),
        }
    }
}

impl CameraConfig {
    /// Checks the image size, fields of view and deadline.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int("devices.camera.width", self.width, 1, MAX_IMAGE_SIDE_PX)?;
        bounds::int("devices.camera.height", self.height, 1, MAX_IMAGE_SIDE_PX)?;
        bounds::float("devices.camera.hfov_deg", self.hfov_deg, FIELD_OF_VIEW_DEG)?;
        bounds::float("devices.camera.vfov_deg", self.vfov_deg, FIELD_OF_VIEW_DEG)?;
        bounds::float("devices.camera.timeout_s", self.timeout_s, DEADLINE_S)?;
        for (i, v) in self.mount_mm.iter().enumerate() {
            bounds::float(&format!("devices.camera.mount_mm[{i}]"), *v, COORDINATE_MM)?;
        }
        Ok(())
    }
}

/// `[devices.env]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// Which driver: `"sim"` (default) or a driver this build has.
    #[serde(default)]
    pub kind: DriverKind,
    /// Deadline of one reading, s (0.001 to 3600).
    #[serde(default = "default_device_timeout_s")]
    pub timeout_s: f64,
    /// The air temperature to use when a reading fails, °C (−40 to 60). Unset (the
    /// default): a failed reading is a fault like any other, and the scan suspends. Set:
    /// the point is recorded with this temperature instead, a warning says so, and the
    /// recording's `/env` message names it as the source.
    #[serde(default)]
    pub fallback_temperature_c: Option<f64>,
    /// Every other key of the table: the settings of the driver `kind` names, parsed
    /// (and unknown keys rejected) by that driver.
    #[serde(flatten)]
    pub driver: DriverSettings,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            kind: DriverKind::sim(),
            driver: DriverSettings::new(),
            timeout_s: default_device_timeout_s(),
            fallback_temperature_c: None,
        }
    }
}

/// Air temperatures accepted as a fallback, °C.
pub const FALLBACK_TEMPERATURE_C: bounds::FloatRange =
    bounds::FloatRange::closed(-40.0, 60.0, "°C");

impl EnvConfig {
    /// Checks the deadline and the fallback temperature.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float("devices.env.timeout_s", self.timeout_s, DEADLINE_S)?;
        bounds::optional_float(
            "devices.env.fallback_temperature_c",
            self.fallback_temperature_c,
            FALLBACK_TEMPERATURE_C,
        )?;
        Ok(())
    }
}

/// `[devices.fan]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FanConfig {
    /// Which driver: `"sim"` (default), `"none"` (no fan: every phase must have
    /// `fan = false`) or a driver this build has.
    #[serde(default)]
    pub kind: DriverKind,
    /// Deadline of switching the fan (until the airflow is established), s (0.001 to
    /// 3600).
    #[serde(default = "default_fan_timeout_s")]
    pub timeout_s: f64,
    /// Every other key of the table: the settings of the driver `kind` names, parsed
    /// (and unknown keys rejected) by that driver.
    #[serde(flatten)]
    pub driver: DriverSettings,
}

fn default_fan_timeout_s() -> f64 {
    10.0
}

impl Default for FanConfig {
    fn default() -> Self {
        Self {
            kind: DriverKind::sim(),
            driver: DriverSettings::new(),
            timeout_s: default_fan_timeout_s(),
        }
    }
}

impl FanConfig {
    /// Checks the deadline.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float("devices.fan.timeout_s", self.timeout_s, DEADLINE_S)?;
        Ok(())
    }
}
