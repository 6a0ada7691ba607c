//! Closing a recording after a write error, in place: the file is cut back to the last
//! point checkpoint and a summary and footer for what it keeps are written there, so a
//! full disk, a removed file or a failing device still leaves a valid `.mcap` holding
//! every point completed before the error, and nothing after it.
//!
//! - [`Guarded`] sits between the MCAP writer and the file: the first OS error is kept
//!   (with the OS's words) and every later write is swallowed, so the writer never
//!   enters its failed state and can still hand over its [`mcap::Summary`].
//! - [`Kept`] is what the file held at the last point checkpoint: its length and the
//!   statistics of the messages before it.
//! - [`seal`] frees the reserve (a small file created next to the recording, so that a
//!   full disk has room for the summary), truncates the file to the kept length and
//!   writes the data end, schemas, channels, statistics, the indexes of the chunks,
//!   metadata and attachments that end before it, the footer and the magic.

use binrw::BinWrite;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Bytes kept free next to a recording for its summary after a full disk.
pub const RESERVE_BYTES: usize = 512 * 1024;

/// The first write error of a recording, shared by the writer and the recorder thread.
pub type Fault = Arc<Mutex<Option<String>>>;

/// Whether `fault` holds an error.
pub fn failed(fault: &Fault) -> bool {
    fault.lock().map_or(true, |f| f.is_some())
}

/// Keeps the first error in `fault` (later ones are consequences).
pub fn set_fault(fault: &Fault, why: String) {
    if let Ok(mut f) = fault.lock() {
        if f.is_none() {
            *f = Some(why);
        }
    }
}

/// The first error kept, if any.
pub fn fault_text(fault: &Fault) -> Option<String> {
    fault.lock().ok().and_then(|f| f.clone())
}

/// A writer that keeps its first error and from then on swallows every write (tracking
/// the position the writer believes in), so that the MCAP writer's bookkeeping stays
/// usable; see the module docs.
pub struct Guarded<W> {
    inner: W,
    pos: u64,
    end: u64,
    shared_end: Arc<AtomicU64>,
    fault: Fault,
}

impl<W> Guarded<W> {
    /// Wraps `inner` (at position 0), keeping errors in `fault` and the length written
    /// in `end`.
    pub fn new(inner: W, fault: Fault, end: Arc<AtomicU64>) -> Self {
        Self {
            inner,
            pos: 0,
            end: 0,
            shared_end: end,
            fault,
        }
    }

    /// The wrapped writer.
    pub fn get_mut(&mut self) -> &mut W {
        &mut self.inner
    }

    /// The wrapped writer, unwrapped.
    pub fn into_inner(self) -> W {
        self.inner
    }

    /// The shared first error.
    pub fn fault(&self) -> &Fault {
        &self.fault
    }

    fn advance(&mut self, n: usize) {
        self.pos += n as u64;
        self.grow();
    }

    fn grow(&mut self) {
        self.end = self.end.max(self.pos);
        self.shared_end.store(self.end, Ordering::Relaxed);
    }
}

impl<W: Write> Write for Guarded<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if !failed(&self.fault) {
            if let Err(e) = self.inner.write_all(buf) {
                set_fault(&self.fault, e.to_string());
            }
        }
        self.advance(buf.len());
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if !failed(&self.fault) {
            if let Err(e) = self.inner.flush() {
                set_fault(&self.fault, e.to_string());
            }
        }
        Ok(())
    }
}

impl<W: Seek> Seek for Guarded<W> {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(n) => Some(n),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
            SeekFrom::End(d) => self.end.checked_add_signed(d),
        };
        let Some(target) = target else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "seek before the start of the file",
            ));
        };
        if !failed(&self.fault) {
            if let Err(e) = self.inner.seek(SeekFrom::Start(target)) {
                set_fault(&self.fault, e.to_string());
            }
        }
        self.pos = target;
        self.grow();
        Ok(target)
    }

    fn stream_position(&mut self) -> std::io::Result<u64> {
        Ok(self.pos)
    }
}

/// What the file held at the last point checkpoint.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Kept {
    /// File length then, bytes: everything before it is in complete chunks and synced.
    pub offset: u64,
    /// Messages per MCAP channel id.
    pub counts: BTreeMap<u16, u64>,
    /// Earliest and latest message log time.
    pub bounds: Option<(u64, u64)>,
    /// MCAP channel ids written by then.
    pub channels: BTreeSet<u16>,
}

impl Kept {
    /// Messages kept.
    pub fn messages(&self) -> u64 {
        self.counts.values().sum()
    }
}

/// Where a sealed recording ended up.
#[derive(Debug, Clone, PartialEq)]
pub struct Sealed {
    /// The valid file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Messages it holds.
    pub messages: u64,
}

/// One MCAP record: opcode, length, body.
fn record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// A record's body in MCAP's little-endian layout.
fn body<T>(r: &T) -> Result<Vec<u8>, String>
where
    T: for<'a> BinWrite<Args<'a> = ()>,
{
    let mut c = std::io::Cursor::new(Vec::new());
    r.write_le(&mut c).map_err(|e| e.to_string())?;
    Ok(c.into_inner())
}

