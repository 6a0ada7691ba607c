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

/// Lens distortion of a camera (OpenCV's conventions, as Foxglove's `CameraCalibration`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Distortion {
    /// An ideal pinhole: no distortion.
    None,
    /// Brown–Conrady ("plumb_bob"): radial `k1, k2, k3`, tangential `p1, p2`.
    BrownConrady {
        /// Radial coefficient k1.
        k1: f64,
        /// Radial coefficient k2.
        k2: f64,
        /// Tangential coefficient p1.
        p1: f64,
        /// Tangential coefficient p2.
        p2: f64,
        /// Radial coefficient k3.
        k3: f64,
    },
}

impl Distortion {
    /// The model name and coefficients as Foxglove's `CameraCalibration` writes them
    /// (`plumb_bob`, `[k1, k2, p1, p2, k3]`; an ideal pinhole is `plumb_bob` with zeros).
    pub fn to_plumb_bob(self) -> [f64; 5] {
        match self {
            Distortion::None => [0.0; 5],
            Distortion::BrownConrady { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
        }
    }
}

/// What a camera stream is calibrated as.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StreamCalibration {
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Lens distortion.
    pub distortion: Distortion,
}

/// A depth camera's calibration: its depth stream, its colour stream if it has one, and
/// the rigid transform between them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// The depth stream.
    pub depth: StreamCalibration,
    /// The colour stream, when the camera has one.
    pub color: Option<StreamCalibration>,
    /// Depth optical frame to colour optical frame.
    pub depth_to_color: Extrinsics,
}

/// Pixel layouts of a depth stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DepthFormat {
    /// 16-bit depth in millimetres (OpenNI `DEPTH_1_MM`, V4L2 `Z16` at 1 mm).
    Z16Millimetres,
    /// 16-bit depth in another unit, given by the frame's `depth_unit_mm`.
    Z16Scaled,
}

/// A video mode a depth camera can stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraMode {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// Depth pixel layout.
    pub format: DepthFormat,
}

impl std::fmt::Display for CameraMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{} at {} fps ({:?})",
            self.width, self.height, self.fps, self.format
        )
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
    /// The rotation as a unit quaternion `[x, y, z, w]` (Shepperd's method, stable for
    /// every rotation).
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.rotation;
        let (m00, m01, m02, m10, m11, m12, m20, m21, m22) =
            (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
        let trace = m00 + m11 + m22;
        let q = if trace > 0.0 {
            let s = (trace + 1.0).sqrt() * 2.0;
            [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
        } else if m00 > m11 && m00 > m22 {
            let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
            [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
        } else if m11 > m22 {
            let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
            [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
        } else {
            let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
            [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
        };
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if n > 0.0 && n.is_finite() {
            q.map(|v| v / n)
        } else {
            [0.0, 0.0, 0.0, 1.0]
        }
    }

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
    /// Lens distortion of the colour camera.
    pub distortion: Distortion,
    /// Row-major RGB triplets, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
}

/// A 16-bit infrared image from the depth sensor's own IR camera (OpenNI2 `GRAY16`,
/// V4L2 `Y16`; an 8-bit sensor's values are widened by × 257 so that full scale stays
/// full scale). It is recorded in the depth camera's frame (`depth_camera`): on the
/// structured-light and ToF cameras the IR image is what the depth was computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct IrImage {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major intensities, `width * height` values.
    pub mono16: Vec<u16>,
}

/// One depth camera capture: depth in millimetres, per-pixel confidence, optional colour
/// and infrared.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Acquisition time on the scan clock.
    pub acquired_at: Timestamp,
    /// Intrinsics of the depth camera.
    pub intrinsics: Intrinsics,
    /// Lens distortion of the depth camera.
    pub distortion: Distortion,
    /// Row-major depth, `depth_unit_mm` per count; 0 = no measurement.
    pub depth: Vec<u16>,
    /// Millimetres per depth count.
    pub depth_unit_mm: f64,
    /// Row-major confidence, 0 (none) to 255 (full).
    pub confidence: Vec<u8>,
    /// Colour image, when the camera has one.
    pub color: Option<ColorImage>,
    /// Infrared image, when the camera has one and it is enabled.
    pub ir: Option<IrImage>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_matrices_become_unit_quaternions() {
        assert_eq!(Extrinsics::IDENTITY.quaternion(), [0.0, 0.0, 0.0, 1.0]);
        // 180° about x.
        let flip = Extrinsics {
            rotation: [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
            translation_mm: [0.0; 3],
        };
        let q = flip.quaternion();
        assert!(
            (q[0].abs() - 1.0).abs() < 1e-12 && q[3].abs() < 1e-12,
            "{q:?}"
        );
        // 90° about z: x → y.
        let rz = Extrinsics {
            rotation: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            translation_mm: [0.0; 3],
        };
        let q = rz.quaternion();
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
            "{q:?}"
        );
    }
}
