//! Domain types to protobuf messages: the one place where units and layouts of the wire
//! format are decided (mm → m for Foxglove poses, i16 little-endian channel-major samples).

use crate::capture::{AcousticFrame, DepthFrame, Distortion, EnvReading, Intrinsics, Position};
use crate::plan::ScanPoint;
use crate::proto::foxglove;
use crate::proto::v1;
use crate::time::Timestamp;
use crate::topics::frames;
use crate::waveform::Waveform;
use bytes::Bytes;

/// Where a capture sits in its scan; the domain twin of `vinescan.v1.ScanContext`.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureContext {
    /// Scan id.
    pub scan_id: String,
    /// Phase name.
    pub phase: String,
    /// Phase index.
    pub phase_index: u32,
    /// The grid point.
    pub point: ScanPoint,
    /// Position the gantry reported when idle at the point.
    pub gantry_position: Position,
}

impl CaptureContext {
    /// As a protobuf `ScanContext`.
    pub fn to_proto(&self) -> v1::ScanContext {
        v1::ScanContext {
            scan_id: self.scan_id.clone(),
            phase: self.phase.clone(),
            phase_index: self.phase_index,
            point_index: self.point.index,
            grid_x: self.point.grid_x,
            grid_y: self.point.grid_y,
            gantry_position: Some(position(&self.gantry_position)),
        }
    }
}

/// A position as protobuf.
pub fn position(p: &Position) -> v1::GantryPosition {
    v1::GantryPosition {
        x_mm: p.x_mm,
        y_mm: p.y_mm,
    }
}

/// Signed 16-bit samples as little-endian bytes.
pub fn i16_le_bytes(samples: &[i16]) -> Bytes {
    let mut out = Vec::with_capacity(samples.len() * 2);
    for s in samples {
        out.extend_from_slice(&s.to_le_bytes());
    }
    Bytes::from(out)
}

/// Little-endian bytes back to samples (`None` for an odd length).
pub fn i16_from_le_bytes(bytes: &[u8]) -> Option<Vec<i16>> {
    if bytes.len() % 2 != 0 {
        return None;
    }
    Some(
        bytes
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]))
            .collect(),
    )
}

/// A waveform as protobuf.
pub fn waveform(w: &Waveform) -> v1::Waveform {
    v1::Waveform {
        sample_rate_hz: w.sample_rate_hz,
        channel_count: w.channel_count as u32,
        samples_per_channel: w.samples_per_channel as u32,
        volts_per_count: w.volts_per_count,
        samples: i16_le_bytes(&w.samples),
        chirp: w.chirp.map(|c| v1::ChirpParameters {
            start_hz: c.start_hz,
            end_hz: c.end_hz,
            duration_s: c.duration_s,
            window: c.window.name().to_owned(),
            amplitude: c.amplitude,
        }),
    }
}

/// An acoustic recording. `waveform` is the protobuf of the fired waveform, built once per
/// scan with [`waveform`] and cloned cheaply (its samples are `Bytes`).
pub fn acoustic_recording(
    frame: &AcousticFrame,
    ctx: &CaptureContext,
    recording_index: u32,
    air: Air,
    waveform: &v1::Waveform,
) -> v1::AcousticRecording {
    let temperature_c = air.temperature_c;
    v1::AcousticRecording {
        relative_humidity_pct: air.relative_humidity_pct,
        air_absorption_db_m: air.absorption_db_m(waveform),
        timestamp: Some(frame.acquired_at.to_proto()),
        context: Some(ctx.to_proto()),
        recording_index,
        temperature_c,
        speed_of_sound_m_s: crate::acoustics::speed_of_sound_m_s(temperature_c),
        sample_rate_hz: frame.sample_rate_hz,
        channel_count: frame.channel_count as u32,
        samples_per_channel: frame.samples_per_channel as u32,
        volts_per_count: frame.volts_per_count,
        samples: i16_le_bytes(&frame.samples),
        waveform: Some(waveform.clone()),
    }
}

/// The air a recording was made in, as read at its point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Air {
    /// Temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, percent, when the sensor measures it.
    pub relative_humidity_pct: Option<f64>,
}

impl Air {
    /// Air absorption at the centre of `waveform`'s chirp (its sample rate / 10 when it
    /// is not a chirp), dB/m; 50 % humidity assumed when none was read
    /// ([`crate::acoustics::ASSUMED_RELATIVE_HUMIDITY_PCT`]).
    pub fn absorption_db_m(&self, waveform: &v1::Waveform) -> f64 {
        crate::acoustics::air_absorption_db_m(
            centre_frequency_hz(waveform),
            self.temperature_c,
            self.relative_humidity_pct
                .unwrap_or(crate::acoustics::ASSUMED_RELATIVE_HUMIDITY_PCT),
        )
    }
}

