//! Command-line interface: `vinescan scan | daemon | ctl | plan | bench | gantry | daq | camera |
//! process | recover | berries | labels | beam-pattern | sim`.

use crate::config_file::{self, ConfigFileError, LoadedConfig};
use crate::engine::FaultPolicy;
use crate::rig::{Rig, StartError};
use crate::scan_run::ScanOutcome;
use crate::status_json::ScanSummaryJson;
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::sync::Arc;
use vinescan_protocol::config::PlanOverrides;
use vinescan_protocol::gantry_control::{GantryOp, JogRequest, MoveRequest};
use vinescan_protocol::plan::Order;

/// vinescan: scan vines with an ultrasonic array and a depth camera, record to MCAP,
/// publish live over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "vinescan", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: CliCommand,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum CliCommand {
    /// Run one whole scan in-process and exit.
    Scan(ScanArgs),
    /// Run until SIGINT/SIGTERM; scans are started and steered over Zenoh.
    Daemon(DaemonArgs),
    /// Control a running daemon (or `vinescan scan`) over Zenoh.
    Ctl(CtlArgs),
    /// Validate a config and print its scan plan; moves nothing.
    Plan(PlanArgs),
    /// Run the scan and report throughput (MB/s to MCAP) and peak memory.
    Bench(ScanArgs),
    /// Operate the gantry directly: status, home, unlock, move, jog, hold, resume,
    /// estop. Opens only the gantry (the port must be free: with a daemon running, use
    /// `vinescan ctl gantry …`).
    Gantry(GantryArgs),
    /// The DAQ alone: `info` (board, serial, firmware) or `acquire` (one recording, as a
    /// scan makes it, optionally to MCAP). Opens only the DAQ.
    Daq(DaqArgs),
    /// The depth camera alone: `info` (modes, calibration) or `capture` (frames as a scan
    /// takes them, optionally to MCAP). Opens only the camera.
    Camera(CameraArgs),
    /// Process a recorded scan offline into acoustic volumes (thesis ch. 5 §4): per
    /// phase and region, the mean and the variance-filtered volume in mL.
    Process(ProcessArgs),
    /// Turn the `.mcap.part` a crash left into a valid `.mcap` with every complete chunk,
    /// and report what it holds: messages per topic, bytes and chunks dropped, the last
    /// complete scan point.
    Recover(RecoverArgs),
    /// Generate a test CA and certificates for a lab: the daemon's, one per operator and
    /// viewer, and a `[zenoh]` snippet using them (keys 0600; never overwrites).
    Certs(crate::certs_ops::CertsArgs),
    /// Write a `zenohd` router's config for rigs behind it (`zenoh.control = "router"`):
    /// the users file, and access control that lets each rig's operators control it.
    RouterConfig(crate::router_config::RouterConfigArgs),
    /// Count and size the berries in every depth frame of an MCAP recording, or in a
    /// simulated bunch scored against its true berries (`--sim-bunch SEED`).
    Berries(crate::berries_ops::BerriesArgs),
    /// Auto-label the colour images of a recording for detector training (YOLO format:
    /// a 50 × 50 px box per berry found in depth, a bunch box).
    Labels(crate::labels_ops::LabelsArgs),
    /// The beam-pattern experiment (thesis ch. 5 Fig. 14) on the simulated array: −3 dB
    /// beamwidth and peak sidelobe of far-field, near-field RX and RX + TX compensation.
    BeamPattern(crate::beam_pattern_ops::BeamPatternArgs),
    /// Serve a device emulator until killed, for any client (the driver, a script, a
    /// G-code sender).
    Sim {
        /// Which emulator.
        #[command(subcommand)]
        emulator: SimEmulator,
    },
}

/// `vinescan sim` emulators.
#[derive(Debug, Subcommand, Clone)]
pub enum SimEmulator {
    /// A GRBL 1.1 controller on a pseudo-terminal symlinked at `--pty`.
    Grbl(SimGrblArgs),
}

