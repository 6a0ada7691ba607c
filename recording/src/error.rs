//! What can be wrong with a recording, naming the file and, for a message, its topic and
//! log time.

use std::path::PathBuf;
use vinescan_protocol::decode::DecodeError;
use vinescan_protocol::time::Timestamp;

/// A recording that cannot be read back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The file could not be read at all.
    #[error("{}: cannot read: {error}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: std::io::Error,
    },
    /// The bytes do not start with the MCAP magic.
    #[error("{}: not an MCAP file ({reason})", .path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// An MCAP start without the MCAP end: cut short, or never closed (a `.mcap.part`).
    #[error(
        "{}: truncated or unfinished MCAP file ({len} bytes, no footer); a closed \
         recording ends with the MCAP magic",
        .path.display()
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Its length, bytes.
        len: u64,
    },
    /// A footer but no summary section: vinescan always writes one.
    #[error(
        "{}: no summary section (vinescan closes every recording with one)",
        .path.display()
    )]
    NoSummary {
        /// The file.
        path: PathBuf,
    },
    /// An MCAP structure (summary, chunk, record) that does not parse.
    #[error("{}: corrupt MCAP {what}: {reason}", .path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Which part (`summary`, `data section`, `attachment config.toml`, ...).
        what: String,
        /// What the MCAP library said.
        reason: String,
    },
    /// A valid MCAP file that is not a vinescan recording.
    #[error("{}: not a vinescan recording: {reason}", .path.display())]
    NotVinescan {
        /// The file.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// A metadata record that does not say what vinescan writes.
    #[error("{}: metadata `{name}`: {reason}", .path.display())]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The metadata record.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A message that does not decode to its domain type.
    #[error(
        "{}: undecodable message at log time {log_time} ns ({}) on topic {topic}: {error}",
        .path.display(),
        Timestamp(*.log_time).to_rfc3339()
    )]
    Message {
        /// The file.
        path: PathBuf,
        /// Its MCAP topic.
        topic: String,
        /// Its MCAP log time, ns.
        log_time: u64,
        /// What is wrong with it (boxed: it is the largest part of the error).
        error: Box<DecodeError>,
    },
    /// Messages that decode but do not fit together (a depth capture without its image,
    /// a capture of another scan, ...).
    #[error(
        "{}: message at log time {log_time} ns ({}) on topic {topic}: {reason}",
        .path.display(),
        Timestamp(*.log_time).to_rfc3339()
    )]
    Inconsistent {
        /// The file.
        path: PathBuf,
        /// The MCAP topic.
        topic: String,
        /// The MCAP log time, ns.
        log_time: u64,
        /// What does not fit.
        reason: String,
    },
    /// The summary's statistics disagree with the messages in the file.
    #[error(
        "{}: topic {topic}: the summary counts {summary} messages, the file holds {found}",
        .path.display()
    )]
    CountMismatch {
        /// The file.
        path: PathBuf,
        /// The MCAP topic.
        topic: String,
        /// Messages the summary's statistics count.
        summary: u64,
        /// Messages found.
        found: u64,
    },
}
