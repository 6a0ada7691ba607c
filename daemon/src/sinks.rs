//! Where captures go. The engine emits each capture once, in domain terms
//! ([`Capture`]); [`Sinks`] encodes it once into protobuf messages ([`Encoded`]) and hands
//! them to the recorder, which never drops (it back-pressures the scan), and to every live
//! path ([`LiveSink`]: Zenoh, the Foxglove WebSocket), which never waits and counts what it
//! drops. This is the one place where captures become messages.

use crate::recorder::{Recorder, RecorderError};
use bytes::Bytes;
use prost::Message;
use vinescan_protocol::capture::{AcousticFrame, DepthFrame, EnvReading, Extrinsics, Position};
use vinescan_protocol::convert::{self, CaptureContext};
use vinescan_protocol::proto::foxglove::LogLevel;
use vinescan_protocol::proto::v1;
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics::{self, frames, Stream};

/// One capture of the scan, as the engine sees it.
#[derive(Debug)]
pub enum Capture<'a> {
    /// The rig's static transforms, at the start of a scan.
    StaticTransforms {
        /// When.
        at: Timestamp,
        /// Depth camera position in the rig frame, mm.
        camera_mount_mm: [f64; 3],
        /// The camera's depth-to-colour extrinsics.
        depth_to_color: &'a Extrinsics,
    },
    /// The gantry idle at a point.
    Pose {
        /// When.
        at: Timestamp,
        /// Where, as the controller reports it.
        position: &'a Position,
    },
    /// A temperature reading.
    Env {
        /// The reading.
        reading: &'a EnvReading,
        /// The sensor's model.
        sensor: &'a str,
    },
    /// A depth capture (depth, confidence, colour and their calibrations).
    Depth {
        /// The frame.
        frame: &'a DepthFrame,
        /// Where in the scan.
        ctx: &'a CaptureContext,
        /// Index at the point, from 0.
        index: u32,
    },
    /// An acoustic recording.
    Recording {
        /// The record.
        frame: &'a AcousticFrame,
        /// Where in the scan.
        ctx: &'a CaptureContext,
        /// Index at the point, from 0.
        index: u32,
        /// The point's air (temperature, humidity).
        air: convert::Air,
        /// The fired waveform, encoded once per scan.
        waveform: &'a v1::Waveform,
    },
    /// An event for people.
    Event {
        /// When.
        at: Timestamp,
        /// How serious.
        level: LogLevel,
        /// What happened.
        text: &'a str,
    },
    /// The scan's status.
    Status {
        /// When.
        at: Timestamp,
        /// The status.
        status: &'a v1::ScanStatus,
    },
    /// The quality gates of one acquisition.
    Quality {
        /// When the acquisition was taken.
        at: Timestamp,
        /// The measures, as recorded.
        msg: &'a v1::RecordingQuality,
    },
    /// Every recording of a point is in (no message: it tells the processing sink to
    /// process the point).
    PointDone {
        /// Which point.
        ctx: &'a CaptureContext,
        /// When: the log time of the messages the processing made since the last point
        /// end (their own stamps stay in their payloads), so that the file stays in
        /// log-time order.
        at: Timestamp,
    },
}

/// One encoded message: its stream, log time (the acquisition time) and payload.
#[derive(Debug, Clone)]
pub struct Encoded {
    /// The stream.
    pub stream: &'static Stream,
    /// Log time.
    pub at: Timestamp,
    /// Protobuf bytes, the same on every sink.
    pub payload: Bytes,
}

impl Encoded {
    /// `msg` encoded once for `stream`, logged at `at`.
    pub fn new<M: Message>(stream: &'static Stream, at: Timestamp, msg: &M) -> Self {
        Self {
            stream,
            at,
            payload: Bytes::from(msg.encode_to_vec()),
        }
    }
}

fn enc<M: Message>(stream: &'static Stream, at: Timestamp, msg: &M) -> Encoded {
    Encoded::new(stream, at, msg)
}

