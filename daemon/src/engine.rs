//! The scan engine: walks the plan, drives the devices, and emits every capture to the
//! recorder (which never drops) and the live publisher (which may).
//!
//! One policy for every device fault ([`crate::fault_policy`]): the scan suspends with
//! the gantry held, the fault is recorded and published as an event and in the status,
//! and the engine waits for an operator's `resume` (which re-opens a disconnected device,
//! re-homes a gantry that lost its position, and retries the failed step, so no point is
//! ever skipped) or `abort`. Unattended runs may choose [`FaultPolicy::Abort`] instead.
//!
//! Every device call has a deadline, and every wait hears operator requests as they
//! come: each request is answered for the state the scan is in when it arrives (a
//! `resume` while running is refused, not kept for later). `abort` comes on a channel
//! of its own that is never full, so it never waits behind other requests.

use crate::devices::{within, Devices, Role};
use crate::fault_policy::{self, Response};
use crate::quality_gate::{self, QualityGates, QualityTracker};
use crate::recorder::RecorderError;
use crate::sinks::{Capture, Sinks};
use std::future::Future;
use std::pin::Pin;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};
use vinescan_drivers::{AcquisitionSetup, DeviceError, ErrorKind};
use vinescan_protocol::capture::{DepthFrame, EnvReading};
use vinescan_protocol::config::AcquisitionConfig;
use vinescan_protocol::convert::{self, CaptureContext};
use vinescan_protocol::plan::{ScanPlan, ScanPoint};
use vinescan_protocol::proto::foxglove::LogLevel;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};
use vinescan_protocol::time::Timestamp;

use vinescan_protocol::waveform::Waveform;

/// An operator's request to a running scan (abort has a channel of its own).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Pause after the current step; the gantry is held.
    Pause,
    /// Resume a paused scan, or retry the failed step of a suspended one.
    Resume,
}

/// A request with the channel its answer goes back on: `Ok` with what happened, or
/// `Err` with why it does not apply in the scan's state.
#[derive(Debug)]
pub struct Request {
    /// The command.
    pub command: Command,
    /// Where the answer goes.
    pub reply: oneshot::Sender<Result<String, String>>,
}

/// The engine's side of the control channels.
pub struct Controls {
    /// Pause and resume requests.
    pub requests: mpsc::Receiver<Request>,
    /// Set once (to the reason) when the scan must end.
    pub abort: watch::Receiver<Option<String>>,
}

/// What the engine does on a device fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaultPolicy {
    /// Suspend with the gantry held and wait for resume or abort (default).
    #[default]
    Suspend,
    /// End the scan at once (unattended runs).
    Abort,
}

/// Everything the engine needs to know about one scan.
#[derive(Debug, Clone)]
pub struct ScanJob {
    /// Scan id.
    pub scan_id: String,
    /// The validated plan.
    pub plan: ScanPlan,
    /// DAQ setup and chirp.
    pub acquisition: AcquisitionConfig,
    /// Feed rate between points, mm/min.
    pub feed_rate_mm_min: f64,
    /// Home before the first move.
    pub home_before_scan: bool,
    /// Fault policy.
    pub fault_policy: FaultPolicy,
    /// Depth camera position in the rig frame, mm (for the static transforms).
    pub camera_mount_mm: [f64; 3],
    /// The recordings' quality gates, if they run.
    pub quality: Option<QualityGates>,
    /// Where a resumed scan starts: the points earlier parts completed, skipped.
    pub resume: Option<ResumeFrom>,
    /// Automatic retries of an idempotent step (`faults.retries`; [`fault_policy`]).
    pub retries: u32,
}

/// What a resumed scan (`vinescan scan --resume`) takes over from its earlier parts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResumeFrom {
    /// This part's number (2 for the first resume).
    pub part: u32,
    /// `(phase_index, point_index)` of every point complete in an earlier part: never
    /// visited again.
    pub skip: std::collections::BTreeSet<(u32, u32)>,
    /// Recordings of those points (for the status's totals).
    pub recordings_before: u64,
}

impl ScanJob {
    fn skips(&self, phase_index: usize, point_index: u32) -> bool {
        self.resume
            .as_ref()
            .is_some_and(|r| r.skip.contains(&(phase_index as u32, point_index)))
    }

    fn points_before(&self) -> u64 {
        self.resume.as_ref().map_or(0, |r| r.skip.len() as u64)
    }

    fn recordings_before(&self) -> u64 {
        self.resume.as_ref().map_or(0, |r| r.recordings_before)
    }
}

