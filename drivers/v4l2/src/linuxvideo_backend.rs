//! [`LinuxVideoBackend`]: the seam of [`crate::device`] over the `linuxvideo` crate
//! (pure Rust ioctls, mmap streaming), with `poll(2)` (through `rustix`) bounding every
//! wait for a buffer.

use crate::device::{
    ControlInfo, FormatOffer, NodeInfo, RateOffer, SizeOffer, StreamFormat, StreamRequest,
    VideoBackend, VideoNode, VideoStream,
};
use crate::error::V4l2Error;
use crate::format::FourCc;
use linuxvideo::controls::{Cid, ControlFlags};
use linuxvideo::format::{FrameIntervals, FrameSizes, PixFormat, PixelFormat};
use linuxvideo::stream::ReadStream;
use linuxvideo::{BufType, CapabilityFlags, Device, Fract};
use rustix::event::{poll, PollFd, PollFlags, Timespec};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Opens real V4L2 nodes.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinuxVideoBackend;

impl LinuxVideoBackend {
    /// The backend.
    pub fn new() -> Self {
        Self
    }
}

impl VideoBackend for LinuxVideoBackend {
    fn open(&self, path: &Path) -> Result<Box<dyn VideoNode>, V4l2Error> {
        if !path.exists() {
            return Err(V4l2Error::NoSuchDevice {
                path: path.display().to_string(),
            });
        }
        let device = Device::open(path).map_err(|e| match e.raw_os_error() {
            // ENOTTY, EINVAL: the file does not answer VIDIOC_QUERYCAP.
            Some(25) | Some(22) => V4l2Error::NotACaptureNode {
                path: path.display().to_string(),
                reason: "it does not answer VIDIOC_QUERYCAP".into(),
            },
            _ => V4l2Error::io(path, "opening", &e),
        })?;
        let caps = device
            .capabilities()
            .map_err(|e| V4l2Error::io(path, "reading its capabilities", &e))?;
        let flags = caps.device_capabilities();
        for (flag, what) in [
            (
                CapabilityFlags::VIDEO_CAPTURE,
                "no single-plane video capture",
            ),
            (CapabilityFlags::STREAMING, "no streaming I/O"),
        ] {
            if !flags.contains(flag) {
                return Err(V4l2Error::NotACaptureNode {
                    path: path.display().to_string(),
                    reason: format!(
                        "{what}; `v4l2-ctl --all -d {}` shows what it is",
                        path.display()
                    ),
                });
            }
        }
        let info = NodeInfo {
            driver: caps.driver().to_owned(),
            card: caps.card().to_owned(),
            bus: caps.bus_info().to_owned(),
        };
        Ok(Box::new(LinuxVideoNode {
            path: path.to_owned(),
            device,
            info,
            cids: Vec::new(),
        }))
    }
}

struct LinuxVideoNode {
    path: PathBuf,
    device: Device,
    info: NodeInfo,
    /// The control ids of the last [`VideoNode::controls`], by index.
    cids: Vec<Cid>,
}

fn fourcc(p: PixelFormat) -> FourCc {
    FourCc(p.as_fourcc())
}

fn fps_of(f: &Fract) -> Option<f64> {
    (f.numerator() > 0).then(|| f64::from(f.denominator()) / f64::from(f.numerator()))
}

impl LinuxVideoNode {
    fn rates(&self, pf: PixelFormat, width: u32, height: u32) -> RateOffer {
        match self.device.frame_intervals(pf, width, height) {
            Ok(FrameIntervals::Discrete(list)) => {
                RateOffer::Discrete(list.iter().filter_map(|i| fps_of(i.fract())).collect())
            }
            Ok(FrameIntervals::Stepwise(s)) | Ok(FrameIntervals::Continuous(s)) => {
                match (fps_of(s.max()), fps_of(s.min())) {
                    (Some(min), Some(max)) => RateOffer::Range { min, max },
                    _ => RateOffer::Unknown,
                }
            }
            Err(_) => RateOffer::Unknown,
        }
    }
}

impl VideoNode for LinuxVideoNode {
    fn info(&self) -> NodeInfo {
        self.info.clone()
    }

    fn formats(&mut self) -> Result<Vec<FormatOffer>, V4l2Error> {
        let mut out = Vec::new();
        for desc in self.device.formats(BufType::VIDEO_CAPTURE) {
            let desc = desc.map_err(|e| V4l2Error::io(&self.path, "listing formats", &e))?;
            let pf = desc.pixel_format();
            let sizes = match self.device.frame_sizes(pf) {
                Ok(FrameSizes::Discrete(list)) => list
                    .iter()
                    .map(|s| SizeOffer::Discrete {
                        width: s.width(),
                        height: s.height(),
                        rates: self.rates(pf, s.width(), s.height()),
                    })
                    .collect(),
                Ok(FrameSizes::Stepwise(s)) | Ok(FrameSizes::Continuous(s)) => {
                    vec![SizeOffer::Stepwise {
                        min_width: s.min_width(),
                        max_width: s.max_width(),
                        step_width: s.step_width(),
                        min_height: s.min_height(),
                        max_height: s.max_height(),
                        step_height: s.step_height(),
                    }]
                }
                Err(_) => Vec::new(),
            };
            out.push(FormatOffer {
                fourcc: fourcc(pf),
                description: desc.description().to_owned(),
                sizes,
            });
        }
        Ok(out)
    }

