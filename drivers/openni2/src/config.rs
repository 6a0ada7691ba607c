//! `[devices.camera]` keys of the OpenNI2 driver (`kind = "openni2"`; the table minus
//! the daemon's own keys — `kind`, `width`, `height`, `hfov_deg`, `vfov_deg`, `color`,
//! `timeout_s`, `mount_mm` — which the driver receives as a [`CameraConfig`]).
//!
//! ```toml
//! [devices.camera]
//! kind = "openni2"
//! width = 640                 # the depth mode: size from the daemon's keys,
//! height = 480
//! fps = 30                    # rate and unit from these
//! depth_unit = "1mm"          # or "100um"
//! uri = "Dummy"               # leave out: the first device OpenNI2 finds
//! color = true                # colour at color_width × color_height (default: depth's)
//! registration = true         # depth resampled into the colour camera
//! ir = false                  # the IR image (most devices: not together with colour)
//! mirror = false
//! open_timeout_s = 10.0
//! frame_timeout_s = 1.0
//! ```

use serde::{Deserialize, Serialize};
use std::time::Duration;
use vinescan_protocol::config::bounds::{self, FloatRange};
use vinescan_protocol::config::ConfigError;

/// Prefix of every key in messages.
pub(crate) const KEY: &str = "devices.camera";

/// Frame rates the driver asks for, frames/s.
pub const FPS: (u32, u32) = (1, 120);
/// Image sizes the driver accepts for colour, px.
pub const SIZE_PX: (u32, u32) = (1, 4096);
/// Deadlines of opening (OpenNI2 start-up, device open, stream start), s.
pub const OPEN_TIMEOUT_S: FloatRange = FloatRange::closed(0.5, 120.0, "s");
/// Deadlines of one frame arriving, s.
pub const FRAME_TIMEOUT_S: FloatRange = FloatRange::closed(0.05, 30.0, "s");
/// Depth-to-colour offsets, mm (each component).
pub const OFFSET_MM: FloatRange = FloatRange::closed(-500.0, 500.0, "mm");

/// The unit of the depth stream's counts (OpenNI2's depth pixel formats).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DepthUnit {
    /// `PIXEL_FORMAT_DEPTH_1_MM`.
    #[serde(rename = "1mm")]
    Millimetre,
    /// `PIXEL_FORMAT_DEPTH_100_UM`.
    #[serde(rename = "100um")]
    HundredMicrometres,
}

impl DepthUnit {
    /// Millimetres per count.
    pub fn mm(self) -> f64 {
        match self {
            DepthUnit::Millimetre => 1.0,
            DepthUnit::HundredMicrometres => 0.1,
        }
    }

    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            DepthUnit::Millimetre => "1mm",
            DepthUnit::HundredMicrometres => "100um",
        }
    }
}

/// The OpenNI2 driver's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Openni2Config {
    /// The device's URI as OpenNI2 lists it (`vinescan camera info` prints them), or
    /// `Dummy` for Debian's software device; none: the first device found.
    #[serde(default)]
    pub uri: Option<String>,
    /// Frame rate of every stream, frames/s (1 to 120; default 30).
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Unit of the depth counts: `"1mm"` (default) or `"100um"`.
    #[serde(default = "default_depth_unit")]
    pub depth_unit: DepthUnit,
    /// Colour image width, px (default: the depth width).
    #[serde(default)]
    pub color_width: Option<u32>,
    /// Colour image height, px (default: the depth height).
    #[serde(default)]
    pub color_height: Option<u32>,
    /// Depth-to-colour registration: the device resamples depth into the colour
    /// camera's view, so both share the colour camera's intrinsics and the transform
    /// between them is the identity (default false; needs `color = true`).
    #[serde(default)]
    pub registration: bool,
    /// Where the colour camera's optical centre sits in the depth camera's frame, mm
    /// (each −500 to 500; default 0, 0, 0). OpenNI2 does not report it; on the
    /// Kinect V1 the two lenses are about 25 mm apart along x. Unused with
    /// `registration` (then both images are in the colour camera's frame).
    #[serde(default)]
    pub depth_to_color_mm: [f64; 3],
    /// Stream the infrared image too, recorded on `/ir/image` (default false). Most
    /// OpenNI2 devices cannot stream IR and colour at once.
    #[serde(default)]
    pub ir: bool,
    /// Mirror the images left–right (default false: the scene as seen from the
    /// camera). OpenNI2's PrimeSense driver mirrors by default; the driver sets it.
    #[serde(default)]
    pub mirror: bool,
    /// Deadline of opening the device and starting its streams, s (0.5 to 120;
    /// default 10).
    #[serde(default = "default_open_timeout_s")]
    pub open_timeout_s: f64,
    /// Deadline of each frame arriving once asked for, s (0.05 to 30; default 1). A
    /// capture waits for up to two frames (see the crate docs), so keep the table's
    /// `timeout_s` at least twice this.
    #[serde(default = "default_frame_timeout_s")]
    pub frame_timeout_s: f64,
}

