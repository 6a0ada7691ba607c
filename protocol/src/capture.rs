//! Domain types that devices produce: positions, envelopes, acoustic and depth frames,
//! environment readings. Devices fill them; the engine adds scan context and records them.

use crate::time::Timestamp;
use serde::{Deserialize, Serialize};

/// Gantry carriage position in the rig frame, millimetres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Position {
    /// Horizontal axis, mm.
    pub x_mm: f64,
    /// Vertical axis, mm.
    pub y_mm: f64,
}

impl Position {
    /// A position from its coordinates in millimetres.
    pub const fn new(x_mm: f64, y_mm: f64) -> Self {
        Self { x_mm, y_mm }
    }

    /// Euclidean distance to `other`, mm.
    pub fn distance_to(&self, other: &Position) -> f64 {
        (self.x_mm - other.x_mm).hypot(self.y_mm - other.y_mm)
    }
}

impl std::fmt::Display for Position {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "(x {:.3} mm, y {:.3} mm)", self.x_mm, self.y_mm)
    }
}

/// The gantry's work envelope (soft limits), millimetres, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Envelope {
    /// Lowest reachable x, mm.
    pub x_min_mm: f64,
    /// Highest reachable x, mm.
    pub x_max_mm: f64,
    /// Lowest reachable y, mm.
    pub y_min_mm: f64,
    /// Highest reachable y, mm.
    pub y_max_mm: f64,
}

impl Default for Envelope {
    /// The thesis's gantry: 1.4 × 1.4 m of travel (ch. 3 §2.1).
    fn default() -> Self {
        Self {
            x_min_mm: 0.0,
            x_max_mm: 1400.0,
            y_min_mm: 0.0,
            y_max_mm: 1400.0,
        }
    }
}

impl Envelope {
    /// Whether `p` lies inside the envelope (boundaries included).
    pub fn contains(&self, p: &Position) -> bool {
        p.x_mm >= self.x_min_mm
            && p.x_mm <= self.x_max_mm
            && p.y_mm >= self.y_min_mm
            && p.y_mm <= self.y_max_mm
    }
}

/// One synchronous acquisition of the DAQ: every ADC channel, sample 0 aligned with the
/// first transmitted DAC sample.
#[derive(Debug, Clone, PartialEq)]
pub struct AcousticFrame {
    /// Time of ADC sample 0 (= first DAC sample) on the scan clock.
    pub acquired_at: Timestamp,
    /// ADC sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Number of ADC channels.
    pub channel_count: usize,
    /// Samples per channel.
    pub samples_per_channel: usize,
    /// Volts per ADC count.
    pub volts_per_count: f64,
    /// Samples, channel-major: channel `c` sample `n` at `c * samples_per_channel + n`.
    pub samples: Vec<i16>,
}

impl AcousticFrame {
    /// The samples of channel `c`, or `None` past the last channel.
    pub fn channel(&self, c: usize) -> Option<&[i16]> {
        let start = c.checked_mul(self.samples_per_channel)?;
        self.samples.get(start..start + self.samples_per_channel)
    }
}

/// Pinhole intrinsics of a camera, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics of an ideal pinhole camera with the given resolution and full fields of
    /// view in degrees, principal point at the image centre.
    pub fn from_fov(width: u32, height: u32, hfov_deg: f64, vfov_deg: f64) -> Self {
        let fx = f64::from(width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        let fy = f64::from(height) / 2.0 / (vfov_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
        }
    }
}

/// Rigid transform from one camera's optical frame to another's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// Row-major 3 × 3 rotation.
    pub rotation: [f64; 9],
    /// Translation, mm.
    pub translation_mm: [f64; 3],
}

impl Extrinsics {
    /// The identity transform.
    pub const IDENTITY: Extrinsics = Extrinsics {
        rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        translation_mm: [0.0; 3],
    };
}

/// An RGB8 colour image.
#[derive(Debug, Clone, PartialEq)]
pub struct ColorImage {
    /// Intrinsics of the colour camera.
    pub intrinsics: Intrinsics,
    /// Row-major RGB triplets, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
}

/// One depth camera capture: depth in millimetres, per-pixel confidence, optional colour.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Acquisition time on the scan clock.
    pub acquired_at: Timestamp,
    /// Intrinsics of the depth camera.
    pub intrinsics: Intrinsics,
    /// Row-major depth, `depth_unit_mm` per count; 0 = no measurement.
    pub depth: Vec<u16>,
    /// Millimetres per depth count.
    pub depth_unit_mm: f64,
    /// Row-major confidence, 0 (none) to 255 (full).
    pub confidence: Vec<u8>,
    /// Colour image, when the camera has one.
    pub color: Option<ColorImage>,
    /// Depth optical frame to colour optical frame.
    pub depth_to_color: Extrinsics,
}

/// One reading of the environment sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvReading {
    /// Acquisition time on the scan clock.
    pub acquired_at: Timestamp,
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, percent, if the sensor measures it.
    pub relative_humidity_pct: Option<f64>,
}

/// What a device says about itself, recorded as MCAP metadata.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// Role of the device in the rig (`daq`, `gantry`, `camera`, `env`, `fan`).
    pub role: String,
    /// Driver kind from the config (`sim`, ...).
    pub kind: String,
    /// Model name.
    pub model: String,
    /// Serial number or other unique identity, if known.
    pub serial: Option<String>,
    /// Firmware or library version, if known.
    pub firmware: Option<String>,
}