/// How a scan ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanReport {
    /// Final state: finished, aborted or failed.
    pub state: ScanState,
    /// Points completed in this file (every recording and frame of the point recorded);
    /// a resumed part does not count the points of earlier parts.
    pub points_done: u64,
    /// Acoustic recordings recorded.
    pub recordings: u64,
    /// Depth frames recorded.
    pub depth_frames: u64,
    /// Live messages dropped during the scan.
    pub live_dropped: u64,
    /// Points with a recorded acquisition that failed a quality gate.
    pub points_flagged: u64,
    /// Acquisitions discarded for failing a gate and taken again.
    pub recordings_recaptured: u64,
    /// Wall time of the scan.
    pub wall: Duration,
    /// Where and why it stopped, for people.
    pub message: String,
}

enum Stop {
    Aborted(String),
    Fault(DeviceError),
    Recorder(RecorderError),
}

/// A device call borrowing the devices, boxed so that one retry loop serves them all.
type DeviceCall<'d, T> = Pin<Box<dyn Future<Output = Result<T, DeviceError>> + Send + 'd>>;

/// Where the engine is, for status and for "stopped at" messages.
#[derive(Debug, Clone, Default)]
struct Cursor {
    phase_index: usize,
    point: Option<ScanPoint>,
    recording: u32,
}

/// Runs one scan to its end. Never panics on device input; every outcome is a report.
pub async fn run(
    devices: &mut Devices,
    job: &ScanJob,
    out: Sinks<'_>,
    controls: &mut Controls,
    status: &watch::Sender<ScanStatus>,
) -> ScanReport {
    let dropped_at_start = out.live_dropped();
    let clock = devices.clock.clone();
    let mut e = Engine {
        devices,
        s: State {
            job,
            out,
            controls,
            status,
            started: Instant::now(),
            dropped_at_start,
            cursor: Cursor::default(),
            // A resumed scan's status counts the points of its earlier parts too.
            points_done: job.points_before(),
            recordings: 0,
            depth_frames: 0,
            durable: (0, 0, 0),
            state: ScanState::Starting,
            fault: None,
            pause_requested: false,
            clock,
            quality: QualityTracker::new(waveform_of(&job.acquisition)),
        },
    };
    let result = e.scan().await;
    e.finish(result).await
}

struct Engine<'a, 'o> {
    devices: &'a mut Devices,
    s: State<'a, 'o>,
}

/// Everything but the devices, so that it can be used while a device call borrows them.
struct State<'a, 'o> {
    job: &'a ScanJob,
    out: Sinks<'o>,
    controls: &'a mut Controls,
    status: &'a watch::Sender<ScanStatus>,
    started: Instant,
    dropped_at_start: u64,
    cursor: Cursor,
    points_done: u64,
    recordings: u64,
    depth_frames: u64,
    /// Points, recordings and depth frames on disk at the last point checkpoint: what
    /// the file keeps after a write error.
    durable: (u64, u64, u64),
    state: ScanState,
    fault: Option<(String, String)>,
    pause_requested: bool,
    clock: std::sync::Arc<dyn vinescan_drivers::Clock>,
    quality: QualityTracker,
}

impl State<'_, '_> {
    fn now(&self) -> Timestamp {
        self.clock.now()
    }

    fn aborted(&self) -> Option<String> {
        self.controls.abort.borrow().clone()
    }

    fn live_dropped(&self) -> u64 {
        self.out
            .live_dropped()
            .saturating_sub(self.dropped_at_start)
    }

    async fn emit(&self, capture: Capture<'_>) -> Result<(), Stop> {
        self.out.emit(capture).await.map_err(Stop::Recorder)
    }

    async fn event(&self, level: LogLevel, text: String) -> Result<(), Stop> {
        // Operators see events through the status (progress display, `ctl status`); the
        // log carries them at debug level for `VINESCAN_LOG=debug`.
        tracing::debug!(level = ?level, "{text}");
        self.emit(Capture::Event {
            at: self.now(),
            level,
            text: &text,
        })
        .await
    }

    fn where_(&self) -> String {
        let plan = &self.job.plan;
        let phase = plan
            .phases
            .get(self.cursor.phase_index)
            .map_or("-", |p| p.name.as_str());
        match &self.cursor.point {
            Some(p) => format!(
                "phase `{phase}` point {} of {} (grid {}, {}) at {}, recording {} of {}",
                p.index + 1,
                plan.points_per_phase(),
                p.grid_x,
                p.grid_y,
                p.position,
                self.cursor.recording.min(plan.recordings_per_point - 1) + 1,
                plan.recordings_per_point
            ),
            None => format!("phase `{phase}`, before the first point"),
        }
    }

