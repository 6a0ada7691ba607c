//! The running rig: its devices, its Zenoh session, and at most one scan at a time.
//! Both `vinescan scan` and `vinescan daemon` run a [`Rig`]; the control queryables steer
//! whichever scan is running.

use crate::config_file::{ConfigFileError, LoadedConfig};
use crate::devices::Devices;
use crate::engine::{self, Command, Controls, FaultPolicy, Request, ScanJob};
use crate::live::{self, LivePublisher};
use crate::motion::GantryEmergency;
use crate::recorder::Recorder;
use crate::scan_run::{self, ScanOutcome};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};
use vinescan_drivers::{AcquisitionSetup, ErrorKind, GantryStatus};
use vinescan_protocol::config::{ConfigError, PlanOverrides};
use vinescan_protocol::gantry_control::GantryOp;
use vinescan_protocol::preflight::Preflight;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};

/// Why a scan could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The plan (config plus overrides) is invalid, or the devices cannot make it.
    #[error("{0}")]
    Plan(ConfigFileError),
    /// Another scan is running.
    #[error("a scan is already running ({0})")]
    Busy(String),
    /// The output directory cannot hold the scan.
    #[error("{0}")]
    Output(String),
    /// A device failed while being prepared.
    #[error("preparing the devices: {0}")]
    Device(vinescan_drivers::DeviceError),
    /// The recording could not be created.
    #[error("{0}")]
    Recorder(#[from] crate::recorder::RecorderError),
}

/// A started scan.
pub struct ScanHandle {
    /// Scan id.
    pub scan_id: String,
    /// The `.part` file being written.
    pub part_path: PathBuf,
    /// Resolves when the scan has ended and its file is closed.
    pub done: tokio::task::JoinHandle<ScanOutcome>,
    /// The estimate the scan was started with.
    pub preflight: Preflight,
}

struct Active {
    scan_id: String,
    requests: mpsc::Sender<Request>,
    abort: watch::Sender<Option<String>>,
    /// Set once the scan has closed its file.
    closed: watch::Receiver<bool>,
}

/// Pause and resume requests waiting for the engine, at most.
const REQUEST_QUEUE: usize = 8;
/// How long `start` waits for a scan that is closing its file.
const CLOSING_WAIT: Duration = Duration::from_secs(30);

/// A rig with its devices and live session.
pub struct Rig {
    loaded: LoadedConfig,
    devices: tokio::sync::Mutex<Option<Devices>>,
    session: Option<zenoh::Session>,
    live: Option<Arc<LivePublisher>>,
    foxglove: Option<crate::foxglove_ws::FoxgloveServer>,
    active: Mutex<Option<Active>>,
    status: watch::Sender<ScanStatus>,
    out_dir: PathBuf,
    fault_policy: FaultPolicy,
    /// Hold and e-stop, which act even while a scan owns the devices.
    emergency: GantryEmergency,
}

impl Rig {
    /// Opens the devices and, if enabled, the Zenoh session (publishers, schema and
    /// catalog queryables).
    pub async fn open(
        loaded: LoadedConfig,
        out_dir: Option<PathBuf>,
        fault_policy: FaultPolicy,
    ) -> anyhow::Result<Arc<Self>> {
        let cfg = &loaded.config;
        let devices = Devices::open(cfg).await?;
        let emergency = devices.gantry.emergency();
        let (session, live) = if cfg.zenoh.enabled {
            let session = live::open_session(&cfg.zenoh, &cfg.rig.name).await?;
            let publisher =
                LivePublisher::start(&session, &cfg.rig.name, cfg.zenoh.live_queue_depth).await?;
            live::serve_schemas(&session, &cfg.rig.name)?;
            (Some(session), Some(Arc::new(publisher)))
        } else {
            (None, None)
        };
        let foxglove = match &cfg.foxglove.listen {
            Some(l) => Some(
                crate::foxglove_ws::FoxgloveServer::start(
                    l,
                    &cfg.rig.name,
                    cfg.foxglove.queue_depth,
                )
                .await?,
            ),
            None => None,
        };
        let idle = ScanStatus {
            state: ScanState::Idle as i32,
            eta_s: -1.0,
            ..Default::default()
        };
        let out_dir = out_dir.unwrap_or_else(|| cfg.recording.out_dir.clone());
        Ok(Arc::new(Self {
            loaded,
            devices: tokio::sync::Mutex::new(Some(devices)),
            session,
            live,
            foxglove,
            active: Mutex::new(None),
            status: watch::Sender::new(idle),
            out_dir,
            fault_policy,
            emergency,
        }))
    }

