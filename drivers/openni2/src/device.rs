//! The thread that owns the OpenNI2 device: OpenNI2's handles are neither `Send` nor
//! async, so one OS thread opens the device, starts its streams and serves capture
//! requests until the request channel closes, then stops the streams and closes the
//! device. The async side ([`crate::Openni2Camera`]) bounds every request with a
//! deadline of its own.

use crate::config::{Openni2Config, KEY};
use crate::error::{one_line, Openni2Error};
use crate::modes::{self, PixelKind, SensorMode};
use crate::pixels;
use openni2::{Device, ImageRegistrationMode, PixelFormat, SensorType, Status, Stream, VideoMode};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use vinescan_drivers::Clock;
use vinescan_protocol::capture::{
    CameraCalibration, CameraMode, Distortion, Extrinsics, Intrinsics, StreamCalibration,
};
use vinescan_protocol::config::CameraConfig;
use vinescan_protocol::time::Timestamp;

/// What the device said when it opened.
#[derive(Debug, Clone)]
pub(crate) struct Opened {
    /// URI, vendor and name as OpenNI2 reports them.
    pub uri: String,
    pub model: String,
    pub serial: Option<String>,
    pub firmware: String,
    /// Every depth mode the device lists.
    pub modes: Vec<CameraMode>,
    /// The depth mode streaming.
    pub mode: CameraMode,
    pub calibration: CameraCalibration,
    pub depth_unit_mm: f64,
    /// The infrared mode streaming, if any.
    pub ir: Option<SensorMode>,
    /// What the driver had to assume (fields of view the device does not report…).
    pub notes: Vec<String>,
}

/// One capture as the thread hands it over.
#[derive(Debug)]
pub(crate) struct Captured {
    pub acquired_at: Timestamp,
    /// When OpenNI2 said the depth frame was ready.
    pub ready_at: Instant,
    pub depth: Vec<u16>,
    pub confidence: Vec<u8>,
    pub rgb: Option<Vec<u8>>,
    pub ir: Option<Vec<u16>>,
}

/// A request to the device thread.
pub(crate) enum Request {
    /// Capture one frame set; the reply is dropped unsent if the requester gave up.
    Capture(oneshot::Sender<Result<Captured, Openni2Error>>),
}

/// The running device thread.
pub(crate) struct DeviceThread {
    requests: mpsc::Sender<Request>,
    join: Option<std::thread::JoinHandle<()>>,
    /// Why the thread stopped, once it has.
    stopped: Arc<Mutex<Option<String>>>,
}

impl DeviceThread {
    /// Sends `r`, or says why the thread is gone.
    pub fn send(&self, r: Request) -> Result<(), Openni2Error> {
        self.requests.send(r).map_err(|_| self.gone())
    }

    /// The error for a thread that has stopped.
    pub fn gone(&self) -> Openni2Error {
        let reason = self
            .stopped
            .lock()
            .ok()
            .and_then(|s| s.clone())
            .unwrap_or_else(|| "it closed the device".to_owned());
        Openni2Error::ThreadStopped { reason }
    }

    /// Closes the request channel (the thread then stops the streams and closes the
    /// device) and hands back the thread to join.
    pub fn close(mut self) -> Option<std::thread::JoinHandle<()>> {
        self.join.take()
    }
}

/// Starts the thread; `opened` answers once the device is open and streaming.
pub(crate) fn spawn(
    common: &CameraConfig,
    cfg: &Openni2Config,
    clock: Arc<dyn Clock>,
) -> Result<
    (
        DeviceThread,
        oneshot::Receiver<Result<Opened, Openni2Error>>,
    ),
    Openni2Error,
