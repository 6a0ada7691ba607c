//! The camera's own thread: it owns the streams, so that every blocking ioctl runs off
//! the async runtime. The async side sends it jobs and waits for each reply under a
//! deadline; a thread stuck in the kernel past that deadline is abandoned (it ends when
//! its call returns and it finds its job queue closed).

use crate::config::{CameraGeometry, V4l2Config};
use crate::controls;
use crate::decode::{self, Layout};
use crate::device::{NodeInfo, RateOffer, SizeOffer, StreamRequest, VideoBackend, VideoStream};
use crate::error::V4l2Error;
use crate::format::{self, FourCc};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use vinescan_drivers::Clock;
use vinescan_protocol::capture::{CameraMode, DepthFormat, IrImage};
use vinescan_protocol::time::Timestamp;

/// Most buffers a flush discards before it gives up (more than any queue holds).
const FLUSH_MAX: usize = 64;
/// Most frames one capture looks at before it gives up (stale or corrupt ones).
pub const FRAMES_MAX: u32 = 4;
/// IR candidates, in order of preference.
pub const IR_FORMATS: [FourCc; 3] = [FourCc::Y16, FourCc::Y8, FourCc::Y8_ALT];

/// What opening found.
#[derive(Debug, Clone, PartialEq)]
pub struct Opened {
    /// The depth node's identity.
    pub info: NodeInfo,
    /// The modes the depth node offers in the configured format.
    pub modes: Vec<CameraMode>,
    /// The mode it streams.
    pub mode: CameraMode,
    /// The IR node's format, if one is configured.
    pub ir_format: Option<FourCc>,
}

/// One capture as the thread hands it over.
#[derive(Debug, Clone, PartialEq)]
pub struct Captured {
    /// When the frame was exposed, on the rig clock.
    pub acquired_at: Timestamp,
    /// Depth counts, row-major.
    pub depth: Vec<u16>,
    /// The IR image taken with it, if an IR node is configured.
    pub ir: Option<IrImage>,
}

enum Job {
    Capture {
        called: Timestamp,
        reply: oneshot::Sender<Result<Captured, V4l2Error>>,
    },
}

/// The async side's handle on the thread. Dropping it lets the thread end.
pub struct Worker {
    jobs: mpsc::Sender<Job>,
}

/// Starts the thread, which opens the nodes; the receiver gets the outcome.
pub fn spawn(
    backend: Arc<dyn VideoBackend>,
    cfg: V4l2Config,
    geometry: CameraGeometry,
    clock: Arc<dyn Clock>,
) -> Result<(Worker, oneshot::Receiver<Result<Opened, V4l2Error>>), V4l2Error> {
    let (jobs_tx, jobs_rx) = mpsc::channel::<Job>();
    let (open_tx, open_rx) = oneshot::channel();
    let path = cfg.path.clone();
    let shown = cfg.path.display().to_string();
    std::thread::Builder::new()
        .name("v4l2-camera".into())
        .spawn(move || {
            let opened = guarded(&path, "opening", || {
                Streams::open(&*backend, &cfg, &geometry)
            });
            let mut streams = match opened {
                Ok((streams, opened)) => {
                    if open_tx.send(Ok(opened)).is_err() {
                        return; // the caller gave up: close the nodes
                    }
                    streams
                }
                Err(e) => {
                    let _ = open_tx.send(Err(e));
                    return;
                }
            };
            while let Ok(job) = jobs_rx.recv() {
                match job {
                    Job::Capture { called, reply } => {
                        let r = guarded(&path, "capturing", || streams.capture(called, &*clock));
                        let failed = r.is_err();
                        let _ = reply.send(r);
                        if failed {
                            // A failed stream is not trusted again: the camera reopens.
                            return;
                        }
                    }
                }
            }
        })
        .map_err(|e| V4l2Error::Io {
            path: shown,
            action: "starting the camera's thread".into(),
            reason: e.to_string(),
            os_code: e.raw_os_error(),
        })?;
    Ok((Worker { jobs: jobs_tx }, open_rx))
}