    /// The configuration.
    pub fn loaded(&self) -> &LoadedConfig {
        &self.loaded
    }

    /// The Zenoh session, if enabled.
    pub fn session(&self) -> Option<&zenoh::Session> {
        self.session.as_ref()
    }

    /// Where the Foxglove live view listens, if enabled.
    pub fn foxglove_addr(&self) -> Option<std::net::SocketAddr> {
        self.foxglove.as_ref().map(|f| f.local_addr())
    }

    /// The Foxglove live view, if enabled.
    pub fn foxglove(&self) -> Option<&crate::foxglove_ws::FoxgloveServer> {
        self.foxglove.as_ref()
    }

    /// Status updates of the current (or last) scan.
    pub fn status(&self) -> watch::Receiver<ScanStatus> {
        self.status.subscribe()
    }

    fn plan_error(&self, overrides: &PlanOverrides, e: ConfigError) -> StartError {
        let mut fe = ConfigFileError::from_validation(&self.loaded.path, e);
        if !overrides.is_empty() {
            fe.path = PathBuf::from(format!("{} (with overrides)", self.loaded.path.display()));
        }
        StartError::Plan(fe)
    }

    /// Takes the devices, waiting a while for a scan that is closing its file.
    async fn take_devices(&self) -> Result<Devices, StartError> {
        let closing = self.active.lock().ok().and_then(|a| {
            a.as_ref().map(|a| {
                let aborting = a.abort.borrow().is_some();
                (a.scan_id.clone(), aborting, a.closed.clone())
            })
        });
        if let Some((id, aborting, mut closed)) = closing {
            if !aborting {
                return Err(StartError::Busy(id));
            }
            // An aborted scan is closing its file: the devices come back when it has.
            let _ = tokio::time::timeout(CLOSING_WAIT, closed.wait_for(|c| *c)).await;
        }
        let mut slot = self.devices.lock().await;
        slot.take().ok_or_else(|| {
            StartError::Busy(
                self.active_id()
                    .map_or("the last scan is still closing its file".into(), |id| id),
            )
        })
    }

    /// Validates the plan with `overrides` against the config and the devices (the
    /// controller's travel, what the DAQ can make, the disk), prepares the DAQ, and
    /// starts a scan. Nothing moves and no file is created unless all of it holds.
    pub async fn start_scan(
        self: &Arc<Self>,
        overrides: &PlanOverrides,
    ) -> Result<ScanHandle, StartError> {
        self.start(overrides, None).await
    }

    /// Starts the next part of an interrupted scan ([`crate::resume_ops`]): its plan,
    /// scan id and skipped points from `resume`, checked like [`Rig::start_scan`], and
    /// the devices checked against the ones the scan was recorded with.
    pub async fn resume_scan(
        self: &Arc<Self>,
        resume: &crate::resume_ops::Resume,
    ) -> Result<ScanHandle, StartError> {
        self.start(&PlanOverrides::default(), Some(resume)).await
    }