> {
    let (requests, rx) = mpsc::channel();
    let (opened_tx, opened_rx) = oneshot::channel();
    let stopped = Arc::new(Mutex::new(None));
    let why = Arc::clone(&stopped);
    let (common, cfg) = (common.clone(), cfg.clone());
    let join = std::thread::Builder::new()
        .name("openni2".into())
        .spawn(move || {
            let run = std::panic::AssertUnwindSafe(|| serve(&common, &cfg, clock, opened_tx, rx));
            let reason = match std::panic::catch_unwind(run) {
                Ok(()) => "it closed the device".to_owned(),
                Err(p) => format!(
                    "the OpenNI2 wrapper failed on data it did not expect ({})",
                    vinescan_drivers::panic_message(p.as_ref())
                ),
            };
            if let Ok(mut s) = why.lock() {
                *s = Some(reason);
            }
        })
        .map_err(|e| Openni2Error::Call {
            action: "starting the device thread".into(),
            reason: e.to_string(),
        })?;
    Ok((
        DeviceThread {
            requests,
            join: Some(join),
            stopped,
        },
        opened_rx,
    ))
}

/// OpenNI2 is started once per process and never shut down: its drivers are shared
/// by every device opened in the process.
fn initialise() -> Result<(), Openni2Error> {
    static STARTED: OnceLock<Result<(), String>> = OnceLock::new();
    STARTED
        .get_or_init(|| openni2::init().map_err(|s| one_line(&s.to_string())))
        .clone()
        .map_err(|reason| Openni2Error::Library { reason })
}

/// The version of the OpenNI2 library, e.g. `2.2.0.33`.
pub(crate) fn library_version() -> String {
    let v = openni2::get_version();
    format!("{}.{}.{}.{}", v.major, v.minor, v.maintenance, v.build)
}

/// The URIs OpenNI2 enumerates (the `Dummy` device is never listed: open it by name).
pub(crate) fn list_uris() -> Result<Vec<String>, Openni2Error> {
    initialise()?;
    Ok(openni2::get_device_list()
        .into_iter()
        .map(|d| d.uri)
        .collect())
}

fn call(action: &str) -> impl Fn(Status) -> Openni2Error + '_ {
    move |s| Openni2Error::Call {
        action: action.to_owned(),
        reason: one_line(&s.to_string()),
    }
}

fn pixel_kind(p: PixelFormat) -> PixelKind {
    match p {
        PixelFormat::DEPTH_1_MM => PixelKind::Depth1Mm,
        PixelFormat::DEPTH_100_UM => PixelKind::Depth100Um,
        PixelFormat::SHIFT_9_2 | PixelFormat::SHIFT_9_3 => PixelKind::Shift,
        PixelFormat::RGB888 => PixelKind::Rgb888,
        PixelFormat::YUV422 | PixelFormat::YUYV => PixelKind::Yuv,
        PixelFormat::GRAY8 => PixelKind::Gray8,
        PixelFormat::GRAY16 => PixelKind::Gray16,
        PixelFormat::JPEG => PixelKind::Jpeg,
    }
}

fn sensor_mode(v: &VideoMode) -> Option<SensorMode> {
    Some(SensorMode {
        width: u32::try_from(v.resolution_x).ok()?,
        height: u32::try_from(v.resolution_y).ok()?,
        fps: u32::try_from(v.fps).ok()?,
        pixel: pixel_kind(v.pixel_format),
    })
}

fn video_mode(m: &SensorMode) -> Result<VideoMode, Openni2Error> {
    let pixel_format = match m.pixel {
        PixelKind::Depth1Mm => PixelFormat::DEPTH_1_MM,
        PixelKind::Depth100Um => PixelFormat::DEPTH_100_UM,
        PixelKind::Rgb888 => PixelFormat::RGB888,
        PixelKind::Gray8 => PixelFormat::GRAY8,
        PixelKind::Gray16 => PixelFormat::GRAY16,
        other => {
            return Err(Openni2Error::Invalid(format!(
                "the driver does not stream pixel format {other:?}"
            )))
        }
    };
    let int = |v: u32| i32::try_from(v).map_err(|_| Openni2Error::Invalid(format!("{v} px")));
    Ok(VideoMode {
        pixel_format,
        resolution_x: int(m.width)?,
        resolution_y: int(m.height)?,
        fps: int(m.fps)?,
    })
}

