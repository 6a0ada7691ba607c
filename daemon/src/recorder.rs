//! The MCAP recorder: one file per scan, chunked and zstd-compressed, protobuf messages
//! with their schemas embedded.
//!
//! Writing happens on a thread of its own, fed by a bounded queue: when the disk is slower
//! than the scan, [`Recorder::write`] waits (the scan is back-pressured), it never drops.
//! The recorder fails closed: after an I/O error it refuses every further message and the
//! scan stops with that error. The file is written as `<scan>.mcap.part` and renamed to
//! `<scan>.mcap` only once [`Recorder::finish`] has written the summary and synced it, so a
//! `.mcap` file is always complete and valid; a `.part` left behind is the honest trace of
//! a crash.
//!
//! Crash safety: the writer closes the open chunk, flushes and `sync_data`s the file at
//! every [`Recorder::checkpoint`] (the engine sends one after each completed point and
//! when the scan pauses or suspends) and at least every [`FLUSH_EVERY`] while messages
//! flow. After a kill at any moment, the `.part` file holds every message up to the last
//! checkpoint in complete chunks, which `vinescan recover` turns back into a valid
//! `.mcap` ([`vinescan_recording::recover`]).
//!
//! A stream's schema and channel records are written just before its first message, in
//! the same chunk: no chunk holds only schemas (viewers such as Foxglove refuse a chunk
//! without message indexes, and take the file's start time from the chunk indexes).

use crate::recorder_seal::{self, Fault, Guarded, Kept};
use bytes::Bytes;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};
use vinescan_protocol::config::{Compression, RecordingConfig};
use vinescan_protocol::schema::{descriptor_set_for, MESSAGE_ENCODING, SCHEMA_ENCODING};
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics::{Stream, ALL_STREAMS};

/// A recorder failure.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RecorderError {
    /// The file could not be created.
    #[error("creating {path}: {message}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Writing failed; the recorder refuses further messages. The message says what
    /// the OS said and where the recording is now.
    #[error("writing {path}: {message}")]
    Write {
        /// The `.part` file.
        path: PathBuf,
        /// Why, and what became of the file.
        message: String,
        /// The valid file the recording was closed as, up to its last complete point,
        /// if closing it worked.
        closed: Option<PathBuf>,
    },
    /// A stream was written that has no channel.
    #[error("no MCAP channel for stream `{0}`")]
    UnknownStream(String),
}

/// A channel of the file: written with its schema before its first message.
enum ChannelSpec {
    /// Already in the file, with this MCAP channel id.
    Added(u16),
    /// Not yet written.
    Lazy {
        topic: String,
        schema: &'static str,
        schema_data: Vec<u8>,
    },
}

/// Something for the file: a message, a metadata record or an attachment.
enum Item {
    Message {
        /// Index into the recorder's channel specs.
        channel: u16,
        log_time: u64,
        data: Bytes,
    },
    Metadata {
        name: String,
        entries: BTreeMap<String, String>,
    },
    Attachment {
        name: String,
        media_type: String,
        log_time: u64,
        data: Vec<u8>,
    },
    /// Close the open chunk, flush and sync; reply once it is on disk. With `point`,
    /// the end of a point: a later write error cuts the file back to here.
    Checkpoint {
        reply: oneshot::Sender<Result<(), RecorderError>>,
        point: bool,
    },
    Finish {
        reply: oneshot::Sender<Result<RecordingSummary, RecorderError>>,
    },
}

/// The longest time written messages stay in an open chunk (or in the write buffer)
/// while messages flow: after a crash, at most this much before the last checkpoint is
/// lost.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Makes the bytes handed to the OS durable (`sync_data` of the file).
type SyncFn = Box<dyn FnMut() -> std::io::Result<()> + Send>;

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSummary {
    /// The final `.mcap` path.
    pub path: PathBuf,
    /// File size, bytes.
    pub bytes: u64,
    /// Messages written.
    pub messages: u64,
}