    fn snapshot(&self, message: String) -> ScanStatus {
        let plan = &self.job.plan;
        let elapsed = self.started.elapsed().as_secs_f64();
        let rate = if elapsed > 0.0 {
            self.recordings as f64 / elapsed
        } else {
            0.0
        };
        let recordings_done = self.job.recordings_before() + self.recordings;
        let left = plan.total_recordings().saturating_sub(recordings_done) as f64;
        let eta = if rate > 0.0 { left / rate } else { -1.0 };
        let (fault_kind, fault_device) = self.fault.clone().unwrap_or_default();
        let progress = self.out.processing_progress().unwrap_or_default();
        ScanStatus {
            timestamp: Some(self.now().to_proto()),
            scan_id: self.job.scan_id.clone(),
            state: self.state as i32,
            points_done: u32::try_from(self.points_done).unwrap_or(u32::MAX),
            points_total: u32::try_from(plan.total_points()).unwrap_or(u32::MAX),
            recordings_done,
            recordings_total: plan.total_recordings(),
            depth_frames_done: self.depth_frames,
            context: self.context_now().map(|c| c.to_proto()),
            recordings_per_s: rate,
            eta_s: eta,
            live_dropped: self.live_dropped(),
            message,
            fault_kind,
            fault_device,
            volumes: progress.volumes,
            points_processed: progress.processed,
            points_processing_failed: progress.failed,
            points_flagged: u32::try_from(self.quality.points_flagged).unwrap_or(u32::MAX),
            recordings_recaptured: u32::try_from(self.quality.recaptured).unwrap_or(u32::MAX),
        }
    }

    fn context_now(&self) -> Option<CaptureContext> {
        let p = self.cursor.point?;
        let phase = self.job.plan.phases.get(self.cursor.phase_index)?;
        Some(CaptureContext {
            scan_id: self.job.scan_id.clone(),
            phase: phase.name.clone(),
            phase_index: self.cursor.phase_index as u32,
            point: p,
            gantry_position: p.position,
        })
    }

    /// Publishes the status (watch for local readers; recorded and live).
    async fn publish_status(&self, message: String) -> Result<(), Stop> {
        let s = self.snapshot(message);
        self.status.send_replace(s.clone());
        self.emit(Capture::Status {
            at: self.now(),
            status: &s,
        })
        .await
    }

    /// Cheap status update for local readers only (progress bar, control/status).
    fn touch_status(&self) {
        self.status.send_replace(self.snapshot(String::new()));
    }

    /// Sets and publishes the state; a pause or a suspension is also a checkpoint of the
    /// recording (the scan may wait there for long, or never resume).
    async fn set_state(&mut self, state: ScanState, message: String) -> Result<(), Stop> {
        self.state = state;
        self.publish_status(message).await?;
        if matches!(state, ScanState::Paused | ScanState::Suspended) {
            self.checkpoint().await?;
        }
        Ok(())
    }

    /// Makes everything recorded so far durable in complete chunks.
    async fn checkpoint(&self) -> Result<(), Stop> {
        self.out.checkpoint().await.map_err(Stop::Recorder)
    }

    /// Answers a request that arrived while the scan is running (moving, settling,
    /// acquiring): a pause is noted for the end of the current step; there is nothing to
    /// resume.
    fn answer_while_running(&mut self, req: Request) {
        let answer = match req.command {
            Command::Pause if self.pause_requested => {
                Err("a pause is already requested; the scan pauses after the current step".into())
            }
            Command::Pause => {
                self.pause_requested = true;
                self.touch_status();
                Ok("pausing after the current step".into())
            }
            Command::Resume if self.pause_requested => {
                self.pause_requested = false;
                Ok("the requested pause is cancelled; the scan goes on".into())
            }
            Command::Resume => Err(format!(
                "the scan is {}: there is nothing to resume",
                crate::status_json::state_name(self.state as i32)
            )),
        };
        let _ = req.reply.send(answer);
    }

