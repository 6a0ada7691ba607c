//! `[recording]`: MCAP files.

use super::bounds;
use super::ConfigError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// MCAP compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Compression {
    /// zstd chunks (default).
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// Smallest chunk, bytes: larger than any schema with its channel, so that the records
/// written before a stream's first message never fill a chunk of their own.
pub const MIN_CHUNK_BYTES: u64 = 64 * 1024;
/// Largest chunk, bytes.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;
/// Deepest writer queue, messages.
pub const MAX_QUEUE_DEPTH: usize = 4096;

/// `[recording]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Directory for MCAP files, one per scan (relative to the working directory; not
    /// empty).
    #[serde(default = "default_out_dir")]
    pub out_dir: PathBuf,
    /// Chunk compression.
    #[serde(default)]
    pub compression: Compression,
    /// Target uncompressed chunk size, bytes (64 KiB to 256 MiB).
    #[serde(default = "default_chunk")]
    pub chunk_size_bytes: u64,
    /// Messages queued between the scan and the writer, 1 to 4096; when full the scan
    /// waits.
    #[serde(default = "default_queue")]
    pub queue_depth: usize,
}

fn default_out_dir() -> PathBuf {
    PathBuf::from("scans")
}
fn default_chunk() -> u64 {
    4 * 1024 * 1024
}
fn default_queue() -> usize {
    64
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            out_dir: default_out_dir(),
            compression: Compression::Zstd,
            chunk_size_bytes: default_chunk(),
            queue_depth: default_queue(),
        }
    }
}

impl RecordingConfig {
    /// Checks the directory name, chunk size and queue depth.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.out_dir.as_os_str().is_empty() {
            return Err(ConfigError::new(
                "recording.out_dir",
                "must name a directory (got an empty path)",
            ));
        }
        bounds::int(
            "recording.chunk_size_bytes",
            self.chunk_size_bytes,
            MIN_CHUNK_BYTES,
            MAX_CHUNK_BYTES,
        )?;
        bounds::int(
            "recording.queue_depth",
            self.queue_depth,
            1,
            MAX_QUEUE_DEPTH,
        )?;
        Ok(())
    }
}
