//! The driver's own errors, and their shared [`ErrorKind`].

use crate::format::FourCc;
use std::time::Duration;
use vinescan_drivers::{DriverError, ErrorKind};

/// What went wrong talking to a V4L2 camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum V4l2Error {
    /// Nothing at the path.
    #[error(
        "no such device {path} (is the camera plugged in? `v4l2-ctl --list-devices` lists \
         the nodes there are)"
    )]
    NoSuchDevice {
        /// The node path.
        path: String,
    },
    /// The node is there but the operating system refused to open it.
    #[error(
        "{path}: permission denied (add the daemon's user to the `video` group, or a udev \
         rule giving it the node)"
    )]
    PermissionDenied {
        /// The node path.
        path: String,
    },
    /// The path is not a V4L2 node that can stream video captures.
    #[error("{path} is not a V4L2 video capture node that can stream ({reason})")]
    NotACaptureNode {
        /// The node path.
        path: String,
        /// What it lacks, in words.
        reason: String,
    },
    /// A call to the device failed.
    #[error("{path}: {action} failed: {reason}")]
    Io {
        /// The node path.
        path: String,
        /// What was being done (`listing formats`, `starting the stream`).
        action: String,
        /// The operating system's words.
        reason: String,
        /// The errno, if any.
        os_code: Option<i32>,
    },
    /// The node does not offer the wanted format, size or rate.
    #[error("{path} does not offer {wanted}; it offers {offered}")]
    FormatUnavailable {
        /// The node path.
        path: String,
        /// What was asked, in words.
        wanted: String,
        /// What the node offers, in words.
        offered: String,
    },
    /// The device took another format, size or rate than it was asked for.
    #[error("{path} was asked for {wanted} but set {got}")]
    FormatAdjusted {
        /// The node path.
        path: String,
        /// What was asked, in words.
        wanted: String,
        /// What it set, in words.
        got: String,
    },
    /// A configured control the device does not have.
    #[error("{path} has no control `{name}` (devices.camera.controls); it has: {available}")]
    UnknownControl {
        /// The node path.
        path: String,
        /// The configured name.
        name: String,
        /// The device's control names.
        available: String,
    },
    /// A configured control value outside the control's range or step.
    #[error(
        "{path}: control `{name}` ({control}) takes {min} to {max} in steps of {step}, not \
         {value} (devices.camera.controls.{name})"
    )]
    ControlOutOfRange {
        /// The node path.
        path: String,
        /// The configured name.
        name: String,
        /// The device's name of the control.
        control: String,
        /// The configured value.
        value: i64,
        /// Lowest value.
        min: i32,
        /// Highest value.
        max: i32,
        /// Step.
        step: i32,
    },
    /// A configured control that cannot be set now.
    #[error("{path}: control `{name}` ({control}) is read-only or inactive")]
    ControlReadOnly {
        /// The node path.
        path: String,
        /// The configured name.
        name: String,
        /// The device's name of the control.
        control: String,
    },
    /// No frame, or no answer, within the deadline.
    #[error("{path}: {action}: nothing within {waited:?}")]
    Timeout {
        /// The node path.
        path: String,
        /// What was being waited for.
        action: String,
        /// How long the driver waited.
        waited: Duration,
    },
    /// A buffer shorter than its format needs.
    #[error("the frame is {got} bytes, its format needs {needed}")]
    ShortBuffer {
        /// Bytes the layout needs.
        needed: usize,
        /// Bytes the buffer has.
        got: usize,
    },
    /// A stride that cannot hold one row.
    #[error(
        "the device's row stride ({bytes_per_line} bytes) is shorter than a row of \
         {width} pixels of {bytes_per_pixel} bytes"
    )]
    BadStride {
        /// Width, px.
        width: u32,
        /// Stride, bytes.
        bytes_per_line: u32,
        /// Bytes per pixel.
        bytes_per_pixel: u32,
    },
    /// A pixel format this driver cannot decode.
    #[error("the driver cannot decode pixel format {fourcc}")]
    UndecodableFormat {
        /// The format.
        fourcc: FourCc,
    },
    /// The driver flagged a buffer as corrupt several times in a row.
    #[error("{path}: the device flagged {count} frames in a row as corrupt")]
    CorruptFrames {
        /// The node path.
        path: String,
        /// How many.
        count: u32,
    },
    /// The camera is not open (call `open` first, or again after a failure).
    #[error("the camera is not open")]
    NotOpen,
    /// The V4L2 library failed inside (a panic on data it did not expect).
    #[error("{path}: the V4L2 library failed while {action}: {reason}")]
    Library {
        /// The node path.
        path: String,
        /// What was being done.
        action: String,
        /// Its message.
        reason: String,
    },
    /// The camera's thread ended (after a failure or a deadline it overran).
    #[error("the camera's thread has stopped; open the camera again")]
    WorkerGone,
}

