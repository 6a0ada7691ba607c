//! The driver's own errors, and their shared [`ErrorKind`].

use vinescan_drivers::{DriverError, ErrorKind};

use crate::hex::HexError;
use crate::transport::TransportError;
use std::time::Duration;

/// What went wrong with a DT9836.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Dt9836Error {
    /// A firmware or loader file that cannot be loaded.
    #[error("firmware file {0}")]
    Hex(#[from] HexError),
    /// A firmware or loader file that cannot be read at all (missing, unreadable, not
    /// text).
    #[error("firmware file {path}: {reason}")]
    FirmwareFile {
        /// The path, as the config gives it.
        path: String,
        /// Why it cannot be read, in words.
        reason: String,
    },
    /// A step of the firmware download that the board or the USB stack refused.
    #[error("firmware download, {step}: {source}")]
    Download {
        /// The step, in words ("holding the CPU", "writing the loader", ...).
        step: String,
        /// What the transfer failed with.
        source: TransportError,
    },
    /// The board did not come back with its firmware running after the download.
    #[error("no DT9836 running its firmware (product id 0x3698{serial}) appeared within {waited:?} after the download: is the firmware file the DT9836's?")]
    Reenumeration {
        /// How long the bus was watched.
        waited: Duration,
        /// `", serial …"` when the board's serial number was known, else empty.
        serial: String,
    },
    /// The USB traffic trace file cannot be written (the trace then stops; transfers
    /// go on).
    #[error("USB trace file {path}: {reason}")]
    Trace {
        /// The trace file.
        path: String,
        /// What went wrong, in words.
        reason: String,
    },
    /// A multi command with no entries, or more than one packet holds.
    #[error("{command}: {given} entries, one packet holds 1 to {max} (split it)")]
    EntryCount {
        /// The command's name.
        command: &'static str,
        /// Entries given.
        given: usize,
        /// Most entries one packet holds.
        max: usize,
    },
    /// An answer of the wrong length (short, long, or one to a command without answer).
    #[error("{command}: answer of {got} bytes, expected {expected}")]
    ReplyLength {
        /// The command's name.
        command: &'static str,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// An answer of the right length whose content cannot be right.
    #[error("{command}: {reason}")]
    Garbage {
        /// The command's name.
        command: &'static str,
        /// What is wrong, in words.
        reason: String,
    },
    /// A sample rate the board's clock cannot make.
    #[error("sample rate {hz} Hz: {reason}")]
    Rate {
        /// The rate asked for.
        hz: u32,
        /// Why not.
        reason: String,
    },
    /// The board reported a fault (FIFO overflow or underflow, over-sampling).
    #[error("board interrupt status 0x{status:04X}: {faults}")]
    Fault {
        /// The interrupt status register.
        status: u16,
        /// The fault bits set, in words.
        faults: String,
    },
    /// A stream decoder for a channel count the board does not have.
    #[error("{given} A/D channels: the DT9836 streams 1 to {max}")]
    ChannelCount {
        /// Channels asked for.
        given: usize,
        /// The most there are.
        max: usize,
    },
    /// The A/D stream ended inside a scan.
    #[error("A/D stream of {channels} channels ended {bytes} bytes into a scan")]
    PartialScan {
        /// Channels per scan.
        channels: usize,
        /// Bytes of the incomplete scan.
        bytes: usize,
    },
    /// A USB transfer failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The A/D stream stopped before the record was complete.
    #[error("the A/D stream stopped after {got} of {expected} bytes (the record is incomplete and was discarded)")]
    StreamTimeout {
        /// Bytes received.
        got: usize,
        /// Bytes the record has.
        expected: usize,
    },
    /// No board on the bus (or not the one asked for).
    #[error("{0}")]
    NotFound(String),
    /// Several boards and no serial number to choose.
    #[error("{0}")]
    Ambiguous(String),
    /// A board that cannot record the array (a 6-channel DT9836, an unknown version).
    #[error("{0}")]
    WrongBoard(String),
    /// A call out of order (acquire before configure, …).
    #[error("{0}")]
    NotConfigured(&'static str),
    /// A setup or waveform the board cannot make.
    #[error("{0}")]
    Invalid(String),
}

impl DriverError for Dt9836Error {
    fn kind(&self) -> ErrorKind {
        match self {
            // The config points at the file: a bad one is the user's to fix.
            Dt9836Error::Hex(_) | Dt9836Error::EntryCount { .. } => ErrorKind::InvalidArgument,
            Dt9836Error::ChannelCount { .. } | Dt9836Error::Rate { .. } => {
                ErrorKind::InvalidArgument
            }
            Dt9836Error::FirmwareFile { .. } => ErrorKind::InvalidArgument,
            Dt9836Error::Download { source, .. } => source.kind(),
            Dt9836Error::Reenumeration { .. } => ErrorKind::Timeout,
            Dt9836Error::Trace { .. } => ErrorKind::Other,
            Dt9836Error::Fault { .. } => ErrorKind::DeviceFault,
            Dt9836Error::Transport(t) => t.kind(),
            Dt9836Error::StreamTimeout { .. } => ErrorKind::Timeout,
            Dt9836Error::NotFound(_) => ErrorKind::Disconnected,
            Dt9836Error::Ambiguous(_) | Dt9836Error::Invalid(_) => ErrorKind::InvalidArgument,
            Dt9836Error::WrongBoard(_) => ErrorKind::Unsupported,
            Dt9836Error::NotConfigured(_) => ErrorKind::InvalidArgument,
            Dt9836Error::ReplyLength { .. }
            | Dt9836Error::Garbage { .. }
            | Dt9836Error::PartialScan { .. } => ErrorKind::Protocol,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hex::HexProblem;

    #[test]
    fn errors_read_as_sentences_with_their_kind() {
        let e = Dt9836Error::from(HexError {
            file: "dt9836.fw".into(),
            line: 7,
            problem: HexProblem::MissingEof,
        });
        assert_eq!(e.kind(), ErrorKind::InvalidArgument);
        assert_eq!(
            e.to_string(),
            "firmware file dt9836.fw:7: no end-of-file record (type 01): the file may be truncated"
        );
    }
}
