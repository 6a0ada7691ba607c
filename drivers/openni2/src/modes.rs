//! Video modes: the driver's own copy of OpenNI2's (so choosing one is testable
//! without a device), and choosing the one the config asks for.

use crate::config::DepthUnit;
use crate::error::Openni2Error;
use vinescan_protocol::capture::{CameraMode, DepthFormat};

/// OpenNI2's pixel formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelKind {
    /// Depth, 1 mm per count.
    Depth1Mm,
    /// Depth, 100 µm per count.
    Depth100Um,
    /// Raw disparity (`SHIFT_9_2`, `SHIFT_9_3`): not depth, never chosen.
    Shift,
    /// 8-bit RGB triplets.
    Rgb888,
    /// YUV 4:2:2 (`YUV422`, `YUYV`): never chosen.
    Yuv,
    /// 8-bit grey.
    Gray8,
    /// 16-bit grey.
    Gray16,
    /// JPEG: never chosen.
    Jpeg,
}

impl PixelKind {
    fn name(self) -> &'static str {
        match self {
            PixelKind::Depth1Mm => "1mm",
            PixelKind::Depth100Um => "100um",
            PixelKind::Shift => "shift",
            PixelKind::Rgb888 => "rgb888",
            PixelKind::Yuv => "yuv422",
            PixelKind::Gray8 => "gray8",
            PixelKind::Gray16 => "gray16",
            PixelKind::Jpeg => "jpeg",
        }
    }
}

/// One video mode of one sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorMode {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// Pixel format.
    pub pixel: PixelKind,
}

impl std::fmt::Display for SensorMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{} at {} fps in {}",
            self.width,
            self.height,
            self.fps,
            self.pixel.name()
        )
    }
}

impl SensorMode {
    /// The mode as the daemon lists camera modes, if it is a depth mode.
    pub fn camera_mode(&self) -> Option<CameraMode> {
        let format = match self.pixel {
            PixelKind::Depth1Mm => DepthFormat::Z16Millimetres,
            PixelKind::Depth100Um => DepthFormat::Z16Scaled,
            _ => return None,
        };
        Some(CameraMode {
            width: self.width,
            height: self.height,
            fps: self.fps,
            format,
        })
    }
}

/// Every mode in words, for messages (`none` for none).
pub fn list(modes: &[SensorMode]) -> String {
    if modes.is_empty() {
        return "no modes".to_owned();
    }
    modes
        .iter()
        .map(|m| m.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The depth pixel format of a unit.
pub fn depth_pixel(unit: DepthUnit) -> PixelKind {
    match unit {
        DepthUnit::Millimetre => PixelKind::Depth1Mm,
        DepthUnit::HundredMicrometres => PixelKind::Depth100Um,
    }
}

/// The mode among `modes` that is exactly `want`, or an error listing them.
pub fn choose(
    sensor: &'static str,
    keys: &'static str,
    modes: &[SensorMode],
    want: SensorMode,
) -> Result<SensorMode, Openni2Error> {
    modes
        .iter()
        .copied()
        .find(|m| *m == want)
        .ok_or_else(|| Openni2Error::NoSuchMode {
            sensor,
            wanted: want.to_string(),
            keys,
            available: list(modes),
        })
}

/// The infrared mode at `width` × `height` and `fps`: 16-bit grey if the sensor has
/// it, else 8-bit.
pub fn choose_ir(
    modes: &[SensorMode],
    width: u32,
    height: u32,
    fps: u32,
) -> Result<SensorMode, Openni2Error> {
    let at = |pixel| SensorMode {
        width,
        height,
        fps,
        pixel,
    };
    choose(IR, IR_KEYS, modes, at(PixelKind::Gray16))
        .or_else(|_| choose(IR, IR_KEYS, modes, at(PixelKind::Gray8)))
        .map_err(|_| Openni2Error::NoSuchMode {
            sensor: IR,
            wanted: format!("{width}x{height} at {fps} fps in gray16 or gray8"),
            keys: IR_KEYS,
            available: list(modes),
        })
}

const IR: &str = "infrared";
const IR_KEYS: &str = "the depth mode's devices.camera.width/height/fps";

#[cfg(test)]
mod tests {
    use super::*;

    fn m(width: u32, height: u32, fps: u32, pixel: PixelKind) -> SensorMode {
        SensorMode {
            width,
            height,
            fps,
            pixel,
        }
    }

    #[test]
    fn a_missing_mode_lists_the_ones_there_are() {
        let modes = [
            m(320, 240, 30, PixelKind::Depth1Mm),
            m(640, 480, 30, PixelKind::Depth1Mm),
            m(640, 480, 30, PixelKind::Depth100Um),
        ];
        let want = m(640, 480, 30, PixelKind::Depth1Mm);
        assert_eq!(choose("depth", "k", &modes, want).unwrap(), want);
        let e = choose("depth", "k", &modes, m(640, 480, 60, PixelKind::Depth1Mm)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the depth sensor has no mode 640x480 at 60 fps in 1mm (k); it has: \
             320x240 at 30 fps in 1mm, 640x480 at 30 fps in 1mm, 640x480 at 30 fps in 100um"
        );
        assert!(choose("depth", "k", &[], want)
            .unwrap_err()
            .to_string()
            .ends_with("it has: no modes"));
    }

    #[test]
    fn infrared_prefers_sixteen_bits() {
        let both = [
            m(640, 480, 30, PixelKind::Gray8),
            m(640, 480, 30, PixelKind::Gray16),
        ];
        assert_eq!(
            choose_ir(&both, 640, 480, 30).unwrap().pixel,
            PixelKind::Gray16
        );
        let eight = [m(640, 480, 30, PixelKind::Gray8)];
        assert_eq!(
            choose_ir(&eight, 640, 480, 30).unwrap().pixel,
            PixelKind::Gray8
        );
        let e = choose_ir(&eight, 320, 240, 30).unwrap_err().to_string();
        assert!(
            e.contains("320x240 at 30 fps in gray16 or gray8") && e.contains("640x480"),
            "{e}"
        );
    }

    #[test]
    fn only_depth_formats_are_camera_modes() {
        assert_eq!(
            m(320, 240, 30, PixelKind::Depth100Um)
                .camera_mode()
                .map(|c| c.format),
            Some(DepthFormat::Z16Scaled)
        );
        assert_eq!(m(320, 240, 30, PixelKind::Shift).camera_mode(), None);
        assert_eq!(m(320, 240, 30, PixelKind::Rgb888).camera_mode(), None);
    }
}