impl Worker {
    /// Asks for a capture; the receiver gets it. `Err` if the thread has ended.
    pub fn capture(
        &self,
        called: Timestamp,
    ) -> Result<oneshot::Receiver<Result<Captured, V4l2Error>>, V4l2Error> {
        let (reply, rx) = oneshot::channel();
        self.jobs
            .send(Job::Capture { called, reply })
            .map_err(|_| V4l2Error::WorkerGone)?;
        Ok(rx)
    }
}

/// Runs `f`, turning a panic inside the V4L2 library (it asserts on some device
/// answers) into an error.
fn guarded<T>(
    path: &Path,
    action: &str,
    f: impl FnOnce() -> Result<T, V4l2Error>,
) -> Result<T, V4l2Error> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => Err(V4l2Error::Library {
            path: path.display().to_string(),
            action: action.into(),
            reason: vinescan_drivers::panic_message(p.as_ref()),
        }),
    }
}

struct Node {
    path: PathBuf,
    stream: Box<dyn VideoStream>,
    layout: Layout,
    fourcc: FourCc,
    period: Duration,
}

struct Streams {
    depth: Node,
    ir: Option<Node>,
    frame_timeout: Duration,
}

fn modes_of(
    offers: &[crate::device::FormatOffer],
    want: &StreamRequest,
    fmt: DepthFormat,
) -> Vec<CameraMode> {
    let mut modes = Vec::new();
    for o in offers.iter().filter(|o| o.fourcc == want.fourcc) {
        for s in &o.sizes {
            if let SizeOffer::Discrete {
                width,
                height,
                rates: RateOffer::Discrete(rates),
            } = s
            {
                for r in rates {
                    let fps = r.round();
                    if fps >= 1.0 && fps <= f64::from(u32::MAX) {
                        modes.push(CameraMode {
                            width: *width,
                            height: *height,
                            fps: fps as u32,
                            format: fmt,
                        });
                    }
                }
            }
        }
    }
    let current = CameraMode {
        width: want.width,
        height: want.height,
        fps: want.fps,
        format: fmt,
    };
    if !modes.contains(&current) {
        modes.push(current);
    }
    modes.dedup();
    modes
}

fn period_of(fps: Option<f64>, asked: u32) -> Duration {
    let f = fps.filter(|f| *f > 0.0).unwrap_or(f64::from(asked.max(1)));
    Duration::try_from_secs_f64(1.0 / f).unwrap_or(Duration::from_millis(33))
}

fn start(
    backend: &dyn VideoBackend,
    path: &Path,
    req: &StreamRequest,
    controls_wanted: Option<&std::collections::BTreeMap<String, i64>>,
    candidates: Option<&[FourCc]>,
) -> Result<
    (
        Node,
        NodeInfo,
        Vec<crate::device::FormatOffer>,
        StreamRequest,
    ),
    V4l2Error,
> {
    let mut node = backend.open(path)?;
    let info = node.info();
    let offers = node.formats()?;
    let req = match candidates {
        Some(c) => StreamRequest {
            fourcc: format::first_offered(path, &offers, c, req)?,
            ..*req
        },
        None => {
            format::check_offered(path, &offers, req)?;
            *req
        }
    };
    if let Some(wanted) = controls_wanted.filter(|w| !w.is_empty()) {
        let device = node.controls()?;
        for (i, v) in controls::resolve(path, wanted, &device)? {
            node.set_control(i, v)?;
        }
    }
    let stream = node.start(&req)?;
    let got = stream.format();
    format::check_taken(path, &req, &got)?;
    let bpp = req.fourcc.bytes_per_pixel().unwrap_or(2);
    let layout = Layout {
        width: got.width,
        height: got.height,
        // A driver that leaves the stride 0 packs its rows.
        bytes_per_line: if got.bytes_per_line == 0 {
            got.width.saturating_mul(bpp)
        } else {
            got.bytes_per_line
        },
    };
    Ok((
        Node {
            path: path.to_owned(),
            stream,
            layout,
            fourcc: req.fourcc,
            period: period_of(got.fps, req.fps),
        },
        info,
        offers,
        req,
    ))
}