impl Capture<'_> {
    /// The messages of this capture, in the order they are recorded.
    pub fn encode(&self) -> Vec<Encoded> {
        match self {
            Capture::StaticTransforms {
                at,
                camera_mount_mm,
                depth_to_color,
            } => convert::static_transforms(*at, *camera_mount_mm, depth_to_color)
                .iter()
                .map(|tf| enc(&topics::TF_STATIC, *at, tf))
                .collect(),
            Capture::Pose { at, position } => vec![enc(
                &topics::GANTRY_POSE,
                *at,
                &convert::gantry_pose(*at, position),
            )],
            Capture::Env { reading, sensor } => vec![enc(
                &topics::ENV,
                reading.acquired_at,
                &convert::env_reading(reading, sensor),
            )],
            Capture::Depth { frame, ctx, index } => {
                let t = frame.acquired_at;
                let mut v = vec![
                    enc(
                        &topics::DEPTH_CAPTURE,
                        t,
                        &convert::depth_capture(frame, ctx, *index),
                    ),
                    enc(
                        &topics::DEPTH_CALIBRATION,
                        t,
                        &convert::camera_calibration(
                            t,
                            frames::DEPTH_CAMERA,
                            &frame.intrinsics,
                            frame.distortion,
                        ),
                    ),
                    enc(&topics::DEPTH_IMAGE, t, &convert::depth_image(frame)),
                    enc(
                        &topics::DEPTH_CONFIDENCE,
                        t,
                        &convert::confidence_image(frame),
                    ),
                ];
                if let (Some(img), Some(c)) = (convert::color_image(frame), frame.color.as_ref()) {
                    v.push(enc(
                        &topics::COLOR_CALIBRATION,
                        t,
                        &convert::camera_calibration(
                            t,
                            frames::COLOR_CAMERA,
                            &c.intrinsics,
                            c.distortion,
                        ),
                    ));
                    v.push(enc(&topics::COLOR_IMAGE, t, &img));
                }
                if let Some(img) = convert::ir_image(frame) {
                    v.push(enc(&topics::IR_IMAGE, t, &img));
                }
                v
            }
            Capture::Recording {
                frame,
                ctx,
                index,
                air,
                waveform,
            } => vec![enc(
                &topics::ACOUSTIC,
                frame.acquired_at,
                &convert::acoustic_recording(frame, ctx, *index, *air, waveform),
            )],
            Capture::Event { at, level, text } => vec![enc(
                &topics::EVENTS,
                *at,
                &convert::log(*at, *level, *text, "vinescan.engine"),
            )],
            Capture::Status { at, status } => vec![enc(&topics::SCAN_STATUS, *at, *status)],
            Capture::Quality { at, msg } => vec![enc(&topics::ACOUSTIC_QUALITY, *at, *msg)],
            Capture::PointDone { .. } => Vec::new(),
        }
    }
}

/// Messages a worker thread (the live processing, the live berry search) leaves for
/// the scan to record and publish at its next point end.
#[derive(Debug, Default)]
pub struct Outbox(std::sync::Mutex<Vec<Encoded>>);

impl Outbox {
    /// Leaves `messages`, in order, after those already left.
    pub fn put(&self, messages: impl IntoIterator<Item = Encoded>) {
        if let Ok(mut v) = self.0.lock() {
            v.extend(messages);
        }
    }

    /// The messages left since the last take, in order.
    pub fn take(&self) -> Vec<Encoded> {
        self.0
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    }
}

/// Gantry poses a [`LiveLatch`] keeps: the live volume's clouds are stamped with
/// their data's time, a point or more late (up to `[processing] live_queue_points`,
/// default 16), so a viewer that joins needs the recent poses to place them; 64 covers
/// four times the default lag and fits a viewer's queue (`foxglove.queue_depth`,
/// default 256).
pub const LATCHED_POSES: usize = 64;

/// What is kept for live subscribers that come late or lost messages on a congested link:
/// the latest scan's static transforms (a transform stamped other than the kept ones
/// starts a new set, a new scan's), the last [`LATCHED_POSES`] gantry poses and the
/// latest scan status.
#[derive(Debug, Default)]
pub struct LiveLatch {
    statics: std::sync::Mutex<Vec<(Timestamp, Bytes)>>,
    poses: std::sync::Mutex<std::collections::VecDeque<(Timestamp, Bytes)>>,
    status: std::sync::Mutex<Option<(Timestamp, Bytes)>>,
}