    fn controls(&mut self) -> Result<Vec<ControlInfo>, V4l2Error> {
        let mut out = Vec::new();
        let mut cids = Vec::new();
        for c in self.device.controls() {
            let c = c.map_err(|e| V4l2Error::io(&self.path, "listing controls", &e))?;
            let locked = ControlFlags::DISABLED | ControlFlags::READ_ONLY | ControlFlags::INACTIVE;
            out.push(ControlInfo {
                name: c.name().to_owned(),
                min: c.minimum(),
                max: c.maximum(),
                step: c.step(),
                default: c.default_value(),
                read_only: c.flags().intersects(locked),
            });
            cids.push(c.id());
        }
        self.cids = cids;
        Ok(out)
    }

    fn set_control(&mut self, index: usize, value: i32) -> Result<(), V4l2Error> {
        let Some(&cid) = self.cids.get(index) else {
            return Err(V4l2Error::Io {
                path: self.path.display().to_string(),
                action: "setting a control".into(),
                reason: format!("no control number {index} (list the controls first)"),
                os_code: None,
            });
        };
        self.device
            .write_control_raw(cid, value)
            .map_err(|e| V4l2Error::io(&self.path, "setting a control", &e))
    }

    fn start(self: Box<Self>, req: &StreamRequest) -> Result<Box<dyn VideoStream>, V4l2Error> {
        let path = self.path;
        let pf = PixelFormat::from_fourcc(req.fourcc.0);
        let capture = self
            .device
            .video_capture(PixFormat::new(req.width, req.height, pf))
            .map_err(|e| V4l2Error::io(&path, "setting the format", &e))?;
        let fmt = capture.format();
        let fps = capture
            .set_frame_interval(Fract::new(1, req.fps.max(1)))
            .ok()
            .and_then(|f| fps_of(&f));
        let format = StreamFormat {
            fourcc: fourcc(fmt.pixel_format()),
            width: fmt.width(),
            height: fmt.height(),
            bytes_per_line: fmt.bytes_per_line(),
            fps,
        };
        let stream = capture
            .into_stream()
            .map_err(|e| V4l2Error::io(&path, "starting the stream", &e))?;
        Ok(Box::new(LinuxVideoStream {
            path,
            stream,
            format,
        }))
    }
}

struct LinuxVideoStream {
    path: PathBuf,
    stream: ReadStream,
    format: StreamFormat,
}

impl VideoStream for LinuxVideoStream {
    fn format(&self) -> StreamFormat {
        self.format
    }

    fn ready(&mut self) -> Result<bool, V4l2Error> {
        self.stream
            .will_block()
            .map(|b| !b)
            .map_err(|e| V4l2Error::io(&self.path, "querying the buffers", &e))
    }

    fn dequeue(&mut self, timeout: Duration) -> Result<crate::device::RawBuffer, V4l2Error> {
        let end = Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let ts = Timespec::try_from(left).unwrap_or(Timespec {
                tv_sec: 1,
                tv_nsec: 0,
            });
            let mut fds = [PollFd::new(&self.stream, PollFlags::IN)];
            match poll(&mut fds, Some(&ts)) {
                Ok(0) => {
                    return Err(V4l2Error::Timeout {
                        path: self.path.display().to_string(),
                        action: "waiting for a frame".into(),
                        waited: timeout,
                    })
                }
                Ok(_) => {
                    let ev = fds[0].revents();
                    if ev.intersects(PollFlags::ERR | PollFlags::HUP | PollFlags::NVAL) {
                        return Err(V4l2Error::Io {
                            path: self.path.display().to_string(),
                            action: "waiting for a frame".into(),
                            reason: "the device reported an error (unplugged?)".into(),
                            os_code: Some(19),
                        });
                    }
                    break;
                }
                Err(rustix::io::Errno::INTR) if Instant::now() < end => continue,
                Err(e) => {
                    return Err(V4l2Error::io(
                        &self.path,
                        "waiting for a frame",
                        &std::io::Error::from(e),
                    ))
                }
            }
        }
        self.stream
            .dequeue(|view| {
                Ok(crate::device::RawBuffer {
                    data: view.to_vec(),
                    corrupt: view.is_error(),
                })
            })
            .map_err(|e| V4l2Error::io(&self.path, "dequeuing a frame", &e))
    }
}
