//! Protobuf messages back to domain types: the inverse of [`crate::convert`], with every
//! field checked (shapes, byte counts, encodings, units), so a reader never panics on a
//! damaged or foreign recording and says which message and field is wrong.
//!
//! - [`acoustic_recording`], [`waveform`]: `vinescan.v1.AcousticRecording` and its
//!   fired `Waveform`.
//! - [`depth_frame`]: the `foxglove.RawImage`s (`16UC1`, `mono8`, optional `rgb8`),
//!   `foxglove.CameraCalibration`s and `vinescan.v1.DepthCapture` of one capture.
//! - [`env_reading`], [`gantry_pose`], [`event`]: `vinescan.v1.EnvReading`,
//!   `foxglove.FrameTransform` (metres back to millimetres) and `foxglove.Log`.
//! - [`protobuf`]: bytes to any message, as a [`DecodeError`].
//!
//! The scan context on the wire has no planned gantry target; [`capture_context`] takes
//! it from the scan plan when one is given (and checks the point against the plan), and
//! otherwise uses the position the gantry reported.
//!
//! ```
//! use vinescan_protocol::{convert, decode, capture::EnvReading, time::Timestamp};
//! let r = EnvReading { acquired_at: Timestamp(7), temperature_c: 21.5, relative_humidity_pct: None };
//! assert_eq!(decode::env_reading(&convert::env_reading(&r, "sim")).unwrap(), r);
//! ```

mod acoustic;
mod depth;
mod scene;

pub use acoustic::{acoustic_recording, waveform, AcousticRecord};
pub use depth::{depth_frame, intrinsics, ColorParts, DepthParts, DepthRecord};
pub use scene::{env_reading, event, gantry_pose, Event, Pose};

use crate::capture::Position;
use crate::convert::CaptureContext;
use crate::plan::{ScanPlan, ScanPoint};
use crate::proto::v1;
use crate::time::Timestamp;

/// A protobuf message that cannot be turned back into its domain type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The bytes are not a valid encoding of the message.
    #[error("{message}: not a valid protobuf encoding: {reason}")]
    Protobuf {
        /// Full name of the message.
        message: &'static str,
        /// What prost said.
        reason: String,
    },
    /// A required field is absent.
    #[error("{message}.{field}: missing")]
    Missing {
        /// Full name of the message.
        message: &'static str,
        /// Field (path) that is missing.
        field: &'static str,
    },
    /// A field has a value the domain type cannot hold.
    #[error("{message}.{field}: expected {expected}, got {got}")]
    Invalid {
        /// Full name of the message.
        message: &'static str,
        /// Field (path) that is wrong.
        field: &'static str,
        /// What was expected.
        expected: String,
        /// What the message holds.
        got: String,
    },
}

impl DecodeError {
    /// An [`DecodeError::Invalid`] error.
    pub fn invalid(
        message: &'static str,
        field: &'static str,
        expected: impl Into<String>,
        got: impl std::fmt::Display,
    ) -> Self {
        DecodeError::Invalid {
            message,
            field,
            expected: expected.into(),
            got: got.to_string(),
        }
    }
}

/// Decodes protobuf `bytes` as message `M` (full name `name`, for the error).
pub fn protobuf<M: prost::Message + Default>(
    name: &'static str,
    bytes: &[u8],
) -> Result<M, DecodeError> {
    M::decode(bytes).map_err(|e| DecodeError::Protobuf {
        message: name,
        reason: e.to_string(),
    })
}

/// A required sub-message.
pub(crate) fn required<'a, T>(
    message: &'static str,
    field: &'static str,
    value: Option<&'a T>,
) -> Result<&'a T, DecodeError> {
    value.ok_or(DecodeError::Missing { message, field })
}

/// A `google.protobuf.Timestamp` at or after the epoch, nanos in `0..1e9`.
pub fn timestamp(
    message: &'static str,
    field: &'static str,
    t: Option<&prost_types::Timestamp>,
) -> Result<Timestamp, DecodeError> {
    let t = required(message, field, t)?;
    let secs = u64::try_from(t.seconds)
        .map_err(|_| DecodeError::invalid(message, field, "seconds at or after 1970", t.seconds))?;
    let nanos = u64::try_from(t.nanos)
        .ok()
        .filter(|n| *n < 1_000_000_000)
        .ok_or_else(|| DecodeError::invalid(message, field, "nanos in 0..1e9", t.nanos))?;
    secs.checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(nanos))
        .map(Timestamp)
        .ok_or_else(|| DecodeError::invalid(message, field, "a time before 2554", t.seconds))
}