/// The sensor's modes, or `None` if the device has no such sensor.
fn sensor_modes(device: &Device, sensor: SensorType) -> Option<Vec<SensorMode>> {
    let info = device.get_sensor_info(sensor)?;
    Some(info.video_modes.iter().filter_map(sensor_mode).collect())
}

/// A stream of `sensor` at `mode`, mirrored or not (not started yet).
fn start_stream<'d>(
    device: &'d Device,
    sensor: SensorType,
    what: &'static str,
    mode: &SensorMode,
    mirror: bool,
) -> Result<Stream<'d>, Openni2Error> {
    let stream = device
        .create_stream(sensor)
        .map_err(call(&format!("creating the {what} stream")))?;
    // A device already in the mode is left alone: some (Dummy) cannot set one.
    let current = stream.get_video_mode().ok().as_ref().and_then(sensor_mode);
    if current != Some(*mode) {
        stream
            .set_video_mode(video_mode(mode)?)
            .map_err(call(&format!("setting the {what} mode to {mode}")))?;
    }
    match stream.set_mirroring(mirror) {
        Ok(()) => {}
        // A device that cannot mirror streams unmirrored: fine unless mirroring was asked.
        Err(_) if !mirror => {}
        Err(s) => {
            return Err(Openni2Error::Unsupported {
                what: "mirroring",
                key: "devices.camera.mirror",
                reason: one_line(&s.to_string()),
            })
        }
    }
    Ok(stream)
}

/// Fields of view of a stream, degrees: the device's, or the configured ones (and a
/// note saying so) when it reports none.
fn fov_deg(
    stream: &Stream<'_>,
    what: &str,
    common: &CameraConfig,
    notes: &mut Vec<String>,
) -> (f64, f64) {
    let h = stream
        .get_horizontal_fov()
        .ok()
        .map(|r| f64::from(r).to_degrees());
    let v = stream
        .get_vertical_fov()
        .ok()
        .map(|r| f64::from(r).to_degrees());
    match (h, v) {
        (Some(h), Some(v)) if (1.0..179.0).contains(&h) && (1.0..179.0).contains(&v) => (h, v),
        _ => {
            notes.push(format!(
                "the {what} stream reports no field of view: its intrinsics assume \
                 devices.camera.hfov_deg = {} and vfov_deg = {} (an ideal pinhole)",
                common.hfov_deg, common.vfov_deg
            ));
            (common.hfov_deg, common.vfov_deg)
        }
    }
}

/// One stream with its frame-ready notices.
struct Feed<'s> {
    what: &'static str,
    stream: &'s Stream<'s>,
    ready: mpsc::Receiver<Instant>,
}

impl Feed<'_> {
    /// Forgets every notice received so far: those frames were exposed before now.
    fn drain(&self) {
        while self.ready.try_recv().is_ok() {}
    }

    /// Waits for a frame that became ready at or after `earliest`, until `deadline`;
    /// returns when it became ready.
    fn wait(
        &self,
        earliest: Instant,
        deadline: Instant,
        limit: Duration,
    ) -> Result<Instant, Openni2Error> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.ready.recv_timeout(left) {
                Ok(at) if at >= earliest => return Ok(at),
                Ok(_) => {}
                Err(_) => {
                    return Err(Openni2Error::NoFrame {
                        stream: self.what,
                        waited: limit,
                    })
                }
            }
        }
    }
}

fn frame_size(what: &'static str, got: (u16, u16), mode: &SensorMode) -> Result<(), Openni2Error> {
    if (u32::from(got.0), u32::from(got.1)) != (mode.width, mode.height) {
        return Err(Openni2Error::BadFrame {
            stream: what,
            reason: format!(
                "{}x{}, the mode is {}x{}",
                got.0, got.1, mode.width, mode.height
            ),
        });
    }
    Ok(())
}

fn serve(
    common: &CameraConfig,
    cfg: &Openni2Config,
    clock: Arc<dyn Clock>,
    opened: oneshot::Sender<Result<Opened, Openni2Error>>,
    requests: mpsc::Receiver<Request>,
) {
    let mut opened = Some(opened);
    let result = open_device(cfg).and_then(|mut device| {
        if common.color {
            // Hardware frame sync where the device has it; not an error where not.
            let _ = device.enable_color_depth_sync(true);
        }
        run(&device, common, cfg, &clock, &mut opened, &requests)
    });
    if let (Err(e), Some(tx)) = (result, opened.take()) {
        let _ = tx.send(Err(e));
    }
}

