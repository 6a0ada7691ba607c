//! # vinescan-recording
//!
//! Reads a closed vinescan MCAP recording back: its metadata records (`vinescan`,
//! `scan_plan`, `devices`, `scan_outcome`), its attachments (`config.toml`,
//! `scan_plan.json`), and every message decoded into the domain types of
//! `vinescan-protocol` (with [`vinescan_protocol::decode`]) and indexed by scan point:
//! per `(phase_index, point_index)`, in visiting order, the acoustic recordings with their
//! context, the depth frames, the environment reading and the gantry pose.
//!
//! [`ScanFile::open`] reads the whole file and decodes it in one linear pass (see
//! [`index`] for why), keeping the decoded scan in memory: about the size of the raw
//! samples (≈ 0.5 GB for the default 216 × 20 scan). [`ScanStream`] reads the acoustic
//! recordings point by point instead, in memory for one point (see [`stream`]). Any problem is a [`ReadError`] that
//! names the file and what is wrong: not an MCAP file, truncated, no summary, not a
//! vinescan recording, or the topic and log time of a message that does not decode.
//!
//! [`recover()`] turns what a crash left (a `.mcap.part` without summary or footer) into a
//! valid, indexed recording of every complete chunk (see [`mod@recover`]).
//!
//! [`ScanSet`] reads the files of one scan as one: the original and the parts that
//! `vinescan scan --resume` added (`<scan_id>.part<N>.mcap`). **A point is never taken
//! twice:** one complete in an earlier part is final; the partial data of a point left
//! incomplete in an earlier part is ignored in favour of the part that completed it; a
//! point counts as complete only with its end mark *and* every recording and depth frame
//! of the plan (see [`mod@set`]).
//!
//! ```no_run
//! let scan = vinescan_recording::ScanFile::open("scans/sim-2026-12-14T16:55:17.123Z.mcap")?;
//! println!("scan {}: {:?}", scan.scan_id(), scan.scan_outcome());
//! for p in scan.points() {
//!     println!("phase {} point {}: {} recordings", p.phase_index, p.point_index, p.recordings.len());
//! }
//! # Ok::<(), vinescan_recording::ReadError>(())
//! ```

pub mod chunk;
mod error;
pub mod index;
pub mod record_layout;
pub mod recover;
pub mod set;
pub mod stream;

pub use error::ReadError;
pub use index::PointRecord;
pub use recover::{recover, CompletePoint, RecoverError, Recovery};
pub use set::{PointSource, ScanSet, SetError, SetPart};
pub use stream::{ScanStream, StreamedPoint};

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use vinescan_protocol::decode::{AcousticRecord, Event};
use vinescan_protocol::plan::ScanPlan;
use vinescan_protocol::schema::{MESSAGE_ENCODING, SCHEMA_ENCODING};
use vinescan_protocol::topics::{Stream, ALL_STREAMS};

/// Name of the metadata record that makes a file a vinescan recording.
pub const VINESCAN_METADATA: &str = "vinescan";
/// Metadata record with the plan (`json`, `phases`, ...).
pub const SCAN_PLAN_METADATA: &str = "scan_plan";
/// Metadata record with one JSON `DeviceInfo` per role.
pub const DEVICES_METADATA: &str = "devices";
/// Metadata record with how the scan ended (`state`, `message`, ...).
pub const SCAN_OUTCOME_METADATA: &str = "scan_outcome";

/// A metadata record: key → value.
pub type MetadataMap = BTreeMap<String, String>;

/// An attachment of the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Its media type (`application/toml`, ...).
    pub media_type: String,
    /// Its log time, ns.
    pub log_time: u64,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// A closed vinescan recording, read and decoded.
#[derive(Debug)]
pub struct ScanFile {
    path: PathBuf,
    message_count: u64,
    metadata: BTreeMap<String, MetadataMap>,
    attachments: BTreeMap<String, Attachment>,
    plan: Option<ScanPlan>,
    index: index::Index,
    slots: HashMap<(u32, u32), usize>,
}