/// A finite number, or an error naming the field.
pub(crate) fn finite(
    message: &'static str,
    field: &'static str,
    v: f64,
) -> Result<f64, DecodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::invalid(message, field, "a finite number", v))
    }
}

/// A finite number above zero.
pub(crate) fn positive(
    message: &'static str,
    field: &'static str,
    v: f64,
) -> Result<f64, DecodeError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(DecodeError::invalid(
            message,
            field,
            "a finite number > 0",
            v,
        ))
    }
}

/// A gantry position with finite coordinates.
pub fn position(
    message: &'static str,
    field: &'static str,
    p: Option<&v1::GantryPosition>,
) -> Result<Position, DecodeError> {
    let p = required(message, field, p)?;
    Ok(Position::new(
        finite(message, field, p.x_mm)?,
        finite(message, field, p.y_mm)?,
    ))
}

/// The scan context of a capture (`context` field of `message`).
///
/// With `plan`, the phase and the point are checked against it (phase index and name,
/// point index, grid column and row) and the point's position is its planned target;
/// without, the point's position is the one the gantry reported.
pub fn capture_context(
    message: &'static str,
    ctx: Option<&v1::ScanContext>,
    plan: Option<&ScanPlan>,
) -> Result<CaptureContext, DecodeError> {
    let c = required(message, "context", ctx)?;
    if c.scan_id.is_empty() {
        return Err(DecodeError::invalid(
            message,
            "context.scan_id",
            "a scan id",
            "an empty string",
        ));
    }
    let gantry_position = position(
        message,
        "context.gantry_position",
        c.gantry_position.as_ref(),
    )?;
    let mut point = ScanPoint {
        index: c.point_index,
        grid_x: c.grid_x,
        grid_y: c.grid_y,
        position: gantry_position,
    };
    if let Some(plan) = plan {
        let phase = usize::try_from(c.phase_index)
            .ok()
            .and_then(|i| plan.phases.get(i))
            .ok_or_else(|| {
                DecodeError::invalid(
                    message,
                    "context.phase_index",
                    format!("below the plan's {} phase(s)", plan.phases.len()),
                    c.phase_index,
                )
            })?;
        if phase.name != c.phase {
            return Err(DecodeError::invalid(
                message,
                "context.phase",
                format!("`{}` (phase {} of the plan)", phase.name, c.phase_index),
                format!("`{}`", c.phase),
            ));
        }
        let planned = plan.point(c.point_index).ok_or_else(|| {
            DecodeError::invalid(
                message,
                "context.point_index",
                format!("below the plan's {} points", plan.points_per_phase()),
                c.point_index,
            )
        })?;
        if (planned.grid_x, planned.grid_y) != (c.grid_x, c.grid_y) {
            return Err(DecodeError::invalid(
                message,
                "context.grid_x/grid_y",
                format!(
                    "({}, {}) for point {}",
                    planned.grid_x, planned.grid_y, c.point_index
                ),
                format!("({}, {})", c.grid_x, c.grid_y),
            ));
        }
        point = planned;
    }
    Ok(CaptureContext {
        scan_id: c.scan_id.clone(),
        phase: c.phase.clone(),
        phase_index: c.phase_index,
        point,
        gantry_position,
    })
}

/// `count` i16 little-endian samples from `bytes`, or an error naming the field.
pub(crate) fn samples(
    message: &'static str,
    field: &'static str,
    bytes: &[u8],
    channels: u32,
    per_channel: u32,
) -> Result<Vec<i16>, DecodeError> {
    let count = usize::try_from(u64::from(channels) * u64::from(per_channel)).map_err(|_| {
        DecodeError::invalid(message, field, "a shape that fits in memory", channels)
    })?;
    let got = crate::convert::i16_from_le_bytes(bytes).ok_or_else(|| {
        DecodeError::invalid(
            message,
            field,
            "an even number of bytes (i16 little-endian)",
            format!("{} bytes", bytes.len()),
        )
    })?;
    if got.len() != count {
        return Err(DecodeError::invalid(
            message,
            field,
            format!("{channels} channels × {per_channel} samples = {count} samples"),
            format!("{} samples", got.len()),
        ));
    }
    Ok(got)
}