/// An open recording.
pub struct Recorder {
    tx: mpsc::Sender<Item>,
    channels: HashMap<&'static str, u16>,
    part_path: PathBuf,
    failure: Arc<Mutex<Option<RecorderError>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Recorder {
    /// Creates `<dir>/<scan_id>.mcap.part` (and `dir`), registers a channel for every
    /// stream, and starts the writer thread.
    pub fn create(
        dir: &Path,
        scan_id: &str,
        opts: &RecordingConfig,
    ) -> Result<Self, RecorderError> {
        let final_path = dir.join(format!("{scan_id}.mcap"));
        let part_path = dir.join(format!("{scan_id}.mcap.part"));
        let create_err = |e: &dyn std::fmt::Display| RecorderError::Create {
            path: part_path.clone(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| create_err(&e))?;
        if final_path.exists() {
            return Err(create_err(&format!(
                "{} already exists",
                final_path.display()
            )));
        }
        let reserve = dir.join(format!(".{scan_id}.mcap.reserve"));
        recorder_seal::create_reserve(&reserve).map_err(|e| {
            let _ = std::fs::remove_file(&reserve);
            create_err(&format!(
                "keeping {} KiB free in {} for closing the file after a full disk: {e}",
                recorder_seal::RESERVE_BYTES / 1024,
                reserve.display()
            ))
        })?;
        let file = File::options()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&part_path)
            .map_err(|e| create_err(&e))?;
        let sync_file = file.try_clone().map_err(|e| create_err(&e))?;
        let seal_file = file.try_clone().map_err(|e| create_err(&e))?;
        let closing = Closing::new(Some(seal_file), Some(reserve));
        let sync: SyncFn = Box::new(move || sync_file.sync_data());
        let compression = match opts.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::None => None,
        };
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(opts.chunk_size_bytes))
            .profile("")
            .library(concat!("vinescan ", env!("CARGO_PKG_VERSION")))
            .create(Guarded::new(
                BufWriter::with_capacity(1 << 20, file),
                closing.fault.clone(),
                closing.end.clone(),
            ))
            .map_err(|e| create_err(&e))?;
        let mut channels = HashMap::new();
        let mut specs = Vec::new();
        for (i, stream) in ALL_STREAMS.iter().enumerate() {
            let schema_data = descriptor_set_for(stream.schema).map_err(|e| create_err(&e))?;
            specs.push(ChannelSpec::Lazy {
                topic: stream.mcap_topic(),
                schema: stream.schema,
                schema_data,
            });
            channels.insert(stream.name, i as u16);
        }
        Self::start(
            writer,
            sync,
            channels,
            specs,
            part_path,
            final_path,
            opts.queue_depth,
            closing,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn start<W: Durable>(
        writer: mcap::Writer<W>,
        sync: SyncFn,
        channels: HashMap<&'static str, u16>,
        specs: Vec<ChannelSpec>,
        part_path: PathBuf,
        final_path: PathBuf,
        queue_depth: usize,
        closing: Closing,
    ) -> Result<Self, RecorderError> {
        let (tx, rx) = mpsc::channel(queue_depth.max(1));
        let failure = Arc::new(Mutex::new(None));
        let thread = {
            let failure = failure.clone();
            let part = part_path.clone();
            std::thread::Builder::new()
                .name("mcap-writer".into())
                .spawn(move || {
                    let sink = Sink { writer, sync };
                    write_loop(sink, specs, rx, part, final_path, failure, closing)
                })
                .map_err(|e| RecorderError::Create {
                    path: part_path.clone(),
                    message: e.to_string(),
                })?
        };
        Ok(Self {
            tx,
            channels,
            part_path,
            failure,
            thread: Some(thread),
        })
    }

    /// The `.part` path being written.
    pub fn part_path(&self) -> &Path {
        &self.part_path
    }

    fn failed(&self) -> RecorderError {
        self.failure
            .lock()
            .ok()
            .and_then(|f| f.clone())
            .unwrap_or_else(|| RecorderError::Write {
                path: self.part_path.clone(),
                message: "the writer thread stopped".into(),
                closed: None,
            })
    }

    async fn send(&self, item: Item) -> Result<(), RecorderError> {
        self.tx.send(item).await.map_err(|_| self.failed())
    }

    /// Queues a message; waits while the queue is full. `log_time` is the acquisition time.
    pub async fn write(
        &self,
        stream: &Stream,
        log_time: Timestamp,
        data: Bytes,
    ) -> Result<(), RecorderError> {
        let channel = *self
            .channels
            .get(stream.name)
            .ok_or_else(|| RecorderError::UnknownStream(stream.name.into()))?;
        self.send(Item::Message {
            channel,
            log_time: log_time.as_nanos(),
            data,
        })
        .await
    }

    /// Queues a metadata record.
    pub async fn metadata(
        &self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecorderError> {
        self.send(Item::Metadata {
            name: name.into(),
            entries,
        })
        .await
    }

    /// Queues an attachment.
    pub async fn attach(
        &self,
        name: &str,
        media_type: &str,
        log_time: Timestamp,
        data: Vec<u8>,
    ) -> Result<(), RecorderError> {
        self.send(Item::Attachment {
            name: name.into(),
            media_type: media_type.into(),
            log_time: log_time.as_nanos(),
            data,
        })
        .await
    }

    /// Writes everything queued, closes the open chunk and syncs the file; returns once
    /// it is on disk. After it, a kill loses nothing queued before it. Cancelling the
    /// call once it is queued does not cancel the checkpoint: it still happens, unobserved.
    pub async fn checkpoint(&self) -> Result<(), RecorderError> {
        self.checkpoint_as(false).await
    }

    /// A [`Recorder::checkpoint`] at the end of a point (or of the header): after a
    /// write error the file is cut back to the last one and closed validly there.
    pub async fn checkpoint_point(&self) -> Result<(), RecorderError> {
        self.checkpoint_as(true).await
    }

    async fn checkpoint_as(&self, point: bool) -> Result<(), RecorderError> {
        let (reply, rx) = oneshot::channel();
        self.send(Item::Checkpoint { reply, point }).await?;
        rx.await.map_err(|_| self.failed())?
    }

    /// Writes everything queued, the summary and index, syncs, and renames the file to
    /// its final `.mcap` name.
    pub async fn finish(mut self) -> Result<RecordingSummary, RecorderError> {
        let (reply, rx) = oneshot::channel();
        self.send(Item::Finish { reply }).await?;
        let result = rx.await.map_err(|_| self.failed())?;
        if let Some(t) = self.thread.take() {
            let _ = tokio::task::spawn_blocking(move || t.join()).await;
        }
        result
    }
}

impl Drop for Recorder {
    /// Backstop only: without [`Recorder::finish`] the file stays `.part`.
    fn drop(&mut self) {
        if self.thread.is_some() {
            tracing::warn!(path = %self.part_path.display(), "recorder dropped without finish; the recording stays partial");
        }
    }
}

/// An error and its sources, `outer: inner: ...` (the mcap crate puts the OS error in
/// the source).
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(inner) = cur {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        cur = inner.source();
    }
    s
}

/// Where the MCAP bytes go: written, then made durable before the rename.
trait Durable: Write + Seek + Send + 'static {
    /// Flushes and syncs to stable storage.
    fn sync(&mut self) -> std::io::Result<()>;