impl Streams {
    fn open(
        backend: &dyn VideoBackend,
        cfg: &V4l2Config,
        g: &CameraGeometry,
    ) -> Result<(Streams, Opened), V4l2Error> {
        let fourcc = FourCc::from_name(&cfg.format).unwrap_or(FourCc::Z16);
        let req = StreamRequest {
            fourcc,
            width: g.width,
            height: g.height,
            fps: cfg.fps,
        };
        let (depth, info, offers, req) =
            start(backend, &cfg.path, &req, Some(&cfg.controls), None)?;
        let ir = match &cfg.ir_path {
            Some(p) => Some(start(backend, p, &req, None, Some(&IR_FORMATS))?.0),
            None => None,
        };
        let fmt = cfg.depth_format();
        let modes = modes_of(&offers, &req, fmt);
        let opened = Opened {
            info,
            modes,
            mode: CameraMode {
                width: req.width,
                height: req.height,
                fps: req.fps,
                format: fmt,
            },
            ir_format: ir.as_ref().map(|n| n.fourcc),
        };
        Ok((
            Streams {
                depth,
                ir,
                frame_timeout: cfg.frame_timeout(),
            },
            opened,
        ))
    }

    fn capture(&mut self, called: Timestamp, clock: &dyn Clock) -> Result<Captured, V4l2Error> {
        let started = Instant::now();
        flush(&mut self.depth)?;
        if let Some(ir) = &mut self.ir {
            flush(ir)?;
        }
        let (buf, at) = next_fresh(&mut self.depth, started, self.frame_timeout, clock)?;
        let depth = decode::decode_depth(&buf, &self.depth.layout)?;
        let ir = match &mut self.ir {
            Some(n) => {
                let (b, _) = next_fresh(n, started, self.frame_timeout, clock)?;
                Some(decode::decode_ir(&b, n.fourcc, &n.layout)?)
            }
            None => None,
        };
        // Exposed about one frame period before its buffer was handed over; never
        // before the call (the frame began after it, see `next_fresh`).
        let exposed = Timestamp(at.0.saturating_sub(duration_ns(self.depth.period)));
        Ok(Captured {
            acquired_at: exposed.max(called),
            depth,
            ir,
        })
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Discards every buffer filled before now (taken while the gantry moved).
fn flush(n: &mut Node) -> Result<(), V4l2Error> {
    for _ in 0..FLUSH_MAX {
        if !n.stream.ready()? {
            return Ok(());
        }
        n.stream.dequeue(Duration::ZERO)?;
    }
    Ok(())
}

/// The first frame that began after `started`: one handed over less than a frame
/// period after it was being exposed when the capture began, and is dropped. Corrupt
/// buffers are dropped too. Returns the bytes and the rig time of the hand-over.
fn next_fresh(
    n: &mut Node,
    started: Instant,
    timeout: Duration,
    clock: &dyn Clock,
) -> Result<(Vec<u8>, Timestamp), V4l2Error> {
    let mut corrupt = 0;
    for _ in 0..FRAMES_MAX {
        let b = n.stream.dequeue(timeout)?;
        let at = clock.now();
        if started.elapsed() < n.period {
            continue;
        }
        if b.corrupt {
            corrupt += 1;
            continue;
        }
        return Ok((b.data, at));
    }
    Err(if corrupt > 0 {
        V4l2Error::CorruptFrames {
            path: n.path.display().to_string(),
            count: corrupt,
        }
    } else {
        V4l2Error::Timeout {
            path: n.path.display().to_string(),
            action: "waiting for a frame exposed after the call".into(),
            waited: started.elapsed(),
        }
    })
}