/// `vinescan sim grbl`.
#[derive(Debug, Args, Clone)]
pub struct SimGrblArgs {
    /// Where to symlink the pseudo-terminal (what a client opens as its serial port).
    #[arg(long)]
    pub pty: PathBuf,
    /// A config whose `[emulators.grbl]` table sets up the controller (its `pty` is
    /// replaced by `--pty`); default: the emulator's defaults.
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// Real seconds per simulated second (0 to 10; default 1, real time).
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Inject a fault, as in `[emulators.grbl] faults`, written as TOML inline-table
    /// keys, e.g. `kind = "alarm", code = 1, after_lines = 20` (repeatable).
    #[arg(long)]
    pub fault: Vec<String>,
}

/// `vinescan process`.
#[derive(Debug, Args, Clone)]
pub struct ProcessArgs {
    /// The scan's `.mcap` file; for a resumed scan, all its parts
    /// (`<id>.mcap <id>.part2.mcap ...`) or a directory holding them, read as one.
    #[arg(value_name = "FILE.mcap", required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// A config whose `[processing]` table is used (default: the thesis's values).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// Override `processing.mode`: `far`, `near` or `near-tx`.
    #[arg(long, value_parser = ["far", "near", "near-tx"])]
    pub mode: Option<String>,
    /// Worker threads (1 to 64; default 2).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write per phase the occupied voxels and the isosurfaces (mean, variance filtered)
    /// as PLY files into DIR (created if needed).
    #[arg(long, value_name = "DIR")]
    pub ply: Option<PathBuf>,
    /// Write per phase PNG depth slices (x–z per grid row, x–y at a few depths) into DIR
    /// (created if needed).
    #[arg(long, value_name = "DIR")]
    pub png: Option<PathBuf>,
}

