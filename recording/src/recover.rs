//! Recovers what a crash left: a `.mcap.part` without summary or footer becomes a valid,
//! indexed `.mcap` with every complete chunk.
//!
//! [`recover`] reads the input record by record from its start: the magic, then each
//! record's opcode and length, checked against the bytes that remain before anything is
//! allocated (a chunk being written when the process was killed may carry any length,
//! `u64::MAX` included). Reading stops cleanly at the first record that is cut short or
//! does not parse; the bytes from there on are the *tail*, dropped and counted. A complete
//! chunk is decompressed and its CRC checked before any of its records is used: one that
//! fails is dropped and counted, and reading goes on after it. Schemas, channels,
//! messages, metadata and attachments are written in their order to a new file with the
//! `mcap` crate's writer (zstd chunks ending where the input's did, a summary with
//! schemas, channels, chunk, metadata and attachment indexes and statistics), under a
//! temporary name that is renamed only once the file is complete and synced. An existing
//! file is never overwritten.
//!
//! **Complete points.** The scan engine publishes a `/scan/status` message after the last
//! recording and depth frame of each point, with `points_done` one more than before and
//! the point in its `context`: that message is the point's end mark, the same count the
//! engine reports ("N points complete"), and the recorder checkpoints right after it. A
//! point counts as complete here only if its mark was recovered; recordings recovered
//! after the last mark belong to a point that is not (they are kept in the file, and
//! counted in [`Recovery::recordings_after_last_point`]).

use crate::{chunk, record_layout};
use mcap::records::Record;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use vinescan_protocol::decode;
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics;

/// The largest record outside a chunk accepted (attachments, metadata).
const MAX_RECORD_BYTES: u64 = 1 << 32;
/// Opcode (1 byte) and length (8 bytes) of a record.
const RECORD_PREFIX: u64 = 9;

/// Why a recovery could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecoverError {
    /// A file could not be read, written or renamed.
    #[error("{}: cannot {action}: {error}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done (`read`, `create`, ...).
        action: &'static str,
        /// What the OS said.
        error: std::io::Error,
    },
    /// The input does not start with the MCAP magic: nothing to recover.
    #[error("{}: not an MCAP file ({reason}); nothing to recover", .path.display())]
    NotMcap {
        /// The input.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// The output exists already; recovery never overwrites a file.
    #[error("{}: already exists; recover never overwrites a file (name another output)", .path.display())]
    OutputExists {
        /// The output.
        path: PathBuf,
    },
    /// Writing the recovered file failed.
    #[error("{}: writing the recovered recording: {reason}", .path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// What the MCAP writer said.
        reason: String,
    },
}

/// The last point whose end mark was recovered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompletePoint {
    /// Points complete over all phases, this one included (the engine's `points_done`).
    pub points_done: u32,
    /// Phase name.
    pub phase: String,
    /// Index of the phase in the plan, from 0.
    pub phase_index: u32,
    /// Index of the point in the phase, from 0.
    pub point_index: u32,
    /// Grid column.
    pub grid_x: u32,
    /// Grid row.
    pub grid_y: u32,
}

/// What [`recover`] kept and dropped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recovery {
    /// The recovered file.
    pub output: PathBuf,
    /// Size of the input, bytes.
    pub input_bytes: u64,
    /// Size of the recovered file, bytes.
    pub output_bytes: u64,
    /// Messages written, in all.
    pub messages: u64,
    /// Messages written per MCAP topic.
    pub topics: BTreeMap<String, u64>,
    /// Complete chunks kept.
    pub chunks_kept: u64,
    /// Complete chunks dropped because their data did not decompress or their CRC failed.
    pub chunks_dropped: u64,
    /// Messages of kept chunks dropped because their channel or schema was in a dropped
    /// chunk.
    pub messages_dropped: u64,
    /// Bytes dropped at the end of the input, from the first incomplete or corrupt
    /// record.
    pub tail_bytes_dropped: u64,
    /// Why reading stopped before the end of the input, if it did.
    pub tail_reason: Option<String>,
    /// The input had a data end record: it was a closed recording, not a crash's trace.
    pub closed: bool,
    /// Metadata record names, in file order.
    pub metadata: Vec<String>,
    /// Attachment names, in file order.
    pub attachments: Vec<String>,
    /// The last point whose end mark was recovered (see the module docs).
    pub last_complete_point: Option<CompletePoint>,
    /// Acoustic recordings recovered after the last end mark (of an incomplete point).
    pub recordings_after_last_point: u64,
}

/// The default output for `input`: the input path without `.part`, or, if that exists
/// (or the input does not end in `.part`), `<stem>.recovered.mcap` next to it.
pub fn default_output(input: &Path) -> PathBuf {
    let name = input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if let Some(stripped) = name.strip_suffix(".part") {
        let candidate = input.with_file_name(stripped);
        if !candidate.exists() {
            return candidate;
        }
    }
    let base = name.strip_suffix(".part").unwrap_or(&name);
    let stem = base.strip_suffix(".mcap").unwrap_or(base);
    input.with_file_name(format!("{stem}.recovered.mcap"))
}

