//! A fake V4L2 camera behind the [`crate::device`] seam, for tests without hardware: it
//! lists formats, sizes, rates and controls like a RealSense D415's depth and IR nodes,
//! and streams generated frames in real time at the negotiated rate into a queue of
//! [`FAKE_BUFFERS`] buffers (the oldest frame is overwritten when nobody dequeues).
//!
//! Where it differs from a device: frames are generated on demand when dequeued, not
//! by a sensor; `ready` and `dequeue` are computed from the stream's start time; no
//! ioctl runs. Fake-only hooks carry a `sim_` prefix.

use crate::device::{
    ControlInfo, FormatOffer, NodeInfo, RateOffer, RawBuffer, SizeOffer, StreamFormat,
    StreamRequest, VideoBackend, VideoNode, VideoStream,
};
use crate::error::V4l2Error;
use crate::format::FourCc;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Buffers a fake stream holds.
pub const FAKE_BUFFERS: u64 = 2;

/// One fake node.
#[derive(Debug, Clone, PartialEq)]
pub struct FakeNode {
    /// What it says about itself.
    pub info: NodeInfo,
    /// What it offers.
    pub offers: Vec<FormatOffer>,
    /// Its controls.
    pub controls: Vec<ControlInfo>,
    /// Bytes of padding after each row of a frame.
    pub row_padding: u32,
    /// Answer `VIDIOC_S_FMT` with this size instead of the asked one (a driver that
    /// adjusts).
    pub adjust_size: Option<(u32, u32)>,
}

impl FakeNode {
    /// A D415-like depth node: `Z16` at 1280×720 (6/15/30 fps), 848×480 and 640×480
    /// (6/15/30/60/90 fps), rows padded by 64 bytes; exposure, gain and laser power.
    pub fn d415_depth() -> Self {
        let rates = |r: &[f64]| RateOffer::Discrete(r.to_vec());
        let size = |width, height, r: &[f64]| SizeOffer::Discrete {
            width,
            height,
            rates: rates(r),
        };
        Self {
            info: NodeInfo {
                driver: "uvcvideo".into(),
                card: "Intel(R) RealSense(TM) Depth Ca".into(),
                bus: "usb-0000:00:14.0-2".into(),
            },
            offers: vec![FormatOffer {
                fourcc: FourCc::Z16,
                description: "16-bit Depth".into(),
                sizes: vec![
                    size(1280, 720, &[6.0, 15.0, 30.0]),
                    size(848, 480, &[6.0, 15.0, 30.0, 60.0, 90.0]),
                    size(640, 480, &[6.0, 15.0, 30.0, 60.0, 90.0]),
                    size(64, 48, &[30.0, 90.0]),
                ],
            }],
            controls: vec![
                ctl("Exposure Time, Absolute", 1, 200_000, 1, 33_000),
                ctl("Gain", 16, 248, 1, 16),
                ctl("Laser Power", 0, 360, 30, 150),
            ],
            row_padding: 64,
            adjust_size: None,
        }
    }

    /// A D415-like IR node: `GREY` (Y8) at the depth node's sizes.
    pub fn d415_ir() -> Self {
        let mut n = Self::d415_depth();
        n.info.card = "Intel(R) RealSense(TM) Depth Ca (IR)".into();
        n.offers[0].fourcc = FourCc::Y8;
        n.offers[0].description = "8-bit Greyscale".into();
        n.controls.clear();
        n.row_padding = 3;
        n
    }
}

fn ctl(name: &str, min: i32, max: i32, step: i32, default: i32) -> ControlInfo {
    ControlInfo {
        name: name.into(),
        min,
        max,
        step,
        default,
        read_only: false,
    }
}

#[derive(Debug, Default)]
struct State {
    nodes: BTreeMap<PathBuf, FakeNode>,
    controls_set: Vec<(PathBuf, String, i32)>,
    streaming: Vec<PathBuf>,
    stall: bool,
    corrupt_next: u32,
    panic_listing_formats: bool,
}

/// A set of fake nodes by path. Clones share their state.
#[derive(Debug, Clone, Default)]
pub struct FakeBackend {
    state: Arc<Mutex<State>>,
}

impl FakeBackend {
    /// No nodes.
    pub fn new() -> Self {
        Self::default()
    }

    /// A D415 with its depth node at `depth` and IR node at `ir`.
    pub fn d415(depth: &str, ir: &str) -> Self {
        let b = Self::new();
        b.sim_add(depth, FakeNode::d415_depth());
        b.sim_add(ir, FakeNode::d415_ir());
        b
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Adds (or replaces) the node at `path`.
    pub fn sim_add(&self, path: &str, node: FakeNode) {
        self.lock().nodes.insert(PathBuf::from(path), node);
    }

    /// Every control set so far: (node, control name, value).
    pub fn sim_controls_set(&self) -> Vec<(PathBuf, String, i32)> {
        self.lock().controls_set.clone()
    }

    /// The nodes streaming now.
    pub fn sim_streaming(&self) -> Vec<PathBuf> {
        self.lock().streaming.clone()
    }

    /// From now on (`true`) no frame arrives any more, as on a camera that stalled.
    pub fn sim_stall(&self, stall: bool) {
        self.lock().stall = stall;
    }

    /// The next `n` buffers handed out carry the driver's error flag (corrupt).
    pub fn sim_corrupt_next(&self, n: u32) {
        self.lock().corrupt_next = n;
    }

    /// Listing formats panics from now on, as the V4L2 library does on a device answer
    /// it does not expect.
    pub fn sim_panic_listing_formats(&self, panic: bool) {
        self.lock().panic_listing_formats = panic;
    }

    /// The depth count the fake writes at `(x, y)` of frame `seq` (0 where
    /// `(x + 2y) % 11 == 0`: no measurement).
    pub fn sim_depth_at(x: u32, y: u32, seq: u64) -> u16 {
        if (x + 2 * y) % 11 == 0 {
            0
        } else {
            (400 + (x + y) as u64 % 500 + seq % 7) as u16
        }
    }
}

impl VideoBackend for FakeBackend {
    fn open(&self, path: &Path) -> Result<Box<dyn VideoNode>, V4l2Error> {
        let node = self.lock().nodes.get(path).cloned();
        match node {
            Some(node) => Ok(Box::new(OpenFake {
                path: path.to_owned(),
                node,
                backend: self.clone(),
            })),
            None => Err(V4l2Error::NoSuchDevice {
                path: path.display().to_string(),
            }),
        }
    }
}

struct OpenFake {
    path: PathBuf,
    node: FakeNode,
    backend: FakeBackend,
}

impl VideoNode for OpenFake {
    fn info(&self) -> NodeInfo {
        self.node.info.clone()
    }