/// `vinescan recover`.
#[derive(Debug, Args, Clone)]
pub struct RecoverArgs {
    /// The partial recording a crash left (`<scan>.mcap.part`).
    #[arg(value_name = "IN.mcap.part")]
    pub input: PathBuf,
    /// The recovered file (default: IN without `.part`, or `<stem>.recovered.mcap` if
    /// that exists). Never overwritten: an existing file is an error.
    #[arg(value_name = "OUT.mcap")]
    pub output: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `vinescan daq`.
#[derive(Debug, Args, Clone)]
pub struct DaqArgs {
    /// Configuration file (`[devices.daq]`, `[acquisition]` and `[emulators]`).
    #[arg(long, short, default_value = "configs/sim.toml", global = true)]
    pub config: PathBuf,
    /// Override `sim.time_scale` (0 = as fast as possible).
    #[arg(long, global = true)]
    pub time_scale: Option<f64>,
    /// Write every USB transfer to FILE in the Linux usbmon pcap format (`dt9836` only).
    #[arg(long, value_name = "FILE.pcap", global = true)]
    pub usb_trace: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: DaqCommand,
}

/// `vinescan camera`.
#[derive(Debug, Args, Clone)]
pub struct CameraArgs {
    /// Configuration file (`[devices.camera]` and `[emulators]`).
    #[arg(long, short, default_value = "configs/sim.toml", global = true)]
    pub config: PathBuf,
    /// Override `sim.time_scale` (0 = as fast as possible).
    #[arg(long, global = true)]
    pub time_scale: Option<f64>,
    /// Print one JSON object instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: CameraCommand,
}

/// `vinescan camera` commands.
#[derive(Debug, Subcommand, Clone)]
pub enum CameraCommand {
    /// Open the camera and print its modes and calibration.
    Info,
    /// Take frames as a scan takes them.
    Capture {
        /// How many frames (1 to 100).
        #[arg(long, default_value_t = 1)]
        frames: u32,
        /// Write them to this `.mcap` file, with their calibration, as a scan records
        /// them.
        #[arg(long, value_name = "FILE.mcap")]
        out: Option<PathBuf>,
    },
}

/// `vinescan daq` commands.
#[derive(Debug, Subcommand, Clone)]
pub enum DaqCommand {
    /// Open the board and print what it is.
    Info,
    /// Make one recording with the config's `[acquisition]` setup and chirp.
    Acquire {
        /// Write it to this `.mcap` file, recorded as a scan records it.
        #[arg(long, value_name = "FILE.mcap")]
        out: Option<PathBuf>,
    },
}

/// `vinescan gantry`.
#[derive(Debug, Args, Clone)]
pub struct GantryArgs {
    /// Configuration file (the gantry's `[devices.gantry]`, and `[emulators]`).
    #[arg(long, short, default_value = "configs/sim.toml")]
    pub config: PathBuf,
    /// Override `sim.time_scale` (0 = as fast as possible).
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Print one JSON object instead of a line of text.
    #[arg(long)]
    pub json: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: GantryCommand,
}

/// The gantry commands, for `vinescan gantry` and `vinescan ctl gantry`.
#[derive(Debug, Subcommand, Clone)]
pub enum GantryCommand {
    /// Print the controller's state and position.
    Status,
    /// Run the homing cycle.
    Home,
    /// Clear an alarm that kept the position (one that lost it needs `home`).
    Unlock,
    /// Move to X Y (rig frame, mm) and wait until idle there.
    Move {
        /// Target x, mm.
        #[arg(allow_negative_numbers = true)]
        x_mm: f64,
        /// Target y, mm.
        #[arg(allow_negative_numbers = true)]
        y_mm: f64,
        /// Feed rate, mm/min (default: `devices.gantry.feed_rate_mm_min`).
        #[arg(long)]
        feed: Option<f64>,
    },
    /// Jog by DX DY (mm) and wait until the jog ends.
    Jog {
        /// Distance in x, mm.
        #[arg(allow_negative_numbers = true)]
        dx_mm: f64,
        /// Distance in y, mm.
        #[arg(allow_negative_numbers = true)]
        dy_mm: f64,
        /// Feed rate, mm/min (default: `devices.gantry.feed_rate_mm_min`).
        #[arg(long)]
        feed: Option<f64>,
    },
    /// Feed hold: stop along the path, position kept.
    Hold,
    /// Continue a held motion.
    Resume,
    /// Emergency stop: feed hold, then reset; re-home before moving again.
    Estop,
}

impl GantryCommand {
    /// The operation, with its numbers checked (exit 2 otherwise).
    pub fn op(&self) -> Result<GantryOp, CliError> {
        let op = match *self {
            GantryCommand::Status => GantryOp::Status,
            GantryCommand::Home => GantryOp::Home,
            GantryCommand::Unlock => GantryOp::Unlock,
            GantryCommand::Move { x_mm, y_mm, feed } => GantryOp::Move(MoveRequest {
                x_mm,
                y_mm,
                feed_mm_min: feed,
            }),
            GantryCommand::Jog { dx_mm, dy_mm, feed } => GantryOp::Jog(JogRequest {
                dx_mm,
                dy_mm,
                feed_mm_min: feed,
            }),
            GantryCommand::Hold => GantryOp::Hold,
            GantryCommand::Resume => GantryOp::Resume,
            GantryCommand::Estop => GantryOp::EStop,
        };
        op.validate().map_err(|e| CliError::Input(e.to_string()))?;
        Ok(op)
    }
}

/// Flags shared by commands that read a config.
#[derive(Debug, Args, Clone)]
pub struct ConfigArgs {
    /// Configuration file.
    #[arg(long, short, default_value = "configs/sim.toml")]
    pub config: PathBuf,
    /// Override `sim.time_scale` (0 = as fast as possible).
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Override `zenoh.listen` (repeatable), e.g. `tcp/127.0.0.1:0` for any free port.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Record only: no Zenoh session, no live data, no control plane.
    #[arg(long)]
    pub no_zenoh: bool,
    /// Serve the live view in Foxglove on HOST:PORT (overrides `foxglove.listen`), e.g.
    /// `127.0.0.1:8765`.
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Write every USB transfer of the DAQ to FILE in the Linux usbmon pcap format
    /// (Wireshark reads it); sets `devices.daq.usb_trace` (`dt9836` driver only).
    #[arg(long, value_name = "FILE.pcap")]
    pub usb_trace: Option<PathBuf>,
}

/// Sets `devices.daq.usb_trace`, refusing it for a DAQ driver that does not talk USB.
pub fn set_usb_trace(
    c: &mut vinescan_protocol::config::Config,
    path: &std::path::Path,
) -> Result<(), CliError> {
    if c.devices.daq.kind.as_str() != "dt9836" {
        return Err(CliError::Input(format!(
            "--usb-trace: devices.daq.kind is `{}`; only the `dt9836` driver talks USB",
            c.devices.daq.kind
        )));
    }
    c.devices.daq.driver.insert(
        "usb_trace".into(),
        serde_json::Value::String(path.display().to_string()),
    );
    Ok(())
}

/// Overrides of the config's `[scan]` table.
#[derive(Debug, Args, Clone, Default)]
pub struct PlanOverrideArgs {
    /// Grid origin x, mm.
    #[arg(long)]
    pub origin_x_mm: Option<f64>,
    /// Grid origin y, mm.
    #[arg(long)]
    pub origin_y_mm: Option<f64>,
    /// Raster width, mm.
    #[arg(long)]
    pub width_mm: Option<f64>,
    /// Raster height, mm.
    #[arg(long)]
    pub height_mm: Option<f64>,
    /// Column step, mm.
    #[arg(long)]
    pub step_x_mm: Option<f64>,
    /// Row step, mm.
    #[arg(long)]
    pub step_y_mm: Option<f64>,
    /// Visiting order.
    #[arg(long, value_enum)]
    pub order: Option<OrderArg>,
    /// Settle time after each move, s.
    #[arg(long)]
    pub settle_s: Option<f64>,
    /// Acoustic recordings per point.
    #[arg(long)]
    pub recordings: Option<u32>,
    /// Depth frames per point.
    #[arg(long)]
    pub depth_frames: Option<u32>,
    /// Phases, comma-separated (`static,agitated`; `name+fan` runs the fan).
    #[arg(long, value_delimiter = ',')]
    pub phases: Option<Vec<String>>,
}

/// `--order` values.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum OrderArg {
    /// Reverse every other row.
    Serpentine,
    /// Always +x.
    Raster,
}

