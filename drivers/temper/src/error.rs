//! The driver's own errors, and their shared [`ErrorKind`].

use std::time::Duration;
use vinescan_drivers::{DriverError, ErrorKind};

/// Where the udev rule giving the `plugdev` group access to the sensor lives.
pub const UDEV_RULES: &str = "configs/99-vinescan.rules";

/// What went wrong talking to a TEMPer sensor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TemperError {
    /// The HID library could not start (no udev, no hidraw in this system).
    #[error("the USB HID library could not start: {reason}")]
    HidUnavailable {
        /// What the library said.
        reason: String,
    },
    /// No attached HID device matches the config.
    #[error(
        "no TEMPer sensor found: looked for USB HID {wanted}; is it plugged in? \
         (if `lsusb` lists it, install {UDEV_RULES} so the daemon's user may open it)"
    )]
    NotFound {
        /// What was looked for, in words (`413d:2107 interface 1 serial ABC`).
        wanted: String,
    },
    /// The device is there but the operating system refused to open it.
    #[error(
        "TEMPer sensor {device}: permission denied (install {UDEV_RULES} and add the \
         daemon's user to the `plugdev` group)"
    )]
    Permission {
        /// The device (path or ids).
        device: String,
    },
    /// The device could not be opened for another reason.
    #[error("TEMPer sensor {device}: cannot open it ({reason})")]
    Open {
        /// The device (path or ids).
        device: String,
        /// What the HID library said.
        reason: String,
    },
    /// The sensor is not open (call `open` first, or again after a disconnect).
    #[error("TEMPer sensor is not open")]
    NotOpen,
    /// The sensor went away or failed while open.
    #[error("TEMPer sensor {device}: {reason}")]
    Disconnected {
        /// The device (path or ids).
        device: String,
        /// What was seen, in words.
        reason: String,
    },
    /// No answer within the deadline.
    #[error("TEMPer sensor: no answer to {what} within {waited:?}")]
    NoReply {
        /// The request, in words (`the reading query`).
        what: String,
        /// How long the driver waited.
        waited: Duration,
    },
    /// The sensor answered something that is not a report of the expected layout.
    #[error("TEMPer sensor sent a report the driver does not understand ({reason}): {bytes}")]
    BadReport {
        /// Why it was rejected.
        reason: String,
        /// The report, in hex.
        bytes: String,
    },
    /// The report was well formed but carried a value the sensor cannot measure.
    #[error("TEMPer sensor reports {quantity} {value}, outside {range}: the sensor is faulty or missing")]
    OutOfRange {
        /// `temperature` or `relative humidity`.
        quantity: &'static str,
        /// The value with its unit.
        value: String,
        /// The range accepted, with units.
        range: String,
    },
    /// The sensor answered with the marker the firmware uses for a missing sensor.
    #[error("TEMPer sensor reports no {quantity} sensor (the firmware's 'absent' marker 0x4e20)")]
    SensorAbsent {
        /// `temperature` or `relative humidity`.
        quantity: &'static str,
    },
    /// The firmware is not one whose report layout this driver knows.
    #[error(
        "TEMPer sensor firmware `{firmware}` is not supported (known: {known}); its report \
         layout or scale may differ"
    )]
    UnsupportedFirmware {
        /// The firmware's name as the device sent it.
        firmware: String,
        /// The known prefixes.
        known: String,
    },
    /// A report the driver would not send, or a bad argument.
    #[error("{0}")]
    Invalid(String),
}

impl DriverError for TemperError {
    fn kind(&self) -> ErrorKind {
        match self {
            TemperError::HidUnavailable { .. } => ErrorKind::Unsupported,
            TemperError::NotFound { .. }
            | TemperError::NotOpen
            | TemperError::Disconnected { .. }
            | TemperError::Open { .. } => ErrorKind::Disconnected,
            TemperError::Permission { .. } => ErrorKind::NotReady,
            TemperError::NoReply { .. } => ErrorKind::Timeout,
            TemperError::BadReport { .. } => ErrorKind::Protocol,
            TemperError::OutOfRange { .. } | TemperError::SensorAbsent { .. } => {
                ErrorKind::DeviceFault
            }
            TemperError::UnsupportedFirmware { .. } => ErrorKind::Unsupported,
            TemperError::Invalid(_) => ErrorKind::InvalidArgument,
        }
    }
}

/// Bytes as `01 80 33 …` for messages.
pub(crate) fn hex(bytes: &[u8]) -> String {
    if bytes.is_empty() {
        return "(empty)".to_owned();
    }
    let mut s = String::with_capacity(bytes.len() * 3);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        s.push_str(&format!("{b:02x}"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_read_as_sentences_with_their_kind() {
        let e = TemperError::NotFound {
            wanted: "413d:2107 interface 1".into(),
        };
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        let s = e.to_string();
        assert!(s.contains("413d:2107") && s.contains(UDEV_RULES), "{s}");
        let t = TemperError::NoReply {
            what: "the reading query".into(),
            waited: Duration::from_millis(500),
        };
        assert_eq!(t.kind(), ErrorKind::Timeout);
        assert_eq!(
            t.to_string(),
            "TEMPer sensor: no answer to the reading query within 500ms"
        );
        assert_eq!(hex(&[0x01, 0x80, 0x33]), "01 80 33");
        assert_eq!(hex(&[]), "(empty)");
    }
}
