//! A recording's acoustic recordings point by point, streamed from the file: memory for
//! one chunk and one point, not for the whole scan.
//!
//! [`ScanStream::open`] reads only the file's ends: the magic, the summary section (by
//! seeking to the footer) and the metadata records it indexes (by their offsets).
//! [`ScanStream::points`] then reads the data section once, in file order, a chunk at a
//! time, decoding only `/acoustic` messages (every other message is counted, not decoded:
//! a malformed depth image does not stop the acoustic processing) and yields a
//! [`StreamedPoint`] each time the recordings of one point are followed by another's:
//! the engine writes a point's recordings one after another. A point whose recordings
//! are split by another point's (none the engine writes) is yielded once per run, so a
//! caller sees its key twice. At the end of the file the messages per topic are checked
//! against the summary's statistics, as [`crate::ScanFile`] does.
//!
//! Peak memory: the file's summary, one decompressed chunk, and the point being gathered
//! (20 recordings × 12 × 4500 samples ≈ 2.2 MB for the default scan), where
//! [`crate::ScanFile`] holds every point (≈ 0.5 GB decoded, plus the file's bytes).

use crate::error::ReadError;
use crate::{channel_streams, plan, vinescan_scan_id, MetadataMap, SCAN_PLAN_METADATA};
use mcap::sans_io::{LinearReadEvent, LinearReader, SummaryReadEvent, SummaryReader};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use vinescan_protocol::convert::CaptureContext;
use vinescan_protocol::decode::{self, AcousticRecord};
use vinescan_protocol::plan::ScanPlan;
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics::{self, Stream};

/// The acoustic recordings of one point, as one run of consecutive messages in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamedPoint {
    /// Index of the phase in the plan, from 0.
    pub phase_index: u32,
    /// Index of the point in the phase.
    pub point_index: u32,
    /// The scan context of the point's first recording.
    pub context: CaptureContext,
    /// The recordings, sorted by recording index.
    pub recordings: Vec<AcousticRecord>,
}

/// A closed recording opened for streaming: its summary and metadata read, its data
/// section not yet.
#[derive(Debug)]
pub struct ScanStream {
    path: PathBuf,
    file: File,
    metadata: BTreeMap<String, MetadataMap>,
    plan: Option<ScanPlan>,
    scan_id: String,
    summary: mcap::Summary,
    streams: HashMap<u16, Option<Stream>>,
}

