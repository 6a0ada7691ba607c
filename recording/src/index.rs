//! The index by scan point, built in one linear pass over the messages in file order.
//!
//! Why one pass and not the summary's chunk and message indexes: the scan point of a
//! capture is inside its payload (the `ScanContext`), not in any MCAP index, so every
//! message has to be decoded anyway; and the gantry pose and the environment reading
//! carry no context at all: they belong to the point whose captures follow them in the
//! file (the engine writes pose → reading → depth frames → recordings per point), an
//! order only a pass over the file sees. The summary is still used for what it indexes
//! well: channels and schemas, metadata, attachments, and per-channel message counts,
//! which are checked against the pass.

use crate::error::ReadError;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use vinescan_protocol::capture::EnvReading;
use vinescan_protocol::convert::CaptureContext;
use vinescan_protocol::decode::{
    self, AcousticRecord, ColorParts, DecodeError, DepthParts, DepthRecord, Event, Pose,
};
use vinescan_protocol::plan::ScanPlan;
use vinescan_protocol::proto::{foxglove, v1};
use vinescan_protocol::topics::{self, Stream};

/// Everything recorded at one point of one phase.
#[derive(Debug, Clone, PartialEq)]
pub struct PointRecord {
    /// Index of the phase in the plan, from 0.
    pub phase_index: u32,
    /// Index of the point in the phase, from 0, in visiting order.
    pub point_index: u32,
    /// The scan context of the point's first capture.
    pub context: CaptureContext,
    /// The gantry pose recorded on arrival, if any.
    pub pose: Option<Pose>,
    /// The environment reading taken at the point, if any.
    pub env: Option<EnvReading>,
    /// The acoustic recordings, by recording index.
    pub recordings: Vec<AcousticRecord>,
    /// The depth captures, by frame index.
    pub depth_frames: Vec<DepthRecord>,
}

/// The decoded messages of a file.
#[derive(Debug, Default)]
pub(crate) struct Index {
    pub points: Vec<PointRecord>,
    pub events: Vec<Event>,
    pub topic_counts: BTreeMap<String, u64>,
}

/// The messages of one depth capture, gathered by their shared log time.
#[derive(Default)]
struct DepthGroup {
    topic: String,
    slot: Option<usize>,
    capture: Option<v1::DepthCapture>,
    calibration: Option<foxglove::CameraCalibration>,
    depth: Option<foxglove::RawImage>,
    confidence: Option<foxglove::RawImage>,
    color_calibration: Option<foxglove::CameraCalibration>,
    color: Option<foxglove::RawImage>,
    ir: Option<foxglove::RawImage>,
}

/// Builds the [`Index`] from messages fed in file order.
pub(crate) struct Builder<'a> {
    path: &'a Path,
    plan: Option<&'a ScanPlan>,
    scan_id: &'a str,
    index: Index,
    slots: HashMap<(u32, u32), usize>,
    pending_pose: Option<Pose>,
    pending_env: Option<EnvReading>,
    depth: BTreeMap<u64, DepthGroup>,
}

impl<'a> Builder<'a> {
    /// A builder for the file at `path` of scan `scan_id`, checked against `plan`.
    pub fn new(path: &'a Path, scan_id: &'a str, plan: Option<&'a ScanPlan>) -> Self {
        Self {
            path,
            plan,
            scan_id,
            index: Index::default(),
            slots: HashMap::new(),
            pending_pose: None,
            pending_env: None,
            depth: BTreeMap::new(),
        }
    }

    fn message_error(&self, topic: &str, log_time: u64, error: DecodeError) -> ReadError {
        ReadError::Message {
            path: self.path.to_owned(),
            topic: topic.to_owned(),
            log_time,
            error: Box::new(error),
        }
    }

    fn inconsistent(&self, topic: &str, log_time: u64, reason: String) -> ReadError {
        ReadError::Inconsistent {
            path: self.path.to_owned(),
            topic: topic.to_owned(),
            log_time,
            reason,
        }
    }