fn default_fps() -> u32 {
    30
}
fn default_depth_unit() -> DepthUnit {
    DepthUnit::Millimetre
}
fn default_open_timeout_s() -> f64 {
    10.0
}
fn default_frame_timeout_s() -> f64 {
    1.0
}

impl Default for Openni2Config {
    fn default() -> Self {
        Self {
            uri: None,
            fps: default_fps(),
            depth_unit: default_depth_unit(),
            color_width: None,
            color_height: None,
            registration: false,
            depth_to_color_mm: [0.0; 3],
            ir: false,
            mirror: false,
            open_timeout_s: default_open_timeout_s(),
            frame_timeout_s: default_frame_timeout_s(),
        }
    }
}

impl Openni2Config {
    /// Checks every value, naming the key (`devices.camera.fps`, …). `color` is the
    /// daemon's `devices.camera.color`.
    pub fn validate(&self, color: bool) -> Result<(), ConfigError> {
        if let Some(uri) = &self.uri {
            if uri.trim().is_empty() || uri.contains('\0') {
                return Err(ConfigError::new(
                    format!("{KEY}.uri"),
                    "must be a device URI (leave it out to open the first device found)",
                ));
            }
        }
        bounds::int(&format!("{KEY}.fps"), self.fps, FPS.0, FPS.1)?;
        for (k, v) in [
            ("color_width", self.color_width),
            ("color_height", self.color_height),
        ] {
            if let Some(v) = v {
                bounds::int(&format!("{KEY}.{k}"), v, SIZE_PX.0, SIZE_PX.1)?;
                if !color {
                    return Err(ConfigError::new(
                        format!("{KEY}.{k}"),
                        "is set but devices.camera.color is false",
                    ));
                }
            }
        }
        if self.registration && !color {
            return Err(ConfigError::new(
                format!("{KEY}.registration"),
                "registers depth to colour: it needs devices.camera.color = true",
            ));
        }
        for (i, v) in self.depth_to_color_mm.iter().enumerate() {
            bounds::float(&format!("{KEY}.depth_to_color_mm[{i}]"), *v, OFFSET_MM)?;
        }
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

    /// `open_timeout_s` as a duration.
    pub fn open_timeout(&self) -> Duration {
        secs(self.open_timeout_s)
    }

    /// `frame_timeout_s` as a duration.
    pub fn frame_timeout(&self) -> Duration {
        secs(self.frame_timeout_s)
    }

    /// The URI in messages: the configured one, or "the first device found".
    pub fn device_name(&self) -> String {
        match &self.uri {
            Some(u) => format!("`{u}`"),
            None => "the first device found".to_owned(),
        }
    }
}

/// A duration from validated seconds (never panics: out of range becomes 1 s).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<Openni2Config, serde_json::Error> {
        serde_json::from_str(json)
    }

    #[test]
    fn the_defaults_are_valid_and_documented_values() {
        let c = parse("{}").unwrap();
        assert_eq!(c, Openni2Config::default());
        c.validate(true).unwrap();
        c.validate(false).unwrap();
        assert_eq!(c.fps, 30);
        assert_eq!(c.depth_unit.mm(), 1.0);
        assert_eq!(c.frame_timeout(), Duration::from_secs(1));
    }

    #[test]
    fn every_key_is_bounded_and_named() {
        let bad = [
            (r#"{"fps": 0}"#, true, "devices.camera.fps"),
            (r#"{"fps": 1000}"#, true, "devices.camera.fps"),
            (r#"{"uri": " "}"#, true, "devices.camera.uri"),
            (r#"{"color_width": 0}"#, true, "devices.camera.color_width"),
            (
                r#"{"color_height": 640}"#,
                false,
                "devices.camera.color_height",
            ),
            (
                r#"{"registration": true}"#,
                false,
                "devices.camera.registration",
            ),
            (
                r#"{"depth_to_color_mm": [0, 1e9, 0]}"#,
                true,
                "devices.camera.depth_to_color_mm[1]",
            ),
            (
                r#"{"open_timeout_s": 1e300}"#,
                true,
                "devices.camera.open_timeout_s",
            ),
            (
                r#"{"frame_timeout_s": 0}"#,
                true,
                "devices.camera.frame_timeout_s",
            ),
        ];
        for (json, color, key) in bad {
            let e = parse(json).unwrap().validate(color).unwrap_err();
            assert_eq!(e.key, key, "{json}: {e}");
        }
        assert!(parse(r#"{"depth_to_color_mm": [0, "NaN", 0]}"#).is_err());
        assert!(parse(r#"{"depth_unit": "1cm"}"#).is_err());
        assert!(parse(r#"{"fsp": 30}"#)
            .unwrap_err()
            .to_string()
            .contains("unknown field `fsp`"));
        let c = parse(r#"{"depth_unit": "100um", "uri": "Dummy"}"#).unwrap();
        assert_eq!(c.depth_unit.mm(), 0.1);
        assert_eq!(c.device_name(), "`Dummy`");
    }
}