    /// Drops the writer without writing what it still buffers (the file is about to be
    /// cut back and closed in place).
    fn discard(self)
    where
        Self: Sized,
    {
        drop(self);
    }
}

impl Durable for Guarded<BufWriter<File>> {
    fn sync(&mut self) -> std::io::Result<()> {
        if let Some(why) = recorder_seal::fault_text(self.fault()) {
            return Err(std::io::Error::other(why));
        }
        self.get_mut().flush()?;
        self.get_mut().get_ref().sync_all()
    }

    fn discard(self) {
        let (_file, _unwritten) = self.into_inner().into_parts();
    }
}

/// What closing a recording after a write error needs: the shared error, the file's
/// length, a second handle on the file, and the reserve to free.
struct Closing {
    fault: Fault,
    end: Arc<AtomicU64>,
    file: Option<File>,
    reserve: Option<PathBuf>,
}

impl Closing {
    fn new(file: Option<File>, reserve: Option<PathBuf>) -> Self {
        Self {
            fault: Arc::new(Mutex::new(None)),
            end: Arc::new(AtomicU64::new(0)),
            file,
            reserve,
        }
    }
}

/// What the writer has written: counts for the summary, and what the file held at the
/// last point checkpoint.
#[derive(Default)]
struct Tally {
    messages: u64,
    counts: BTreeMap<u16, u64>,
    bounds: Option<(u64, u64)>,
    channels: BTreeSet<u16>,
    kept: Option<Kept>,
}