    async fn start(
        self: &Arc<Self>,
        overrides: &PlanOverrides,
        resume: Option<&crate::resume_ops::Resume>,
    ) -> Result<ScanHandle, StartError> {
        let cfg = &self.loaded.config;
        let plan = match resume {
            Some(r) => r.plan.clone(),
            None => self.loaded.plan_with(overrides).map_err(StartError::Plan)?,
        };
        let mut devices = self.take_devices().await?;
        let give_back = |devices| async {
            *self.devices.lock().await = Some(devices);
        };
        if let Some(r) = resume {
            let diffs = crate::resume_ops::device_diffs(&r.devices, &devices.infos());
            if !diffs.is_empty() {
                give_back(devices).await;
                return Err(StartError::Output(format!(
                    "--resume: the devices differ from the ones scan `{}` was recorded with: {}",
                    r.scan_id,
                    diffs.join("; ")
                )));
            }
        }
        if let Some(p) = plan.first_outside(&devices.gantry.travel()) {
            let t = devices.gantry.travel();
            let e = ConfigError::new(
                "scan",
                format!(
                    "grid point {} (column {}, row {}) at {} lies outside the controller's \
                     travel x {}..{} mm, y {}..{} mm",
                    p.index + 1,
                    p.grid_x,
                    p.grid_y,
                    p.position,
                    t.x_min_mm,
                    t.x_max_mm,
                    t.y_min_mm,
                    t.y_max_mm
                ),
            );
            give_back(devices).await;
            return Err(self.plan_error(overrides, e));
        }
        let preflight = Preflight::estimate(cfg, &plan);
        if let Err(why) = check_disk(&self.out_dir, &preflight) {
            give_back(devices).await;
            return Err(StartError::Output(why));
        }
        let setup = AcquisitionSetup::from_config(&cfg.acquisition);
        if let Err(e) = devices
            .prepare_daq(&setup, &engine::waveform_of(&cfg.acquisition))
            .await
        {
            give_back(devices).await;
            return Err(if e.kind == ErrorKind::InvalidArgument {
                let (key, reason) = e
                    .message
                    .split_once(": ")
                    .filter(|(k, _)| k.starts_with("acquisition."))
                    .map_or(("acquisition".to_owned(), e.to_string()), |(k, r)| {
                        (k.to_owned(), format!("{r} ({})", e.device))
                    });
                self.plan_error(overrides, ConfigError::new(key, reason))
            } else {
                StartError::Device(e)
            });
        }
        let (scan_id, stem) = match resume {
            Some(r) => (r.scan_id.clone(), r.stem.clone()),
            None => {
                let id = self.new_scan_id(&devices);
                (id.clone(), id)
            }
        };
        let recorder = match Recorder::create(&self.out_dir, &stem, &cfg.recording) {
            Ok(r) => r,
            Err(e) => {
                give_back(devices).await;
                return Err(e.into());
            }
        };
        let part_path = recorder.part_path().to_owned();
        let job = ScanJob {
            scan_id: scan_id.clone(),
            plan,
            acquisition: cfg.acquisition.clone(),
            feed_rate_mm_min: cfg.devices.gantry.feed_rate_mm_min,
            home_before_scan: cfg.devices.gantry.home_before_scan,
            fault_policy: self.fault_policy,
            camera_mount_mm: cfg.devices.camera.mount_mm,
            quality: crate::quality_gate::QualityGates::from_config(&cfg.processing),
            resume: resume.map(|r| r.from.clone()),
            retries: cfg.faults.retries,
        };
        let resumes = resume.map(|r| r.resumes.clone());
        let (req_tx, req_rx) = mpsc::channel(REQUEST_QUEUE);
        let (abort_tx, abort_rx) = watch::channel(None);
        let (closed_tx, closed_rx) = watch::channel(false);
        if let Ok(mut a) = self.active.lock() {
            *a = Some(Active {
                scan_id: scan_id.clone(),
                requests: req_tx,
                abort: abort_tx,
                closed: closed_rx,
            });
        }
        let rig = self.clone();
        let done = tokio::spawn(async move {
            let live = rig.live.as_deref();
            let foxglove = rig.foxglove.as_ref();
            let mut controls = Controls {
                requests: req_rx,
                abort: abort_rx,
            };
            let outcome = scan_run::record(
                &mut devices,
                &job,
                resumes.as_deref(),
                &rig.loaded,
                recorder,
                live,
                foxglove,
                &mut controls,
                &rig.status,
            )
            .await;
            *rig.devices.lock().await = Some(devices);
            if let Ok(mut a) = rig.active.lock() {
                *a = None;
            }
            let _ = closed_tx.send(true);
            outcome
        });
        Ok(ScanHandle {
            scan_id,
            part_path,
            done,
            preflight,
        })
    }