    /// Awaits a device call while hearing requests: `abort` ends the wait at once (the
    /// call is dropped; the engine then holds the gantry), other requests are answered
    /// as they come. `limit` bounds the call (None: the call bounds itself).
    async fn wait<T>(
        &mut self,
        device: &str,
        what: &str,
        limit: Option<Duration>,
        call: impl Future<Output = Result<T, DeviceError>>,
    ) -> Result<Result<T, DeviceError>, Stop> {
        let call = async {
            match limit {
                Some(l) => within(device.to_owned(), what, l, call).await,
                None => call.await,
            }
        };
        tokio::pin!(call);
        loop {
            if let Some(why) = self.aborted() {
                return Err(Stop::Aborted(why));
            }
            tokio::select! {
                out = &mut call => return Ok(out),
                _ = self.controls.abort.changed() => {
                    // Checked at the top of the loop; a closed channel means the rig
                    // went away.
                    if self.controls.abort.has_changed().is_err() && self.aborted().is_none() {
                        return Err(Stop::Aborted("the control channel closed".into()));
                    }
                }
                req = self.controls.requests.recv() => match req {
                    Some(req) => self.answer_while_running(req),
                    None => return Err(Stop::Aborted("the control channel closed".into())),
                },
            }
        }
    }

    /// Waits for `resume` (Ok) or `abort` (Err) while paused or suspended, answering
    /// every other request for that state.
    async fn wait_for_resume(&mut self, resumed: &str) -> Result<(), Stop> {
        loop {
            if let Some(why) = self.aborted() {
                return Err(Stop::Aborted(why));
            }
            tokio::select! {
                _ = self.controls.abort.changed() => {
                    if self.controls.abort.has_changed().is_err() && self.aborted().is_none() {
                        return Err(Stop::Aborted("the control channel closed".into()));
                    }
                }
                req = self.controls.requests.recv() => match req {
                    Some(Request { command: Command::Resume, reply }) => {
                        let _ = reply.send(Ok(resumed.to_owned()));
                        return Ok(());
                    }
                    Some(Request { command: Command::Pause, reply }) => {
                        let state = crate::status_json::state_name(self.state as i32);
                        let _ = reply.send(Err(format!(
                            "the scan is already {state}; resume or abort it"
                        )));
                    }
                    None => return Err(Stop::Aborted("the control channel closed".into())),
                },
            }
        }
    }

    /// Answers the requests that arrived since the last step.
    fn drain_requests(&mut self) {
        while let Ok(req) = self.controls.requests.try_recv() {
            self.answer_while_running(req);
        }
    }
}

