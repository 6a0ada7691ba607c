//! The shared error vocabulary.

use std::fmt;

/// What kind of failure a device reported, independent of the device. The scan policy
/// decides on this alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device went away (unplugged, port closed, USB reset).
    Disconnected,
    /// The device did not answer or complete in time.
    Timeout,
    /// The device is busy with another operation.
    Busy,
    /// The device answered something the driver does not understand.
    Protocol,
    /// The device reported a fault of its own (FIFO overflow, hardware error).
    DeviceFault,
    /// The motion controller is in alarm (limit switch, abort during motion).
    Alarm,
    /// An emergency stop was pressed or commanded: motion is dead until a person
    /// clears it; never resumed automatically.
    EStop,
    /// The device is not ready yet (warming up, re-enumerating, door open); trying
    /// again later can succeed.
    NotReady,
    /// A target outside the soft limits or the device's travel.
    LimitViolation,
    /// The request is not valid for this device (rate it cannot make, bad shape).
    InvalidArgument,
    /// The device cannot do this at all.
    Unsupported,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// Every kind.
    pub const ALL: [ErrorKind; 12] = [
        ErrorKind::Disconnected,
        ErrorKind::Timeout,
        ErrorKind::Busy,
        ErrorKind::Protocol,
        ErrorKind::DeviceFault,
        ErrorKind::Alarm,
        ErrorKind::EStop,
        ErrorKind::NotReady,
        ErrorKind::LimitViolation,
        ErrorKind::InvalidArgument,
        ErrorKind::Unsupported,
        ErrorKind::Other,
    ];

    /// Stable snake_case name, as used in configs, status messages and logs.
    pub fn name(self) -> &'static str {
        match self {
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::Timeout => "timeout",
            ErrorKind::Busy => "busy",
            ErrorKind::Protocol => "protocol",
            ErrorKind::DeviceFault => "device_fault",
            ErrorKind::Alarm => "alarm",
            ErrorKind::EStop => "e_stop",
            ErrorKind::NotReady => "not_ready",
            ErrorKind::LimitViolation => "limit_violation",
            ErrorKind::InvalidArgument => "invalid_argument",
            ErrorKind::Unsupported => "unsupported",
            ErrorKind::Other => "other",
        }
    }

    /// Parses a name from [`ErrorKind::name`].
    pub fn from_name(s: &str) -> Option<ErrorKind> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Implemented by every driver crate's own error enum.
pub trait DriverError: std::error::Error + Send + Sync + 'static {
    /// The shared kind of this error.
    fn kind(&self) -> ErrorKind;
}

/// A device failure as the daemon sees it: which device, doing what, of which kind.
#[derive(Debug, thiserror::Error)]
#[error("{device}: {action}: {kind}: {message}")]
pub struct DeviceError {
    /// Device role and name, e.g. `daq (sim)`.
    pub device: String,
    /// What was being done, e.g. `acquiring recording`.
    pub action: String,
    /// Shared kind.
    pub kind: ErrorKind,
    /// What went wrong.
    pub message: String,
    /// The driver's own error, if any.
    #[source]
    pub source: Option<Box<dyn std::error::Error + Send + Sync>>,
}

impl DeviceError {
    /// A new error without a driver source.
    pub fn new(
        device: impl Into<String>,
        action: impl Into<String>,
        kind: ErrorKind,
        message: impl Into<String>,
    ) -> Self {
        Self {
            device: device.into(),
            action: action.into(),
            kind,
            message: message.into(),
            source: None,
        }
    }

    /// Wraps a driver's own error, keeping its kind and message.
    pub fn from_driver<E: DriverError>(
        device: impl Into<String>,
        action: impl Into<String>,
        err: E,
    ) -> Self {
        Self {
            device: device.into(),
            action: action.into(),
            kind: err.kind(),
            message: err.to_string(),
            source: Some(Box::new(err)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("port /dev/ttyUSB0: no ack for `G0 X1` after 5s")]
    struct AckTimeout;

    impl DriverError for AckTimeout {
        fn kind(&self) -> ErrorKind {
            ErrorKind::Timeout
        }
    }

    #[test]
    fn names_round_trip() {
        for k in ErrorKind::ALL {
            assert_eq!(ErrorKind::from_name(k.name()), Some(k));
        }
        assert_eq!(ErrorKind::from_name("bogus"), None);
    }

    #[test]
    fn driver_errors_keep_kind_and_source() {
        let e = DeviceError::from_driver("gantry (grbl)", "moving to (1, 2)", AckTimeout);
        assert_eq!(e.kind, ErrorKind::Timeout);
        assert!(std::error::Error::source(&e).is_some());
        assert_eq!(
            e.to_string(),
            "gantry (grbl): moving to (1, 2): timeout: port /dev/ttyUSB0: no ack for `G0 X1` after 5s"
        );
    }
}