    fn active_id(&self) -> Option<String> {
        self.active
            .lock()
            .ok()
            .and_then(|a| a.as_ref().map(|a| a.scan_id.clone()))
    }

    fn new_scan_id(&self, devices: &Devices) -> String {
        let t = devices.clock.now().to_rfc3339(); // 2026-12-14T16:55:17.123Z
        let compact: String = t
            .chars()
            .filter(|c| c.is_ascii_digit() || *c == 'T')
            .collect();
        let base = format!("{}-{}", self.loaded.config.rig.name, compact);
        let mut id = base.clone();
        let mut n = 1;
        while self.out_dir.join(format!("{id}.mcap")).exists()
            || self.out_dir.join(format!("{id}.mcap.part")).exists()
        {
            id = format!("{base}-{n}");
            n += 1;
        }
        id
    }

    /// Sends pause or resume to the running scan and waits (briefly) for its answer,
    /// which says whether it applied in the scan's state.
    pub async fn command(&self, command: Command) -> Result<String, String> {
        let active = self
            .active
            .lock()
            .ok()
            .and_then(|a| a.as_ref().map(|a| (a.scan_id.clone(), a.requests.clone())));
        let Some((id, tx)) = active else {
            return Err("no scan is running".into());
        };
        let (reply, answer) = oneshot::channel();
        match tx.try_send(Request { command, reply }) {
            Ok(()) => {}
            Err(mpsc::error::TrySendError::Full(_)) => {
                return Err(format!(
                    "scan {id} has {REQUEST_QUEUE} requests waiting; try again when it answers"
                ))
            }
            Err(mpsc::error::TrySendError::Closed(_)) => {
                return Err(format!("scan {id} has just ended"))
            }
        }
        match tokio::time::timeout(Duration::from_secs(5), answer).await {
            Ok(Ok(Ok(what))) => Ok(format!("scan {id}: {what}")),
            Ok(Ok(Err(why))) => Err(format!("scan {id}: {why}")),
            Ok(Err(_)) => Err(format!("scan {id} has just ended")),
            Err(_) => Err(format!(
                "scan {id} did not answer within 5 s (a device call is still running; \
                 the request stays queued)"
            )),
        }
    }

    /// Aborts the running scan. Never waits behind other requests; a second abort is
    /// refused with the reason the first gave.
    pub fn abort(&self, why: impl Into<String>) -> Result<String, String> {
        let guard = self
            .active
            .lock()
            .map_err(|_| "the rig's state is poisoned")?;
        let Some(a) = guard.as_ref() else {
            return Err("no scan is running".into());
        };
        if let Some(first) = a.abort.borrow().clone() {
            return Err(format!(
                "scan {} is already aborting ({first}); its recording is being closed",
                a.scan_id
            ));
        }
        if crate::status_json::is_terminal(self.status.borrow().state) {
            return Err(format!(
                "no scan is running (scan {} has ended and is closing its recording)",
                a.scan_id
            ));
        }
        a.abort.send_replace(Some(why.into()));
        Ok(format!(
            "scan {}: aborting; closing its recording",
            a.scan_id
        ))
    }