impl LiveLatch {
    /// Keeps `payload` if it is a static transform, a gantry pose or a scan status.
    pub fn keep(&self, stream: &Stream, at: Timestamp, payload: &Bytes) {
        if stream.name == topics::SCAN_STATUS.name {
            if let Ok(mut l) = self.status.lock() {
                *l = Some((at, payload.clone()));
            }
        } else if stream.name == topics::TF_STATIC.name {
            if let Ok(mut l) = self.statics.lock() {
                if l.first().is_some_and(|(t, _)| *t != at) {
                    l.clear();
                }
                l.push((at, payload.clone()));
            }
        } else if stream.name == topics::GANTRY_POSE.name {
            if let Ok(mut l) = self.poses.lock() {
                if l.len() == LATCHED_POSES {
                    l.pop_front();
                }
                l.push_back((at, payload.clone()));
            }
        }
    }

    /// The kept static transforms, in the order they came.
    pub fn latest(&self) -> Vec<(Timestamp, Bytes)> {
        self.statics.lock().map(|l| l.clone()).unwrap_or_default()
    }

    /// The latest scan status, if a scan has published one.
    pub fn status(&self) -> Option<(Timestamp, Bytes)> {
        self.status.lock().ok().and_then(|l| l.clone())
    }

    /// The kept gantry poses, oldest first.
    pub fn recent_poses(&self) -> Vec<(Timestamp, Bytes)> {
        self.poses
            .lock()
            .map(|l| l.iter().cloned().collect())
            .unwrap_or_default()
    }
}

/// A live path: takes every encoded message, never waits, and counts what it drops.
pub trait LiveSink: Send + Sync {
    /// Offers a message; returns at once.
    fn offer(&self, m: &Encoded);
    /// Messages dropped so far because a consumer was slow.
    fn dropped(&self) -> u64;
}

impl LiveSink for crate::live::LivePublisher {
    fn offer(&self, m: &Encoded) {
        crate::live::LivePublisher::offer(self, m.stream, m.at, m.payload.clone());
    }
    fn dropped(&self) -> u64 {
        crate::live::LivePublisher::dropped(self)
    }
}

impl LiveSink for crate::foxglove_ws::FoxgloveServer {
    fn offer(&self, m: &Encoded) {
        crate::foxglove_ws::FoxgloveServer::offer(self, m.stream, m.at, m.payload.clone());
    }
    fn dropped(&self) -> u64 {
        crate::foxglove_ws::FoxgloveServer::dropped(self)
    }
}

/// `messages` logged no earlier than `at` (a message made from earlier data is recorded
/// when it is ready; its payload keeps the data's own time).
pub fn logged_at(mut messages: Vec<Encoded>, at: Timestamp) -> Vec<Encoded> {
    for m in &mut messages {
        m.at = m.at.max(at);
    }
    messages
}

/// The sinks of one scan.
pub struct Sinks<'a> {
    /// The MCAP recorder: every message, in order; waits when the disk is slow.
    pub recorder: &'a Recorder,
    /// The live paths.
    pub live: Vec<&'a dyn LiveSink>,
    /// The processing sink, if the scan processes points live: it gets the domain
    /// captures, not messages; waits only when its queue is full.
    pub processing: Option<&'a dyn crate::processing_sink::PointFeed>,
    /// The live berry search, if the scan has one: it gets the depth frames and never
    /// makes the scan wait.
    pub depth: Option<&'a dyn crate::live_berries::DepthFeed>,
}