impl Tally {
    fn message(&mut self, channel: u16, log_time: u64) {
        self.messages += 1;
        *self.counts.entry(channel).or_default() += 1;
        self.channels.insert(channel);
        self.bounds = Some(match self.bounds {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
    }

    fn keep(&mut self, offset: u64) {
        self.kept = Some(Kept {
            offset,
            counts: self.counts.clone(),
            bounds: self.bounds,
            channels: self.channels.clone(),
        });
    }
}

/// The MCAP channel id of spec `index`, writing its schema and channel first if this is
/// its first message.
fn channel_id<W: Write + Seek>(
    writer: &mut mcap::Writer<W>,
    specs: &mut [ChannelSpec],
    schema_ids: &mut HashMap<&'static str, u16>,
    index: u16,
) -> Result<u16, mcap::McapError> {
    let Some(spec) = specs.get_mut(usize::from(index)) else {
        return Err(mcap::McapError::UnknownChannel(0, index));
    };
    let id = match spec {
        ChannelSpec::Added(id) => return Ok(*id),
        ChannelSpec::Lazy {
            topic,
            schema,
            schema_data,
        } => {
            let schema_id = match schema_ids.get(schema) {
                Some(id) => *id,
                None => {
                    let id = writer.add_schema(schema, SCHEMA_ENCODING, schema_data)?;
                    schema_ids.insert(schema, id);
                    id
                }
            };
            writer.add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new())?
        }
    };
    *spec = ChannelSpec::Added(id);
    Ok(id)
}

/// The MCAP writer and how to make what it wrote durable.
struct Sink<W: Durable> {
    writer: mcap::Writer<W>,
    sync: SyncFn,
}

impl<W: Durable> Sink<W> {
    /// Closes the open chunk (if any), flushes the buffers to the OS and syncs the data.
    fn checkpoint(&mut self) -> Result<(), String> {
        self.writer.flush().map_err(|e| error_chain(&e))?;
        (self.sync)().map_err(|e| format!("syncing: {e}"))
    }
}

/// How the loop over the queue ended.
enum End {
    /// The recorder went away (dropped without finish).
    Dropped,
    /// A write, flush or sync failed (or the file was removed), with the checkpoint
    /// waiting for its answer, if one was.
    Failed(String, Option<oneshot::Sender<Result<(), RecorderError>>>),
    /// `finish` was asked for.
    Finish(oneshot::Sender<Result<RecordingSummary, RecorderError>>),
}

fn write_loop<W: Durable>(
    mut sink: Sink<W>,
    mut specs: Vec<ChannelSpec>,
    mut rx: mpsc::Receiver<Item>,
    part: PathBuf,
    final_path: PathBuf,
    failure: Arc<Mutex<Option<RecorderError>>>,
    closing: Closing,
) {
    let fail = |message: String, closed: Option<PathBuf>| {
        let e = RecorderError::Write {
            path: part.clone(),
            message,
            closed,
        };
        if let Ok(mut f) = failure.lock() {
            *f = Some(e.clone());
        }
        e
    };
    let mut tally = Tally::default();
    let end = run_items(&mut sink, &mut specs, &mut rx, &mut tally, &closing, &part);
    match end {
        End::Dropped => {}
        End::Failed(why, reply) => {
            tracing::error!(path = %part.display(), "recording failed: {why}");
            recorder_seal::set_fault(&closing.fault, why.clone());
            let (message, closed) = match sink.writer.finish() {
                Ok(summary) => {
                    sink.writer.into_inner().discard();
                    close_in_place(&summary, &tally, &closing, &part, &final_path, why)
                }
                Err(e) => (cannot_close(&why, &error_chain(&e), &part), None),
            };
            let e = fail(message, closed);
            if let Some(reply) = reply {
                let _ = reply.send(Err(e));
            }
        }
        End::Finish(reply) => {
            let result = finish_file(sink.writer, &tally, &closing, &part, &final_path)
                .map_err(|(message, closed)| fail(message, closed));
            let _ = reply.send(result);
        }
    }
    if let Some(r) = &closing.reserve {
        let _ = std::fs::remove_file(r);
    }
    // Dropping rx here makes every later write fail: fail closed.
}

/// The queue's items into the file until it ends (see [`End`]).
fn run_items<W: Durable>(
    sink: &mut Sink<W>,
    specs: &mut [ChannelSpec],
    rx: &mut mpsc::Receiver<Item>,
    tally: &mut Tally,
    closing: &Closing,
    part: &Path,
) -> End {
    // A timer for the periodic flush while the queue is idle.
    let timer = match tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => return End::Failed(format!("starting the flush timer: {e}"), None),
    };
    let mut sequence: u32 = 0;
    let mut schema_ids = HashMap::new();
    // When the oldest record not yet checkpointed was written.
    let mut dirty_since: Option<Instant> = None;
    let fault = || recorder_seal::fault_text(&closing.fault);
    loop {
        let item = match dirty_since {
            None => rx.blocking_recv(),
            Some(since) => {
                let left = FLUSH_EVERY.saturating_sub(since.elapsed());
                // The timeout is made inside the runtime: its timer needs one.
                match timer.block_on(async { tokio::time::timeout(left, rx.recv()).await }) {
                    Ok(item) => item,
                    Err(_) => {
                        // Idle for the rest of the second: flush what is written.
                        if let Err(e) = sink.checkpoint() {
                            return End::Failed(fault().unwrap_or(e), None);
                        }
                        if let Some(why) = fault() {
                            return End::Failed(why, None);
                        }
                        dirty_since = None;
                        continue;
                    }
                }
            }
        };
        let Some(item) = item else {
            return End::Dropped;
        };
        let writer = &mut sink.writer;
        let r = match item {
            Item::Message {
                channel,
                log_time,
                data,
            } => {
                sequence = sequence.wrapping_add(1);
                channel_id(writer, specs, &mut schema_ids, channel).and_then(|id| {
                    tally.message(id, log_time);
                    writer.write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: id,
                            sequence,
                            log_time,
                            publish_time: log_time,
                        },
                        &data,
                    )
                })
            }
            Item::Metadata { name, entries } => writer.write_metadata(&mcap::records::Metadata {
                name,
                metadata: entries,
            }),
            Item::Attachment {
                name,
                media_type,
                log_time,
                data,
            } => writer.attach(&mcap::Attachment {
                log_time,
                create_time: log_time,
                name,
                media_type,
                data: std::borrow::Cow::Owned(data),
            }),
            Item::Checkpoint { reply, point } => {
                if let Err(e) = sink.checkpoint() {
                    return End::Failed(fault().unwrap_or(e), Some(reply));
                }
                if let Some(why) = fault() {
                    return End::Failed(why, Some(reply));
                }
                if let Some(f) = &closing.file {
                    if let Err(why) = recorder_seal::still_there(part, f) {
                        return End::Failed(why, Some(reply));
                    }
                }
                if point {
                    tally.keep(closing.end.load(Ordering::Relaxed));
                }
                let _ = reply.send(Ok(()));
                dirty_since = None;
                continue;
            }
            Item::Finish { reply } => return End::Finish(reply),
        };
        if let Err(e) = r {
            return End::Failed(fault().unwrap_or_else(|| error_chain(&e)), None);
        }
        if let Some(why) = fault() {
            return End::Failed(why, None);
        }
        let since = *dirty_since.get_or_insert_with(Instant::now);
        if since.elapsed() >= FLUSH_EVERY {
            if let Err(e) = sink.checkpoint() {
                return End::Failed(fault().unwrap_or(e), None);
            }
            if let Some(why) = fault() {
                return End::Failed(why, None);
            }
            dirty_since = None;
        }
    }
}