impl PlanOverrideArgs {
    /// As protocol overrides.
    pub fn overrides(&self) -> PlanOverrides {
        PlanOverrides {
            origin_x_mm: self.origin_x_mm,
            origin_y_mm: self.origin_y_mm,
            width_mm: self.width_mm,
            height_mm: self.height_mm,
            step_x_mm: self.step_x_mm,
            step_y_mm: self.step_y_mm,
            order: self.order.map(|o| match o {
                OrderArg::Serpentine => Order::Serpentine,
                OrderArg::Raster => Order::Raster,
            }),
            settle_s: self.settle_s,
            recordings_per_point: self.recordings,
            depth_frames_per_point: self.depth_frames,
            phases: self.phases.clone(),
        }
    }
}

/// `vinescan scan`.
#[derive(Debug, Args, Clone)]
pub struct ScanArgs {
    /// Config and its overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Plan overrides.
    #[command(flatten)]
    pub plan: PlanOverrideArgs,
    /// Directory for the MCAP file (default: `recording.out_dir`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// What a device fault does: suspend (wait for `vinescan ctl resume|abort`) or abort.
    #[arg(long, value_enum, default_value = "suspend")]
    pub on_fault: OnFault,
    /// Continue the interrupted scan recorded in FILE (a closed or recovered `.mcap`,
    /// or its latest `.part<N>.mcap`) from its first incomplete point, into
    /// `<scan_id>.part<N+1>.mcap` next to FILE (or in `--out`); the plan comes from the
    /// file. See `daemon/src/resume_ops.rs`.
    #[arg(long, value_name = "FILE.mcap")]
    pub resume: Option<PathBuf>,
}

/// `--on-fault` values.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum OnFault {
    /// Hold the gantry and wait for resume or abort.
    Suspend,
    /// End the scan.
    Abort,
}

