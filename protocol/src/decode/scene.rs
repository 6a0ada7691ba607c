//! The small messages of a scan back to domain types: environment readings, the gantry
//! pose and events.

use super::{finite, required, timestamp, DecodeError};
use crate::capture::{EnvReading, Position};
use crate::proto::{foxglove, v1};
use crate::time::Timestamp;
use crate::topics::frames;

const ENV: &str = "vinescan.v1.EnvReading";
const POSE: &str = "foxglove.FrameTransform";
const LOG: &str = "foxglove.Log";

/// Decodes an environment reading: a finite temperature and, when present, a relative
/// humidity between 0 and 100 %. (The sensor name is in the message's `sensor`.)
pub fn env_reading(m: &v1::EnvReading) -> Result<EnvReading, DecodeError> {
    let relative_humidity_pct = match m.relative_humidity_pct {
        None => None,
        Some(h) if (0.0..=100.0).contains(&h) => Some(h),
        Some(h) => {
            return Err(DecodeError::invalid(
                ENV,
                "relative_humidity_pct",
                "0 to 100 %",
                h,
            ))
        }
    };
    Ok(EnvReading {
        acquired_at: timestamp(ENV, "timestamp", m.timestamp.as_ref())?,
        temperature_c: finite(ENV, "temperature_c", m.temperature_c)?,
        relative_humidity_pct,
    })
}

/// The gantry's pose at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// When the gantry reported it, on the scan clock.
    pub at: Timestamp,
    /// The position, mm.
    pub position: Position,
}

/// Decodes a gantry pose, the `rig` → `vine` transform of
/// [`crate::convert::gantry_pose`]: a translation in the xy plane, metres, back to
/// millimetres (exact to the last bit or two of an `f64`), and no rotation.
pub fn gantry_pose(m: &foxglove::FrameTransform) -> Result<Pose, DecodeError> {
    for (field, got, expected) in [
        ("parent_frame_id", &m.parent_frame_id, frames::RIG),
        ("child_frame_id", &m.child_frame_id, frames::VINE),
    ] {
        if got != expected {
            return Err(DecodeError::invalid(
                POSE,
                field,
                format!("`{expected}`"),
                format!("`{}`", got.escape_debug()),
            ));
        }
    }
    let t = required(POSE, "translation", m.translation.as_ref())?;
    if t.z != 0.0 {
        return Err(DecodeError::invalid(
            POSE,
            "translation.z",
            "0 (the gantry moves in x and y)",
            t.z,
        ));
    }
    let q = required(POSE, "rotation", m.rotation.as_ref())?;
    if (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 1.0) {
        return Err(DecodeError::invalid(
            POSE,
            "rotation",
            "the identity (0, 0, 0, 1)",
            format!("({}, {}, {}, {})", q.x, q.y, q.z, q.w),
        ));
    }
    Ok(Pose {
        at: timestamp(POSE, "timestamp", m.timestamp.as_ref())?,
        position: Position::new(
            finite(POSE, "translation.x", t.x)? * 1000.0,
            finite(POSE, "translation.y", t.y)? * 1000.0,
        ),
    })
}

/// One event of the `/events` topic.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When it happened, on the scan clock.
    pub at: Timestamp,
    /// Its level.
    pub level: foxglove::LogLevel,
    /// The text.
    pub message: String,
    /// What emitted it (`vinescan.engine`, ...).
    pub name: String,
}

/// Decodes an event: a timestamp and a known level.
pub fn event(m: &foxglove::Log) -> Result<Event, DecodeError> {
    let level = foxglove::LogLevel::try_from(m.level)
        .map_err(|_| DecodeError::invalid(LOG, "level", "a foxglove.LogLevel (0 to 5)", m.level))?;
    Ok(Event {
        at: timestamp(LOG, "timestamp", m.timestamp.as_ref())?,
        level,
        message: m.message.clone(),
        name: m.name.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert;

    #[test]
    fn env_readings_round_trip() {
        for h in [None, Some(45.5)] {
            let r = EnvReading {
                acquired_at: Timestamp(123),
                temperature_c: -3.25,
                relative_humidity_pct: h,
            };
            assert_eq!(env_reading(&convert::env_reading(&r, "sim")).unwrap(), r);
        }
    }

    #[test]
    fn bad_env_readings_are_refused() {
        let r = EnvReading {
            acquired_at: Timestamp(123),
            temperature_c: 20.0,
            relative_humidity_pct: Some(101.0),
        };
        let e = env_reading(&convert::env_reading(&r, "sim")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "vinescan.v1.EnvReading.relative_humidity_pct: expected 0 to 100 %, got 101"
        );
        let mut m = convert::env_reading(&r, "sim");
        m.relative_humidity_pct = None;
        m.temperature_c = f64::INFINITY;
        assert!(env_reading(&m).is_err());
        m.temperature_c = 1.0;
        m.timestamp = None;
        assert!(env_reading(&m).is_err());
    }

    #[test]
    fn poses_round_trip_from_metres_to_millimetres() {
        for (x, y) in [
            (700.0, 250.0),
            (470.0, 500.0),
            (0.025, 1399.975),
            (-1.5, 0.0),
        ] {
            let p = Position::new(x, y);
            let back = gantry_pose(&convert::gantry_pose(Timestamp(42), &p)).unwrap();
            assert_eq!(back.at, Timestamp(42));
            assert!(
                back.position.distance_to(&p) < 1e-9,
                "{p} → {}",
                back.position
            );
        }
        let back = gantry_pose(&convert::gantry_pose(
            Timestamp(1),
            &Position::new(700.0, 250.0),
        ))
        .unwrap();
        assert_eq!(back.position, Position::new(700.0, 250.0));
    }

    #[test]
    fn other_transforms_are_not_poses() {
        let p = Position::new(700.0, 250.0);
        let mut m = convert::gantry_pose(Timestamp(1), &p);
        m.child_frame_id = "depth_camera".into();
        assert!(gantry_pose(&m)
            .unwrap_err()
            .to_string()
            .contains("child_frame_id"));
        let mut m = convert::gantry_pose(Timestamp(1), &p);
        m.rotation = Some(foxglove::Quaternion {
            x: 1.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        });
        assert!(gantry_pose(&m)
            .unwrap_err()
            .to_string()
            .contains("rotation"));
        let mut m = convert::gantry_pose(Timestamp(1), &p);
        m.translation = None;
        assert_eq!(
            gantry_pose(&m),
            Err(DecodeError::Missing {
                message: POSE,
                field: "translation"
            })
        );
        let tf = convert::static_transforms(
            Timestamp(1),
            [0.0, 0.0, 100.0],
            &crate::capture::Extrinsics::IDENTITY,
        );
        assert!(tf.iter().all(|t| gantry_pose(t).is_err()));
    }

    #[test]
    fn events_round_trip() {
        let m = convert::log(
            Timestamp(5),
            foxglove::LogLevel::Warning,
            "paused at point 3",
            "vinescan.engine",
        );
        assert_eq!(
            event(&m).unwrap(),
            Event {
                at: Timestamp(5),
                level: foxglove::LogLevel::Warning,
                message: "paused at point 3".into(),
                name: "vinescan.engine".into(),
            }
        );
        let mut m = m;
        m.level = 9;
        assert!(event(&m).is_err());
    }
}