impl ScanStream {
    /// Opens the recording at `path`: checks its magic at both ends, reads the summary
    /// and the metadata, and checks that it is a vinescan recording.
    pub fn open(path: impl AsRef<Path>) -> Result<ScanStream, ReadError> {
        let path = path.as_ref().to_owned();
        let io = |error: std::io::Error| ReadError::Io {
            path: path.clone(),
            error,
        };
        let mut file = File::open(&path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let magic = mcap::MAGIC.len() as u64;
        let mut head = vec![0u8; magic.min(len) as usize];
        file.read_exact(&mut head).map_err(io)?;
        if head.as_slice() != mcap::MAGIC {
            return Err(ReadError::NotMcap {
                path,
                reason: if len == 0 {
                    "the file is empty".into()
                } else {
                    "it does not start with the MCAP magic".into()
                },
            });
        }
        let mut tail = vec![0u8; magic as usize];
        let tail_ok = len >= 2 * magic
            && file.seek(SeekFrom::End(-(magic as i64))).is_ok()
            && file.read_exact(&mut tail).is_ok()
            && tail.as_slice() == mcap::MAGIC;
        if !tail_ok {
            return Err(ReadError::Truncated { path, len });
        }
        let corrupt = |what: String, reason: String| ReadError::Corrupt {
            path: path.clone(),
            what,
            reason,
        };
        let summary = read_summary(&mut file, len)
            .map_err(|e| corrupt("summary".into(), e))?
            .ok_or_else(|| ReadError::NoSummary { path: path.clone() })?;
        let mut metadata = BTreeMap::new();
        for idx in &summary.metadata_indexes {
            let m = read_metadata(&mut file, idx)
                .map_err(|e| corrupt(format!("metadata `{}`", idx.name), e))?;
            metadata.insert(m.name, m.metadata);
        }
        let scan_id = vinescan_scan_id(&path, &metadata)?;
        let plan = plan(&path, &metadata)?;
        let streams = channel_streams(&path, &summary)?;
        Ok(ScanStream {
            path,
            file,
            metadata,
            plan,
            scan_id,
            summary,
            streams,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The scan id (from the `vinescan` metadata).
    pub fn scan_id(&self) -> &str {
        &self.scan_id
    }

    /// A metadata record by name.
    pub fn metadata(&self, name: &str) -> Option<&MetadataMap> {
        self.metadata.get(name)
    }

    /// The `scan_plan` record.
    pub fn scan_plan_metadata(&self) -> Option<&MetadataMap> {
        self.metadata(SCAN_PLAN_METADATA)
    }

    /// The plan, parsed from the `scan_plan` record's `json`, if it has one.
    pub fn plan(&self) -> Option<&ScanPlan> {
        self.plan.as_ref()
    }

    /// The attachment `name` (`config.toml`, `scan_plan.json`), read at its index's
    /// offset; `None` if the file has none by that name.
    pub fn attachment(&mut self, name: &str) -> Result<Option<Vec<u8>>, ReadError> {
        let Some(idx) = self
            .summary
            .attachment_indexes
            .iter()
            .find(|a| a.name == name)
            .cloned()
        else {
            return Ok(None);
        };
        read_attachment(&mut self.file, &idx)
            .map(Some)
            .map_err(|reason| ReadError::Corrupt {
                path: self.path.clone(),
                what: format!("attachment `{name}`"),
                reason,
            })
    }

    /// Calls `each` with every message of the data section in file order (its stream,
    /// `None` for a topic vinescan does not write; its log time; its bytes), then checks
    /// the messages per topic against the summary's statistics. Memory for one chunk.
    pub(crate) fn each_message(
        &mut self,
        mut each: impl FnMut(Option<Stream>, u64, &[u8]) -> Result<(), ReadError>,
    ) -> Result<(), ReadError> {
        let path = self.path.clone();
        self.file
            .seek(SeekFrom::Start(0))
            .map_err(|error| ReadError::Io {
                path: path.clone(),
                error,
            })?;
        let mut reader = LinearReader::new();
        let mut topic_counts: BTreeMap<String, u64> = BTreeMap::new();
        let mut count = 0u64;
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| corrupt(&path, count, e.to_string()))? {
                LinearReadEvent::ReadRequest(need) => {
                    let written =
                        self.file
                            .read(reader.insert(need))
                            .map_err(|error| ReadError::Io {
                                path: path.clone(),
                                error,
                            })?;
                    reader.notify_read(written);
                }
                LinearReadEvent::Record { data, opcode } => {
                    match mcap::parse_record(opcode, data) {
                        Ok(mcap::records::Record::Message { header, data }) => {
                            count += 1;
                            let topic = self
                                .summary
                                .channels
                                .get(&header.channel_id)
                                .map(|c| c.topic.clone())
                                .unwrap_or_else(|| format!("(channel {})", header.channel_id));
                            *topic_counts.entry(topic).or_default() += 1;
                            let stream = self.streams.get(&header.channel_id).copied().flatten();
                            each(stream, header.log_time, &data)?;
                        }
                        Ok(_) => {}
                        Err(e) => return Err(corrupt(&path, count, e.to_string())),
                    }
                }
            }
        }
        crate::check_counts(&path, &self.summary, &topic_counts, count)
    }

    /// The acoustic recordings point by point, in file order (see the module docs).
    /// Reads the data section from its start; each call starts over.
    pub fn points(&mut self) -> Points<'_> {
        Points {
            stream: self,
            reader: LinearReader::new(),
            started: false,
            current: None,
            topic_counts: BTreeMap::new(),
            message_count: 0,
            state: State::Reading,
        }
    }
}

/// Where a [`Points`] iterator is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Reading,
    /// The data is read; the counts are still to be checked.
    Check,
    Done,
}

