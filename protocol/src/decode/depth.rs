//! One depth capture back to a [`DepthFrame`]: its `vinescan.v1.DepthCapture`, the
//! `16UC1` depth and `mono8` confidence `foxglove.RawImage`s with their
//! `foxglove.CameraCalibration`, and optionally the `rgb8` colour image and calibration
//! and the `mono16` infrared image.

use super::{capture_context, positive, timestamp, DecodeError};
use crate::capture::{ColorImage, DepthFrame, Distortion, Extrinsics, Intrinsics, IrImage};
use crate::convert::CaptureContext;
use crate::plan::ScanPlan;
use crate::proto::{foxglove, v1};
use crate::time::Timestamp;
use crate::topics::frames;

const CAPTURE: &str = "vinescan.v1.DepthCapture";
const DEPTH_IMAGE: &str = "foxglove.RawImage (depth)";
const CONFIDENCE_IMAGE: &str = "foxglove.RawImage (confidence)";
const COLOR_IMAGE: &str = "foxglove.RawImage (colour)";
const IR_IMAGE: &str = "foxglove.RawImage (infrared)";
const DEPTH_CALIBRATION: &str = "foxglove.CameraCalibration (depth)";
const COLOR_CALIBRATION: &str = "foxglove.CameraCalibration (colour)";

/// The messages of one depth capture, as recorded with equal timestamps.
#[derive(Debug, Clone, Copy)]
pub struct DepthParts<'a> {
    /// `/depth/capture`.
    pub capture: &'a v1::DepthCapture,
    /// `/depth/calibration`.
    pub calibration: &'a foxglove::CameraCalibration,
    /// `/depth/image` (`16UC1`).
    pub depth: &'a foxglove::RawImage,
    /// `/depth/confidence` (`mono8`).
    pub confidence: &'a foxglove::RawImage,
    /// The colour image, when the camera has one.
    pub color: Option<ColorParts<'a>>,
    /// `/ir/image` (`mono16`), when the camera has one.
    pub ir: Option<&'a foxglove::RawImage>,
}

/// The colour messages of a depth capture.
#[derive(Debug, Clone, Copy)]
pub struct ColorParts<'a> {
    /// `/color/calibration`.
    pub calibration: &'a foxglove::CameraCalibration,
    /// `/color/image` (`rgb8`).
    pub image: &'a foxglove::RawImage,
}

/// One decoded depth capture: what [`crate::convert::depth_capture`] and the image
/// conversions were given.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthRecord {
    /// The camera's capture.
    pub frame: DepthFrame,
    /// Where it was taken.
    pub context: CaptureContext,
    /// Index of the frame at its point, from 0.
    pub frame_index: u32,
}

/// Decodes a depth capture; `plan` as in [`super::capture_context`].
///
/// Checks that every part has the capture's timestamp, the encodings, frame ids, steps
/// and byte counts of the images against their calibration's size, the intrinsics
/// ([`intrinsics`]), a positive depth unit and a 3 × 3 + 3 depth-to-colour transform.
pub fn depth_frame(
    parts: &DepthParts<'_>,
    plan: Option<&ScanPlan>,
) -> Result<DepthRecord, DecodeError> {
    let c = parts.capture;
    let acquired_at = timestamp(CAPTURE, "timestamp", c.timestamp.as_ref())?;
    let context = capture_context(CAPTURE, c.context.as_ref(), plan)?;
    let depth_unit_mm = positive(CAPTURE, "depth_unit_mm", c.depth_unit_mm)?;
    let rotation: [f64; 9] = array(
        CAPTURE,
        "depth_to_color_rotation",
        &c.depth_to_color_rotation,
    )?;
    let translation_mm: [f64; 3] = array(
        CAPTURE,
        "depth_to_color_translation_mm",
        &c.depth_to_color_translation_mm,
    )?;
    let k = intrinsics_of(DEPTH_CALIBRATION, parts.calibration)?;
    same_time(
        DEPTH_CALIBRATION,
        parts.calibration.timestamp.as_ref(),
        acquired_at,
    )?;
    let depth = image(DEPTH_IMAGE, parts.depth, &k, Layout::DEPTH, acquired_at)?;
    let depth = depth
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect();
    let confidence = image(
        CONFIDENCE_IMAGE,
        parts.confidence,
        &k,
        Layout::CONFIDENCE,
        acquired_at,
    )?
    .to_vec();
    let color = match &parts.color {
        None => None,
        Some(p) => {
            let k = intrinsics_of(COLOR_CALIBRATION, p.calibration)?;
            same_time(
                COLOR_CALIBRATION,
                p.calibration.timestamp.as_ref(),
                acquired_at,
            )?;
            let rgb = image(COLOR_IMAGE, p.image, &k, Layout::COLOR, acquired_at)?.to_vec();
            Some(ColorImage {
                intrinsics: k,
                distortion: distortion_of(COLOR_CALIBRATION, p.calibration)?,
                rgb,
            })
        }
    };
    let ir = match parts.ir {
        None => None,
        Some(img) => {
            let size = Intrinsics {
                width: img.width,
                height: img.height,
                ..k
            };
            let bytes = image(IR_IMAGE, img, &size, Layout::IR, acquired_at)?;
            Some(IrImage {
                width: img.width,
                height: img.height,
                mono16: bytes
                    .chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect(),
            })
        }
    };
    Ok(DepthRecord {
        frame: DepthFrame {
            acquired_at,
            intrinsics: k,
            distortion: distortion_of(DEPTH_CALIBRATION, parts.calibration)?,
            depth,
            depth_unit_mm,
            confidence,
            color,
            ir,
            depth_to_color: Extrinsics {
                rotation,
                translation_mm,
            },
        },
        context,
        frame_index: c.frame_index,
    })
}