/// `vinescan daemon`.
#[derive(Debug, Args, Clone)]
pub struct DaemonArgs {
    /// Config and its overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Directory for MCAP files (default: `recording.out_dir`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `vinescan ctl`.
#[derive(Debug, Args, Clone)]
pub struct CtlArgs {
    /// Endpoint of the daemon (default: the config's first `zenoh.listen`).
    #[arg(long, global = true)]
    pub connect: Option<String>,
    /// Config naming the rig and its endpoint (default `configs/sim.toml`; not read when
    /// both `--connect` and `--rig` are given).
    #[arg(long, short, global = true)]
    pub config: Option<PathBuf>,
    /// Rig name (default: the config's `rig.name`).
    #[arg(long, global = true)]
    pub rig: Option<String>,
    /// Seconds to wait for the reply (0.1 to 300).
    #[arg(long, global = true, default_value_t = 10.0, value_parser = parse_reply_timeout)]
    pub timeout_s: f64,
    /// User name for a daemon that asks for a user and password (`[zenoh.auth]`).
    #[arg(long, global = true, requires = "password_file")]
    pub user: Option<String>,
    /// File whose first line is the password of `--user`.
    #[arg(long, global = true, requires = "user")]
    pub password_file: Option<PathBuf>,
    /// CA certificate (PEM) for a `tls/` endpoint (`vinescan certs` writes `ca.pem`).
    #[arg(long, global = true, requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// This client's certificate (PEM), e.g. `NAME.pem` from `vinescan certs`.
    #[arg(long, global = true, requires = "tls_ca")]
    pub tls_cert: Option<PathBuf>,
    /// This client's private key (PEM), e.g. `NAME-key.pem`.
    #[arg(long, global = true, requires = "tls_ca")]
    pub tls_key: Option<PathBuf>,
    /// The verb.
    #[command(subcommand)]
    pub verb: CtlVerb,
}

/// `vinescan ctl` verbs.
#[derive(Debug, Subcommand, Clone)]
pub enum CtlVerb {
    /// Start a scan (plan overrides as flags).
    Start(PlanOverrideArgs),
    /// Pause the running scan.
    Pause,
    /// Resume a paused or suspended scan.
    Resume,
    /// Abort the running scan (its file is closed validly).
    Abort,
    /// Print the status.
    Status,
    /// Operate the gantry of the running daemon (hold and estop act during a scan too).
    Gantry {
        /// What to do.
        #[command(subcommand)]
        command: GantryCommand,
    },
}

/// `vinescan plan`.
#[derive(Debug, Args, Clone)]
pub struct PlanArgs {
    /// Configuration file.
    #[arg(long, short, default_value = "configs/sim.toml")]
    pub config: PathBuf,
    /// Plan overrides.
    #[command(flatten)]
    pub plan: PlanOverrideArgs,
    /// Print every point.
    #[arg(long)]
    pub points: bool,
}

/// `--timeout-s`: a finite number of seconds, 0.1 to 300.
fn parse_reply_timeout(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if (0.1..=300.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be 0.1 to 300 seconds (got {s})"))
    }
}

/// A failure with the exit code it deserves.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad config or plan: exit 2.
    #[error("{0}")]
    Config(ConfigFileError),
    /// Other bad input (an output directory, a port in use): exit 2.
    #[error("{0}")]
    Input(String),
    /// Anything else: exit 1.
    #[error("{0:#}")]
    Other(#[from] anyhow::Error),
}

impl CliError {
    /// Process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Config(_) | CliError::Input(_) => 2,
            CliError::Other(_) => 1,
        }
    }
}

/// Loads the config and applies the non-plan overrides (time scale, listen, zenoh).
pub fn load_config(args: &ConfigArgs) -> Result<LoadedConfig, CliError> {
    let mut loaded = config_file::load(&args.config).map_err(CliError::Config)?;
    let c = &mut loaded.config;
    if let Some(t) = args.time_scale {
        c.sim.time_scale = t;
    }
    if !args.listen.is_empty() {
        c.zenoh.listen = args.listen.clone();
    }
    if args.no_zenoh {
        c.zenoh.enabled = false;
    }
    if let Some(f) = &args.foxglove {
        c.foxglove.listen = Some(f.clone());
    }
    if let Some(p) = &args.usb_trace {
        set_usb_trace(c, p)?;
    }
    c.validate().map_err(|e| {
        let mut fe = ConfigFileError::from_validation(&args.config, e);
        fe.path = PathBuf::from(format!(
            "{} (with command-line overrides)",
            args.config.display()
        ));
        CliError::Config(fe)
    })?;
    Ok(loaded)
}

