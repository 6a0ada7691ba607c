//! The scan engine: walks the plan, drives the devices, and emits every capture to the
//! recorder (which never drops) and the live publisher (which may).
//!
//! One policy for every device fault: the scan suspends with the gantry held, the fault
//! is recorded and published as an event and in the status, and the engine waits for an
//! operator's `resume` (which retries the failed step, so no point is ever skipped) or
//! `abort`. Unattended runs may choose [`FaultPolicy::Abort`] instead.

use crate::devices::Devices;
use crate::live::LivePublisher;
use crate::recorder::{Recorder, RecorderError};
use bytes::Bytes;
use prost::Message;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use vinescan_drivers::{AcquisitionSetup, DeviceError, ErrorKind};
use vinescan_protocol::capture::DepthFrame;
use vinescan_protocol::config::AcquisitionConfig;
use vinescan_protocol::convert::{self, CaptureContext};
use vinescan_protocol::plan::{ScanPlan, ScanPoint};
use vinescan_protocol::proto::foxglove::LogLevel;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics::{self, frames, Stream};

/// An operator's command to a running scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// Pause after the current step; the gantry is held.
    Pause,
    /// Resume a paused scan, or retry the failed step of a suspended one.
    Resume,
    /// End the scan; the recording is closed validly.
    Abort(String),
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
    /// Bound on one acquisition (real time).
    pub daq_timeout: Duration,
    /// Fault policy.
    pub fault_policy: FaultPolicy,
}

/// Where the engine's output goes.
pub struct Outputs<'a> {
    /// The MCAP recorder.
    pub recorder: &'a Recorder,
    /// The live publisher, if Zenoh is enabled.
    pub live: Option<&'a LivePublisher>,
}

/// How a scan ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanReport {
    /// Final state: finished, aborted or failed.
    pub state: ScanState,
    /// Points completed (every recording and frame of the point recorded).
    pub points_done: u64,
    /// Acoustic recordings recorded.
    pub recordings: u64,
    /// Depth frames recorded.
    pub depth_frames: u64,
    /// Live messages dropped during the scan.
    pub live_dropped: u64,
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
    out: Outputs<'_>,
    commands: &mut mpsc::Receiver<Command>,
    status: &watch::Sender<ScanStatus>,
) -> ScanReport {
    let mut e = Engine {
        devices,
        job,
        out,
        commands,
        status,
        started: Instant::now(),
        dropped_at_start: 0,
        cursor: Cursor::default(),
        points_done: 0,
        recordings: 0,
        depth_frames: 0,
        state: ScanState::Starting,
        fault: None,
        deferred: std::collections::VecDeque::new(),
    };
    e.dropped_at_start = e.out.live.map_or(0, |l| l.dropped());
    let result = e.scan().await;
    e.finish(result).await
}

struct Engine<'a, 'o> {
    devices: &'a mut Devices,
    job: &'a ScanJob,
    out: Outputs<'o>,
    commands: &'a mut mpsc::Receiver<Command>,
    status: &'a watch::Sender<ScanStatus>,
    started: Instant,
    dropped_at_start: u64,
    cursor: Cursor,
    points_done: u64,
    recordings: u64,
    depth_frames: u64,
    state: ScanState,
    fault: Option<(String, String)>,
    /// Commands heard during an interruptible wait, handled at the next step.
    deferred: std::collections::VecDeque<Command>,
}

/// Awaits `$fut` while still hearing commands: `abort` ends the wait at once (the future
/// is dropped; the engine then holds the gantry), `pause`/`resume` are kept for the next
/// step. Long waits (moves, settling, homing) use this so Ctrl-C is prompt in real time.
macro_rules! interruptible {
    ($self:ident, $fut:expr) => {{
        let fut = $fut;
        tokio::pin!(fut);
        loop {
            tokio::select! {
                out = &mut fut => break out,
                cmd = $self.commands.recv() => match cmd {
                    Some(Command::Abort(why)) => return Err(Stop::Aborted(why)),
                    None => return Err(Stop::Aborted("control channel closed".into())),
                    Some(other) => $self.deferred.push_back(other),
                },
            }
        }
    }};
}

/// Runs a device operation under the fault policy: on error, suspend and retry after
/// resume, or stop. The operation is interruptible by `abort`.
macro_rules! retrying {
    ($self:ident, $what:expr, $op:expr) => {
        loop {
            match interruptible!($self, $op) {
                Ok(v) => break v,
                Err(err) => $self.on_fault(err, $what).await?,
            }
        }
    };
}

impl Engine<'_, '_> {
    fn now(&self) -> Timestamp {
        self.devices.clock.now()
    }

    fn live_dropped(&self) -> u64 {
        self.out
            .live
            .map_or(0, |l| l.dropped())
            .saturating_sub(self.dropped_at_start)
    }