    /// One message on `topic` (of `stream`, `None` for a topic vinescan does not write,
    /// which is only counted).
    pub fn add(
        &mut self,
        topic: &str,
        stream: Option<Stream>,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), ReadError> {
        *self.index.topic_counts.entry(topic.to_owned()).or_default() += 1;
        let Some(stream) = stream else {
            return Ok(());
        };
        let err = |b: &Self, e| b.message_error(topic, log_time, e);
        if stream == topics::ACOUSTIC {
            let m: v1::AcousticRecording =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            let r = decode::acoustic_recording(&m, self.plan).map_err(|e| err(self, e))?;
            let slot = self.slot(&r.context, topic, log_time)?;
            self.index.points[slot].recordings.push(r);
        } else if stream == topics::DEPTH_CAPTURE {
            let m: v1::DepthCapture =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            let ctx = decode::capture_context(stream.schema, m.context.as_ref(), self.plan)
                .map_err(|e| err(self, e))?;
            let slot = self.slot(&ctx, topic, log_time)?;
            let group = self.group(log_time, topic);
            group.slot = Some(slot);
            let dup = group.capture.replace(m).is_some();
            self.no_duplicate(dup, topic, log_time)?;
        } else if stream == topics::DEPTH_CALIBRATION || stream == topics::COLOR_CALIBRATION {
            let m: foxglove::CameraCalibration =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            let group = self.group(log_time, topic);
            let field = if stream == topics::DEPTH_CALIBRATION {
                &mut group.calibration
            } else {
                &mut group.color_calibration
            };
            let dup = field.replace(m).is_some();
            self.no_duplicate(dup, topic, log_time)?;
        } else if stream == topics::DEPTH_IMAGE
            || stream == topics::DEPTH_CONFIDENCE
            || stream == topics::COLOR_IMAGE
            || stream == topics::IR_IMAGE
        {
            let m: foxglove::RawImage =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            let group = self.group(log_time, topic);
            let field = if stream == topics::DEPTH_IMAGE {
                &mut group.depth
            } else if stream == topics::DEPTH_CONFIDENCE {
                &mut group.confidence
            } else if stream == topics::COLOR_IMAGE {
                &mut group.color
            } else {
                &mut group.ir
            };
            let dup = field.replace(m).is_some();
            self.no_duplicate(dup, topic, log_time)?;
        } else if stream == topics::GANTRY_POSE {
            let m: foxglove::FrameTransform =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            self.pending_pose = Some(decode::gantry_pose(&m).map_err(|e| err(self, e))?);
        } else if stream == topics::ENV {
            let m: v1::EnvReading =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            self.pending_env = Some(decode::env_reading(&m).map_err(|e| err(self, e))?);
        } else if stream == topics::EVENTS {
            let m: foxglove::Log =
                decode::protobuf(stream.schema, data).map_err(|e| err(self, e))?;
            let e = decode::event(&m).map_err(|e| err(self, e))?;
            self.index.events.push(e);
        } else if stream == topics::SCAN_STATUS {
            decode::protobuf::<v1::ScanStatus>(stream.schema, data).map_err(|e| err(self, e))?;
        } else if stream == topics::TF_STATIC {
            decode::protobuf::<foxglove::FrameTransform>(stream.schema, data)
                .map_err(|e| err(self, e))?;
        }
        Ok(())
    }

    fn no_duplicate(&self, dup: bool, topic: &str, log_time: u64) -> Result<(), ReadError> {
        if dup {
            Err(self.inconsistent(
                topic,
                log_time,
                "a second message at the same log time: one depth capture per time".into(),
            ))
        } else {
            Ok(())
        }
    }

    fn group(&mut self, log_time: u64, topic: &str) -> &mut DepthGroup {
        self.depth.entry(log_time).or_insert_with(|| DepthGroup {
            topic: topic.to_owned(),
            ..DepthGroup::default()
        })
    }

    /// The point of `ctx`, created on its first capture; the pose and reading seen since
    /// the last capture belong to it.
    fn slot(
        &mut self,
        ctx: &CaptureContext,
        topic: &str,
        log_time: u64,
    ) -> Result<usize, ReadError> {
        if ctx.scan_id != self.scan_id {
            return Err(self.inconsistent(
                topic,
                log_time,
                format!(
                    "a capture of scan `{}` in the file of scan `{}`",
                    ctx.scan_id, self.scan_id
                ),
            ));
        }
        let key = (ctx.phase_index, ctx.point.index);
        let slot = match self.slots.get(&key) {
            Some(&s) => s,
            None => {
                self.index.points.push(PointRecord {
                    phase_index: key.0,
                    point_index: key.1,
                    context: ctx.clone(),
                    pose: None,
                    env: None,
                    recordings: Vec::new(),
                    depth_frames: Vec::new(),
                });
                self.slots.insert(key, self.index.points.len() - 1);
                self.index.points.len() - 1
            }
        };
        let point = &mut self.index.points[slot];
        if let Some(p) = self.pending_pose.take() {
            point.pose = Some(p);
        }
        if let Some(r) = self.pending_env.take() {
            point.env = Some(r);
        }
        Ok(slot)
    }

    /// Assembles the depth captures and orders each point's captures.
    pub fn finish(mut self) -> Result<Index, ReadError> {
        let groups = std::mem::take(&mut self.depth);
        for (log_time, g) in groups {
            let missing = |what: &str| {
                self.inconsistent(
                    &g.topic,
                    log_time,
                    format!("a depth capture without its {what} at the same log time"),
                )
            };
            let (Some(slot), Some(capture)) = (g.slot, g.capture.as_ref()) else {
                return Err(missing("/depth/capture"));
            };
            let calibration = g
                .calibration
                .as_ref()
                .ok_or_else(|| missing("/depth/calibration"))?;
            let depth = g.depth.as_ref().ok_or_else(|| missing("/depth/image"))?;
            let confidence = g
                .confidence
                .as_ref()
                .ok_or_else(|| missing("/depth/confidence"))?;
            let color = match (&g.color_calibration, &g.color) {
                (None, None) => None,
                (Some(calibration), Some(image)) => Some(ColorParts { calibration, image }),
                (None, Some(_)) => return Err(missing("/color/calibration")),
                (Some(_), None) => return Err(missing("/color/image")),
            };
            let parts = DepthParts {
                capture,
                calibration,
                depth,
                confidence,
                color,
                ir: g.ir.as_ref(),
            };
            let record = decode::depth_frame(&parts, self.plan)
                .map_err(|e| self.message_error(&g.topic, log_time, e))?;
            self.index.points[slot].depth_frames.push(record);
        }
        for p in &mut self.index.points {
            p.recordings.sort_by_key(|r| r.recording_index);
            p.depth_frames.sort_by_key(|d| d.frame_index);
        }
        Ok(self.index)
    }
}