/// The lens distortion of a calibration: `plumb_bob` with its five coefficients
/// `[k1, k2, p1, p2, k3]`; all zeros (how an ideal pinhole is written) is
/// [`Distortion::None`].
pub fn distortion_of(
    message: &'static str,
    c: &foxglove::CameraCalibration,
) -> Result<Distortion, DecodeError> {
    if c.distortion_model != "plumb_bob" {
        return Err(DecodeError::invalid(
            message,
            "distortion_model",
            "`plumb_bob`".to_owned(),
            format!("`{}`", c.distortion_model.escape_debug()),
        ));
    }
    let d: [f64; 5] = array(message, "d", &c.d)?;
    if d.iter().any(|v| !v.is_finite()) {
        return Err(DecodeError::invalid(
            message,
            "d",
            "finite coefficients".to_owned(),
            format!("{d:?}"),
        ));
    }
    Ok(if d == [0.0; 5] {
        Distortion::None
    } else {
        Distortion::BrownConrady {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        }
    })
}

/// Pinhole intrinsics from a calibration's `K` (`[fx, 0, cx, 0, fy, cy, 0, 0, 1]`, no
/// skew), with a non-zero size and positive focal lengths.
pub fn intrinsics(c: &foxglove::CameraCalibration) -> Result<Intrinsics, DecodeError> {
    intrinsics_of("foxglove.CameraCalibration", c)
}

fn intrinsics_of(
    message: &'static str,
    c: &foxglove::CameraCalibration,
) -> Result<Intrinsics, DecodeError> {
    let k: [f64; 9] = array(message, "k", &c.k)?;
    let fixed = [(1, 0.0), (3, 0.0), (6, 0.0), (7, 0.0), (8, 1.0)];
    if fixed.iter().any(|&(i, v)| k[i] != v) || k.iter().any(|v| !v.is_finite()) {
        return Err(DecodeError::invalid(
            message,
            "k",
            "a finite pinhole matrix [fx, 0, cx, 0, fy, cy, 0, 0, 1]",
            format!("{k:?}"),
        ));
    }
    if c.width == 0 || c.height == 0 {
        return Err(DecodeError::invalid(
            message,
            "width/height",
            "a non-empty image",
            format!("{} × {}", c.width, c.height),
        ));
    }
    Ok(Intrinsics {
        width: c.width,
        height: c.height,
        fx: positive(message, "k[0] (fx)", k[0])?,
        fy: positive(message, "k[4] (fy)", k[4])?,
        cx: k[2],
        cy: k[5],
    })
}

/// Expected encoding, bytes per pixel and frame id of an image.
struct Layout {
    encoding: &'static str,
    bytes_per_pixel: u32,
    frame_id: &'static str,
}

impl Layout {
    const DEPTH: Layout = Layout {
        encoding: "16UC1",
        bytes_per_pixel: 2,
        frame_id: frames::DEPTH_CAMERA,
    };
    const CONFIDENCE: Layout = Layout {
        encoding: "mono8",
        bytes_per_pixel: 1,
        frame_id: frames::DEPTH_CAMERA,
    };
    const COLOR: Layout = Layout {
        encoding: "rgb8",
        bytes_per_pixel: 3,
        frame_id: frames::COLOR_CAMERA,
    };
    const IR: Layout = Layout {
        encoding: "mono16",
        bytes_per_pixel: 2,
        frame_id: frames::DEPTH_CAMERA,
    };
}