/// Recovers `input` (usually a `.mcap.part`) into the new file `output` (see the module
/// docs). Fails without writing `output` if the input is not an MCAP file or `output`
/// exists.
pub fn recover(input: &Path, output: &Path) -> Result<Recovery, RecoverError> {
    if output.exists() {
        return Err(RecoverError::OutputExists {
            path: output.to_owned(),
        });
    }
    let io = |path: &Path, action: &'static str| {
        let path = path.to_owned();
        move |error| RecoverError::Io {
            path,
            action,
            error,
        }
    };
    let file = File::open(input).map_err(io(input, "open"))?;
    let len = file.metadata().map_err(io(input, "read"))?.len();
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; 8];
    let got = read_up_to(&mut reader, &mut magic).map_err(io(input, "read"))?;
    if got < magic.len() || magic != *mcap::MAGIC {
        return Err(RecoverError::NotMcap {
            path: input.to_owned(),
            reason: if len == 0 {
                "the file is empty".into()
            } else if got < magic.len() && mcap::MAGIC.starts_with(&magic[..got]) {
                format!("{len} bytes, shorter than the MCAP magic")
            } else {
                "it does not start with the MCAP magic".into()
            },
        });
    }
    let tmp = temp_name(output);
    let out_file = File::options()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(io(&tmp, "create"))?;
    let result = copy(&mut reader, len, input, out_file, &tmp).and_then(|mut r| {
        publish(&tmp, output)?;
        r.output = output.to_owned();
        Ok(r)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// `<output>.recovering`, next to it.
fn temp_name(output: &Path) -> PathBuf {
    let mut name = output.file_name().unwrap_or_default().to_owned();
    name.push(".recovering");
    output.with_file_name(name)
}

/// Gives `tmp` its final name `output`, failing if `output` appeared meanwhile.
fn publish(tmp: &Path, output: &Path) -> Result<(), RecoverError> {
    match std::fs::hard_link(tmp, output) {
        Ok(()) => {
            let _ = std::fs::remove_file(tmp);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            Err(RecoverError::OutputExists {
                path: output.to_owned(),
            })
        }
        // A filesystem without hard links: a rename, checked just before.
        Err(_) if !output.exists() => {
            std::fs::rename(tmp, output).map_err(|error| RecoverError::Io {
                path: output.to_owned(),
                action: "rename the recovered file to",
                error,
            })
        }
        Err(_) => Err(RecoverError::OutputExists {
            path: output.to_owned(),
        }),
    }
}

/// Parses a record once [`record_layout::fits`] says its fields lie within its body:
/// the `mcap` crate reserves a field's claimed length before reading it (found by
/// fuzzing: one corrupt length asked for 4 GB).
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if record_layout::fits(opcode, body) {
        mcap::parse_record(opcode, body).map_err(|e| e.to_string())
    } else {
        Err(format!(
            "a field of the record (opcode {opcode:#04x}) runs past its {} bytes",
            body.len()
        ))
    }
}

/// Reads until `buf` is full or the input ends; the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// A schema, channel or message of a chunk, owned.
enum Inner {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel(mcap::records::Channel),
    Message {
        header: mcap::records::MessageHeader,
        data: Vec<u8>,
    },
}

/// The records of one complete chunk record's `body`, decompressed and CRC-checked
/// before any is returned ([`chunk`]).
fn chunk_records(body: &[u8]) -> Result<Vec<Inner>, String> {
    let records = chunk::decompress(body)?;
    let mut out = Vec::new();
    for (opcode, data) in chunk::split(&records)? {
        match parse(opcode, data)? {
            Record::Schema { header, data } => out.push(Inner::Schema {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data: data.into_owned(),
            }),
            Record::Channel(c) => out.push(Inner::Channel(c)),
            Record::Message { header, data } => out.push(Inner::Message {
                header,
                data: data.into_owned(),
            }),
            _ => {}
        }
    }
    Ok(out)
}

/// Where the records go: the new file, with the input's ids mapped to its own.
struct Output<'a> {
    writer: mcap::Writer<BufWriter<File>>,
    path: &'a Path,
    schemas: HashMap<u16, u16>,
    channels: HashMap<u16, (u16, String)>,
    report: Recovery,
    status_topic: String,
    acoustic_topic: String,
    /// The highest `points_done` of any status so far (a resumed part starts above 0).
    status_points_done: u32,
}