/// The iterator of [`ScanStream::points`].
pub struct Points<'a> {
    stream: &'a mut ScanStream,
    reader: LinearReader,
    started: bool,
    current: Option<StreamedPoint>,
    topic_counts: BTreeMap<String, u64>,
    message_count: u64,
    state: State,
}

impl std::fmt::Debug for Points<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Points")
            .field("path", &self.stream.path)
            .field("message_count", &self.message_count)
            .field("state", &self.state)
            .finish()
    }
}

impl Iterator for Points<'_> {
    type Item = Result<StreamedPoint, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.state {
            State::Done => None,
            State::Check => {
                self.state = State::Done;
                self.check_counts().err().map(Err)
            }
            State::Reading => match self.read_until_point() {
                Ok(Some(p)) => Some(Ok(p)),
                Ok(None) => {
                    self.state = State::Done;
                    self.check_counts().err().map(Err)
                }
                Err(e) => {
                    self.state = State::Done;
                    Some(Err(e))
                }
            },
        }
    }
}

fn corrupt(path: &Path, message_count: u64, reason: String) -> ReadError {
    ReadError::Corrupt {
        path: path.to_owned(),
        what: format!("data section after {message_count} messages"),
        reason,
    }
}

impl Points<'_> {
    /// Reads messages until a point is complete (`Some`) or the file ends (`None`, the
    /// last point handed out first).
    fn read_until_point(&mut self) -> Result<Option<StreamedPoint>, ReadError> {
        if !self.started {
            self.started = true;
            let path = self.stream.path.clone();
            self.stream
                .file
                .seek(SeekFrom::Start(0))
                .map_err(|error| ReadError::Io { path, error })?;
        }
        loop {
            let Some(event) = self.reader.next_event() else {
                if let Some(p) = self.current.take() {
                    self.state = State::Check;
                    return Ok(Some(finish(p)));
                }
                return Ok(None);
            };
            let count = self.message_count;
            let path = &self.stream.path;
            let message = match event.map_err(|e| corrupt(path, count, e.to_string()))? {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    let written = self.stream.file.read(buf);
                    let written = written.map_err(|error| ReadError::Io {
                        path: self.stream.path.clone(),
                        error,
                    })?;
                    self.reader.notify_read(written);
                    continue;
                }
                LinearReadEvent::Record { data, opcode } => {
                    match mcap::parse_record(opcode, data) {
                        Ok(mcap::records::Record::Message { header, data }) => {
                            Some((header.channel_id, header.log_time, data.into_owned()))
                        }
                        Ok(_) => None,
                        Err(e) => return Err(corrupt(path, count, e.to_string())),
                    }
                }
            };
            let Some((channel, log_time, data)) = message else {
                continue;
            };
            if let Some(done) = self.message(channel, log_time, &data)? {
                return Ok(Some(done));
            }
        }
    }

    /// One message; a finished point when this recording starts another.
    fn message(
        &mut self,
        channel: u16,
        log_time: u64,
        data: &[u8],
    ) -> Result<Option<StreamedPoint>, ReadError> {
        self.message_count += 1;
        let topic = self
            .stream
            .summary
            .channels
            .get(&channel)
            .map(|c| c.topic.clone())
            .unwrap_or_else(|| format!("(channel {channel})"));
        *self.topic_counts.entry(topic.clone()).or_default() += 1;
        let stream = self.stream.streams.get(&channel).copied().flatten();
        if stream != Some(topics::ACOUSTIC) {
            return Ok(None);
        }
        let err = |error| ReadError::Message {
            path: self.stream.path.clone(),
            topic: topic.clone(),
            log_time,
            error: Box::new(error),
        };
        let m: v1::AcousticRecording =
            decode::protobuf(topics::ACOUSTIC.schema, data).map_err(err)?;
        let r = decode::acoustic_recording(&m, self.stream.plan.as_ref()).map_err(err)?;
        if r.context.scan_id != self.stream.scan_id {
            return Err(ReadError::Inconsistent {
                path: self.stream.path.clone(),
                topic,
                log_time,
                reason: format!(
                    "a capture of scan `{}` in the file of scan `{}`",
                    r.context.scan_id, self.stream.scan_id
                ),
            });
        }
        let key = (r.context.phase_index, r.context.point.index);
        match &mut self.current {
            Some(p) if (p.phase_index, p.point_index) == key => {
                p.recordings.push(r);
                Ok(None)
            }
            _ => {
                let next = StreamedPoint {
                    phase_index: key.0,
                    point_index: key.1,
                    context: r.context.clone(),
                    recordings: vec![r],
                };
                Ok(self.current.replace(next).map(finish))
            }
        }
    }

    fn check_counts(&self) -> Result<(), ReadError> {
        crate::check_counts(
            &self.stream.path,
            &self.stream.summary,
            &self.topic_counts,
            self.message_count,
        )
    }
}