impl Sinks<'_> {
    /// Encodes `capture` once, records every message, offers each to the live paths,
    /// and hands recordings and point ends to the processing sink. Fails only when the
    /// recording fails.
    ///
    /// At a point's end, the messages the live processing and the berry search have
    /// made since the last one (voxels, berries) are recorded and offered too.
    pub async fn emit(&self, capture: Capture<'_>) -> Result<(), RecorderError> {
        let mut messages = capture.encode();
        if let Some(d) = self.depth {
            match &capture {
                Capture::Depth { frame, .. } => d.offer(frame),
                Capture::PointDone { at, .. } => messages.extend(logged_at(d.take_messages(), *at)),
                _ => {}
            }
        }
        if let Some(p) = self.processing {
            match &capture {
                Capture::Recording {
                    frame,
                    ctx,
                    index,
                    air,
                    ..
                } => p.recording(ctx, *index, frame, *air),
                Capture::PointDone { ctx, at } => {
                    p.point_done(ctx).await;
                    messages.extend(logged_at(p.take_messages(), *at));
                }
                _ => {}
            }
        }
        self.emit_encoded(&messages).await
    }

    /// Records every message in order and offers each to the live paths.
    pub async fn emit_encoded(&self, messages: &[Encoded]) -> Result<(), RecorderError> {
        for m in messages {
            self.recorder
                .write(m.stream, m.at, m.payload.clone())
                .await?;
            for l in &self.live {
                l.offer(m);
            }
        }
        Ok(())
    }

    /// Closes the recording's open chunk and syncs it (see [`Recorder::checkpoint`]): what
    /// was emitted before survives a crash.
    pub async fn checkpoint(&self) -> Result<(), RecorderError> {
        self.recorder.checkpoint().await
    }

    /// A checkpoint at a point's end ([`Recorder::checkpoint_point`]): after a write
    /// error the file is closed validly here.
    pub async fn checkpoint_point(&self) -> Result<(), RecorderError> {
        self.recorder.checkpoint_point().await
    }

    /// The live processing's progress, if the scan is processed live.
    pub fn processing_progress(&self) -> Option<crate::processing_sink::ProcessingProgress> {
        self.processing.map(|p| p.progress())
    }

    /// Live messages dropped so far over every live path.
    pub fn live_dropped(&self) -> u64 {
        self.live.iter().map(|l| l.dropped()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::capture::Intrinsics;

    #[test]
    fn the_latch_keeps_the_scans_static_transforms_the_recent_poses_and_the_latest_status() {
        let latch = LiveLatch::default();
        let b = |x: u8| Bytes::from(vec![x]);
        latch.keep(&topics::TF_STATIC, Timestamp(1), &b(1));
        latch.keep(&topics::TF_STATIC, Timestamp(1), &b(2));
        latch.keep(&topics::ENV, Timestamp(1), &b(3));
        for i in 0..LATCHED_POSES as u64 + 5 {
            latch.keep(&topics::GANTRY_POSE, Timestamp(10 + i), &b(4));
        }
        assert_eq!(latch.latest().len(), 2);
        let poses = latch.recent_poses();
        assert_eq!(poses.len(), LATCHED_POSES);
        assert_eq!(poses[0].0, Timestamp(15), "the oldest were let go");
        assert!(latch.status().is_none());
        latch.keep(&topics::SCAN_STATUS, Timestamp(7), &b(5));
        latch.keep(&topics::SCAN_STATUS, Timestamp(8), &b(6));
        assert_eq!(
            latch.status(),
            Some((Timestamp(8), b(6))),
            "only the latest"
        );
        assert!(poses.windows(2).all(|w| w[0].0 < w[1].0));
        // A new scan's static transforms replace the old ones.
        latch.keep(&topics::TF_STATIC, Timestamp(99), &b(5));
        assert_eq!(latch.latest(), vec![(Timestamp(99), b(5))]);
    }

    #[test]
    fn a_depth_capture_is_its_images_and_calibrations_at_one_time() {
        let k = Intrinsics::from_fov(4, 2, 60.0, 40.0);
        let frame = DepthFrame {
            acquired_at: Timestamp(7),
            intrinsics: k,
            distortion: vinescan_protocol::capture::Distortion::None,
            depth: vec![0; 8],
            depth_unit_mm: 1.0,
            confidence: vec![0; 8],
            color: Some(vinescan_protocol::capture::ColorImage {
                intrinsics: k,
                distortion: vinescan_protocol::capture::Distortion::None,
                rgb: vec![0; 24],
            }),
            ir: Some(vinescan_protocol::capture::IrImage {
                width: 4,
                height: 2,
                mono16: vec![0; 8],
            }),
            depth_to_color: Extrinsics::IDENTITY,
        };
        let ctx = CaptureContext {
            scan_id: "s".into(),
            phase: "static".into(),
            phase_index: 0,
            point: vinescan_protocol::plan::ScanPoint {
                index: 0,
                grid_x: 0,
                grid_y: 0,
                position: Position::new(1.0, 2.0),
            },
            gantry_position: Position::new(1.0, 2.0),
        };
        let m = Capture::Depth {
            frame: &frame,
            ctx: &ctx,
            index: 0,
        }
        .encode();
        let names: Vec<_> = m.iter().map(|e| e.stream.name).collect();
        assert_eq!(
            names,
            [
                "depth/capture",
                "depth/calibration",
                "depth/image",
                "depth/confidence",
                "color/calibration",
                "color/image",
                "ir/image"
            ]
        );
        assert!(m.iter().all(|e| e.at == Timestamp(7)));
    }
}