impl Engine<'_, '_> {
    /// Runs one device step under the fault policy: with its deadline, hearing
    /// requests, retried after a fault once the operator resumes (or by itself for
    /// faults that say "try again later"). The one retry loop of the engine.
    async fn step<T>(
        &mut self,
        role: Role,
        what: &str,
        mut call: impl for<'d> FnMut(&'d mut Devices) -> DeviceCall<'d, T>,
    ) -> Result<T, Stop> {
        let mut automatic = 0;
        loop {
            let (device, limit) = self.device_and_deadline(role);
            let fut = call(&mut *self.devices);
            match self.s.wait(&device, what, limit, fut).await? {
                Ok(v) => return Ok(v),
                Err(err)
                    if automatic
                        < fault_policy::automatic_retries(role, err.kind, self.s.job.retries) =>
                {
                    automatic += 1;
                    self.s
                        .event(LogLevel::Warning, format!("{err}; retrying ({automatic})"))
                        .await?;
                    let clock = self.devices.clock.clone();
                    self.s
                        .wait(&device, what, None, async move {
                            clock.sleep(Duration::from_millis(500)).await;
                            Ok(())
                        })
                        .await?
                        .map_err(Stop::Fault)?;
                }
                Err(err) => {
                    automatic = 0;
                    self.on_fault(role, err, what).await?;
                }
            }
        }
    }

    /// The point's air temperature and its source: the sensor's model, or with
    /// `devices.env.fallback_temperature_c` set and the reading failed, the fallback
    /// (with a warning). Without a fallback a failed reading is a fault like any other.
    async fn read_env(&mut self) -> Result<(EnvReading, String), Stop> {
        const WHAT: &str = "reading the temperature";
        let Some(fallback_c) = self.devices.env_fallback_c else {
            let reading = self.step(Role::Env, WHAT, |d| d.env.read()).await?;
            return Ok((reading, self.devices.env.info().model));
        };
        let (device, limit) = self.device_and_deadline(Role::Env);
        let fut = self.devices.env.read();
        match self.s.wait(&device, WHAT, limit, fut).await? {
            Ok(reading) => Ok((reading, self.devices.env.info().model)),
            Err(err) => {
                self.s
                    .event(
                        LogLevel::Warning,
                        format!(
                            "{err}; this point uses devices.env.fallback_temperature_c = \
                             {fallback_c} °C"
                        ),
                    )
                    .await?;
                let reading = EnvReading {
                    acquired_at: self.devices.clock.now(),
                    temperature_c: fallback_c,
                    relative_humidity_pct: None,
                };
                Ok((
                    reading,
                    format!(
                        "fallback: devices.env.fallback_temperature_c (the sensor, {}, failed)",
                        self.devices.env.info().model
                    ),
                ))
            }
        }
    }

    fn device_and_deadline(&self, role: Role) -> (String, Option<Duration>) {
        let d = &self.devices;
        let dl = d.deadlines;
        let kind = |info: vinescan_drivers::DeviceInfo| format!("{} ({})", info.role, info.kind);
        match role {
            Role::Daq => (kind(d.daq.info()), Some(dl.acquire)),
            // SafeGantry bounds every call itself (moves by the move deadline).
            Role::Gantry => (d.gantry.name().to_owned(), None),
            Role::Camera => (
                d.camera
                    .as_ref()
                    .map_or("camera".into(), |c| kind(c.info())),
                Some(dl.camera),
            ),
            Role::Env => (kind(d.env.info()), Some(dl.env)),
            Role::Fan => (
                d.fan.as_ref().map_or("fan".into(), |f| kind(f.info())),
                Some(dl.fan),
            ),
        }
    }

    /// Holds the gantry, saying truthfully whether that worked.
    async fn hold(&mut self) -> String {
        match self.devices.gantry.hold().await {
            Ok(()) => "gantry held".into(),
            Err(e) => {
                tracing::error!("holding the gantry failed: {e}");
                format!("HOLDING THE GANTRY FAILED ({e})")
            }
        }
    }

    /// Brings the device of `role` back after a fault of `kind`, before the step is
    /// retried: re-open after a disconnect (and re-configure a DAQ, which forgets its
    /// setup), re-home a gantry whose position was lost.
    async fn recover(&mut self, role: Role, kind: ErrorKind) -> Result<(), DeviceError> {
        if fault_policy::reopen_before_retry(role, kind) {
            self.devices.reopen(role).await?;
            if role == Role::Daq {
                let a = &self.s.job.acquisition;
                let setup = AcquisitionSetup::from_config(a);
                let waveform = waveform_of(a);
                self.devices.prepare_daq(&setup, &waveform).await?;
            }
        }
        if role == Role::Gantry || kind == ErrorKind::Alarm || kind == ErrorKind::EStop {
            let status = self.devices.gantry.status().await?;
            if status.state.needs_homing() {
                self.s
                    .event(
                        LogLevel::Info,
                        "the gantry lost its position; homing before retrying".into(),
                    )
                    .await
                    .ok();
                self.devices.gantry.home().await?;
            } else if matches!(status.state, vinescan_drivers::GantryState::Alarm { .. }) {
                self.devices.gantry.unlock().await?;
            } else if status.state != vinescan_drivers::GantryState::Idle {
                // Held after a move it gave up on (a timeout), or still moving: a new move
                // starts from Idle only, so stop it and home (SafeGantry::home resets a
                // controller that is not idle first).
                self.s
                    .event(
                        LogLevel::Info,
                        format!(
                            "the gantry is not idle ({:?}); homing before retrying",
                            status.state
                        ),
                    )
                    .await
                    .ok();
                self.devices.gantry.home().await?;
            }
        }
        Ok(())
    }

    /// The fault policy. Ok(()) means "retry the step".
    async fn on_fault(&mut self, role: Role, err: DeviceError, what: &str) -> Result<(), Stop> {
        let mut err = err;
        loop {
            let held = self.hold().await;
            self.s.fault = Some((err.kind.name().to_owned(), err.device.clone()));
            let text = format!("fault while {what} at {}: {err}", self.s.where_());
            self.s
                .event(LogLevel::Error, format!("{text}; {held}"))
                .await?;
            if self.s.job.fault_policy == FaultPolicy::Abort
                || fault_policy::response(err.kind) == Response::Fail
            {
                self.s.state = ScanState::Failed;
                return Err(Stop::Fault(err));
            }
            self.s.pause_requested = false;
            self.s
                .set_state(
                    ScanState::Suspended,
                    format!("{text}; {held}; resume to retry, abort to end"),
                )
                .await?;
            self.s.wait_for_resume(&format!("retrying {what}")).await?;
            match self.recover(role, err.kind).await {
                Ok(()) => break,
                Err(e) => err = e,
            }
        }
        self.s.fault = None;
        self.s
            .event(LogLevel::Info, format!("resumed; retrying {what}"))
            .await?;
        self.s.set_state(ScanState::Running, String::new()).await
    }

    /// Pauses here if a pause was requested.
    async fn pause_point(&mut self) -> Result<(), Stop> {
        self.s.drain_requests();
        if let Some(why) = self.s.aborted() {
            return Err(Stop::Aborted(why));
        }
        if !self.s.pause_requested {
            return Ok(());
        }
        self.s.pause_requested = false;
        let held = self.hold().await;
        self.s
            .event(
                LogLevel::Info,
                format!("paused at {}; {held}", self.s.where_()),
            )
            .await?;
        self.s
            .set_state(ScanState::Paused, format!("paused by operator; {held}"))
            .await?;
        self.s.wait_for_resume("resuming").await?;
        self.s.event(LogLevel::Info, "resumed".into()).await?;
        self.s.set_state(ScanState::Running, String::new()).await
    }

    async fn scan(&mut self) -> Result<(), Stop> {
        let job = self.s.job;
        let plan = &job.plan;
        // The transform tree first, so that a viewer places every image and pose.
        let at = self.s.now();
        let depth_to_color = self
            .devices
            .camera
            .as_ref()
            .map_or(vinescan_protocol::capture::Extrinsics::IDENTITY, |c| {
                c.calibration().depth_to_color
            });
        self.s
            .emit(Capture::StaticTransforms {
                at,
                camera_mount_mm: job.camera_mount_mm,
                depth_to_color: &depth_to_color,
            })
            .await?;
        self.s.publish_status("starting".into()).await?;
        self.s
            .event(
                LogLevel::Info,
                format!(
                    "scan {} starting: {} phase(s) × {} points × {} recordings, {} depth frame(s) per point",
                    job.scan_id,
                    plan.phases.len(),
                    plan.points_per_phase(),
                    plan.recordings_per_point,
                    plan.depth_frames_per_point
                ),
            )
            .await?;
        if let Some(r) = &job.resume {
            self.s
                .event(
                    LogLevel::Info,
                    format!(
                        "resuming scan {} as part {}: {} of {} points complete in earlier parts are skipped",
                        job.scan_id,
                        r.part,
                        r.skip.len(),
                        plan.total_points()
                    ),
                )
                .await?;
        }
        let waveform_msg = convert::waveform(&waveform_of(&job.acquisition));
        if job.home_before_scan {
            self.step(Role::Gantry, "homing", |d| Box::pin(d.gantry.home()))
                .await?;
        }
        self.s.set_state(ScanState::Running, String::new()).await?;
        for (phase_index, phase) in plan.phases.iter().enumerate() {
            if plan.points().all(|p| job.skips(phase_index, p.index)) {
                continue; // complete in earlier parts: not even the fan
            }
            self.s.cursor = Cursor {
                phase_index,
                point: None,
                recording: 0,
            };
            self.set_fan(phase.fan).await?;
            self.s
                .event(
                    LogLevel::Info,
                    format!(
                        "phase `{}` (fan {})",
                        phase.name,
                        if phase.fan { "on" } else { "off" }
                    ),
                )
                .await?;
            for point in plan.points() {
                if job.skips(phase_index, point.index) {
                    continue;
                }
                self.s.cursor.point = Some(point);
                self.s.cursor.recording = 0;
                self.pause_point().await?;
                self.visit(point, phase_index, &waveform_msg).await?;
                self.s.points_done += 1;
                // The status with the new `points_done` marks the point complete in the
                // recording (`vinescan recover` counts on it); the checkpoint puts the
                // point and its mark on disk before the next point starts.
                self.s.publish_status(String::new()).await?;
                self.s
                    .out
                    .checkpoint_point()
                    .await
                    .map_err(Stop::Recorder)?;
                self.s.durable = (self.s.points_done, self.s.recordings, self.s.depth_frames);
                tracing::info!(
                    points_done = self.s.points_done,
                    "point complete and on disk: phase {} point {}",
                    phase_index,
                    point.index
                );
            }
        }
        self.set_fan(false).await?;
        Ok(())
    }

    /// Switches the fan (if the rig has one) under the fault policy.
    async fn set_fan(&mut self, on: bool) -> Result<(), Stop> {
        if self.devices.fan.is_none() {
            return Ok(());
        }
        let what = if on {
            "starting the fan"
        } else {
            "stopping the fan"
        };
        self.step(Role::Fan, what, move |d| match d.fan.as_mut() {
            Some(f) => f.set_running(on),
            None => Box::pin(async { Ok(()) }),
        })
        .await
    }

    /// One depth capture under the fault policy; `None` if the rig has no camera.
    async fn capture_depth(&mut self, frame_index: u32) -> Result<Option<DepthFrame>, Stop> {
        if self.devices.camera.is_none() {
            return Ok(None);
        }
        let what = format!("capturing depth frame {}", frame_index + 1);
        self.step(Role::Camera, &what, |d| match d.camera.as_mut() {
            Some(c) => Box::pin(async move { c.capture().await.map(Some) }),
            None => Box::pin(async { Ok(None) }),
        })
        .await
    }

    /// One acquisition under the fault policy, checked for the configured shape.
    async fn acquire(
        &mut self,
        r: u32,
        shape: (usize, usize),
    ) -> Result<vinescan_protocol::capture::AcousticFrame, Stop> {
        let what = format!("acquiring recording {}", r + 1);
        self.step(Role::Daq, &what, move |d| {
            Box::pin(async move {
                let f = d.daq.acquire().await?;
                if vinescan_protocol::waveform::frame_has_shape(&f, shape.0, shape.1) {
                    Ok(f)
                } else {
                    let info = d.daq.info();
                    Err(DeviceError::new(
                        format!("{} ({})", info.role, info.kind),
                        "checking the record",
                        ErrorKind::Protocol,
                        format!(
                            "record has {} channels × {} samples ({} values), expected {} × {}",
                            f.channel_count,
                            f.samples_per_channel,
                            f.samples.len(),
                            shape.0,
                            shape.1
                        ),
                    ))
                }
            })
        })
        .await
    }

    async fn visit(
        &mut self,
        point: ScanPoint,
        phase_index: usize,
        waveform_msg: &vinescan_protocol::proto::v1::Waveform,
    ) -> Result<(), Stop> {
        let job = self.s.job;
        let plan = &job.plan;
        let feed = job.feed_rate_mm_min;
        let what = format!("moving to {}", point.position);
        let reached = self
            .step(Role::Gantry, &what, move |d| {
                Box::pin(d.gantry.move_to(point.position, feed))
            })
            .await?;
        self.s
            .emit(Capture::Pose {
                at: self.s.now(),
                position: &reached,
            })
            .await?;
        let clock = self.devices.clock.clone();
        let settle = plan.settle;
        self.s
            .wait("clock", "settling", None, async move {
                clock.sleep(settle).await;
                Ok(())
            })
            .await?
            .map_err(Stop::Fault)?;
        // The carriage must still be idle where it arrived: a drift, an alarm or a
        // controller that stopped answering since the move suspends the scan. Retried
        // after a resume by moving back and settling again (the operator asked for it).
        let target = point.position;
        let mut retried = false;
        self.step(
            Role::Gantry,
            &format!("checking the carriage is still at {target}"),
            move |d| {
                let again = std::mem::replace(&mut retried, true);
                Box::pin(async move {
                    if again {
                        d.gantry.move_to(target, feed).await?;
                        d.clock.sleep(settle).await;
                    }
                    d.gantry.confirm_at(target).await
                })
            },
        )
        .await?;
        let (reading, sensor) = self.read_env().await?;
        self.s
            .emit(Capture::Env {
                reading: &reading,
                sensor: &sensor,
            })
            .await?;
        let ctx = CaptureContext {
            scan_id: job.scan_id.clone(),
            phase: plan.phases[phase_index].name.clone(),
            phase_index: phase_index as u32,
            point,
            gantry_position: reached,
        };
        for frame_index in 0..plan.depth_frames_per_point {
            if frame_index > 0 {
                self.pause_point().await?;
            }
            let Some(frame) = self.capture_depth(frame_index).await? else {
                break;
            };
            self.s
                .emit(Capture::Depth {
                    frame: &frame,
                    ctx: &ctx,
                    index: frame_index,
                })
                .await?;
            self.s.depth_frames += 1;
        }
        let shape = (
            job.acquisition.adc_channels,
            job.acquisition.samples_per_channel,
        );
        let mut flagged: Vec<String> = Vec::new();
        for r in 0..plan.recordings_per_point {
            self.s.cursor.recording = r;
            if r > 0 {
                self.pause_point().await?;
            }
            let mut attempt = 0;
            let frame = loop {
                let frame = self.acquire(r, shape).await?;
                let Some(gates) = &job.quality else {
                    break frame;
                };
                let verdict = self
                    .s
                    .quality
                    .assess(gates, &frame, reading.temperature_c, attempt);
                let msg = quality_gate::message(&frame, &ctx, r, attempt, &verdict);
                self.s
                    .emit(Capture::Quality {
                        at: frame.acquired_at,
                        msg: &msg,
                    })
                    .await?;
                if verdict.retake {
                    let text = format!(
                        "recording {} at {} failed its quality gates ({}); taking it again",
                        r + 1,
                        self.s.where_(),
                        verdict.report.failures.join("; ")
                    );
                    self.s.event(LogLevel::Warning, text).await?;
                    attempt += 1;
                    continue;
                }
                for f in verdict.report.failures {
                    if !flagged.contains(&f) {
                        flagged.push(f);
                    }
                }
                break frame;
            };
            self.s
                .emit(Capture::Recording {
                    frame: &frame,
                    ctx: &ctx,
                    index: r,
                    air: convert::Air {
                        temperature_c: reading.temperature_c,
                        relative_humidity_pct: reading.relative_humidity_pct,
                    },
                    waveform: waveform_msg,
                })
                .await?;
            self.s.recordings += 1;
            tracing::debug!(
                recordings_taken = self.s.recordings,
                "recording handed to the recorder"
            );
            self.s.touch_status();
            // Let the live drain tasks run: a simulated DAQ computes without awaiting I/O,
            // and tasks it wakes would otherwise wait for the engine to yield.
            tokio::task::yield_now().await;
        }
        if !flagged.is_empty() {
            self.s.quality.points_flagged += 1;
            let text = format!(
                "phase `{}` point {} (grid {}, {}) is flagged: a recording failed its quality gates ({})",
                ctx.phase,
                point.index + 1,
                point.grid_x,
                point.grid_y,
                flagged.join("; ")
            );
            self.s.event(LogLevel::Warning, text).await?;
        }
        self.s
            .emit(Capture::PointDone {
                ctx: &ctx,
                at: self.s.now(),
            })
            .await
    }

    async fn finish(mut self, result: Result<(), Stop>) -> ScanReport {
        let (state, message) = match result {
            Ok(()) => (
                ScanState::Finished,
                format!(
                    "scan {} finished: {} points",
                    self.s.job.scan_id, self.s.points_done
                ),
            ),
            Err(Stop::Aborted(why)) => {
                let held = self.hold().await;
                (
                    ScanState::Aborted,
                    format!(
                        "aborted ({why}) at {}; {} points complete; {held}",
                        self.s.where_(),
                        self.s.points_done
                    ),
                )
            }
            Err(Stop::Fault(err)) => (
                ScanState::Failed,
                format!(
                    "failed at {}: {err}; {} points complete",
                    self.s.where_(),
                    self.s.points_done
                ),
            ),
            Err(Stop::Recorder(err)) => {
                let held = self.hold().await;
                self.s.state = ScanState::Failed;
                // What the file holds: everything up to the last point checkpoint (the
                // recorder cut it back there), not what was acquired since.
                let at = self.s.where_();
                (self.s.points_done, self.s.recordings, self.s.depth_frames) = self.s.durable;
                self.s.fault = Some(("write_error".into(), "recorder".into()));
                let message = format!(
                    "recording failed at {at}: {err}; {held}; the file holds {} complete \
                     points, {} recordings, {} depth frames",
                    self.s.points_done, self.s.recordings, self.s.depth_frames
                );
                self.s.status.send_replace(self.s.snapshot(message.clone()));
                return self.report(ScanState::Failed, message);
            }
        };
        self.s.state = state;
        let level = if state == ScanState::Finished {
            LogLevel::Info
        } else {
            LogLevel::Warning
        };
        let mut message = message;
        if let Err(Stop::Recorder(err)) = self.s.event(level, message.clone()).await {
            message = format!("{message}; and recording the end failed: {err}");
        } else if let Err(Stop::Recorder(err)) = self.s.publish_status(message.clone()).await {
            message = format!("{message}; and recording the end failed: {err}");
        }
        self.s.status.send_replace(self.s.snapshot(message.clone()));
        self.report(state, message)
    }

    fn report(&self, state: ScanState, message: String) -> ScanReport {
        ScanReport {
            state,
            points_done: self.s.points_done - self.s.job.points_before(),
            recordings: self.s.recordings,
            depth_frames: self.s.depth_frames,
            live_dropped: self.s.live_dropped(),
            points_flagged: self.s.quality.points_flagged,
            recordings_recaptured: self.s.quality.recaptured,
            wall: self.s.started.elapsed(),
            message,
        }
    }
}

/// The waveform an `[acquisition]` table fires.
pub fn waveform_of(a: &AcquisitionConfig) -> Waveform {
    a.chirp.to_waveform(a.dac_channels, a.dac_volts_per_count())
}