/// errnos of a device that went away.
const GONE: [i32; 3] = [19 /* ENODEV */, 6 /* ENXIO */, 5 /* EIO */];

impl DriverError for V4l2Error {
    fn kind(&self) -> ErrorKind {
        match self {
            V4l2Error::NoSuchDevice { .. } => ErrorKind::Disconnected,
            V4l2Error::PermissionDenied { .. } => ErrorKind::Other,
            V4l2Error::NotACaptureNode { .. } => ErrorKind::Unsupported,
            V4l2Error::Io { os_code, .. } => match os_code {
                Some(c) if GONE.contains(c) => ErrorKind::Disconnected,
                Some(16) => ErrorKind::Busy, // EBUSY: another program streams
                _ => ErrorKind::Other,
            },
            V4l2Error::FormatUnavailable { .. }
            | V4l2Error::FormatAdjusted { .. }
            | V4l2Error::UnknownControl { .. }
            | V4l2Error::ControlOutOfRange { .. }
            | V4l2Error::ControlReadOnly { .. } => ErrorKind::InvalidArgument,
            V4l2Error::Timeout { .. } => ErrorKind::Timeout,
            V4l2Error::ShortBuffer { .. } | V4l2Error::BadStride { .. } => ErrorKind::Protocol,
            V4l2Error::UndecodableFormat { .. } => ErrorKind::Unsupported,
            V4l2Error::CorruptFrames { .. } => ErrorKind::DeviceFault,
            V4l2Error::NotOpen => ErrorKind::NotReady,
            V4l2Error::Library { .. } => ErrorKind::Protocol,
            V4l2Error::WorkerGone => ErrorKind::Disconnected,
        }
    }
}

impl V4l2Error {
    /// An I/O failure of `action` on `path`, in the operating system's words (an
    /// unplugged device becomes [`V4l2Error::NoSuchDevice`]).
    pub fn io(path: &std::path::Path, action: &str, e: &std::io::Error) -> Self {
        let path = path.display().to_string();
        match e.kind() {
            std::io::ErrorKind::NotFound => V4l2Error::NoSuchDevice { path },
            std::io::ErrorKind::PermissionDenied => V4l2Error::PermissionDenied { path },
            _ => V4l2Error::Io {
                path,
                action: action.into(),
                reason: os_words(e),
                os_code: e.raw_os_error(),
            },
        }
    }
}

/// The operating system's message without Rust's ` (os error N)` suffix.
fn os_words(e: &std::io::Error) -> String {
    let s = e.to_string();
    match s.find(" (os error") {
        Some(i) => s[..i].to_owned(),
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn os_errors_become_words_and_kinds() {
        let p = Path::new("/dev/video7");
        let e = V4l2Error::io(p, "opening", &std::io::Error::from_raw_os_error(2));
        assert_eq!(
            e,
            V4l2Error::NoSuchDevice {
                path: "/dev/video7".into()
            }
        );
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        let e = V4l2Error::io(p, "opening", &std::io::Error::from_raw_os_error(13));
        assert!(matches!(e, V4l2Error::PermissionDenied { .. }));
        let e = V4l2Error::io(
            p,
            "starting the stream",
            &std::io::Error::from_raw_os_error(16),
        );
        assert_eq!(e.kind(), ErrorKind::Busy);
        assert_eq!(
            e.to_string(),
            "/dev/video7: starting the stream failed: Device or resource busy"
        );
        let e = V4l2Error::io(p, "dequeuing", &std::io::Error::from_raw_os_error(19));
        assert_eq!(e.kind(), ErrorKind::Disconnected);
    }
}
