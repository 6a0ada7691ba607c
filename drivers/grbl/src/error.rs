//! The driver's own errors, and their shared [`ErrorKind`].

use std::time::Duration;
use vinescan_drivers::{AlarmCode, DriverError, ErrorKind};

use crate::report::{alarm_text, error_text};

/// What went wrong talking to a GRBL controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GrblError {
    /// The serial port could not be opened.
    #[error("serial port {port}: {reason}")]
    Open {
        /// Port path.
        port: String,
        /// Why, in words (`not found`, `permission denied`, …).
        reason: String,
        /// The shared kind (not found/unplugged → disconnected, in use → busy).
        kind: ErrorKind,
    },
    /// The port went away or failed while open.
    #[error("serial port {port}: {reason}")]
    Disconnected {
        /// Port path.
        port: String,
        /// What was seen.
        reason: String,
    },
    /// The port is not open (call `open` first, or again after a disconnect).
    #[error("serial port {port} is not open")]
    NotOpen {
        /// Port path.
        port: String,
    },
    /// No reply (`ok`/`error`) to a line in time.
    #[error("serial port {port}: no reply to `{line}` within {waited:?}")]
    NoReply {
        /// Port path.
        port: String,
        /// The line sent.
        line: String,
        /// How long the driver waited.
        waited: Duration,
    },
    /// Status reports stopped arriving while the port is open.
    #[error("serial port {port}: controller stopped reporting status (none for {waited:?})")]
    Stalled {
        /// Port path.
        port: String,
        /// How long without a report.
        waited: Duration,
    },
    /// The start-up banner did not arrive in time.
    #[error("serial port {port}: no `Grbl 1.1` banner within {waited:?} (is it a GRBL controller at this baud rate?)")]
    NoBanner {
        /// Port path.
        port: String,
        /// How long the driver waited.
        waited: Duration,
    },
    /// The controller answered `error:N` to a line.
    #[error("`{line}` refused: error:{code} ({})", error_text(*code))]
    Refused {
        /// The line sent.
        line: String,
        /// GRBL's error code.
        code: u8,
    },
    /// The controller raised `ALARM:N` (or is in alarm).
    #[error("alarm: {message}")]
    Alarm {
        /// Why.
        code: AlarmCode,
        /// The words to show.
        message: String,
    },
    /// The controller was reset (by us or by itself) while a call waited: GRBL flushed
    /// its buffers, so the pending lines were dropped.
    #[error("controller reset while waiting for `{line}`")]
    Flushed {
        /// The line that was dropped.
        line: String,
    },
    /// A line the link will not send (too long for GRBL's receive buffer, or with
    /// characters GRBL takes as real-time commands).
    #[error("line `{line}` not sent: {reason}")]
    BadLine {
        /// The line.
        line: String,
        /// Why.
        reason: String,
    },
    /// A `$N` setting reported after open differs from the config's `expect`.
    #[error("setting ${number} ({name}) is {reported}, the config expects {expected}")]
    SettingMismatch {
        /// GRBL's setting number.
        number: u16,
        /// What it is.
        name: &'static str,
        /// Expected value from the config.
        expected: String,
        /// Value the controller reported (or `missing`).
        reported: String,
    },
    /// A target outside the controller's travel.
    #[error("target {target} is outside the travel x {x_min}..{x_max} mm, y {y_min}..{y_max} mm")]
    OutsideTravel {
        /// The target (rig frame).
        target: String,
        /// Travel bounds (rig frame).
        x_min: f64,
        /// Travel bounds (rig frame).
        x_max: f64,
        /// Travel bounds (rig frame).
        y_min: f64,
        /// Travel bounds (rig frame).
        y_max: f64,
    },
    /// The controller is not in a state that allows the call.
    #[error("controller is {state}, not idle")]
    Busy {
        /// The state it is in.
        state: String,
    },
    /// An argument the driver cannot send (NaN target, non-positive feed).
    #[error("{0}")]
    Invalid(String),
    /// The controller said something unexpected.
    #[error("unexpected from the controller: {0}")]
    Protocol(String),
    /// The move ended somewhere other than its target.
    #[error("the controller stopped at {at}, not at the target {target}")]
    MissedTarget {
        /// Where it stopped (rig frame).
        at: String,
        /// Where it was sent (rig frame).
        target: String,
    },
}

impl GrblError {
    /// An alarm from GRBL's `ALARM:n`, with the firmware's meaning.
    pub fn alarm(n: u8) -> Self {
        GrblError::Alarm {
            code: AlarmCode::from_grbl(n),
            message: format!("ALARM:{n} ({})", alarm_text(n)),
        }
    }

