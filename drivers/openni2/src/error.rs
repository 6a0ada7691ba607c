//! The driver's own errors, and their shared [`ErrorKind`].

use std::time::Duration;
use vinescan_drivers::{DriverError, ErrorKind};

/// What went wrong talking to an OpenNI2 device.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Openni2Error {
    /// The OpenNI2 library did not start (no drivers found, wrong library version).
    #[error("the OpenNI2 library did not start: {reason}")]
    Library {
        /// What OpenNI2 said.
        reason: String,
    },
    /// No device could be opened.
    #[error(
        "no OpenNI2 device {device} could be opened: {reason} (devices OpenNI2 lists: \
         {listed}; is it plugged in, and may this user open it? Debian's libopenni2-0 \
         installs udev rules for PrimeSense devices; `Dummy` is its software device)"
    )]
    NotFound {
        /// The URI asked for, in words.
        device: String,
        /// What OpenNI2 said.
        reason: String,
        /// The URIs OpenNI2 enumerates, or `none`.
        listed: String,
    },
    /// The device lacks a sensor the config asks for.
    #[error("the device has no {sensor} sensor; {hint}")]
    NoSensor {
        /// `depth`, `colour` or `infrared`.
        sensor: &'static str,
        /// What to change, naming the key.
        hint: &'static str,
    },
    /// The device has no video mode like the one asked for.
    #[error("the {sensor} sensor has no mode {wanted} ({keys}); it has: {available}")]
    NoSuchMode {
        /// `depth`, `colour` or `infrared`.
        sensor: &'static str,
        /// The mode asked for, in words.
        wanted: String,
        /// The keys that chose it.
        keys: &'static str,
        /// Every mode the sensor lists, in words.
        available: String,
    },
    /// A setting the device does not support.
    #[error("the device does not support {what} ({key}): {reason}")]
    Unsupported {
        /// The setting, in words.
        what: &'static str,
        /// Its config key.
        key: &'static str,
        /// What OpenNI2 said.
        reason: String,
    },
    /// An OpenNI2 call failed.
    #[error("OpenNI2 failed {action}: {reason}")]
    Call {
        /// What was being done (`starting the depth stream`).
        action: String,
        /// What OpenNI2 said.
        reason: String,
    },
    /// No frame arrived within the deadline.
    #[error("no {stream} frame arrived within {waited:?}")]
    NoFrame {
        /// `depth`, `colour` or `infrared`.
        stream: &'static str,
        /// How long the driver waited.
        waited: Duration,
    },
    /// A frame whose size or layout is not the stream's mode.
    #[error("a {stream} frame does not match its mode: {reason}")]
    BadFrame {
        /// `depth`, `colour` or `infrared`.
        stream: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// The camera is not open (call `open` first, or again after a failure).
    #[error("the camera is not open")]
    NotOpen,
    /// The thread that owns the device stopped (the device failed or the OpenNI2
    /// wrapper panicked on data it did not expect).
    #[error("the OpenNI2 device thread stopped: {reason}")]
    ThreadStopped {
        /// Why, in words.
        reason: String,
    },
    /// A bad setting found at open.
    #[error("{0}")]
    Invalid(String),
}

impl DriverError for Openni2Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Openni2Error::Library { .. } => ErrorKind::Unsupported,
            Openni2Error::NotFound { .. }
            | Openni2Error::NotOpen
            | Openni2Error::ThreadStopped { .. } => ErrorKind::Disconnected,
            Openni2Error::NoSensor { .. }
            | Openni2Error::NoSuchMode { .. }
            | Openni2Error::Unsupported { .. } => ErrorKind::Unsupported,
            Openni2Error::Call { .. } => ErrorKind::DeviceFault,
            Openni2Error::NoFrame { .. } => ErrorKind::Timeout,
            Openni2Error::BadFrame { .. } => ErrorKind::Protocol,
            Openni2Error::Invalid(_) => ErrorKind::InvalidArgument,
        }
    }
}

/// OpenNI2's status text in one line: its extended errors span lines with tabs
/// ("Unknown property: 3\n\n\tDevice.getProperty(3) failed").
pub(crate) fn one_line(s: &str) -> String {
    let s = s.strip_prefix("OpenNI2 error: ").unwrap_or(s);
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_read_as_sentences_with_their_kind() {
        let e = Openni2Error::NoSuchMode {
            sensor: "depth",
            wanted: "640x480 at 30 fps in 1mm".into(),
            keys: "devices.camera.width/height/fps/depth_unit",
            available: "320x240 at 30 fps in 1mm".into(),
        };
        assert_eq!(e.kind(), ErrorKind::Unsupported);
        assert_eq!(
            e.to_string(),
            "the depth sensor has no mode 640x480 at 30 fps in 1mm \
             (devices.camera.width/height/fps/depth_unit); it has: 320x240 at 30 fps in 1mm"
        );
        let t = Openni2Error::NoFrame {
            stream: "depth",
            waited: Duration::from_millis(250),
        };
        assert_eq!(t.kind(), ErrorKind::Timeout);
        assert_eq!(t.to_string(), "no depth frame arrived within 250ms");
    }

    #[test]
    fn openni_messages_become_one_line() {
        assert_eq!(
            one_line("OpenNI2 error: Unknown property: 3\n\n\tDevice.getProperty(3) failed\n"),
            "Unknown property: 3 Device.getProperty(3) failed"
        );
    }
}