impl ScanFile {
    /// Reads and decodes the recording at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<ScanFile, ReadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|error| ReadError::Io {
            path: path.to_owned(),
            error,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Decodes a recording already in memory; `path` names it in errors.
    pub fn from_bytes(path: impl Into<PathBuf>, bytes: &[u8]) -> Result<ScanFile, ReadError> {
        let path = path.into();
        let summary = read_summary(&path, bytes)?;
        let corrupt = |what: String, e: mcap::McapError| ReadError::Corrupt {
            path: path.clone(),
            what,
            reason: e.to_string(),
        };
        let mut metadata = BTreeMap::new();
        for idx in &summary.metadata_indexes {
            let m = mcap::read::metadata(bytes, idx)
                .map_err(|e| corrupt(format!("metadata `{}`", idx.name), e))?;
            metadata.insert(m.name, m.metadata);
        }
        let mut attachments = BTreeMap::new();
        for idx in &summary.attachment_indexes {
            let a = mcap::read::attachment(bytes, idx)
                .map_err(|e| corrupt(format!("attachment `{}`", idx.name), e))?;
            attachments.insert(
                a.name,
                Attachment {
                    media_type: a.media_type,
                    log_time: a.log_time,
                    data: a.data.into_owned(),
                },
            );
        }
        let scan_id = vinescan_scan_id(&path, &metadata)?;
        let plan = plan(&path, &metadata)?;
        let streams = channel_streams(&path, &summary)?;
        let mut builder = index::Builder::new(&path, &scan_id, plan.as_ref());
        let messages =
            mcap::MessageStream::new(bytes).map_err(|e| corrupt("data section".into(), e))?;
        let mut message_count = 0u64;
        for m in messages {
            let m =
                m.map_err(|e| corrupt(format!("data section after {message_count} messages"), e))?;
            message_count += 1;
            let stream = streams.get(&m.channel.id).copied().flatten();
            builder.add(&m.channel.topic, stream, m.log_time, &m.data)?;
        }
        let index = builder.finish()?;
        check_counts(&path, &summary, &index.topic_counts, message_count)?;
        let slots = index
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| ((p.phase_index, p.point_index), i))
            .collect();
        Ok(ScanFile {
            path,
            message_count,
            metadata,
            attachments,
            plan,
            index,
            slots,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The scan id (from the `vinescan` metadata).
    pub fn scan_id(&self) -> &str {
        self.vinescan()
            .get("scan_id")
            .map(String::as_str)
            .unwrap_or_default()
    }

    /// A metadata record by name.
    pub fn metadata(&self, name: &str) -> Option<&MetadataMap> {
        self.metadata.get(name)
    }

    /// Names of the metadata records.
    pub fn metadata_names(&self) -> impl Iterator<Item = &str> {
        self.metadata.keys().map(String::as_str)
    }

    /// The `vinescan` record (version, scan id, rig, start time, ...); always present.
    pub fn vinescan(&self) -> &MetadataMap {
        static EMPTY: MetadataMap = BTreeMap::new();
        self.metadata.get(VINESCAN_METADATA).unwrap_or(&EMPTY)
    }

    /// The `scan_plan` record.
    pub fn scan_plan_metadata(&self) -> Option<&MetadataMap> {
        self.metadata(SCAN_PLAN_METADATA)
    }

    /// The `devices` record.
    pub fn devices(&self) -> Option<&MetadataMap> {
        self.metadata(DEVICES_METADATA)
    }

    /// The `scan_outcome` record (`state`, `message`, ...), written when the scan ended.
    pub fn scan_outcome(&self) -> Option<&MetadataMap> {
        self.metadata(SCAN_OUTCOME_METADATA)
    }

    /// The plan, parsed from the `scan_plan` record's `json`, if it has one.
    pub fn plan(&self) -> Option<&ScanPlan> {
        self.plan.as_ref()
    }

    /// An attachment by name (`config.toml`, `scan_plan.json`).
    pub fn attachment(&self, name: &str) -> Option<&Attachment> {
        self.attachments.get(name)
    }

    /// Names of the attachments.
    pub fn attachment_names(&self) -> impl Iterator<Item = &str> {
        self.attachments.keys().map(String::as_str)
    }

    /// Every point with a capture, in the order they were first captured.
    pub fn points(&self) -> &[PointRecord] {
        &self.index.points
    }

    /// `(phase_index, point_index)` of every point, in order.
    pub fn point_keys(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.index
            .points
            .iter()
            .map(|p| (p.phase_index, p.point_index))
    }

    /// The point `point_index` of phase `phase_index`, if anything was captured there.
    pub fn point(&self, phase_index: u32, point_index: u32) -> Option<&PointRecord> {
        self.slots
            .get(&(phase_index, point_index))
            .map(|&i| &self.index.points[i])
    }

    /// Every acoustic recording, point by point.
    pub fn recordings(&self) -> impl Iterator<Item = &AcousticRecord> {
        self.index.points.iter().flat_map(|p| p.recordings.iter())
    }

    /// The `/events` log, in order.
    pub fn events(&self) -> &[Event] {
        &self.index.events
    }

    /// Messages per MCAP topic.
    pub fn topic_counts(&self) -> &BTreeMap<String, u64> {
        &self.index.topic_counts
    }

    /// Messages on `stream`'s topic.
    pub fn count(&self, stream: &Stream) -> u64 {
        self.index
            .topic_counts
            .get(&stream.mcap_topic())
            .copied()
            .unwrap_or(0)
    }

    /// Messages in the file.
    pub fn message_count(&self) -> u64 {
        self.message_count
    }
}

fn read_summary(path: &Path, bytes: &[u8]) -> Result<mcap::Summary, ReadError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            reason: if bytes.is_empty() {
                "the file is empty".into()
            } else {
                "it does not start with the MCAP magic".into()
            },
        });
    }
    if bytes.len() < 2 * mcap::MAGIC.len() || !bytes.ends_with(mcap::MAGIC) {
        return Err(ReadError::Truncated {
            path: path.to_owned(),
            len: bytes.len() as u64,
        });
    }
    match mcap::Summary::read(bytes) {
        Ok(Some(s)) => Ok(s),
        Ok(None) => Err(ReadError::NoSummary {
            path: path.to_owned(),
        }),
        Err(e) => Err(ReadError::Corrupt {
            path: path.to_owned(),
            what: "summary".into(),
            reason: e.to_string(),
        }),
    }
}