/// The message of a write error whose file could not be closed validly.
fn cannot_close(why: &str, how: &str, part: &Path) -> String {
    format!(
        "{why}; closing it validly failed too ({how}): the partial recording stays as {}, \
         `vinescan recover` rebuilds what it holds",
        part.display()
    )
}

/// After a write error: cuts the file back to the last point checkpoint and closes it
/// validly there ([`recorder_seal::seal`]); the message for people and the valid file.
fn close_in_place(
    summary: &mcap::Summary,
    tally: &Tally,
    closing: &Closing,
    part: &Path,
    final_path: &Path,
    why: String,
) -> (String, Option<PathBuf>) {
    let (Some(kept), Some(file)) = (tally.kept.as_ref(), closing.file.as_ref()) else {
        return (
            format!(
                "{why}; no point was complete, nothing to keep: the partial recording stays as {}",
                part.display()
            ),
            None,
        );
    };
    match recorder_seal::seal(
        file,
        part,
        final_path,
        closing.reserve.as_deref(),
        summary,
        kept,
    ) {
        Ok(sealed) => (
            format!(
                "{why}; the recording is closed valid up to its last complete point as {} \
                 ({} messages, {} bytes)",
                sealed.path.display(),
                sealed.messages,
                sealed.bytes
            ),
            Some(sealed.path),
        ),
        Err(how) => (cannot_close(&why, &how, part), None),
    }
}