/// The centre frequency of a fired waveform, Hz: the chirp's mid-band, or a tenth of the
/// sample rate for samples of unknown origin.
pub fn centre_frequency_hz(waveform: &v1::Waveform) -> f64 {
    match &waveform.chirp {
        Some(c) => (c.start_hz + c.end_hz) / 2.0,
        None => waveform.sample_rate_hz / 10.0,
    }
}

/// The `16UC1` depth image of a capture.
pub fn depth_image(f: &DepthFrame) -> foxglove::RawImage {
    let mut data = Vec::with_capacity(f.depth.len() * 2);
    for d in &f.depth {
        data.extend_from_slice(&d.to_le_bytes());
    }
    foxglove::RawImage {
        timestamp: Some(f.acquired_at.to_proto()),
        frame_id: frames::DEPTH_CAMERA.into(),
        width: f.intrinsics.width,
        height: f.intrinsics.height,
        encoding: "16UC1".into(),
        step: f.intrinsics.width * 2,
        data: Bytes::from(data),
    }
}

/// The `mono8` confidence image of a capture.
pub fn confidence_image(f: &DepthFrame) -> foxglove::RawImage {
    foxglove::RawImage {
        timestamp: Some(f.acquired_at.to_proto()),
        frame_id: frames::DEPTH_CAMERA.into(),
        width: f.intrinsics.width,
        height: f.intrinsics.height,
        encoding: "mono8".into(),
        step: f.intrinsics.width,
        data: Bytes::copy_from_slice(&f.confidence),
    }
}

/// The `rgb8` colour image of a capture, if it has one.
pub fn color_image(f: &DepthFrame) -> Option<foxglove::RawImage> {
    let c = f.color.as_ref()?;
    Some(foxglove::RawImage {
        timestamp: Some(f.acquired_at.to_proto()),
        frame_id: frames::COLOR_CAMERA.into(),
        width: c.intrinsics.width,
        height: c.intrinsics.height,
        encoding: "rgb8".into(),
        step: c.intrinsics.width * 3,
        data: Bytes::copy_from_slice(&c.rgb),
    })
}

/// The `mono16` infrared image of a capture, if it has one.
pub fn ir_image(f: &DepthFrame) -> Option<foxglove::RawImage> {
    let ir = f.ir.as_ref()?;
    let mut data = Vec::with_capacity(ir.mono16.len() * 2);
    for v in &ir.mono16 {
        data.extend_from_slice(&v.to_le_bytes());
    }
    Some(foxglove::RawImage {
        timestamp: Some(f.acquired_at.to_proto()),
        frame_id: frames::DEPTH_CAMERA.into(),
        width: ir.width,
        height: ir.height,
        encoding: "mono16".into(),
        step: ir.width * 2,
        data: Bytes::from(data),
    })
}