fn open_device(cfg: &Openni2Config) -> Result<Device, Openni2Error> {
    initialise()?;
    match &cfg.uri {
        Some(u) => Device::open_uri(u),
        None => Device::open_default(),
    }
    .map_err(|s| Openni2Error::NotFound {
        device: cfg.device_name(),
        reason: one_line(&s.to_string()),
        listed: match list_uris() {
            Ok(l) if !l.is_empty() => l.join(", "),
            _ => "none".to_owned(),
        },
    })
}

/// Frame-ready notices of a stream: OpenNI2 calls the listener from its own thread;
/// it only sends the instant (a panic there would abort the process).
fn listen<'s>(
    s: &'s Stream<'_>,
    what: &'static str,
) -> Result<(openni2::StreamListener<'s>, Feed<'s>), Openni2Error> {
    let (tx, ready) = mpsc::channel::<Instant>();
    let l = s
        .listener(move |_: &Stream<'_>| {
            let _ = tx.send(Instant::now());
        })
        .map_err(call(&format!("listening to the {what} stream")))?;
    s.start()
        .map_err(call(&format!("starting the {what} stream")))?;
    Ok((
        l,
        Feed {
            what,
            stream: s,
            ready,
        },
    ))
}

/// The colour mode the config asks for, if colour is on.
fn color_mode(
    device: &Device,
    common: &CameraConfig,
    cfg: &Openni2Config,
) -> Result<Option<SensorMode>, Openni2Error> {
    if !common.color {
        return Ok(None);
    }
    let have = sensor_modes(device, SensorType::COLOR).ok_or(Openni2Error::NoSensor {
        sensor: "colour",
        hint: "set devices.camera.color = false",
    })?;
    let want = SensorMode {
        width: cfg.color_width.unwrap_or(common.width),
        height: cfg.color_height.unwrap_or(common.height),
        fps: cfg.fps,
        pixel: PixelKind::Rgb888,
    };
    modes::choose(
        "colour",
        "devices.camera.color_width/color_height/fps",
        &have,
        want,
    )
    .map(Some)
}

/// The infrared mode (the depth mode's size and rate), if IR is on.
fn ir_mode(
    device: &Device,
    cfg: &Openni2Config,
    depth: &SensorMode,
) -> Result<Option<SensorMode>, Openni2Error> {
    if !cfg.ir {
        return Ok(None);
    }
    let have = sensor_modes(device, SensorType::IR).ok_or(Openni2Error::NoSensor {
        sensor: "infrared",
        hint: "set devices.camera.ir = false",
    })?;
    modes::choose_ir(&have, depth.width, depth.height, depth.fps).map(Some)
}

fn set_registration(device: &Device, on: bool) -> Result<(), Openni2Error> {
    let supported =
        device.is_image_registration_mode_supported(ImageRegistrationMode::DEPTH_TO_COLOR);
    if on && !supported {
        return Err(Openni2Error::Unsupported {
            what: "depth-to-colour registration",
            key: "devices.camera.registration",
            reason: "OpenNI2 says the device has no such mode".into(),
        });
    }
    if supported {
        device
            .set_image_registration(on)
            .map_err(call("switching depth-to-colour registration"))?;
    }
    Ok(())
}