/// The data end, summary, footer and magic for a file cut at `kept.offset`, from the
/// writer's `summary` of everything it wrote (indexes past the cut are left out).
pub fn summary_bytes(summary: &mcap::Summary, kept: &Kept) -> Result<Vec<u8>, String> {
    use mcap::records::{self, op};
    let cut = kept.offset;
    let mut out = Vec::new();
    record(
        &mut out,
        op::DATA_END,
        &body(&records::DataEnd {
            data_section_crc: 0,
        })?,
    );
    let summary_start = cut + out.len() as u64;
    let channels: Vec<_> = kept
        .channels
        .iter()
        .filter_map(|id| summary.channels.get(id))
        .collect();
    let schema_ids: BTreeSet<u16> = channels
        .iter()
        .filter_map(|c| c.schema.as_ref().map(|s| s.id))
        .collect();
    for id in &schema_ids {
        let Some(s) = summary.schemas.get(id) else {
            continue;
        };
        let mut b = body(&records::SchemaHeader {
            id: s.id,
            name: s.name.clone(),
            encoding: s.encoding.clone(),
        })?;
        b.extend_from_slice(&(s.data.len() as u32).to_le_bytes());
        b.extend_from_slice(&s.data);
        record(&mut out, op::SCHEMA, &b);
    }
    for c in &channels {
        let b = body(&records::Channel {
            id: c.id,
            schema_id: c.schema.as_ref().map_or(0, |s| s.id),
            topic: c.topic.clone(),
            message_encoding: c.message_encoding.clone(),
            metadata: c.metadata.clone(),
        })?;
        record(&mut out, op::CHANNEL, &b);
    }
    let chunks: Vec<_> = summary
        .chunk_indexes
        .iter()
        .filter(|c| c.chunk_start_offset + c.chunk_length + c.message_index_length <= cut)
        .collect();
    let metadata: Vec<_> = summary
        .metadata_indexes
        .iter()
        .filter(|m| m.offset + m.length <= cut)
        .collect();
    let attachments: Vec<_> = summary
        .attachment_indexes
        .iter()
        .filter(|a| a.offset + a.length <= cut)
        .collect();
    let (start, end) = kept.bounds.unwrap_or((0, 0));
    let stats = records::Statistics {
        message_count: kept.messages(),
        schema_count: schema_ids.len() as u16,
        channel_count: channels.len() as u32,
        attachment_count: attachments.len() as u32,
        metadata_count: metadata.len() as u32,
        chunk_count: chunks.len() as u32,
        message_start_time: start,
        message_end_time: end,
        channel_message_counts: kept.counts.clone(),
    };
    record(&mut out, op::STATISTICS, &body(&stats)?);
    for c in chunks {
        record(&mut out, op::CHUNK_INDEX, &body(c)?);
    }
    for m in metadata {
        record(&mut out, op::METADATA_INDEX, &body(m)?);
    }
    for a in attachments {
        record(&mut out, op::ATTACHMENT_INDEX, &body(a)?);
    }
    let mut footer = Vec::with_capacity(20);
    footer.extend_from_slice(&summary_start.to_le_bytes());
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u32.to_le_bytes());
    record(&mut out, op::FOOTER, &footer);
    out.extend_from_slice(mcap::MAGIC);
    Ok(out)
}

/// Whether `path` still names the open `file` (not removed, not replaced).
pub fn still_there(path: &Path, file: &File) -> Result<(), String> {
    use std::os::unix::fs::MetadataExt;
    let open = file
        .metadata()
        .map_err(|e| format!("checking the open file: {e}"))?;
    match std::fs::metadata(path) {
        Ok(m) if m.ino() == open.ino() && m.dev() == open.dev() => Ok(()),
        Ok(_) => Err("the file was replaced by another while it was being written".into()),
        Err(e) => Err(format!(
            "the file was removed while it was being written ({e})"
        )),
    }
}

/// Cuts the open `file` (written at `part`) back to `kept` and writes `summary`'s
/// indexes there, freeing `reserve` first; renames it to `final_path`, or, if `part`
/// no longer names it (removed), copies it there. Returns where the valid file is.
pub fn seal(
    file: &File,
    part: &Path,
    final_path: &Path,
    reserve: Option<&Path>,
    summary: &mcap::Summary,
    kept: &Kept,
) -> Result<Sealed, String> {
    if let Some(r) = reserve {
        let _ = std::fs::remove_file(r);
    }
    let tail = summary_bytes(summary, kept)?;
    let mut f = file;
    f.set_len(kept.offset)
        .map_err(|e| format!("cutting it back to the last complete point: {e}"))?;
    f.seek(SeekFrom::Start(kept.offset))
        .and_then(|_| f.write_all(&tail))
        .and_then(|_| f.sync_all())
        .map_err(|e| format!("writing its summary: {e}"))?;
    let bytes = kept.offset + tail.len() as u64;
    if still_there(part, file).is_ok() {
        std::fs::rename(part, final_path)
            .map_err(|e| format!("renaming it to {}: {e}", final_path.display()))?;
    } else {
        // Removed while written: the open file is the only copy; put it back.
        let mut out = File::options()
            .write(true)
            .create_new(true)
            .open(final_path)
            .map_err(|e| format!("creating {}: {e}", final_path.display()))?;
        f.seek(SeekFrom::Start(0))
            .and_then(|_| std::io::copy(&mut f, &mut out))
            .and_then(|_| out.sync_all())
            .map_err(|e| format!("copying it to {}: {e}", final_path.display()))?;
    }
    Ok(Sealed {
        path: final_path.to_owned(),
        bytes,
        messages: kept.messages(),
    })
}

/// Creates the reserve file `path` of [`RESERVE_BYTES`].
pub fn create_reserve(path: &Path) -> std::io::Result<()> {
    let mut f = File::create(path)?;
    f.write_all(&vec![0u8; RESERVE_BYTES])?;
    f.sync_all()
}