#[cfg(test)]
pub(crate) mod test_support {
    use crate::capture::Position;
    use crate::convert::CaptureContext;
    use crate::plan::{Order, Phase, ScanPlan};
    use std::time::Duration;

    /// A 3 × 2 serpentine plan with two phases.
    pub fn plan() -> ScanPlan {
        ScanPlan {
            origin: Position::new(470.0, 500.0),
            nx: 3,
            ny: 2,
            step_x_mm: 20.0,
            step_y_mm: 50.0,
            order: Order::Serpentine,
            settle: Duration::from_millis(10),
            recordings_per_point: 2,
            depth_frames_per_point: 1,
            phases: vec![
                Phase {
                    name: "static".into(),
                    fan: false,
                },
                Phase {
                    name: "agitated".into(),
                    fan: true,
                },
            ],
        }
    }

    /// The context of point `index` of phase 1 of [`plan`].
    pub fn context(index: u32) -> CaptureContext {
        let point = plan().point(index).unwrap();
        CaptureContext {
            scan_id: "sim-1".into(),
            phase: "agitated".into(),
            phase_index: 1,
            point,
            gantry_position: Position::new(point.position.x_mm + 0.01, point.position.y_mm),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{context, plan};
    use super::*;

    #[test]
    fn context_round_trips_with_the_plan() {
        let ctx = context(4);
        assert_eq!(
            capture_context("m", Some(&ctx.to_proto()), Some(&plan())).unwrap(),
            ctx
        );
        // Without the plan the point's position is the reported one.
        let bare = capture_context("m", Some(&ctx.to_proto()), None).unwrap();
        assert_eq!(bare.point.position, ctx.gantry_position);
        assert_eq!(bare.point.grid_x, ctx.point.grid_x);
    }

    #[test]
    fn context_is_checked_against_the_plan() {
        let plan = plan();
        let mut p = context(4).to_proto();
        p.grid_x = 9;
        let e = capture_context("m", Some(&p), Some(&plan)).unwrap_err();
        assert!(e.to_string().contains("context.grid_x/grid_y"), "{e}");
        let mut p = context(4).to_proto();
        p.point_index = 6;
        let e = capture_context("m", Some(&p), Some(&plan)).unwrap_err();
        assert!(e.to_string().contains("below the plan's 6 points"), "{e}");
        let mut p = context(4).to_proto();
        p.phase = "static".into();
        assert!(capture_context("m", Some(&p), Some(&plan)).is_err());
        let mut p = context(4).to_proto();
        p.phase_index = 2;
        assert!(capture_context("m", Some(&p), Some(&plan)).is_err());
        let mut p = context(4).to_proto();
        p.gantry_position = None;
        assert_eq!(
            capture_context("m", Some(&p), None),
            Err(DecodeError::Missing {
                message: "m",
                field: "context.gantry_position"
            })
        );
        assert_eq!(
            capture_context("m", None, None),
            Err(DecodeError::Missing {
                message: "m",
                field: "context"
            })
        );
    }

    #[test]
    fn timestamps_are_checked() {
        let t = Timestamp(1_700_000_000_123_456_789);
        assert_eq!(timestamp("m", "t", Some(&t.to_proto())), Ok(t));
        let bad = prost_types::Timestamp {
            seconds: -1,
            nanos: 0,
        };
        assert!(timestamp("m", "t", Some(&bad)).is_err());
        let bad = prost_types::Timestamp {
            seconds: 1,
            nanos: 1_000_000_000,
        };
        let e = timestamp("m", "t", Some(&bad)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.t: expected nanos in 0..1e9, got 1000000000"
        );
        assert!(timestamp("m", "t", None).is_err());
    }

    #[test]
    fn garbage_bytes_are_a_protobuf_error() {
        let e = protobuf::<v1::AcousticRecording>("vinescan.v1.AcousticRecording", &[0xff; 7])
            .unwrap_err();
        assert!(matches!(e, DecodeError::Protobuf { .. }), "{e}");
    }
}