/// Opens the streams, answers `opened`, then serves requests until the channel closes.
fn run(
    device: &Device,
    common: &CameraConfig,
    cfg: &Openni2Config,
    clock: &Arc<dyn Clock>,
    opened: &mut Option<oneshot::Sender<Result<Opened, Openni2Error>>>,
    requests: &mpsc::Receiver<Request>,
) -> Result<(), Openni2Error> {
    let depth_modes = sensor_modes(device, SensorType::DEPTH).ok_or(Openni2Error::NoSensor {
        sensor: "depth",
        hint: "vinescan needs a depth camera",
    })?;
    let want = SensorMode {
        width: common.width,
        height: common.height,
        fps: cfg.fps,
        pixel: modes::depth_pixel(cfg.depth_unit),
    };
    let depth_mode = modes::choose(
        "depth",
        "devices.camera.width/height/fps/depth_unit",
        &depth_modes,
        want,
    )?;
    let color_mode = color_mode(device, common, cfg)?;
    let ir_mode = ir_mode(device, cfg, &depth_mode)?;
    set_registration(device, cfg.registration)?;
    let depth = start_stream(device, SensorType::DEPTH, "depth", &depth_mode, cfg.mirror)?;
    let color = match &color_mode {
        Some(m) => Some(start_stream(
            device,
            SensorType::COLOR,
            "colour",
            m,
            cfg.mirror,
        )?),
        None => None,
    };
    let ir = match &ir_mode {
        Some(m) => Some(start_stream(
            device,
            SensorType::IR,
            "infrared",
            m,
            cfg.mirror,
        )?),
        None => None,
    };
    let mut notes = Vec::new();
    let calibration = calibrate(
        common,
        cfg,
        &depth,
        &depth_mode,
        color.as_ref().zip(color_mode.as_ref()),
        &mut notes,
    );
    let Some(mode) = depth_mode.camera_mode() else {
        return Err(Openni2Error::Invalid(format!(
            "{KEY}: the chosen depth mode {depth_mode} is not a depth mode"
        )));
    };
    let (_depth_l, depth_feed) = listen(&depth, "depth")?;
    let color_feed = match &color {
        Some(s) => Some(listen(s, "colour")?),
        None => None,
    };
    let ir_feed = match &ir {
        Some(s) => Some(listen(s, "infrared")?),
        None => None,
    };
    let o = Opened {
        uri: device
            .info()
            .ok()
            .map(|i| i.uri)
            .or_else(|| cfg.uri.clone())
            .unwrap_or_default(),
        model: model(device),
        serial: device
            .get_serial_number()
            .ok()
            .map(|s| s.trim().to_owned())
            .filter(|s| !s.is_empty()),
        firmware: match device.get_firmware_version() {
            Ok(f) if !f.trim().is_empty() => {
                format!("firmware {}, OpenNI2 {}", f.trim(), library_version())
            }
            _ => format!("OpenNI2 {}", library_version()),
        },
        modes: depth_modes
            .iter()
            .filter_map(SensorMode::camera_mode)
            .collect(),
        mode,
        calibration,
        depth_unit_mm: cfg.depth_unit.mm(),
        ir: ir_mode,
        notes,
    };
    let answered = opened.take().is_some_and(|tx| tx.send(Ok(o)).is_ok());
    if !answered {
        // Whoever opened gave up (its deadline passed): close again.
        return Ok(());
    }
    let period = Duration::try_from_secs_f64(1.0 / f64::from(depth_mode.fps.max(1)))
        .unwrap_or(Duration::from_millis(33));
    let limit = cfg.frame_timeout();
    let color = color_feed.as_ref().zip(color_mode.as_ref());
    let ir = ir_feed.as_ref().zip(ir_mode.as_ref());
    while let Ok(Request::Capture(reply)) = requests.recv() {
        if reply.is_closed() {
            continue;
        }
        let r = capture_once(
            clock,
            &depth_feed,
            &depth_mode,
            color.map(|((_, f), m)| (f, m)),
            ir.map(|((_, f), m)| (f, m)),
            period,
            limit,
        );
        let _ = reply.send(r);
    }
    Ok(())
}

fn model(device: &Device) -> String {
    device
        .info()
        .ok()
        .map(|i| {
            format!("{} {}", i.vendor.trim(), i.name.trim())
                .trim()
                .to_owned()
        })
        .filter(|m| !m.is_empty())
        .unwrap_or_else(|| "OpenNI2 device".to_owned())
}