/// Loads `path` (checked as it is loaded) for a one-device command (`gantry`, `daq`,
/// `camera`), with `sim.time_scale` overridden; a bad override is one message naming
/// `--time-scale` and the key.
pub fn load_with_time_scale(
    path: &std::path::Path,
    time_scale: Option<f64>,
) -> Result<LoadedConfig, CliError> {
    let mut loaded = config_file::load(path).map_err(CliError::Config)?;
    if let Some(t) = time_scale {
        loaded.config.sim.time_scale = t;
        loaded
            .config
            .validate()
            .map_err(|e| CliError::Input(format!("--time-scale: {e}")))?;
    }
    Ok(loaded)
}

/// What `run_scan` needs besides the config.
pub struct ScanRequest {
    /// The loaded config.
    pub loaded: LoadedConfig,
    /// Plan overrides.
    pub overrides: PlanOverrides,
    /// Output directory override.
    pub out: Option<PathBuf>,
    /// Fault policy.
    pub fault_policy: FaultPolicy,
    /// Draw progress on stderr.
    pub progress: bool,
}

/// A start failure as the command line reports it: bad input exits 2 with one message.
pub fn start_error(e: StartError) -> CliError {
    match e {
        StartError::Plan(fe) => CliError::Config(fe),
        StartError::Output(why) => CliError::Input(why),
        StartError::Recorder(r) => CliError::Input(r.to_string()),
        other => CliError::Other(anyhow::anyhow!("{other}")),
    }
}

/// Runs one scan in-process: opens the rig, serves the control plane, runs the scan,
/// and aborts it cleanly (closing the file validly) when `interrupt` resolves, with the
/// reason it gives.
pub async fn run_scan(
    req: ScanRequest,
    interrupt: impl std::future::Future<Output = String>,
) -> Result<ScanOutcome, CliError> {
    run_scan_watching(req, Arc::default(), interrupt).await
}

/// Where a running scan writes and its status, for a handler that must report without
/// waiting for the scan (a second Ctrl-C).
pub type ScanWatch = Arc<std::sync::Mutex<Option<(PathBuf, ScanStatusRx)>>>;

/// A receiver of status updates.
pub type ScanStatusRx = tokio::sync::watch::Receiver<vinescan_protocol::proto::v1::ScanStatus>;

/// [`run_scan`], filling `watch` with the `.part` path and the status once the scan has
/// started.
pub async fn run_scan_watching(
    req: ScanRequest,
    watch: ScanWatch,
    interrupt: impl std::future::Future<Output = String>,
) -> Result<ScanOutcome, CliError> {
    run_scan_resuming(req, None, watch, interrupt).await
}

