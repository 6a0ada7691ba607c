//! What a scan will take before it starts: points, rig time and disk space, estimated
//! from the validated config and plan alone (no device is asked).

use crate::capture::Position;
use crate::config::Config;
use crate::plan::ScanPlan;
use std::time::Duration;

/// Duration of a straight move of `distance_mm` with a symmetric trapezoidal profile:
/// `d/v + v/a` when the feed `v = feed_mm_min / 60` is reached (`d ≥ v²/a`), else
/// `2·√(d/a)`. Zero for a zero distance; non-positive or non-finite inputs give zero;
/// at most one day.
pub fn trapezoid_move_time(distance_mm: f64, feed_mm_min: f64, accel_mm_s2: f64) -> Duration {
    let v = feed_mm_min / 60.0;
    let d = distance_mm.abs();
    if !(d.is_finite()
        && d > 0.0
        && v.is_finite()
        && v > 0.0
        && accel_mm_s2.is_finite()
        && accel_mm_s2 > 0.0)
    {
        return Duration::ZERO;
    }
    let t = if d >= v * v / accel_mm_s2 {
        d / v + v / accel_mm_s2
    } else {
        2.0 * (d / accel_mm_s2).sqrt()
    };
    Duration::try_from_secs_f64(t.min(86_400.0)).unwrap_or(Duration::ZERO)
}

/// Bytes of MCAP framing, scan context and small messages allowed per message.
const MESSAGE_OVERHEAD_BYTES: u64 = 512;
/// Bytes allowed for the file's header, metadata, attachments and summary.
const FILE_OVERHEAD_BYTES: u64 = 4 << 20;

/// The estimate of a scan.
#[derive(Debug, Clone, PartialEq)]
pub struct Preflight {
    /// Points over all phases.
    pub points: u64,
    /// Acoustic recordings over all phases.
    pub recordings: u64,
    /// Depth frames over all phases.
    pub depth_frames: u64,
    /// Rig time the scan takes at least: moves at the configured feed and acceleration,
    /// settling, records and depth frames (30 frames/s); device overheads not included.
    pub rig_time: Duration,
    /// Largest the recording can be, bytes: every sample and pixel uncompressed, plus
    /// framing. The compressed file is smaller (about a third for the simulator).
    pub max_bytes: u64,
}

impl Preflight {
    /// Estimates `plan` on the rig `cfg` describes.
    pub fn estimate(cfg: &Config, plan: &ScanPlan) -> Self {
        let g = &cfg.devices.gantry;
        let move_time = |a: Position, b: Position| {
            trapezoid_move_time(a.distance_to(&b), g.feed_rate_mm_min, g.acceleration_mm_s2)
        };
        let mut moves = Duration::ZERO;
        let mut prev = if g.home_before_scan {
            Some(Position::new(0.0, 0.0))
        } else {
            None
        };
        for _ in &plan.phases {
            for p in plan.points() {
                if let Some(q) = prev {
                    moves += move_time(q, p.position);
                }
                prev = Some(p.position);
            }
        }
        let points = plan.total_points();
        let recordings = plan.total_recordings();
        let depth_frames = plan.total_depth_frames();
        let a = &cfg.acquisition;
        let record = Duration::try_from_secs_f64(a.record_duration_s()).unwrap_or(Duration::MAX);
        let frame = Duration::from_nanos(33_333_333);
        let rig_time = moves
            + plan.settle * u32::try_from(points).unwrap_or(u32::MAX)
            + record * u32::try_from(recordings).unwrap_or(u32::MAX)
            + frame * u32::try_from(depth_frames).unwrap_or(u32::MAX);
        let waveform_bytes = (a.chirp.len() * a.dac_channels * 2) as u64;
        let recording_bytes = a.record_bytes() + waveform_bytes + MESSAGE_OVERHEAD_BYTES;
        let c = &cfg.devices.camera;
        let pixels = u64::from(c.width) * u64::from(c.height);
        let colour = if c.color { 3 } else { 0 };
        let frame_bytes = pixels * (2 + 1 + colour) + 5 * MESSAGE_OVERHEAD_BYTES;
        let point_bytes = 4 * MESSAGE_OVERHEAD_BYTES; // pose, env, status, events
        let max_bytes = FILE_OVERHEAD_BYTES
            + recordings * recording_bytes
            + depth_frames * frame_bytes
            + points * point_bytes;
        Self {
            points,
            recordings,
            depth_frames,
            rig_time,
            max_bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_with_and_without_cruise() {
        // 3000 mm/min = 50 mm/s, 200 mm/s²: cruise reached after 12.5 mm.
        let long = trapezoid_move_time(20.0, 3000.0, 200.0).as_secs_f64();
        assert!((long - (20.0 / 50.0 + 50.0 / 200.0)).abs() < 1e-9);
        let short = trapezoid_move_time(4.0, 3000.0, 200.0).as_secs_f64();
        assert!((short - 2.0 * (4.0f64 / 200.0).sqrt()).abs() < 1e-9);
        let a = trapezoid_move_time(12.5, 3000.0, 200.0).as_secs_f64();
        assert!((a - 2.0 * (12.5f64 / 200.0).sqrt()).abs() < 1e-9);
        assert_eq!(trapezoid_move_time(0.0, 3000.0, 200.0), Duration::ZERO);
        assert_eq!(trapezoid_move_time(10.0, 1e-300, 200.0).as_secs(), 86_400);
    }

    #[test]
    fn the_default_scan_is_estimated_from_its_parts() {
        let cfg = Config::with_rig("sim");
        let plan = cfg.plan_for(&cfg.scan).unwrap();
        let p = Preflight::estimate(&cfg, &plan);
        assert_eq!((p.points, p.recordings, p.depth_frames), (216, 4320, 216));
        // 216 × 3 s settle + 4320 × 20 ms + 216 frames + moves: between 12 and 20 min.
        let s = p.rig_time.as_secs_f64();
        assert!((720.0..1200.0).contains(&s), "{s}");
        // 4320 × (108 000 + 3000) B of samples + 216 × 1.84 MB of pixels ≈ 0.88 GB.
        assert!(
            (850_000_000..950_000_000).contains(&p.max_bytes),
            "{}",
            p.max_bytes
        );
    }
}
