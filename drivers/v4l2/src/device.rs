//! The seam between the driver and V4L2: a [`VideoBackend`] opens a node as a
//! [`VideoNode`] (what it offers, its controls), which starts a [`VideoStream`] (mmap
//! buffers, one dequeued at a time). The real one is `LinuxVideoBackend` (the
//! `linuxvideo` crate); [`crate::fake::FakeBackend`] stands in for a camera in tests.
//!
//! Every method blocks (ioctls); the driver calls them on its own thread only, never on
//! the async runtime.

use crate::error::V4l2Error;
use crate::format::FourCc;
use std::path::Path;
use std::time::Duration;

/// What a node says about itself (`VIDIOC_QUERYCAP`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct NodeInfo {
    /// Kernel driver, e.g. `uvcvideo`.
    pub driver: String,
    /// Device name, e.g. `Intel(R) RealSense(TM) Depth Ca`.
    pub card: String,
    /// Bus position, e.g. `usb-0000:00:14.0-2`.
    pub bus: String,
}

/// One frame size a format offers, with its frame rates.
#[derive(Debug, Clone, PartialEq)]
pub enum SizeOffer {
    /// A fixed size (`V4L2_FRMSIZE_TYPE_DISCRETE`).
    Discrete {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
        /// Frame rates it streams at (fps).
        rates: RateOffer,
    },
    /// Any size in a range, in steps (`STEPWISE` or `CONTINUOUS`, step 1).
    Stepwise {
        /// Smallest width, px.
        min_width: u32,
        /// Largest width, px.
        max_width: u32,
        /// Width step, px.
        step_width: u32,
        /// Smallest height, px.
        min_height: u32,
        /// Largest height, px.
        max_height: u32,
        /// Height step, px.
        step_height: u32,
    },
}

/// The frame rates of one size.
#[derive(Debug, Clone, PartialEq)]
pub enum RateOffer {
    /// Fixed rates, fps (intervals of `1/fps` s; fractional rates rounded).
    Discrete(Vec<f64>),
    /// Any rate from `min` to `max` fps.
    Range {
        /// Lowest rate, fps.
        min: f64,
        /// Highest rate, fps.
        max: f64,
    },
    /// The device lists none (it takes whatever `VIDIOC_S_PARM` gives).
    Unknown,
}

/// One pixel format a node offers (`VIDIOC_ENUM_FMT`) and its sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct FormatOffer {
    /// Pixel format.
    pub fourcc: FourCc,
    /// The driver's description, e.g. `16-bit Depth`.
    pub description: String,
    /// Its sizes (`VIDIOC_ENUM_FRAMESIZES`).
    pub sizes: Vec<SizeOffer>,
}

/// A control a node has (`VIDIOC_QUERYCTRL`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlInfo {
    /// The name the device gives it, e.g. `Exposure (Absolute)`.
    pub name: String,
    /// Lowest value.
    pub min: i32,
    /// Highest value.
    pub max: i32,
    /// Step between values (0 or 1: any).
    pub step: i32,
    /// Default value.
    pub default: i32,
    /// Read-only, disabled or inactive: it cannot be set.
    pub read_only: bool,
}

/// What a stream is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamRequest {
    /// Pixel format.
    pub fourcc: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

/// What the device took (`VIDIOC_S_FMT` and `VIDIOC_S_PARM` as answered).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamFormat {
    /// Pixel format.
    pub fourcc: FourCc,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Bytes from one row's start to the next (≥ width × bytes per pixel).
    pub bytes_per_line: u32,
    /// Frames per second the device set (`None` if it does not say).
    pub fps: Option<f64>,
}

/// One dequeued buffer, copied out of the mmap area.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawBuffer {
    /// The used bytes (`bytesused`).
    pub data: Vec<u8>,
    /// The driver flagged the buffer as corrupt (`V4L2_BUF_FLAG_ERROR`).
    pub corrupt: bool,
}

/// Opens V4L2 nodes.
pub trait VideoBackend: Send + Sync {
    /// Opens the node at `path` and checks it is a streaming video capture node.
    fn open(&self, path: &Path) -> Result<Box<dyn VideoNode>, V4l2Error>;
}

/// An open node, not streaming.
pub trait VideoNode: Send {
    /// What the node says about itself.
    fn info(&self) -> NodeInfo;
    /// The formats, sizes and rates it offers for video capture.
    fn formats(&mut self) -> Result<Vec<FormatOffer>, V4l2Error>;
    /// Its controls.
    fn controls(&mut self) -> Result<Vec<ControlInfo>, V4l2Error>;
    /// Sets the control at `index` of [`VideoNode::controls`] to `value`.
    fn set_control(&mut self, index: usize, value: i32) -> Result<(), V4l2Error>;
    /// Sets the format and rate, maps the buffers, queues them and starts streaming.
    fn start(self: Box<Self>, request: &StreamRequest) -> Result<Box<dyn VideoStream>, V4l2Error>;
}

/// A streaming node. Dropping it stops the stream and unmaps the buffers.
pub trait VideoStream: Send {
    /// The format the device took.
    fn format(&self) -> StreamFormat;
    /// Whether a filled buffer is waiting (a dequeue would not block).
    fn ready(&mut self) -> Result<bool, V4l2Error>;
    /// Waits at most `timeout` for a filled buffer, copies it and queues it again.
    fn dequeue(&mut self, timeout: Duration) -> Result<RawBuffer, V4l2Error>;
}