    /// Carries out an operator's gantry command and returns what happened with the
    /// controller's status. While a scan runs only `status` (the latest report, without
    /// asking the controller), `hold` and `estop` act; they always do.
    pub async fn gantry(&self, op: GantryOp) -> Result<(String, GantryStatus), String> {
        let verb = op.verb();
        let running = self.active_id();
        match (op, running) {
            (GantryOp::Hold, _) => {
                self.emergency.hold().await.map_err(|e| e.to_string())?;
                Ok(("feed hold sent".into(), self.emergency.latest()))
            }
            (GantryOp::EStop, _) => {
                self.emergency.estop().await.map_err(|e| e.to_string())?;
                Ok((
                    crate::gantry_ops::ESTOP_DONE.into(),
                    self.emergency.latest(),
                ))
            }
            (GantryOp::Status, Some(_)) => Ok((String::new(), self.emergency.latest())),
            (_, Some(id)) => Err(format!(
                "scan {id} is running: only status, hold and estop act during a scan \
                 (`{}` refused); abort the scan first",
                verb.name()
            )),
            (op, None) => {
                let mut slot = self.devices.lock().await;
                let Some(devices) = slot.as_mut() else {
                    return Err(
                        "the devices are busy with a scan that is starting or closing".into(),
                    );
                };
                let feed = self.loaded.config.devices.gantry.feed_rate_mm_min;
                let said = crate::gantry_ops::perform(&mut devices.gantry, op, feed)
                    .await
                    .map_err(|e| e.to_string())?;
                let status = devices
                    .gantry
                    .status()
                    .await
                    .unwrap_or_else(|_| self.emergency.latest());
                Ok((said, status))
            }
        }
    }

    /// Aborts the running scan, if any, and waits until its file is closed.
    pub async fn shutdown(&self, why: &str) {
        let closed = self
            .active
            .lock()
            .ok()
            .and_then(|a| a.as_ref().map(|a| a.closed.clone()));
        if let Some(mut closed) = closed {
            let _ = self.abort(why);
            let _ = closed.wait_for(|c| *c).await;
        }
    }

    /// Stops live publishing and closes the session.
    pub async fn close(self: Arc<Self>) {
        if let Some(f) = &self.foxglove {
            f.close().await;
        }
        if let Some(live) = &self.live {
            live.close().await;
        }
        if let Some(s) = &self.session {
            if let Err(e) = s.close().await {
                tracing::debug!("closing zenoh session: {e}");
            }
        }
    }
}

/// Refuses a scan whose largest possible recording does not fit in the free space of
/// `dir` (or, if it does not exist yet, of its nearest existing parent), which must be
/// a directory, or creatable as one.
pub fn check_disk(dir: &Path, preflight: &Preflight) -> Result<(), String> {
    let mut probe = dir.to_path_buf();
    loop {
        match std::fs::metadata(&probe) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return Err(format!(
                    "{}: output path {} is not a directory",
                    dir.display(),
                    probe.display()
                ))
            }
            Err(_) => {
                if !probe.pop() || probe.as_os_str().is_empty() {
                    probe = PathBuf::from(".");
                    break;
                }
            }
        }
    }
    let free = fs4::available_space(&probe).map_err(|e| {
        format!(
            "{}: cannot read the free space of {}: {e}",
            dir.display(),
            probe.display()
        )
    })?;
    if preflight.max_bytes > free {
        return Err(format!(
            "{}: the scan may need up to {:.1} GB ({} recordings, {} depth frames) but {} has {:.1} GB free",
            dir.display(),
            preflight.max_bytes as f64 / 1e9,
            preflight.recordings,
            preflight.depth_frames,
            probe.display(),
            free as f64 / 1e9
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn needing(bytes: u64) -> Preflight {
        Preflight {
            points: 1,
            recordings: 1,
            depth_frames: 0,
            rig_time: Duration::ZERO,
            max_bytes: bytes,
        }
    }

    #[test]
    fn a_scan_that_cannot_fit_on_the_disk_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_disk(dir.path(), &needing(1)).is_ok());
        let e = check_disk(&dir.path().join("not/yet/made"), &needing(u64::MAX)).unwrap_err();
        assert!(e.contains("may need up to") && e.contains("GB free"), "{e}");
        let file = dir.path().join("f");
        std::fs::write(&file, b"x").unwrap();
        let e = check_disk(&file.join("sub"), &needing(1)).unwrap_err();
        assert!(e.contains("is not a directory"), "{e}");
    }
}