impl Output<'_> {
    fn err(&self, e: mcap::McapError) -> RecoverError {
        RecoverError::Write {
            path: self.path.to_owned(),
            reason: e.to_string(),
        }
    }

    fn inner(&mut self, record: Inner) -> Result<(), RecoverError> {
        match record {
            Inner::Schema {
                id,
                name,
                encoding,
                data,
            } => {
                let new = self
                    .writer
                    .add_schema(&name, &encoding, &data)
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(id, new);
            }
            Inner::Channel(c) => {
                let schema = if c.schema_id == 0 {
                    Some(0)
                } else {
                    self.schemas.get(&c.schema_id).copied()
                };
                // A channel whose schema was in a dropped chunk is dropped with it.
                if let Some(schema) = schema {
                    let new = self
                        .writer
                        .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                        .map_err(|e| self.err(e))?;
                    self.channels.insert(c.id, (new, c.topic));
                }
            }
            Inner::Message { header, data } => {
                let Some((id, topic)) = self.channels.get(&header.channel_id).cloned() else {
                    self.report.messages_dropped += 1;
                    return Ok(());
                };
                self.writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: id,
                            ..header
                        },
                        &data,
                    )
                    .map_err(|e| self.err(e))?;
                self.report.messages += 1;
                self.mark(&topic, &data);
                *self.report.topics.entry(topic).or_default() += 1;
            }
        }
        Ok(())
    }

    /// Notes a point's end mark (a `/scan/status` with a new `points_done`) or a
    /// recording after the last one.
    fn mark(&mut self, topic: &str, data: &[u8]) {
        if topic == self.acoustic_topic {
            self.report.recordings_after_last_point += 1;
            return;
        }
        if topic != self.status_topic {
            return;
        }
        let Ok(s) = decode::protobuf::<v1::ScanStatus>(topics::SCAN_STATUS.schema, data) else {
            return;
        };
        let before = self.status_points_done;
        self.status_points_done = before.max(s.points_done);
        if s.points_done <= before {
            return;
        }
        let Some(c) = s.context else {
            return;
        };
        self.report.last_complete_point = Some(CompletePoint {
            points_done: s.points_done,
            phase: c.phase,
            phase_index: c.phase_index,
            point_index: c.point_index,
            grid_x: c.grid_x,
            grid_y: c.grid_y,
        });
        self.report.recordings_after_last_point = 0;
    }
}