/// A camera stream's calibration for Foxglove: pinhole intrinsics and `plumb_bob`
/// distortion (zeros for an ideal pinhole).
pub fn camera_calibration(
    at: Timestamp,
    frame_id: &str,
    k: &Intrinsics,
    distortion: Distortion,
) -> foxglove::CameraCalibration {
    foxglove::CameraCalibration {
        timestamp: Some(at.to_proto()),
        frame_id: frame_id.into(),
        width: k.width,
        height: k.height,
        distortion_model: "plumb_bob".into(),
        d: distortion.to_plumb_bob().to_vec(),
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// The scan context of a depth capture.
pub fn depth_capture(f: &DepthFrame, ctx: &CaptureContext, frame_index: u32) -> v1::DepthCapture {
    v1::DepthCapture {
        timestamp: Some(f.acquired_at.to_proto()),
        context: Some(ctx.to_proto()),
        frame_index,
        depth_unit_mm: f.depth_unit_mm,
        depth_to_color_rotation: f.depth_to_color.rotation.to_vec(),
        depth_to_color_translation_mm: f.depth_to_color.translation_mm.to_vec(),
    }
}

/// The gantry pose as a Foxglove transform `rig` → `vine`, in metres. The rig frame has
/// the array at its origin; the gantry moves the vine in x and y.
pub fn gantry_pose(at: Timestamp, p: &Position) -> foxglove::FrameTransform {
    foxglove::FrameTransform {
        timestamp: Some(at.to_proto()),
        parent_frame_id: frames::RIG.into(),
        child_frame_id: frames::VINE.into(),
        translation: Some(foxglove::Vector3 {
            x: p.x_mm / 1000.0,
            y: p.y_mm / 1000.0,
            z: 0.0,
        }),
        rotation: Some(foxglove::Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

/// The static transforms of the rig: `rig` → `array` (identity), `rig` →
/// `depth_camera` at `camera_mount_mm` (optical frame: 180° about x, see
/// [`crate::topics::frames`]), and `depth_camera` → `color_camera` (the camera's
/// depth-to-colour extrinsics).
pub fn static_transforms(
    at: Timestamp,
    camera_mount_mm: [f64; 3],
    depth_to_color: &crate::capture::Extrinsics,
) -> Vec<foxglove::FrameTransform> {
    let tf = |parent: &str, child: &str, t: [f64; 3], q: [f64; 4]| foxglove::FrameTransform {
        timestamp: Some(at.to_proto()),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(foxglove::Vector3 {
            x: t[0],
            y: t[1],
            z: t[2],
        }),
        rotation: Some(foxglove::Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        }),
    };
    let m = camera_mount_mm;
    let c = depth_to_color.translation_mm;
    vec![
        tf(frames::RIG, frames::ARRAY, [0.0; 3], [0.0, 0.0, 0.0, 1.0]),
        tf(
            frames::RIG,
            frames::DEPTH_CAMERA,
            [m[0] / 1000.0, m[1] / 1000.0, -m[2] / 1000.0],
            [1.0, 0.0, 0.0, 0.0],
        ),
        tf(
            frames::DEPTH_CAMERA,
            frames::COLOR_CAMERA,
            [c[0] / 1000.0, c[1] / 1000.0, c[2] / 1000.0],
            depth_to_color.quaternion(),
        ),
    ]
}

/// An environment reading.
pub fn env_reading(r: &EnvReading, sensor: &str) -> v1::EnvReading {
    v1::EnvReading {
        timestamp: Some(r.acquired_at.to_proto()),
        temperature_c: r.temperature_c,
        relative_humidity_pct: r.relative_humidity_pct,
        sensor: sensor.into(),
    }
}

/// An event for the `/events` topic.
pub fn log(
    at: Timestamp,
    level: foxglove::LogLevel,
    message: impl Into<String>,
    name: &str,
) -> foxglove::Log {
    foxglove::Log {
        timestamp: Some(at.to_proto()),
        level: level as i32,
        message: message.into(),
        name: name.into(),
        file: String::new(),
        line: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::waveform::Chirp;
    use prost::Message;

    #[test]
    fn samples_round_trip_through_le_bytes() {
        let s = vec![0i16, 1, -1, i16::MAX, i16::MIN, 1234];
        assert_eq!(i16_from_le_bytes(&i16_le_bytes(&s)).unwrap(), s);
        assert_eq!(i16_from_le_bytes(&[1, 2, 3]), None);
    }

    #[test]
    fn acoustic_recording_round_trips_through_protobuf() {
        let frame = AcousticFrame {
            acquired_at: Timestamp(5_000_000_007),
            sample_rate_hz: 225_000.0,
            channel_count: 2,
            samples_per_channel: 3,
            volts_per_count: 10.0 / 32768.0,
            samples: vec![1, 2, 3, -4, -5, -6],
        };
        let ctx = CaptureContext {
            scan_id: "s".into(),
            phase: "static".into(),
            phase_index: 0,
            point: ScanPoint {
                index: 7,
                grid_x: 7,
                grid_y: 0,
                position: Position::new(610.0, 500.0),
            },
            gantry_position: Position::new(610.0, 500.0),
        };
        let w = waveform(&Chirp::default().to_waveform(2, 1.0));
        let msg = acoustic_recording(
            &frame,
            &ctx,
            3,
            Air {
                temperature_c: 23.0,
                relative_humidity_pct: None,
            },
            &w,
        );
        let back = v1::AcousticRecording::decode(msg.encode_to_vec().as_slice()).unwrap();
        assert_eq!(back.recording_index, 3);
        assert_eq!(back.context.as_ref().unwrap().point_index, 7);
        assert_eq!(i16_from_le_bytes(&back.samples).unwrap(), frame.samples);
        assert_eq!(back.waveform.unwrap().samples_per_channel, 750);
        assert!((back.speed_of_sound_m_s - 345.18).abs() < 0.01);
    }

    #[test]
    fn pose_is_in_metres() {
        let t = gantry_pose(Timestamp(1), &Position::new(700.0, 250.0));
        let tr = t.translation.unwrap();
        assert_eq!((tr.x, tr.y, tr.z), (0.7, 0.25, 0.0));
    }
}