/// The pixel bytes of `img`, after checking it against `layout` and the size in `k`.
fn image<'a>(
    message: &'static str,
    img: &'a foxglove::RawImage,
    k: &Intrinsics,
    layout: Layout,
    at: Timestamp,
) -> Result<&'a [u8], DecodeError> {
    same_time(message, img.timestamp.as_ref(), at)?;
    if img.encoding != layout.encoding {
        return Err(DecodeError::invalid(
            message,
            "encoding",
            format!("`{}`", layout.encoding),
            format!("`{}`", img.encoding.escape_debug()),
        ));
    }
    if img.frame_id != layout.frame_id {
        return Err(DecodeError::invalid(
            message,
            "frame_id",
            format!("`{}`", layout.frame_id),
            format!("`{}`", img.frame_id.escape_debug()),
        ));
    }
    if (img.width, img.height) != (k.width, k.height) {
        return Err(DecodeError::invalid(
            message,
            "width/height",
            format!("{} × {} (its calibration)", k.width, k.height),
            format!("{} × {}", img.width, img.height),
        ));
    }
    let step = u64::from(img.width) * u64::from(layout.bytes_per_pixel);
    if u64::from(img.step) != step {
        return Err(DecodeError::invalid(
            message,
            "step",
            format!("{step} bytes ({} × {})", img.width, layout.bytes_per_pixel),
            img.step,
        ));
    }
    let len = step * u64::from(img.height);
    if img.data.len() as u64 != len {
        return Err(DecodeError::invalid(
            message,
            "data",
            format!("{len} bytes ({step} × {} rows)", img.height),
            format!("{} bytes", img.data.len()),
        ));
    }
    Ok(&img.data[..])
}

fn same_time(
    message: &'static str,
    t: Option<&prost_types::Timestamp>,
    expected: Timestamp,
) -> Result<(), DecodeError> {
    let t = timestamp(message, "timestamp", t)?;
    if t == expected {
        Ok(())
    } else {
        Err(DecodeError::invalid(
            message,
            "timestamp",
            format!("{} ns (the capture's)", expected.as_nanos()),
            format!("{} ns", t.as_nanos()),
        ))
    }
}