    async fn emit<M: Message>(&self, stream: &Stream, at: Timestamp, msg: &M) -> Result<(), Stop> {
        let data = Bytes::from(msg.encode_to_vec());
        self.out
            .recorder
            .write(stream, at, data.clone())
            .await
            .map_err(Stop::Recorder)?;
        if let Some(live) = self.out.live {
            live.offer(stream, data);
        }
        Ok(())
    }

    async fn event(&self, level: LogLevel, text: String) -> Result<(), Stop> {
        // Operators see events through the status (progress display, `ctl status`); the
        // log carries them at debug level for `VINESCAN_LOG=debug`.
        tracing::debug!(level = ?level, "{text}");
        let at = self.now();
        self.emit(
            &topics::EVENTS,
            at,
            &convert::log(at, level, text, "vinescan.engine"),
        )
        .await
    }

    fn where_(&self) -> String {
        let phase = self
            .job
            .plan
            .phases
            .get(self.cursor.phase_index)
            .map_or("-", |p| p.name.as_str());
        match &self.cursor.point {
            Some(p) => format!(
                "phase `{phase}` point {} of {} (grid {}, {}) at {}, recording {} of {}",
                p.index + 1,
                self.job.plan.points_per_phase(),
                p.grid_x,
                p.grid_y,
                p.position,
                self.cursor
                    .recording
                    .min(self.job.plan.recordings_per_point - 1)
                    + 1,
                self.job.plan.recordings_per_point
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
        let left = plan.total_recordings().saturating_sub(self.recordings) as f64;
        let eta = if rate > 0.0 { left / rate } else { -1.0 };
        let (fault_kind, fault_device) = self.fault.clone().unwrap_or_default();
        ScanStatus {
            timestamp: Some(self.now().to_proto()),
            scan_id: self.job.scan_id.clone(),
            state: self.state as i32,
            points_done: self.points_done as u32,
            points_total: plan.total_points() as u32,
            recordings_done: self.recordings,
            recordings_total: plan.total_recordings(),
            depth_frames_done: self.depth_frames,
            context: self.context_now().map(|c| c.to_proto()),
            recordings_per_s: rate,
            eta_s: eta,
            live_dropped: self.live_dropped(),
            message,
            fault_kind,
            fault_device,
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
        let at = self.now();
        self.emit(&topics::SCAN_STATUS, at, &s).await
    }

    /// Cheap status update for local readers only (progress bar, control/status).
    fn touch_status(&self) {
        self.status.send_replace(self.snapshot(String::new()));
    }

    async fn set_state(&mut self, state: ScanState, message: String) -> Result<(), Stop> {
        self.state = state;
        self.publish_status(message).await
    }

    /// The fault policy. Ok(()) means "retry the step".
    async fn on_fault(&mut self, err: DeviceError, what: impl Into<String>) -> Result<(), Stop> {
        let what = what.into();
        let mut err = err;
        loop {
            if let Err(h) = self.devices.gantry.hold().await {
                tracing::error!("holding the gantry after a fault also failed: {h}");
            }
            self.fault = Some((err.kind.name().to_owned(), err.device.clone()));
            let text = format!("fault while {what} at {}: {err}", self.where_());
            self.event(LogLevel::Error, text.clone()).await?;
            if self.job.fault_policy == FaultPolicy::Abort || !err.kind.is_resumable() {
                self.state = ScanState::Failed;
                return Err(Stop::Fault(err));
            }
            self.set_state(
                ScanState::Suspended,
                format!("{text}; gantry held; resume to retry, abort to end"),
            )
            .await?;
            self.wait_for_resume().await?;
            if err.kind == ErrorKind::Alarm {
                // An alarm loses the machine position: re-home before retrying.
                if let Err(e) = self.devices.gantry.home().await {
                    err = e;
                    continue;
                }
            }
            break;
        }
        self.fault = None;
        self.event(LogLevel::Info, format!("resumed; retrying {what}"))
            .await?;
        self.set_state(ScanState::Running, String::new()).await
    }

    /// Waits for `resume` (Ok) or `abort` (Err); `pause` changes nothing here.
    async fn wait_for_resume(&mut self) -> Result<(), Stop> {
        loop {
            let next = match self.deferred.pop_front() {
                Some(cmd) => Some(cmd),
                None => self.commands.recv().await,
            };
            match next {
                Some(Command::Resume) => return Ok(()),
                Some(Command::Pause) => continue,
                Some(Command::Abort(why)) => return Err(Stop::Aborted(why)),
                None => return Err(Stop::Aborted("control channel closed".into())),
            }
        }
    }

    /// Handles commands that arrived; waits while paused.
    async fn poll_commands(&mut self) -> Result<(), Stop> {
        while let Ok(cmd) = self.commands.try_recv() {
            self.deferred.push_back(cmd);
        }
        while let Some(cmd) = self.deferred.pop_front() {
            match cmd {
                Command::Abort(why) => return Err(Stop::Aborted(why)),
                Command::Resume => {}
                Command::Pause => {
                    if let Err(e) = self.devices.gantry.hold().await {
                        self.on_fault(e, "holding the gantry for a pause").await?;
                    }
                    self.event(LogLevel::Info, format!("paused at {}", self.where_()))
                        .await?;
                    self.set_state(ScanState::Paused, "paused by operator; gantry held".into())
                        .await?;
                    self.wait_for_resume().await?;
                    self.event(LogLevel::Info, "resumed".into()).await?;
                    self.set_state(ScanState::Running, String::new()).await?;
                }
            }
        }
        Ok(())
    }

    async fn scan(&mut self) -> Result<(), Stop> {
        let job = self.job;
        let plan = &job.plan;
        self.publish_status("starting".into()).await?;
        self.event(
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
        let setup = AcquisitionSetup::from_config(&job.acquisition);
        retrying!(
            self,
            "configuring the DAQ",
            self.devices.daq.configure(&setup)
        );
        let waveform = job.acquisition.chirp.to_waveform(
            job.acquisition.dac_channels,
            job.acquisition.dac_volts_per_count(),
        );
        let waveform_msg = convert::waveform(&waveform);
        if job.home_before_scan {
            retrying!(self, "homing", self.devices.gantry.home());
        }
        self.set_state(ScanState::Running, String::new()).await?;
        for (phase_index, phase) in plan.phases.iter().enumerate() {
            self.cursor = Cursor {
                phase_index,
                point: None,
                recording: 0,
            };
            self.set_fan(phase.fan).await?;
            self.event(
                LogLevel::Info,
                format!(
                    "phase `{}` (fan {})",
                    phase.name,
                    if phase.fan { "on" } else { "off" }
                ),
            )
            .await?;
            for point in plan.points() {
                self.cursor.point = Some(point);
                self.cursor.recording = 0;
                self.poll_commands().await?;
                self.visit(point, phase_index, &waveform, &waveform_msg)
                    .await?;
                self.points_done += 1;
                self.publish_status(String::new()).await?;
            }
        }
        self.set_fan(false).await?;
        Ok(())
    }

    /// Switches the fan (if the rig has one) under the fault policy.
    async fn set_fan(&mut self, on: bool) -> Result<(), Stop> {
        let what = if on {
            "starting the fan"
        } else {
            "stopping the fan"
        };
        loop {
            let Some(fan) = self.devices.fan.as_mut() else {
                return Ok(());
            };
            match interruptible!(self, fan.set_running(on)) {
                Ok(()) => return Ok(()),
                Err(err) => self.on_fault(err, what).await?,
            }
        }
    }

    /// One depth capture under the fault policy; `None` if the rig has no camera.
    async fn capture_depth(&mut self, frame_index: u32) -> Result<Option<DepthFrame>, Stop> {
        loop {
            let Some(camera) = self.devices.camera.as_mut() else {
                return Ok(None);
            };
            match camera.capture().await {
                Ok(f) => return Ok(Some(f)),
                Err(err) => {
                    self.on_fault(err, format!("capturing depth frame {}", frame_index + 1))
                        .await?
                }
            }
        }
    }

    async fn visit(
        &mut self,
        point: ScanPoint,
        phase_index: usize,
        waveform: &vinescan_protocol::waveform::Waveform,
        waveform_msg: &vinescan_protocol::proto::v1::Waveform,
    ) -> Result<(), Stop> {
        let job = self.job;
        let plan = &job.plan;
        let what = format!("moving to {}", point.position);
        let reached = retrying!(
            self,
            what.clone(),
            self.devices
                .gantry
                .move_to(point.position, job.feed_rate_mm_min)
        );
        let at = self.now();
        self.emit(
            &topics::GANTRY_POSE,
            at,
            &convert::gantry_pose(at, &reached),
        )
        .await?;
        interruptible!(self, self.devices.clock.sleep(plan.settle));
        let reading = retrying!(self, "reading the temperature", self.devices.env.read());
        let sensor = self.devices.env.info().model;
        self.emit(
            &topics::ENV,
            reading.acquired_at,
            &convert::env_reading(&reading, &sensor),
        )
        .await?;
        let ctx = CaptureContext {
            scan_id: job.scan_id.clone(),
            phase: plan.phases[phase_index].name.clone(),
            phase_index: phase_index as u32,
            point,
            gantry_position: reached,
        };
        for frame_index in 0..plan.depth_frames_per_point {
            let Some(frame) = self.capture_depth(frame_index).await? else {
                break;
            };
            let t = frame.acquired_at;
            self.emit(
                &topics::DEPTH_CAPTURE,
                t,
                &convert::depth_capture(&frame, &ctx, frame_index),
            )
            .await?;
            self.emit(
                &topics::DEPTH_CALIBRATION,
                t,
                &convert::camera_calibration(t, frames::DEPTH_CAMERA, &frame.intrinsics),
            )
            .await?;
            self.emit(&topics::DEPTH_IMAGE, t, &convert::depth_image(&frame))
                .await?;
            self.emit(
                &topics::DEPTH_CONFIDENCE,
                t,
                &convert::confidence_image(&frame),
            )
            .await?;
            if let (Some(img), Some(c)) = (convert::color_image(&frame), frame.color.as_ref()) {
                self.emit(
                    &topics::COLOR_CALIBRATION,
                    t,
                    &convert::camera_calibration(t, frames::COLOR_CAMERA, &c.intrinsics),
                )
                .await?;
                self.emit(&topics::COLOR_IMAGE, t, &img).await?;
            }
            self.depth_frames += 1;
        }
        let shape = (
            job.acquisition.adc_channels,
            job.acquisition.samples_per_channel,
        );
        for r in 0..plan.recordings_per_point {
            self.cursor.recording = r;
            if r > 0 {
                self.poll_commands().await?;
            }
            let what = format!("acquiring recording {}", r + 1);
            let frame = loop {
                let timeout = job.daq_timeout;
                let attempt =
                    match tokio::time::timeout(timeout, self.devices.daq.acquire(waveform)).await {
                        Ok(res) => res,
                        Err(_) => Err(DeviceError::new(
                            format!("daq ({})", self.devices.daq.info().kind),
                            what.clone(),
                            ErrorKind::Timeout,
                            format!("no complete record after {timeout:?}"),
                        )),
                    };
                let checked = attempt.and_then(|f| {
                    if vinescan_protocol::waveform::frame_has_shape(&f, shape.0, shape.1) {
                        Ok(f)
                    } else {
                        Err(DeviceError::new(
                            format!("daq ({})", self.devices.daq.info().kind),
                            what.clone(),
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
                });
                match checked {
                    Ok(f) => break f,
                    Err(err) => self.on_fault(err, what.clone()).await?,
                }
            };
            let msg =
                convert::acoustic_recording(&frame, &ctx, r, reading.temperature_c, waveform_msg);
            self.emit(&topics::ACOUSTIC, frame.acquired_at, &msg)
                .await?;
            self.recordings += 1;
            self.touch_status();
            // Let the live drain tasks run: a simulated DAQ computes without awaiting I/O,
            // and tasks it wakes would otherwise wait for the engine to yield.
            tokio::task::yield_now().await;
        }
        Ok(())
    }

    async fn finish(mut self, result: Result<(), Stop>) -> ScanReport {
        let (state, message) = match result {
            Ok(()) => (
                ScanState::Finished,
                format!(
                    "scan {} finished: {} points",
                    self.job.scan_id, self.points_done
                ),
            ),
            Err(Stop::Aborted(why)) => {
                let _ = self.devices.gantry.hold().await;
                (
                    ScanState::Aborted,
                    format!(
                        "aborted ({why}) at {}; {} points complete",
                        self.where_(),
                        self.points_done
                    ),
                )
            }
            Err(Stop::Fault(err)) => (
                ScanState::Failed,
                format!(
                    "failed at {}: {err}; {} points complete",
                    self.where_(),
                    self.points_done
                ),
            ),
            Err(Stop::Recorder(err)) => {
                let _ = self.devices.gantry.hold().await;
                self.state = ScanState::Failed;
                let message = format!("recording failed at {}: {err}", self.where_());
                self.status.send_replace(self.snapshot(message.clone()));
                return self.report(ScanState::Failed, message);
            }
        };
        self.state = state;
        let level = if state == ScanState::Finished {
            LogLevel::Info
        } else {
            LogLevel::Warning
        };
        let mut message = message;
        if let Err(Stop::Recorder(err)) = self.event(level, message.clone()).await {
            message = format!("{message}; and recording the end failed: {err}");
        } else if let Err(Stop::Recorder(err)) = self.publish_status(message.clone()).await {
            message = format!("{message}; and recording the end failed: {err}");
        }
        self.status.send_replace(self.snapshot(message.clone()));
        self.report(state, message)
    }

    fn report(&self, state: ScanState, message: String) -> ScanReport {
        ScanReport {
            state,
            points_done: self.points_done,
            recordings: self.recordings,
            depth_frames: self.depth_frames,
            live_dropped: self.live_dropped(),
            wall: self.started.elapsed(),
            message,
        }
    }
}