    fn formats(&mut self) -> Result<Vec<FormatOffer>, V4l2Error> {
        if self.backend.lock().panic_listing_formats {
            panic!("unknown frame size type 7");
        }
        Ok(self.node.offers.clone())
    }

    fn controls(&mut self) -> Result<Vec<ControlInfo>, V4l2Error> {
        Ok(self.node.controls.clone())
    }

    fn set_control(&mut self, index: usize, value: i32) -> Result<(), V4l2Error> {
        let name = self
            .node
            .controls
            .get(index)
            .map(|c| c.name.clone())
            .ok_or_else(|| V4l2Error::Io {
                path: self.path.display().to_string(),
                action: "setting a control".into(),
                reason: "Invalid argument".into(),
                os_code: Some(22),
            })?;
        self.backend
            .lock()
            .controls_set
            .push((self.path.clone(), name, value));
        Ok(())
    }

    fn start(self: Box<Self>, req: &StreamRequest) -> Result<Box<dyn VideoStream>, V4l2Error> {
        let (width, height) = self.node.adjust_size.unwrap_or((req.width, req.height));
        let bpp = req.fourcc.bytes_per_pixel().unwrap_or(2);
        let format = StreamFormat {
            fourcc: req.fourcc,
            width,
            height,
            bytes_per_line: width * bpp + self.node.row_padding,
            fps: Some(f64::from(req.fps)),
        };
        self.backend.lock().streaming.push(self.path.clone());
        Ok(Box::new(FakeStream {
            path: self.path,
            backend: self.backend,
            format,
            start: Instant::now(),
            period: Duration::from_secs(1) / req.fps.max(1),
            next: 0,
        }))
    }
}

struct FakeStream {
    path: PathBuf,
    backend: FakeBackend,
    format: StreamFormat,
    start: Instant,
    period: Duration,
    /// Sequence number of the next frame to hand out.
    next: u64,
}

impl FakeStream {
    /// Frames completed by now.
    fn completed(&self) -> u64 {
        let p = self.period.as_nanos().max(1);
        u64::try_from(self.start.elapsed().as_nanos() / p).unwrap_or(u64::MAX)
    }

    /// The oldest frame still in the queue (older ones were overwritten).
    fn oldest_queued(&self) -> u64 {
        self.next.max(self.completed().saturating_sub(FAKE_BUFFERS))
    }

    fn frame(&self, seq: u64) -> Vec<u8> {
        let f = &self.format;
        let mut b = Vec::with_capacity((f.bytes_per_line * f.height) as usize);
        for y in 0..f.height {
            let start = b.len();
            for x in 0..f.width {
                let d = FakeBackend::sim_depth_at(x, y, seq);
                match f.fourcc {
                    FourCc::Y8 | FourCc::Y8_ALT => b.push((d % 256) as u8),
                    _ => b.extend_from_slice(&d.to_le_bytes()),
                }
            }
            b.resize(start + f.bytes_per_line as usize, 0xEE);
        }
        b
    }
}

impl VideoStream for FakeStream {
    fn format(&self) -> StreamFormat {
        self.format
    }

    fn ready(&mut self) -> Result<bool, V4l2Error> {
        Ok(!self.backend.lock().stall && self.oldest_queued() < self.completed())
    }

    fn dequeue(&mut self, timeout: Duration) -> Result<RawBuffer, V4l2Error> {
        let seq = self.oldest_queued();
        let due = self
            .period
            .saturating_mul(u32::try_from(seq + 1).unwrap_or(u32::MAX));
        let wait = due.saturating_sub(self.start.elapsed());
        if wait > timeout || self.backend.lock().stall {
            std::thread::sleep(timeout);
            return Err(V4l2Error::Timeout {
                path: self.path.display().to_string(),
                action: "waiting for a frame".into(),
                waited: timeout,
            });
        }
        std::thread::sleep(wait);
        self.next = seq + 1;
        let corrupt = {
            let mut s = self.backend.lock();
            let c = s.corrupt_next > 0;
            s.corrupt_next = s.corrupt_next.saturating_sub(1);
            c
        };
        Ok(RawBuffer {
            data: self.frame(seq),
            corrupt,
        })
    }
}

impl Drop for FakeStream {
    fn drop(&mut self) {
        let mut s = self.backend.lock();
        if let Some(i) = s.streaming.iter().position(|p| *p == self.path) {
            s.streaming.remove(i);
        }
    }
}
