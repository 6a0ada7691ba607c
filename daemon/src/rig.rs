//! The running rig: its devices, its Zenoh session, and at most one scan at a time.
//! Both `vinescan scan` and `vinescan daemon` run a [`Rig`]; the control queryables steer
//! whichever scan is running.

use crate::config_file::{ConfigFileError, LoadedConfig};
use crate::devices::Devices;
use crate::engine::{Command, FaultPolicy, ScanJob};
use crate::live::{self, LivePublisher};
use crate::recorder::Recorder;
use crate::scan_run::{self, ScanOutcome};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::proto::v1::{ScanState, ScanStatus};

/// Why a scan could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The plan (config plus overrides) is invalid.
    #[error("{0}")]
    Plan(ConfigFileError),
    /// Another scan is running.
    #[error("a scan is already running ({0})")]
    Busy(String),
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
}

struct Active {
    scan_id: String,
    commands: mpsc::Sender<Command>,
}

/// A rig with its devices and live session.
pub struct Rig {
    loaded: LoadedConfig,
    devices: tokio::sync::Mutex<Option<Devices>>,
    session: Option<zenoh::Session>,
    live: Option<Arc<LivePublisher>>,
    active: Mutex<Option<Active>>,
    status: watch::Sender<ScanStatus>,
    out_dir: PathBuf,
    fault_policy: FaultPolicy,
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
        let devices = Devices::open(cfg)?;
        let (session, live) = if cfg.zenoh.enabled {
            let session = live::open_session(&cfg.zenoh).await?;
            let publisher =
                LivePublisher::start(&session, &cfg.rig.name, cfg.zenoh.live_queue_depth).await?;
            live::serve_schemas(&session, &cfg.rig.name).await?;
            (Some(session), Some(Arc::new(publisher)))
        } else {
            (None, None)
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
            active: Mutex::new(None),
            status: watch::Sender::new(idle),
            out_dir,
            fault_policy,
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

    /// Status updates of the current (or last) scan.
    pub fn status(&self) -> watch::Receiver<ScanStatus> {
        self.status.subscribe()
    }

    /// Validates the plan with `overrides` and starts a scan.
    pub async fn start_scan(
        self: &Arc<Self>,
        overrides: &PlanOverrides,
    ) -> Result<ScanHandle, StartError> {
        let cfg = &self.loaded.config;
        let plan = self.loaded.plan_with(overrides).map_err(StartError::Plan)?;
        let mut devices = {
            let mut slot = self.devices.lock().await;
            match slot.take() {
                Some(d) => d,
                None => {
                    let id = self.active_id().unwrap_or_else(|| "finishing".into());
                    return Err(StartError::Busy(id));
                }
            }
        };
        let scan_id = self.new_scan_id(&devices);
        let recorder = match Recorder::create(&self.out_dir, &scan_id, &cfg.recording) {
            Ok(r) => r,
            Err(e) => {
                *self.devices.lock().await = Some(devices);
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
            daq_timeout: Duration::from_secs_f64(cfg.devices.daq.timeout_s),
            fault_policy: self.fault_policy,
        };
        let (tx, mut rx) = mpsc::channel(16);
        if let Ok(mut a) = self.active.lock() {
            *a = Some(Active {
                scan_id: scan_id.clone(),
                commands: tx,
            });
        }
        let rig = self.clone();
        let done = tokio::spawn(async move {
            let live = rig.live.as_deref();
            let outcome = scan_run::record(
                &mut devices,
                &job,
                &rig.loaded,
                recorder,
                live,
                &mut rx,
                &rig.status,
            )
            .await;
            if let Ok(mut a) = rig.active.lock() {
                *a = None;
            }
            *rig.devices.lock().await = Some(devices);
            outcome
        });
        Ok(ScanHandle {
            scan_id,
            part_path,
            done,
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

    /// Sends a command to the running scan.
    pub async fn command(&self, cmd: Command) -> Result<String, String> {
        let active = self
            .active
            .lock()
            .ok()
            .and_then(|a| a.as_ref().map(|a| (a.scan_id.clone(), a.commands.clone())));
        match active {
            Some((id, tx)) => tx
                .send(cmd)
                .await
                .map(|_| id)
                .map_err(|_| "the scan has just ended".to_string()),
            None => Err("no scan is running".into()),
        }
    }

    /// Stops live publishing and closes the session.
    pub async fn close(self: Arc<Self>) {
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