    /// From an I/O error on an open port.
    pub(crate) fn io(port: &str, e: &std::io::Error) -> Self {
        GrblError::Disconnected {
            port: port.to_owned(),
            reason: io_reason(e),
        }
    }

    /// From a failure to open the port.
    pub(crate) fn open(port: &str, e: &serialport::Error) -> Self {
        use serialport::ErrorKind as K;
        let (reason, kind) = match e.kind() {
            // serialport's word for EBUSY or a lock held by another opener.
            K::NoDevice => (
                "in use by another program (locked)".to_owned(),
                ErrorKind::Busy,
            ),
            K::InvalidInput => (
                format!("invalid setting ({})", e.description),
                ErrorKind::InvalidArgument,
            ),
            K::Io(k) => match k {
                std::io::ErrorKind::NotFound => ("not found".to_owned(), ErrorKind::Disconnected),
                std::io::ErrorKind::PermissionDenied => (
                    "permission denied (is the user in the `dialout` group?)".to_owned(),
                    ErrorKind::NotReady,
                ),
                std::io::ErrorKind::ResourceBusy | std::io::ErrorKind::WouldBlock => {
                    ("in use by another program".to_owned(), ErrorKind::Busy)
                }
                _ => (
                    format!("cannot open ({})", tidy(&e.description)),
                    ErrorKind::Disconnected,
                ),
            },
            K::Unknown => (
                format!("cannot open ({})", tidy(&e.description)),
                ErrorKind::Other,
            ),
        };
        GrblError::Open {
            port: port.to_owned(),
            reason,
            kind,
        }
    }
}

/// An I/O error in words.
fn io_reason(e: &std::io::Error) -> String {
    use std::io::ErrorKind as K;
    match e.kind() {
        K::UnexpectedEof => "closed (end of file)".to_owned(),
        K::BrokenPipe => "hung up (unplugged or closed at the other end)".to_owned(),
        K::PermissionDenied => "permission denied".to_owned(),
        K::NotFound => "gone".to_owned(),
        _ => format!("input/output error ({})", tidy(&e.to_string())),
    }
}

/// A library message without its `(os error N)` tail.
fn tidy(s: &str) -> String {
    match s.find(" (os error") {
        Some(i) => s[..i].to_owned(),
        None => s.to_owned(),
    }
}

impl DriverError for GrblError {
    fn kind(&self) -> ErrorKind {
        match self {
            GrblError::Open { kind, .. } => *kind,
            GrblError::Disconnected { .. } | GrblError::NotOpen { .. } => ErrorKind::Disconnected,
            GrblError::NoReply { .. } | GrblError::Stalled { .. } | GrblError::NoBanner { .. } => {
                ErrorKind::Timeout
            }
            GrblError::Refused { code: 15, .. } => ErrorKind::LimitViolation,
            GrblError::Refused { code: 9, .. } => ErrorKind::Alarm,
            GrblError::Refused { .. } => ErrorKind::DeviceFault,
            GrblError::Alarm {
                code: AlarmCode::EStop,
                ..
            } => ErrorKind::EStop,
            GrblError::Alarm { .. } | GrblError::Flushed { .. } => ErrorKind::Alarm,
            GrblError::BadLine { .. } | GrblError::Invalid(_) => ErrorKind::InvalidArgument,
            GrblError::SettingMismatch { .. } => ErrorKind::DeviceFault,
            GrblError::OutsideTravel { .. } => ErrorKind::LimitViolation,
            GrblError::Busy { .. } => ErrorKind::Busy,
            GrblError::Protocol(_) => ErrorKind::Protocol,
            GrblError::MissedTarget { .. } => ErrorKind::DeviceFault,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_read_as_sentences_with_their_kind() {
        let e = GrblError::Refused {
            line: "$J=G53 X5".into(),
            code: 15,
        };
        assert_eq!(e.kind(), ErrorKind::LimitViolation);
        assert_eq!(
            e.to_string(),
            "`$J=G53 X5` refused: error:15 (jog target exceeds machine travel)"
        );
        let a = GrblError::alarm(1);
        assert_eq!(a.kind(), ErrorKind::Alarm);
        assert!(a.to_string().contains("hard limit"), "{a}");
        let io = std::io::Error::from_raw_os_error(5);
        let d = GrblError::io("/dev/ttyACM0", &io);
        assert_eq!(d.kind(), ErrorKind::Disconnected);
        assert!(!d.to_string().contains("os error"), "{d}");
    }
}