fn finish(mut p: StreamedPoint) -> StreamedPoint {
    p.recordings.sort_by_key(|r| r.recording_index);
    p
}

/// The summary section, read by seeking to the footer.
fn read_summary(file: &mut File, len: u64) -> Result<Option<mcap::Summary>, String> {
    let options = mcap::sans_io::SummaryReaderOptions::default().with_file_size(len);
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            SummaryReadEvent::ReadRequest(need) => {
                let written = file.read(reader.insert(need)).map_err(|e| e.to_string())?;
                reader.notify_read(written);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).map_err(|e| e.to_string())?;
                reader.notify_seeked(at);
            }
        }
    }
    Ok(reader.finish())
}

/// One attachment's bytes, read at its index's offset.
fn read_attachment(
    file: &mut File,
    idx: &mcap::records::AttachmentIndex,
) -> Result<Vec<u8>, String> {
    const MAX_ATTACHMENT: u64 = 64 << 20;
    if idx.length > MAX_ATTACHMENT {
        return Err(format!(
            "{} bytes, more than the {MAX_ATTACHMENT} a vinescan attachment can have",
            idx.length
        ));
    }
    file.seek(SeekFrom::Start(idx.offset))
        .map_err(|e| e.to_string())?;
    let mut buf = vec![0u8; idx.length as usize];
    file.read_exact(&mut buf).map_err(|e| e.to_string())?;
    let local = mcap::records::AttachmentIndex {
        offset: 0,
        ..idx.clone()
    };
    mcap::read::attachment(&buf, &local)
        .map(|a| a.data.into_owned())
        .map_err(|e| e.to_string())
}

/// One metadata record, read at its index's offset.
fn read_metadata(
    file: &mut File,
    idx: &mcap::records::MetadataIndex,
) -> Result<mcap::records::Metadata, String> {
    const MAX_METADATA: u64 = 64 << 20;
    if idx.length > MAX_METADATA {
        return Err(format!(
            "{} bytes, more than the {MAX_METADATA} a vinescan record can have",
            idx.length
        ));
    }
    file.seek(SeekFrom::Start(idx.offset))
        .map_err(|e| e.to_string())?;
    let mut buf = vec![0u8; idx.length as usize];
    file.read_exact(&mut buf).map_err(|e| e.to_string())?;
    let local = mcap::records::MetadataIndex {
        offset: 0,
        ..idx.clone()
    };
    mcap::read::metadata(&buf, &local).map_err(|e| e.to_string())
}