fn finish_file<W: Durable>(
    mut writer: mcap::Writer<W>,
    tally: &Tally,
    closing: &Closing,
    part: &Path,
    final_path: &Path,
) -> Result<RecordingSummary, (String, Option<PathBuf>)> {
    let summary = writer
        .finish()
        .map_err(|e| (cannot_close("finishing", &error_chain(&e), part), None))?;
    let mut inner = writer.into_inner();
    let removed = closing
        .file
        .as_ref()
        .and_then(|f| recorder_seal::still_there(part, f).err());
    if let Some(why) = recorder_seal::fault_text(&closing.fault).or(removed) {
        inner.discard();
        return Err(close_in_place(
            &summary, tally, closing, part, final_path, why,
        ));
    }
    if let Err(e) = inner.sync() {
        inner.discard();
        let why = recorder_seal::fault_text(&closing.fault).unwrap_or_else(|| e.to_string());
        return Err(close_in_place(
            &summary, tally, closing, part, final_path, why,
        ));
    }
    drop(inner);
    let bytes = std::fs::metadata(part)
        .map_err(|e| (e.to_string(), None))?
        .len();
    std::fs::rename(part, final_path)
        .map_err(|e| (format!("renaming to {}: {e}", final_path.display()), None))?;
    Ok(RecordingSummary {
        path: final_path.to_owned(),
        bytes,
        messages: tally.messages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::topics::{ACOUSTIC, EVENTS};

    fn opts() -> RecordingConfig {
        RecordingConfig {
            chunk_size_bytes: vinescan_protocol::config::recording::MIN_CHUNK_BYTES,
            queue_depth: 2,
            ..RecordingConfig::default()
        }
    }

    #[tokio::test]
    async fn finished_file_is_renamed_and_readable() {
        let dir = tempfile::tempdir().unwrap();
        let r = Recorder::create(dir.path(), "s1", &opts()).unwrap();
        assert!(dir.path().join("s1.mcap.part").exists());
        for i in 0..50u64 {
            r.write(
                &ACOUSTIC,
                Timestamp(1000 + i),
                Bytes::from(vec![i as u8; 20_000]),
            )
            .await
            .unwrap();
        }
        r.write(&EVENTS, Timestamp(2000), Bytes::from_static(b"x"))
            .await
            .unwrap();
        r.metadata("scan", BTreeMap::from([("k".to_string(), "v".to_string())]))
            .await
            .unwrap();
        r.attach(
            "config.toml",
            "application/toml",
            Timestamp(1),
            b"[rig]".to_vec(),
        )
        .await
        .unwrap();
        let s = r.finish().await.unwrap();
        assert_eq!(s.messages, 51);
        assert_eq!(s.path, dir.path().join("s1.mcap"));
        assert!(!dir.path().join("s1.mcap.part").exists());
        let bytes = std::fs::read(&s.path).unwrap();
        assert_eq!(bytes.len() as u64, s.bytes);
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(msgs.len(), 51);
        assert_eq!(msgs[0].channel.topic, "/acoustic");
        assert_eq!(
            msgs[0].channel.schema.as_ref().unwrap().name,
            "vinescan.v1.AcousticRecording"
        );
        assert!(msgs.windows(2).all(|w| w[0].log_time <= w[1].log_time));
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.stats.as_ref().unwrap().message_count, 51);
        assert!(summary.chunk_indexes.len() > 1, "chunked");
        assert!(summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd"));
        // No chunk without messages: every chunk index has message indexes and true
        // times (the first one starts at the first message).
        assert!(summary
            .chunk_indexes
            .iter()
            .all(|c| !c.message_index_offsets.is_empty() && c.message_start_time >= 1000));
        assert_eq!(summary.chunk_indexes[0].message_start_time, 1000);
        assert_eq!(summary.stats.as_ref().unwrap().message_start_time, 1000);
    }

    /// What `recover` gets back from the `.part` as it is on disk now (the writer still
    /// running, as at a kill).
    fn recovered_now(dir: &Path, part: &Path, name: &str) -> vinescan_recording::Recovery {
        let copy = dir.join(format!("{name}.mcap.part"));
        std::fs::copy(part, &copy).unwrap();
        vinescan_recording::recover(&copy, &dir.join(format!("{name}.mcap"))).unwrap()
    }

    /// A recorder whose chunks are far larger than what the tests write, so that only a
    /// checkpoint or the timer closes them; and its `.part` path.
    fn big_chunk_recorder(dir: &Path) -> (Recorder, PathBuf) {
        let opts = RecordingConfig {
            chunk_size_bytes: 64 << 20,
            ..opts()
        };
        let r = Recorder::create(dir, "s", &opts).unwrap();
        let part = r.part_path().to_owned();
        (r, part)
    }

    #[tokio::test]
    async fn a_checkpoint_puts_everything_before_it_on_disk_in_complete_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let (r, part) = big_chunk_recorder(dir.path());
        for i in 0..10u64 {
            r.write(&ACOUSTIC, Timestamp(1000 + i), Bytes::from(vec![1u8; 1000]))
                .await
                .unwrap();
        }
        // Nothing recoverable yet: the header may still be in the write buffer too.
        let copy = dir.path().join("before.mcap.part");
        std::fs::copy(&part, &copy).unwrap();
        let before = vinescan_recording::recover(&copy, &dir.path().join("before.mcap"));
        assert!(before.map_or(true, |r| r.messages == 0));
        r.checkpoint().await.unwrap();
        let got = recovered_now(dir.path(), &part, "after");
        assert_eq!(got.messages, 10);
        assert_eq!(got.tail_bytes_dropped, 0, "{got:?}");
        r.write(&EVENTS, Timestamp(2000), Bytes::from_static(b"x"))
            .await
            .unwrap();
        r.checkpoint().await.unwrap();
        assert_eq!(recovered_now(dir.path(), &part, "again").messages, 11);
        let s = r.finish().await.unwrap();
        assert_eq!(s.messages, 11);
    }

    #[tokio::test]
    async fn written_messages_reach_the_disk_within_a_second_without_checkpoints() {
        let dir = tempfile::tempdir().unwrap();
        let (r, part) = big_chunk_recorder(dir.path());
        r.write(&ACOUSTIC, Timestamp(1000), Bytes::from(vec![1u8; 1000]))
            .await
            .unwrap();
        // The queue is idle: the timer flushes.
        tokio::time::sleep(FLUSH_EVERY + Duration::from_millis(500)).await;
        assert_eq!(recovered_now(dir.path(), &part, "idle").messages, 1);
        // Messages that keep flowing are flushed too.
        let started = Instant::now();
        let mut i = 0;
        while started.elapsed() < FLUSH_EVERY + Duration::from_millis(500) {
            i += 1;
            r.write(&ACOUSTIC, Timestamp(1000 + i), Bytes::from(vec![1u8; 100]))
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(recovered_now(dir.path(), &part, "flowing").messages > 1);
        r.finish().await.unwrap();
    }

    #[tokio::test]
    async fn refuses_to_overwrite_an_existing_recording() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("s.mcap"), b"old").unwrap();
        let e = Recorder::create(dir.path(), "s", &opts()).err().unwrap();
        assert!(e.to_string().contains("already exists"), "{e}");
        assert_eq!(std::fs::read(dir.path().join("s.mcap")).unwrap(), b"old");
    }

    /// A sink that accepts `budget` bytes, then fails every write like a full disk.
    struct FillingDisk {
        inner: std::io::Cursor<Vec<u8>>,
        budget: usize,
    }

    impl Write for FillingDisk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.inner.get_ref().len() + buf.len() > self.budget {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::StorageFull,
                    "disk full",
                ));
            }
            self.inner.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FillingDisk {
        fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(pos)
        }
    }

    impl Durable for FillingDisk {
        fn sync(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[tokio::test]
    async fn fails_closed_after_a_write_error() {
        let dir = tempfile::tempdir().unwrap();
        let sink = FillingDisk {
            inner: std::io::Cursor::new(Vec::new()),
            budget: 20_000,
        };
        let mut w = mcap::WriteOptions::new()
            .chunk_size(Some(1024))
            .create(sink)
            .unwrap();
        let schema = w.add_schema("x", "protobuf", b"").unwrap();
        let ch = w
            .add_channel(schema, "/acoustic", "protobuf", &BTreeMap::new())
            .unwrap();
        let part = dir.path().join("s.mcap.part");
        std::fs::write(&part, b"").unwrap();
        let r = Recorder::start(
            w,
            Box::new(|| Ok(())),
            HashMap::from([("acoustic", 0)]),
            vec![ChannelSpec::Added(ch)],
            part.clone(),
            dir.path().join("s.mcap"),
            1,
            Closing::new(None, None),
        )
        .unwrap();
        let mut first_err = None;
        let mut x: u32 = 1;
        for i in 0..200u64 {
            // Incompressible payloads, so the chunks really reach the sink.
            let payload: Vec<u8> = (0..500)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    (x >> 24) as u8
                })
                .collect();
            if let Err(e) = r.write(&ACOUSTIC, Timestamp(i), Bytes::from(payload)).await {
                first_err = Some(e);
                break;
            }
        }
        let e = first_err.expect("a full disk must surface as an error");
        assert!(e.to_string().contains("disk full"), "{e}");
        // Every later write is refused too, and finish does not produce a .mcap.
        assert!(r
            .write(&ACOUSTIC, Timestamp(999), Bytes::from_static(b"x"))
            .await
            .is_err());
        assert!(r.finish().await.is_err());
        assert!(!dir.path().join("s.mcap").exists());
    }

    /// A file that takes `budget` bytes, then fails every write with `error`, like a
    /// full disk or a read-only remount; behind the recorder's real [`Guarded`].
    struct FailingFile {
        file: File,
        budget: u64,
        /// The OS error number (ENOSPC, EROFS).
        error: i32,
    }

    impl Write for FailingFile {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let at = self.file.stream_position()?;
            if at + buf.len() as u64 > self.budget {
                return Err(std::io::Error::from_raw_os_error(self.error));
            }
            self.file.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FailingFile {
        fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
            self.file.seek(pos)
        }
    }

    impl Durable for Guarded<FailingFile> {
        fn sync(&mut self) -> std::io::Result<()> {
            if let Some(why) = recorder_seal::fault_text(self.fault()) {
                return Err(std::io::Error::other(why));
            }
            self.get_mut().file.sync_all()
        }
    }

    /// Writes 8-message "points" with a point checkpoint after each into a recorder whose
    /// file fails after `budget` bytes with `error`; returns the error, the messages
    /// acknowledged at the last point checkpoint, and the final path.
    async fn fill_until_error(
        dir: &Path,
        budget: u64,
        error: i32,
    ) -> (RecorderError, u64, PathBuf) {
        let part = dir.join("s.mcap.part");
        let final_path = dir.join("s.mcap");
        let file = File::options()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&part)
            .unwrap();
        let closing = Closing::new(Some(file.try_clone().unwrap()), None);
        let failing = FailingFile {
            file,
            budget,
            error,
        };
        let w = mcap::WriteOptions::new()
            .chunk_size(Some(4096))
            .create(Guarded::new(
                failing,
                closing.fault.clone(),
                closing.end.clone(),
            ))
            .unwrap();
        let specs = vec![ChannelSpec::Lazy {
            topic: "/acoustic".into(),
            schema: "x",
            schema_data: vec![1, 2, 3],
        }];
        let r = Recorder::start(
            w,
            Box::new(|| Ok(())),
            HashMap::from([("acoustic", 0)]),
            specs,
            part.clone(),
            final_path.clone(),
            1,
            closing,
        )
        .unwrap();
        let mut x: u32 = 7;
        let mut acknowledged = 0;
        for point in 0..1000u64 {
            for i in 0..8u64 {
                let payload: Vec<u8> = (0..700)
                    .map(|_| {
                        x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                        (x >> 24) as u8
                    })
                    .collect();
                if let Err(e) = r
                    .write(&ACOUSTIC, Timestamp(point * 100 + i), Bytes::from(payload))
                    .await
                {
                    return (e, acknowledged, final_path);
                }
            }
            match r.checkpoint_point().await {
                Ok(()) => acknowledged = (point + 1) * 8,
                Err(e) => return (e, acknowledged, final_path),
            }
        }
        panic!("the budget of {budget} bytes was never reached");
    }

    /// Messages in a closed MCAP, read by the `mcap` crate through its summary and
    /// through every message (both fail on an invalid file).
    fn messages_in(path: &Path) -> (u64, u64) {
        let bytes = std::fs::read(path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let streamed = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.map(|_| ()))
            .collect::<Result<Vec<_>, _>>()
            .unwrap()
            .len() as u64;
        (summary.stats.unwrap().message_count, streamed)
    }

    #[tokio::test]
    async fn a_write_error_closes_the_file_validly_at_its_last_point() {
        for (error, words) in [
            (28, "No space left on device"),
            (30, "Read-only file system"),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let (e, kept, final_path) = fill_until_error(dir.path(), 60_000, error).await;
            let text = e.to_string();
            assert!(text.contains("s.mcap.part"), "names the file: {text}");
            assert!(text.contains(words), "the OS reason: {text}");
            let RecorderError::Write { closed, .. } = &e else {
                panic!("{e:?}");
            };
            assert_eq!(closed.as_deref(), Some(final_path.as_path()), "{text}");
            assert!(kept > 0, "some points were complete before the error");
            assert_eq!(
                messages_in(&final_path),
                (kept, kept),
                "the file holds exactly the points acknowledged: {text}"
            );
            assert!(text.contains(&format!("{kept} messages")), "{text}");
            assert!(!dir.path().join("s.mcap.part").exists());
        }
    }

    #[tokio::test]
    async fn a_removed_file_is_noticed_at_the_next_point_and_put_back_valid() {
        let dir = tempfile::tempdir().unwrap();
        let r = Recorder::create(dir.path(), "s", &opts()).unwrap();
        let part = r.part_path().to_owned();
        for i in 0..20u64 {
            r.write(
                &ACOUSTIC,
                Timestamp(1000 + i),
                Bytes::from(vec![i as u8; 5000]),
            )
            .await
            .unwrap();
        }
        r.checkpoint_point().await.unwrap();
        std::fs::remove_file(&part).unwrap();
        // Writes still succeed on Linux; the next checkpoint notices.
        r.write(&ACOUSTIC, Timestamp(5000), Bytes::from(vec![9u8; 5000]))
            .await
            .unwrap();
        let e = r
            .checkpoint_point()
            .await
            .expect_err("the file was removed");
        let text = e.to_string();
        assert!(text.contains("removed"), "{text}");
        assert!(text.contains("s.mcap.part"), "{text}");
        let final_path = dir.path().join("s.mcap");
        assert!(
            matches!(&e, RecorderError::Write { closed: Some(p), .. } if *p == final_path),
            "{e:?}"
        );
        assert_eq!(messages_in(&final_path), (20, 20));
        assert!(r.finish().await.is_err(), "fail closed");
    }
}