fn vinescan_scan_id(
    path: &Path,
    metadata: &BTreeMap<String, MetadataMap>,
) -> Result<String, ReadError> {
    let not = |reason: String| ReadError::NotVinescan {
        path: path.to_owned(),
        reason,
    };
    let v = metadata
        .get(VINESCAN_METADATA)
        .ok_or_else(|| not(format!("no `{VINESCAN_METADATA}` metadata record")))?;
    match v.get("schema_package").map(String::as_str) {
        Some("vinescan.v1") => {}
        other => {
            return Err(not(format!(
                "schema_package is {other:?} in `{VINESCAN_METADATA}`, expected \"vinescan.v1\""
            )))
        }
    }
    match v.get("scan_id") {
        Some(id) if !id.is_empty() => Ok(id.clone()),
        _ => Err(ReadError::Metadata {
            path: path.to_owned(),
            name: VINESCAN_METADATA.into(),
            reason: "no `scan_id`".into(),
        }),
    }
}

fn plan(
    path: &Path,
    metadata: &BTreeMap<String, MetadataMap>,
) -> Result<Option<ScanPlan>, ReadError> {
    let Some(json) = metadata.get(SCAN_PLAN_METADATA).and_then(|m| m.get("json")) else {
        return Ok(None);
    };
    serde_json::from_str(json)
        .map(Some)
        .map_err(|e| ReadError::Metadata {
            path: path.to_owned(),
            name: SCAN_PLAN_METADATA.into(),
            reason: format!("`json` is not a scan plan: {e}"),
        })
}

/// The stream of every channel (`None` for topics vinescan does not write), after
/// checking that a vinescan topic carries its schema as protobuf.
fn channel_streams(
    path: &Path,
    summary: &mcap::Summary,
) -> Result<HashMap<u16, Option<Stream>>, ReadError> {
    let mut out = HashMap::new();
    for (id, ch) in &summary.channels {
        let stream = ALL_STREAMS
            .iter()
            .find(|s| s.mcap_topic() == ch.topic)
            .copied();
        if let Some(s) = stream {
            let schema = ch
                .schema
                .as_ref()
                .map(|s| (s.name.as_str(), s.encoding.as_str()));
            if schema != Some((s.schema, SCHEMA_ENCODING))
                || ch.message_encoding != MESSAGE_ENCODING
            {
                return Err(ReadError::NotVinescan {
                    path: path.to_owned(),
                    reason: format!(
                        "topic {} has schema {schema:?} and message encoding `{}`, expected \
                         ({:?}, {SCHEMA_ENCODING:?}) and `{MESSAGE_ENCODING}`",
                        ch.topic, ch.message_encoding, s.schema
                    ),
                });
            }
        }
        out.insert(*id, stream);
    }
    Ok(out)
}

/// Checks the messages read (`found` in all, `topic_counts` per topic) against the
/// summary's statistics.
pub(crate) fn check_counts(
    path: &Path,
    summary: &mcap::Summary,
    topic_counts: &BTreeMap<String, u64>,
    found: u64,
) -> Result<(), ReadError> {
    let Some(stats) = &summary.stats else {
        return Err(ReadError::Corrupt {
            path: path.to_owned(),
            what: "summary".into(),
            reason: "no statistics record (vinescan writes one)".into(),
        });
    };
    let mismatch = |topic: String, summary: u64, found: u64| ReadError::CountMismatch {
        path: path.to_owned(),
        topic,
        summary,
        found,
    };
    if stats.message_count != found {
        return Err(mismatch("(all)".into(), stats.message_count, found));
    }
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    for (id, &n) in &stats.channel_message_counts {
        let topic = summary
            .channels
            .get(id)
            .map(|c| c.topic.clone())
            .unwrap_or_else(|| format!("(channel {id})"));
        *per_topic.entry(topic).or_default() += n;
    }
    for (topic, n) in per_topic {
        let got = topic_counts.get(&topic).copied().unwrap_or(0);
        if got != n {
            return Err(mismatch(topic, n, got));
        }
    }
    Ok(())
}