/// [`run_scan_watching`], or with `resume` the next part of the scan recorded in that
/// file ([`crate::resume_ops`]), written next to it unless the request names `out`.
pub async fn run_scan_resuming(
    mut req: ScanRequest,
    resume: Option<&std::path::Path>,
    watch: ScanWatch,
    interrupt: impl std::future::Future<Output = String>,
) -> Result<ScanOutcome, CliError> {
    // Validate the plan (or the resumed scan) before opening anything, so bad input
    // creates no file. (start_scan checks again, against the same config: it also
    // serves `control/start`.)
    let resume = match resume {
        Some(file) => {
            let out = req.out.clone().unwrap_or_else(|| {
                file.parent()
                    .filter(|p| !p.as_os_str().is_empty())
                    .map_or(PathBuf::from("."), |p| p.to_owned())
            });
            let r = crate::resume_ops::prepare(file, &req.loaded, &req.overrides, &out)?;
            req.out = Some(out);
            Some(r)
        }
        None => {
            req.loaded
                .plan_with(&req.overrides)
                .map_err(CliError::Config)?;
            None
        }
    };
    let cfg = &req.loaded.config;
    let zenoh = cfg.zenoh.enabled;
    if zenoh {
        check_listen_ports(&cfg.zenoh.listen)?;
    }
    let rig = Rig::open(req.loaded, req.out, req.fault_policy).await?;
    if zenoh {
        crate::control::serve(rig.clone())?;
    }
    let started = match &resume {
        Some(r) => rig.resume_scan(r).await,
        None => rig.start_scan(&req.overrides).await,
    };
    let handle = match started {
        Ok(h) => h,
        Err(e) => {
            rig.close().await;
            return Err(start_error(e));
        }
    };
    if let Ok(mut w) = watch.lock() {
        *w = Some((handle.part_path.clone(), rig.status()));
    }
    if let Some(addr) = rig.foxglove_addr() {
        eprintln!("vinescan: Foxglove live view on ws://{addr}");
    }
    let stop = Arc::new(tokio::sync::Notify::new());
    let bar = req
        .progress
        .then(|| tokio::spawn(crate::progress::show(rig.status(), stop.clone())));
    let mut done = handle.done;
    tokio::pin!(interrupt);
    let outcome = tokio::select! {
        o = &mut done => o,
        why = &mut interrupt => {
            let _ = rig.abort(why);
            done.await
        }
    };
    stop.notify_one();
    if let Some(b) = bar {
        let _ = b.await;
    }
    let outcome = outcome.map_err(|e| anyhow::anyhow!("the scan task ended abnormally: {e}"))?;
    rig.close().await;
    Ok(outcome)
}

/// The `--json` object of an outcome.
pub fn summary_json(o: &ScanOutcome) -> ScanSummaryJson {
    ScanSummaryJson {
        mcap: o.mcap.clone(),
        points: o.report.points_done,
        recordings: o.report.recordings,
        depth_frames: o.report.depth_frames,
        duration_s: o.report.wall.as_secs_f64(),
        live_dropped: o.report.live_dropped,
        points_flagged: o.report.points_flagged,
        recordings_recaptured: o.report.recordings_recaptured,
        volumes_ml: o.volumes.as_ref().map(|v| v.volumes_ml()),
        processing: o.volumes.as_ref().map(|v| v.summary()),
        berries: o
            .berries
            .as_ref()
            .and_then(|b| serde_json::to_value(b).ok()),
    }
}

/// Refuses `listen` endpoints whose port another program holds, before anything is
/// opened: one clear line instead of the Zenoh library's error.
pub fn check_listen_ports(listen: &[String]) -> Result<(), CliError> {
    for (i, e) in listen.iter().enumerate() {
        let Some(addr) = e.strip_prefix("tcp/") else {
            continue;
        };
        let addr = addr.split(['?', '#']).next().unwrap_or(addr);
        if addr.ends_with(":0") {
            continue;
        }
        if let Err(err) = std::net::TcpListener::bind(addr) {
            let why = match err.kind() {
                std::io::ErrorKind::AddrInUse => {
                    "the port is in use (is another vinescan running? pass --listen tcp/127.0.0.1:0 for any free port)".to_owned()
                }
                std::io::ErrorKind::AddrNotAvailable => {
                    "this machine has no such address".to_owned()
                }
                _ => err.to_string(),
            };
            return Err(CliError::Input(format!(
                "zenoh.listen[{i}]: cannot listen on {e}: {why}"
            )));
        }
    }
    Ok(())
}

/// Which signal asked the process to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM.
    Terminate,
}

impl Signal {
    /// Why the scan stopped, in the words the status and the file's outcome carry.
    pub fn reason(self) -> &'static str {
        match self {
            Signal::Interrupt => "interrupted (Ctrl-C)",
            Signal::Terminate => "terminated (SIGTERM)",
        }
    }
}

/// Resolves on SIGINT or SIGTERM, saying which.
pub async fn shutdown_signal() -> Signal {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = ctrl_c => Signal::Interrupt,
                    _ = term.recv() => Signal::Terminate,
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
                Signal::Interrupt
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
        Signal::Interrupt
    }
}