/// Pinhole intrinsics from the streams' fields of view; with registration the depth
/// image is in the colour camera's view.
fn calibrate(
    common: &CameraConfig,
    cfg: &Openni2Config,
    depth: &Stream<'_>,
    depth_mode: &SensorMode,
    color: Option<(&Stream<'_>, &SensorMode)>,
    notes: &mut Vec<String>,
) -> CameraCalibration {
    let (dh, dv) = fov_deg(depth, "depth", common, notes);
    let color_cal = color.map(|(s, m)| {
        let (h, v) = fov_deg(s, "colour", common, notes);
        (m.width, m.height, h, v)
    });
    let (dh, dv) = match (cfg.registration, color_cal) {
        (true, Some((_, _, h, v))) => (h, v),
        _ => (dh, dv),
    };
    notes.push(
        "OpenNI2 reports no lens distortion: every stream is written as an ideal pinhole"
            .to_owned(),
    );
    let stream_cal = |w, h, hf, vf| StreamCalibration {
        intrinsics: Intrinsics::from_fov(w, h, hf, vf),
        distortion: Distortion::None,
    };
    CameraCalibration {
        depth: stream_cal(depth_mode.width, depth_mode.height, dh, dv),
        color: color_cal.map(|(w, h, hf, vf)| stream_cal(w, h, hf, vf)),
        depth_to_color: if cfg.registration {
            Extrinsics::IDENTITY
        } else {
            Extrinsics {
                rotation: Extrinsics::IDENTITY.rotation,
                translation_mm: cfg.depth_to_color_mm,
            }
        },
    }
}

/// One capture: every frame buffered before the call is dropped, and each stream's
/// first frame that became ready at least one frame period after the call began is
/// taken (a frame ready sooner was partly exposed before the call; module docs of
/// [`crate::assumptions`]).
fn capture_once(
    clock: &Arc<dyn Clock>,
    depth: &Feed<'_>,
    depth_mode: &SensorMode,
    color: Option<(&Feed<'_>, &SensorMode)>,
    ir: Option<(&Feed<'_>, &SensorMode)>,
    period: Duration,
    limit: Duration,
) -> Result<Captured, Openni2Error> {
    let called = Instant::now();
    let earliest = called + period;
    depth.drain();
    if let Some((f, _)) = color {
        f.drain();
    }
    if let Some((f, _)) = ir {
        f.drain();
    }
    let deadline = earliest + limit;
    let ready_at = depth.wait(earliest, deadline, limit)?;
    let acquired_at = clock.now();
    let frame = depth
        .stream
        .read_frame::<u16>()
        .map_err(call("reading a depth frame"))?;
    frame_size("depth", frame.dimensions(), depth_mode)?;
    let (depth_px, confidence) =
        pixels::depth(frame.pixels(), depth_mode.width, depth_mode.height)?;
    drop(frame);
    let rgb = match color {
        Some((f, m)) => {
            f.wait(earliest, deadline, limit)?;
            let frame = f
                .stream
                .read_frame::<openni2::OniRGB888Pixel>()
                .map_err(call("reading a colour frame"))?;
            frame_size("colour", frame.dimensions(), m)?;
            let px = frame.pixels().iter().map(|p| [p.r, p.g, p.b]);
            Some(pixels::rgb(px, m.width, m.height)?)
        }
        None => None,
    };
    let ir = match ir {
        Some((f, m)) => {
            f.wait(earliest, deadline, limit)?;
            let values = if m.pixel == PixelKind::Gray16 {
                let frame = f
                    .stream
                    .read_frame::<u16>()
                    .map_err(call("reading an infrared frame"))?;
                frame_size("infrared", frame.dimensions(), m)?;
                pixels::ir16(frame.pixels(), m.width, m.height)?
            } else {
                let frame = f
                    .stream
                    .read_frame::<u8>()
                    .map_err(call("reading an infrared frame"))?;
                frame_size("infrared", frame.dimensions(), m)?;
                pixels::ir8(frame.pixels(), m.width, m.height)?
            };
            Some(values)
        }
        None => None,
    };
    Ok(Captured {
        acquired_at,
        ready_at,
        depth: depth_px,
        confidence,
        rgb,
        ir,
    })
}