fn array<const N: usize>(
    message: &'static str,
    field: &'static str,
    v: &[f64],
) -> Result<[f64; N], DecodeError> {
    let a: [f64; N] = v
        .try_into()
        .map_err(|_| DecodeError::invalid(message, field, format!("{N} numbers"), v.len()))?;
    match a.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(DecodeError::invalid(message, field, "finite numbers", x)),
        None => Ok(a),
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{context, plan};
    use super::*;
    use crate::convert;
    use bytes::Bytes;

    fn frame(color: bool) -> DepthFrame {
        frame_with(color, false)
    }

    fn frame_with(color: bool, ir: bool) -> DepthFrame {
        let k = Intrinsics::from_fov(4, 3, 87.0, 58.0);
        let kc = Intrinsics::from_fov(2, 2, 69.0, 42.0);
        DepthFrame {
            acquired_at: Timestamp(9_000_000_001),
            intrinsics: k,
            distortion: Distortion::BrownConrady {
                k1: 0.1,
                k2: -0.02,
                p1: 0.001,
                p2: 0.0,
                k3: 0.0,
            },
            depth: (0..12).map(|i| i * 1000 + 7).collect(),
            depth_unit_mm: 1.0,
            confidence: (0..12).map(|i| i * 20).collect(),
            color: color.then(|| ColorImage {
                intrinsics: kc,
                distortion: Distortion::None,
                rgb: (0..12).collect(),
            }),
            ir: ir.then(|| IrImage {
                width: 2,
                height: 3,
                mono16: (0..6).map(|i| i * 10_000 + 3).collect(),
            }),
            depth_to_color: Extrinsics {
                rotation: Extrinsics::IDENTITY.rotation,
                translation_mm: [15.0, 0.0, -1.5],
            },
        }
    }

    struct Msgs {
        capture: v1::DepthCapture,
        calibration: foxglove::CameraCalibration,
        depth: foxglove::RawImage,
        confidence: foxglove::RawImage,
        color: Option<(foxglove::CameraCalibration, foxglove::RawImage)>,
        ir: Option<foxglove::RawImage>,
    }

    fn msgs(f: &DepthFrame) -> Msgs {
        let t = f.acquired_at;
        Msgs {
            capture: convert::depth_capture(f, &context(5), 2),
            calibration: convert::camera_calibration(
                t,
                frames::DEPTH_CAMERA,
                &f.intrinsics,
                f.distortion,
            ),
            depth: convert::depth_image(f),
            confidence: convert::confidence_image(f),
            color: f.color.as_ref().map(|c| {
                (
                    convert::camera_calibration(
                        t,
                        frames::COLOR_CAMERA,
                        &c.intrinsics,
                        c.distortion,
                    ),
                    convert::color_image(f).unwrap(),
                )
            }),
            ir: convert::ir_image(f),
        }
    }

    fn decode(m: &Msgs) -> Result<DepthRecord, DecodeError> {
        depth_frame(
            &DepthParts {
                capture: &m.capture,
                calibration: &m.calibration,
                depth: &m.depth,
                confidence: &m.confidence,
                color: m.color.as_ref().map(|(c, i)| ColorParts {
                    calibration: c,
                    image: i,
                }),
                ir: m.ir.as_ref(),
            },
            Some(&plan()),
        )
    }

    #[test]
    fn depth_frames_round_trip_with_and_without_colour_and_infrared() {
        for (color, ir) in [(true, false), (false, false), (true, true), (false, true)] {
            let f = frame_with(color, ir);
            let back = decode(&msgs(&f)).unwrap();
            assert_eq!(
                back,
                DepthRecord {
                    frame: f,
                    context: context(5),
                    frame_index: 2
                }
            );
        }
    }

    #[test]
    fn wrong_encodings_and_sizes_are_refused() {
        let f = frame(true);
        let mut m = msgs(&f);
        m.depth.encoding = "mono16".into();
        let e = decode(&m).unwrap_err();
        assert_eq!(
            e.to_string(),
            "foxglove.RawImage (depth).encoding: expected `16UC1`, got `mono16`"
        );
        let mut m = msgs(&f);
        m.depth.data = Bytes::from(vec![0u8; 23]);
        let e = decode(&m).unwrap_err();
        assert!(
            e.to_string()
                .contains("data: expected 24 bytes (8 × 3 rows), got 23 bytes"),
            "{e}"
        );
        let mut m = msgs(&f);
        m.confidence.width = 3;
        m.confidence.step = 3;
        assert!(decode(&m).unwrap_err().to_string().contains("width/height"));
        let mut m = msgs(&f);
        m.confidence.step = 5;
        assert!(decode(&m).unwrap_err().to_string().contains("step"));
        let mut m = msgs(&f);
        if let Some((_, img)) = m.color.as_mut() {
            img.encoding = "bgr8".into();
        }
        assert!(decode(&m).unwrap_err().to_string().contains("(colour)"));
        let mut m = msgs(&f);
        m.depth.frame_id = "camera".into();
        assert!(decode(&m).unwrap_err().to_string().contains("frame_id"));
        let f = frame_with(false, true);
        let mut m = msgs(&f);
        if let Some(img) = m.ir.as_mut() {
            img.encoding = "mono8".into();
        }
        assert_eq!(
            decode(&m).unwrap_err().to_string(),
            "foxglove.RawImage (infrared).encoding: expected `mono16`, got `mono8`"
        );
        let mut m = msgs(&f);
        if let Some(img) = m.ir.as_mut() {
            img.data = Bytes::from(vec![0u8; 11]);
        }
        assert!(decode(&m).unwrap_err().to_string().contains("(infrared)"));
    }

    #[test]
    fn calibration_and_capture_are_checked() {
        let f = frame(false);
        let mut m = msgs(&f);
        m.calibration.k[1] = 0.5;
        assert!(decode(&m).unwrap_err().to_string().contains(".k: expected"));
        let mut m = msgs(&f);
        m.calibration.k.pop();
        assert!(decode(&m)
            .unwrap_err()
            .to_string()
            .contains("k: expected 9 numbers, got 8"));
        let mut m = msgs(&f);
        m.calibration.k[0] = -1.0;
        assert!(decode(&m).unwrap_err().to_string().contains("fx"));
        let mut m = msgs(&f);
        m.capture.depth_to_color_rotation.truncate(4);
        assert!(decode(&m).is_err());
        let mut m = msgs(&f);
        m.capture.depth_unit_mm = 0.0;
        assert!(decode(&m).is_err());
        let mut m = msgs(&f);
        m.capture.context = None;
        assert_eq!(
            decode(&m),
            Err(DecodeError::Missing {
                message: CAPTURE,
                field: "context"
            })
        );
        let mut m = msgs(&f);
        m.confidence.timestamp = Some(Timestamp(1).to_proto());
        assert!(decode(&m)
            .unwrap_err()
            .to_string()
            .contains("the capture's"));
    }

    #[test]
    fn intrinsics_come_from_k() {
        let k = Intrinsics::from_fov(640, 480, 87.0, 58.0);
        let c =
            convert::camera_calibration(Timestamp(1), frames::DEPTH_CAMERA, &k, Distortion::None);
        assert_eq!(intrinsics(&c).unwrap(), k);
    }
}