/// Copies every complete record of `reader` (after the magic) to `out_file`.
fn copy(
    reader: &mut BufReader<File>,
    len: u64,
    input: &Path,
    out_file: File,
    tmp: &Path,
) -> Result<Recovery, RecoverError> {
    let io_in = |error| RecoverError::Io {
        path: input.to_owned(),
        action: "read",
        error,
    };
    let sync_file = out_file.try_clone().map_err(|error| RecoverError::Io {
        path: tmp.to_owned(),
        action: "open",
        error,
    })?;
    let mut pos = mcap::MAGIC.len() as u64;
    // The header is the first record; without it (cut inside it) the output gets an
    // empty profile.
    let mut header: Option<mcap::records::Header> = None;
    let mut pending: Option<(u8, Vec<u8>)> = None;
    let mut tail_reason = None;
    let mut closed = false;
    // Read the header first, so the output's header can carry its profile and library.
    match next_record(reader, pos, len).map_err(io_in)? {
        Next::Record(op, body) => {
            pos += RECORD_PREFIX + body.len() as u64;
            if op == mcap::records::op::HEADER {
                match parse(op, &body) {
                    Ok(Record::Header(h)) => header = Some(h),
                    _ => {
                        tail_reason = Some("the header record does not parse".to_string());
                        pos -= RECORD_PREFIX + body.len() as u64;
                    }
                }
            } else {
                pending = Some((op, body));
            }
        }
        Next::End => {}
        Next::Stop(why) => tail_reason = Some(why),
    }
    let header = header.unwrap_or(mcap::records::Header {
        profile: String::new(),
        library: String::new(),
    });
    let library = if header.library.is_empty() {
        concat!(
            "vinescan-recording ",
            env!("CARGO_PKG_VERSION"),
            " (recovered)"
        )
        .to_string()
    } else {
        format!("{} (recovered)", header.library)
    };
    let writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        // Chunks end where the input's did (flushed after each), not by size.
        .chunk_size(None)
        .profile(header.profile)
        .library(library)
        .create(BufWriter::with_capacity(1 << 20, out_file))
        .map_err(|e| RecoverError::Write {
            path: tmp.to_owned(),
            reason: e.to_string(),
        })?;
    let mut out = Output {
        writer,
        path: tmp,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        report: Recovery {
            input_bytes: len,
            ..Recovery::default()
        },
        status_topic: topics::SCAN_STATUS.mcap_topic(),
        acoustic_topic: topics::ACOUSTIC.mcap_topic(),
        status_points_done: 0,
    };
    if tail_reason.is_none() {
        loop {
            let (op, body) = match pending.take() {
                Some(r) => r,
                None => match next_record(reader, pos, len).map_err(io_in)? {
                    Next::Record(op, body) => {
                        pos += RECORD_PREFIX + body.len() as u64;
                        (op, body)
                    }
                    Next::End => break,
                    Next::Stop(why) => {
                        tail_reason = Some(why);
                        break;
                    }
                },
            };
            let at = pos - RECORD_PREFIX - body.len() as u64;
            if op == mcap::records::op::CHUNK {
                match chunk_records(&body) {
                    Ok(records) => {
                        for r in records {
                            out.inner(r)?;
                        }
                        out.writer.flush().map_err(|e| out.err(e))?;
                        out.report.chunks_kept += 1;
                    }
                    Err(_) => out.report.chunks_dropped += 1,
                }
                continue;
            }
            let record = match parse(op, &body) {
                Ok(r) => r,
                Err(e) => {
                    tail_reason = Some(format!("the record at byte {at} does not parse: {e}"));
                    pos = at;
                    break;
                }
            };
            match record {
                Record::Schema { header, data } => out.inner(Inner::Schema {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                })?,
                Record::Channel(c) => out.inner(Inner::Channel(c))?,
                Record::Message { header, data } => out.inner(Inner::Message {
                    header,
                    data: data.into_owned(),
                })?,
                Record::Metadata(m) => {
                    out.writer.write_metadata(&m).map_err(|e| out.err(e))?;
                    out.report.metadata.push(m.name);
                }
                Record::Attachment { header, data, .. } => {
                    out.writer
                        .attach(&mcap::Attachment {
                            log_time: header.log_time,
                            create_time: header.create_time,
                            name: header.name.clone(),
                            media_type: header.media_type,
                            data,
                        })
                        .map_err(|e| out.err(e))?;
                    out.report.attachments.push(header.name);
                }
                Record::DataEnd(_) => {
                    closed = true;
                    break;
                }
                // Indexes are rebuilt; a second header or a footer in the data section
                // would be corrupt, and is skipped like unknown records.
                _ => {}
            }
        }
    }
    out.writer.finish().map_err(|e| out.err(e))?;
    let mut inner = out.writer.into_inner();
    inner.flush().map_err(|error| RecoverError::Io {
        path: tmp.to_owned(),
        action: "write",
        error,
    })?;
    sync_file.sync_all().map_err(|error| RecoverError::Io {
        path: tmp.to_owned(),
        action: "sync",
        error,
    })?;
    let mut report = out.report;
    report.output_bytes = sync_file.metadata().map(|m| m.len()).unwrap_or_default();
    report.closed = closed;
    if !closed {
        report.tail_bytes_dropped = len.saturating_sub(pos);
        if report.tail_bytes_dropped > 0 && tail_reason.is_none() {
            tail_reason = Some("an incomplete record".into());
        }
        report.tail_reason = tail_reason;
    }
    Ok(report)
}

/// The next record of the input, or why there is none.
enum Next {
    /// A complete record: opcode and body.
    Record(u8, Vec<u8>),
    /// The input ends exactly here.
    End,
    /// The input ends inside a record, or the record is impossible.
    Stop(String),
}

/// Reads the record at byte `pos` of an input of `len` bytes, checking its length
/// against what remains before reading it.
fn next_record(reader: &mut impl Read, pos: u64, len: u64) -> std::io::Result<Next> {
    let remaining = len.saturating_sub(pos);
    if remaining == 0 {
        return Ok(Next::End);
    }
    let mut prefix = [0u8; RECORD_PREFIX as usize];
    let got = read_up_to(reader, &mut prefix)?;
    if got < prefix.len() {
        return Ok(Next::Stop(format!(
            "the record at byte {pos} is cut inside its opcode and length"
        )));
    }
    let op = prefix[0];
    let mut length = [0u8; 8];
    length.copy_from_slice(&prefix[1..]);
    let length = u64::from_le_bytes(length);
    let left = remaining - RECORD_PREFIX;
    if op == 0 {
        return Ok(Next::Stop(format!(
            "the record at byte {pos} has opcode 0 (reserved): not a record"
        )));
    }
    if length > left {
        return Ok(Next::Stop(format!(
            "the record at byte {pos} (opcode {op:#04x}) claims {length} bytes where {left} remain"
        )));
    }
    if length > MAX_RECORD_BYTES {
        return Ok(Next::Stop(format!(
            "the record at byte {pos} (opcode {op:#04x}) claims {length} bytes, more than \
             a vinescan record has"
        )));
    }
    let mut body = vec![0u8; length as usize];
    let got = read_up_to(reader, &mut body)?;
    if got < body.len() {
        return Ok(Next::Stop(format!(
            "the record at byte {pos} is cut short (the file shrank while read)"
        )));
    }
    Ok(Next::Record(op, body))
}
