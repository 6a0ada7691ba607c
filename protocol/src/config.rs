//! The daemon configuration, as written in `configs/*.toml`.
//!
//! Every table rejects unknown keys, so a typo is an error naming the key rather than a
//! silently ignored setting. Devices are chosen by `kind` (`"sim"` for now); a real
//! driver later is a change of `kind` plus its own keys. [`Config::validate`] checks
//! what types cannot (ranges, the plan against the envelope) and names the key at fault.

use crate::capture::Envelope;
use crate::plan::{Order, ScanPlan};
use crate::topics::validate_rig_name;
use crate::waveform::Chirp;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A configuration value that is wrong, with the dotted key that holds it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ConfigError {
    /// Dotted key path, e.g. `scan.step_x_mm`.
    pub key: String,
    /// Why the value is not acceptable.
    pub reason: String,
}

impl ConfigError {
    /// A new error for `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Identity of this rig.
    pub rig: RigConfig,
    /// The instruments and which driver runs each.
    #[serde(default)]
    pub devices: DevicesConfig,
    /// DAQ acquisition parameters and the transmit chirp.
    #[serde(default)]
    pub acquisition: AcquisitionConfig,
    /// The default scan plan (CLI flags and `control/start` may override it).
    #[serde(default)]
    pub scan: ScanConfig,
    /// Simulator settings, used by devices of kind `sim`.
    #[serde(default)]
    pub sim: SimConfig,
    /// MCAP recording.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// Zenoh live publishing and control.
    #[serde(default)]
    pub zenoh: ZenohConfig,
}

impl Config {
    /// Every default, for a rig named `rig`: the thesis's scan on simulated devices.
    /// Note `sim.time_scale` defaults to 1 (real time); tests set it to 0.
    pub fn with_rig(rig: impl Into<String>) -> Self {
        Self {
            rig: RigConfig { name: rig.into() },
            devices: DevicesConfig::default(),
            acquisition: AcquisitionConfig::default(),
            scan: ScanConfig::default(),
            sim: SimConfig::default(),
            recording: RecordingConfig::default(),
            zenoh: ZenohConfig::default(),
        }
    }
}

/// `[rig]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Rig name, the `<rig>` in `vinescan/<rig>/...` (letters, digits, `-`, `_`).
    pub name: String,
}

/// `[devices]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DevicesConfig {
    /// The DAQ (DT9836 on the real rig).
    #[serde(default)]
    pub daq: DaqConfig,
    /// The 2-axis gantry (GRBL on the real rig).
    #[serde(default)]
    pub gantry: GantryConfig,
    /// The depth camera.
    #[serde(default)]
    pub camera: CameraConfig,
    /// The air-temperature sensor.
    #[serde(default)]
    pub env: EnvConfig,
    /// The fan that agitates the foliage in phases with `fan = true`.
    #[serde(default)]
    pub fan: FanConfig,
}

/// Driver kinds of the DAQ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaqKind {
    /// The simulator.
    #[default]
    Sim,
}

/// `[devices.daq]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaqConfig {
    /// Which driver.
    #[serde(default)]
    pub kind: DaqKind,
    /// Per-acquisition timeout, s: an acquisition not complete by then is a timeout fault.
    #[serde(default = "default_daq_timeout_s")]
    pub timeout_s: f64,
}

fn default_daq_timeout_s() -> f64 {
    2.0
}

impl Default for DaqConfig {
    fn default() -> Self {
        Self {
            kind: DaqKind::Sim,
            timeout_s: default_daq_timeout_s(),
        }
    }
}

/// Driver kinds of the gantry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GantryKind {
    /// The simulator.
    #[default]
    Sim,
}

/// `[devices.gantry]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GantryConfig {
    /// Which driver.
    #[serde(default)]
    pub kind: GantryKind,
    /// Feed rate for moves between points, mm/min.
    #[serde(default = "default_feed")]
    pub feed_rate_mm_min: f64,
    /// Acceleration, mm/s² (the simulator's motion profile; GRBL has its own `$120`).
    #[serde(default = "default_accel")]
    pub acceleration_mm_s2: f64,
    /// Soft limits the daemon enforces on every move, whatever the controller allows.
    #[serde(default)]
    pub envelope: Envelope,
    /// Home the gantry before the first move of a scan.
    #[serde(default = "default_true")]
    pub home_before_scan: bool,
    /// Longest a single move may take before it is a timeout fault, s (at time scale 1).
    #[serde(default = "default_move_timeout_s")]
    pub move_timeout_s: f64,
}

fn default_feed() -> f64 {
    3000.0
}
fn default_accel() -> f64 {
    200.0
}
fn default_true() -> bool {
    true
}
fn default_move_timeout_s() -> f64 {
    120.0
}

impl Default for GantryConfig {
    fn default() -> Self {
        Self {
            kind: GantryKind::Sim,
            feed_rate_mm_min: default_feed(),
            acceleration_mm_s2: default_accel(),
            envelope: Envelope::default(),
            home_before_scan: true,
            move_timeout_s: default_move_timeout_s(),
        }
    }
}

/// Driver kinds of the depth camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraKind {
    /// The simulator.
    #[default]
    Sim,
    /// No camera: scans take no depth frames (`scan.depth_frames_per_point` must be 0).
    None,
}

/// `[devices.camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Which driver.
    #[serde(default)]
    pub kind: CameraKind,
    /// Depth image width, px.
    #[serde(default = "default_width")]
    pub width: u32,
    /// Depth image height, px.
    #[serde(default = "default_height")]
    pub height: u32,
    /// Horizontal field of view, degrees (Kinect V1: 58.5).
    #[serde(default = "default_hfov")]
    pub hfov_deg: f64,
    /// Vertical field of view, degrees (Kinect V1: 46.6).
    #[serde(default = "default_vfov")]
    pub vfov_deg: f64,
    /// Capture colour alongside depth.
    #[serde(default = "default_true")]
    pub color: bool,
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_hfov() -> f64 {
    58.5
}
fn default_vfov() -> f64 {
    46.6
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            kind: CameraKind::Sim,
            width: default_width(),
            height: default_height(),
            hfov_deg: default_hfov(),
            vfov_deg: default_vfov(),
            color: true,
        }
    }
}

/// Driver kinds of the environment sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvKind {
    /// The simulator.
    #[default]
    Sim,
}

/// `[devices.env]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Which driver.
    #[serde(default)]
    pub kind: EnvKind,
}

/// Driver kinds of the fan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FanKind {
    /// The simulator (agitates the simulated foliage).
    #[default]
    Sim,
    /// No fan: every phase must have `fan = false`.
    None,
}

/// `[devices.fan]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FanConfig {
    /// Which driver.
    #[serde(default)]
    pub kind: FanKind,
}

/// `[acquisition]`: one DAQ acquisition fires the chirp on every DAC channel and records
/// every ADC channel synchronously.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcquisitionConfig {
    /// ADC sample rate, Hz (225 kHz = 36 MHz / 160).
    #[serde(default = "default_adc_rate")]
    pub adc_sample_rate_hz: f64,
    /// Samples recorded per channel (4500 = 20 ms at 225 kHz).
    #[serde(default = "default_samples")]
    pub samples_per_channel: usize,
    /// ADC channels (one per microphone ring).
    #[serde(default = "default_adc_channels")]
    pub adc_channels: usize,
    /// DAC channels driven with the chirp (half the transducer rings each).
    #[serde(default = "default_dac_channels")]
    pub dac_channels: usize,
    /// ADC input range, ±V.
    #[serde(default = "default_range")]
    pub adc_range_v: f64,
    /// DAC output range, ±V.
    #[serde(default = "default_range")]
    pub dac_range_v: f64,
    /// The transmit chirp.
    #[serde(default)]
    pub chirp: Chirp,
}

fn default_adc_rate() -> f64 {
    225_000.0
}
fn default_samples() -> usize {
    4500
}
fn default_adc_channels() -> usize {
    12
}
fn default_dac_channels() -> usize {
    2
}
fn default_range() -> f64 {
    10.0
}

impl Default for AcquisitionConfig {
    fn default() -> Self {
        Self {
            adc_sample_rate_hz: default_adc_rate(),
            samples_per_channel: default_samples(),
            adc_channels: default_adc_channels(),
            dac_channels: default_dac_channels(),
            adc_range_v: default_range(),
            dac_range_v: default_range(),
            chirp: Chirp::default(),
        }
    }
}

impl AcquisitionConfig {
    /// Volts per ADC count for the configured range (16-bit, two's complement).
    pub fn adc_volts_per_count(&self) -> f64 {
        self.adc_range_v / 32768.0
    }

    /// Volts per DAC count for the configured range.
    pub fn dac_volts_per_count(&self) -> f64 {
        self.dac_range_v / 32768.0
    }
}

/// One named phase of a scan: a whole raster taken under one condition.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseConfig {
    /// Name recorded with every capture (`static`, `agitated`, ...).
    pub name: String,
    /// Whether the fan runs during this phase.
    #[serde(default)]
    pub fan: bool,
}

/// `[scan]`: the rectangular raster.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanConfig {
    /// Gantry x of the first grid column, mm.
    #[serde(default = "default_origin_x")]
    pub origin_x_mm: f64,
    /// Gantry y of the first grid row, mm.
    #[serde(default = "default_origin_y")]
    pub origin_y_mm: f64,
    /// Raster width along x, mm (a multiple of `step_x_mm`).
    #[serde(default = "default_scan_width")]
    pub width_mm: f64,
    /// Raster height along y, mm (a multiple of `step_y_mm`).
    #[serde(default = "default_scan_height")]
    pub height_mm: f64,
    /// Step between columns, mm.
    #[serde(default = "default_step_x")]
    pub step_x_mm: f64,
    /// Step between rows, mm.
    #[serde(default = "default_step_y")]
    pub step_y_mm: f64,
    /// Visiting order.
    #[serde(default)]
    pub order: Order,
    /// Pause after each move for the vine to stop swinging, s.
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    /// Acoustic recordings per point.
    #[serde(default = "default_recordings")]
    pub recordings_per_point: u32,
    /// Depth frames per point.
    #[serde(default = "default_depth_frames")]
    pub depth_frames_per_point: u32,
    /// Phases, each a whole raster, in order.
    #[serde(default = "default_phases")]
    pub phases: Vec<PhaseConfig>,
}

fn default_origin_x() -> f64 {
    470.0
}
fn default_origin_y() -> f64 {
    500.0
}
fn default_scan_width() -> f64 {
    460.0
}
fn default_scan_height() -> f64 {
    400.0
}
fn default_step_x() -> f64 {
    20.0
}
fn default_step_y() -> f64 {
    50.0
}
fn default_settle() -> f64 {
    3.0
}
fn default_recordings() -> u32 {
    20
}
fn default_depth_frames() -> u32 {
    1
}
fn default_phases() -> Vec<PhaseConfig> {
    vec![PhaseConfig {
        name: "static".into(),
        fan: false,
    }]
}

impl Default for ScanConfig {
    fn default() -> Self {
        Self {
            origin_x_mm: default_origin_x(),
            origin_y_mm: default_origin_y(),
            width_mm: default_scan_width(),
            height_mm: default_scan_height(),
            step_x_mm: default_step_x(),
            step_y_mm: default_step_y(),
            order: Order::default(),
            settle_s: default_settle(),
            recordings_per_point: default_recordings(),
            depth_frames_per_point: default_depth_frames(),
            phases: default_phases(),
        }
    }
}

/// Overrides of the `[scan]` table, from CLI flags or a `control/start` request.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanOverrides {
    /// Overrides `scan.origin_x_mm`.
    pub origin_x_mm: Option<f64>,
    /// Overrides `scan.origin_y_mm`.
    pub origin_y_mm: Option<f64>,
    /// Overrides `scan.width_mm`.
    pub width_mm: Option<f64>,
    /// Overrides `scan.height_mm`.
    pub height_mm: Option<f64>,
    /// Overrides `scan.step_x_mm`.
    pub step_x_mm: Option<f64>,
    /// Overrides `scan.step_y_mm`.
    pub step_y_mm: Option<f64>,
    /// Overrides `scan.order`.
    pub order: Option<Order>,
    /// Overrides `scan.settle_s`.
    pub settle_s: Option<f64>,
    /// Overrides `scan.recordings_per_point`.
    pub recordings_per_point: Option<u32>,
    /// Overrides `scan.depth_frames_per_point`.
    pub depth_frames_per_point: Option<u32>,
    /// Overrides `scan.phases`: names of phases; a phase named `agitated` or ending in
    /// `+fan` runs the fan, unless the config already defines a phase of that name.
    pub phases: Option<Vec<String>>,
}

impl PlanOverrides {
    /// `scan` with these overrides applied.
    pub fn apply(&self, scan: &ScanConfig) -> ScanConfig {
        let mut s = scan.clone();
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f.clone() { s.$f = v; } )* };
        }
        set!(
            origin_x_mm,
            origin_y_mm,
            width_mm,
            height_mm,
            step_x_mm,
            step_y_mm,
            order,
            settle_s,
            recordings_per_point,
            depth_frames_per_point
        );
        if let Some(names) = &self.phases {
            s.phases = names
                .iter()
                .map(|n| {
                    scan.phases
                        .iter()
                        .find(|p| &p.name == n)
                        .cloned()
                        .unwrap_or_else(|| {
                            let (name, fan) = match n.strip_suffix("+fan") {
                                Some(base) => (base.to_owned(), true),
                                None => (n.clone(), n == "agitated"),
                            };
                            PhaseConfig { name, fan }
                        })
                })
                .collect();
        }
        s
    }
}

/// `[sim]`: the simulated world, shared by every `kind = "sim"` device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Scale of every simulated wait (moves, settling, acquisitions): 1 = real time,
    /// 0 = as fast as possible. Simulated timestamps always advance by the full,
    /// unscaled durations.
    #[serde(default = "default_time_scale")]
    pub time_scale: f64,
    /// Seed of the world's random numbers (noise, foliage, berries).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The scene.
    #[serde(default)]
    pub world: WorldConfig,
    /// Faults to inject, for testing the scan policy.
    #[serde(default)]
    pub faults: Vec<SimFault>,
}

fn default_time_scale() -> f64 {
    1.0
}
fn default_seed() -> u64 {
    1
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            time_scale: default_time_scale(),
            seed: default_seed(),
            world: WorldConfig::default(),
            faults: Vec::new(),
        }
    }
}

/// `[sim.world]`: the simulated vine in front of the array. Positions are in the rig frame:
/// the array at the origin facing +z, x to the right, y up, millimetres. The vine hangs
/// from the gantry carriage, so it moves with the gantry; `gantry_centre_*` is the gantry
/// position at which the vine's reference point sits on the array axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Distance from the array to the vine's reference plane, mm (thesis: 1100).
    #[serde(default = "default_vine_distance")]
    pub vine_distance_mm: f64,
    /// Gantry x at which the vine is centred on the array axis, mm.
    #[serde(default = "default_centre_x")]
    pub gantry_centre_x_mm: f64,
    /// Gantry y at which the vine is centred on the array axis, mm.
    #[serde(default = "default_centre_y")]
    pub gantry_centre_y_mm: f64,
    /// Number of berries in the bunch.
    #[serde(default = "default_berries")]
    pub berries: u32,
    /// Mean berry radius, mm.
    #[serde(default = "default_berry_radius")]
    pub berry_radius_mm: f64,
    /// Number of leaves.
    #[serde(default = "default_leaves")]
    pub leaves: u32,
    /// Mean leaf radius, mm.
    #[serde(default = "default_leaf_radius")]
    pub leaf_radius_mm: f64,
    /// Mean air temperature, °C.
    #[serde(default = "default_temperature")]
    pub temperature_c: f64,
    /// RMS of the ADC noise, counts.
    #[serde(default = "default_noise")]
    pub adc_noise_counts: f64,
    /// Leaf sway amplitude with the fan on, mm.
    #[serde(default = "default_sway")]
    pub fan_sway_mm: f64,
    /// Depth camera position in the rig frame, mm (it looks along +z).
    #[serde(default = "default_camera_pos")]
    pub camera_position_mm: [f64; 3],
}

fn default_vine_distance() -> f64 {
    1100.0
}
fn default_centre_x() -> f64 {
    700.0
}
fn default_centre_y() -> f64 {
    700.0
}
fn default_berries() -> u32 {
    120
}
fn default_berry_radius() -> f64 {
    8.0
}
fn default_leaves() -> u32 {
    14
}
fn default_leaf_radius() -> f64 {
    60.0
}
fn default_temperature() -> f64 {
    23.0
}
fn default_noise() -> f64 {
    20.0
}
fn default_sway() -> f64 {
    15.0
}
fn default_camera_pos() -> [f64; 3] {
    [0.0, 150.0, 0.0]
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            vine_distance_mm: default_vine_distance(),
            gantry_centre_x_mm: default_centre_x(),
            gantry_centre_y_mm: default_centre_y(),
            berries: default_berries(),
            berry_radius_mm: default_berry_radius(),
            leaves: default_leaves(),
            leaf_radius_mm: default_leaf_radius(),
            temperature_c: default_temperature(),
            adc_noise_counts: default_noise(),
            fan_sway_mm: default_sway(),
            camera_position_mm: default_camera_pos(),
        }
    }
}

/// A fault the simulator injects: the `nth` call (from 0) of `device`'s operation fails.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFault {
    /// Device role: `daq`, `gantry`, `camera`, `env` or `fan`.
    pub device: String,
    /// Which call fails, counting that device's acquisitions (or moves, captures, reads).
    pub nth: u64,
    /// Shared error kind to report: `timeout`, `disconnected`, `protocol`, `device_fault`, ...
    pub kind: String,
}

/// MCAP compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Compression {
    /// zstd chunks (default).
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// `[recording]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Directory for MCAP files, one per scan (relative to the working directory).
    #[serde(default = "default_out_dir")]
    pub out_dir: PathBuf,
    /// Chunk compression.
    #[serde(default)]
    pub compression: Compression,
    /// Target uncompressed chunk size, bytes.
    #[serde(default = "default_chunk")]
    pub chunk_size_bytes: u64,
    /// Messages queued between the scan and the writer; when full the scan waits.
    #[serde(default = "default_queue")]
    pub queue_depth: usize,
}

fn default_out_dir() -> PathBuf {
    PathBuf::from("scans")
}
fn default_chunk() -> u64 {
    4 * 1024 * 1024
}
fn default_queue() -> usize {
    64
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            out_dir: default_out_dir(),
            compression: Compression::Zstd,
            chunk_size_bytes: default_chunk(),
            queue_depth: default_queue(),
        }
    }
}

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    /// Embedded peer: no router needed (default).
    #[default]
    Peer,
    /// Client of a router named in `connect`.
    Client,
}

/// `[zenoh]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// Publish live and serve control; `false` records only.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Session mode.
    #[serde(default)]
    pub mode: ZenohMode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    #[serde(default = "default_listen")]
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    #[serde(default)]
    pub connect: Vec<String>,
    /// Multicast scouting (off by default: clients connect to `listen`).
    #[serde(default)]
    pub multicast_scouting: bool,
    /// Live messages queued per stream before the oldest is dropped.
    #[serde(default = "default_live_queue")]
    pub live_queue_depth: usize,
}

fn default_listen() -> Vec<String> {
    vec!["tcp/127.0.0.1:7447".into()]
}
fn default_live_queue() -> usize {
    8
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: ZenohMode::Peer,
            listen: default_listen(),
            connect: Vec::new(),
            multicast_scouting: false,
            live_queue_depth: default_live_queue(),
        }
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be a positive number (got {v})"),
        ))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be zero or positive (got {v})"),
        ))
    }
}

impl Config {
    /// Checks everything types cannot, including the default scan plan against the
    /// gantry envelope. Returns the first problem found.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_rig_name(&self.rig.name).map_err(|r| ConfigError::new("rig.name", r))?;
        let g = &self.devices.gantry;
        positive("devices.gantry.feed_rate_mm_min", g.feed_rate_mm_min)?;
        positive("devices.gantry.acceleration_mm_s2", g.acceleration_mm_s2)?;
        positive("devices.gantry.move_timeout_s", g.move_timeout_s)?;
        let e = &g.envelope;
        if !(e.x_min_mm.is_finite() && e.x_max_mm.is_finite() && e.x_min_mm < e.x_max_mm) {
            return Err(ConfigError::new(
                "devices.gantry.envelope",
                format!(
                    "x_min_mm ({}) must be below x_max_mm ({})",
                    e.x_min_mm, e.x_max_mm
                ),
            ));
        }
        if !(e.y_min_mm.is_finite() && e.y_max_mm.is_finite() && e.y_min_mm < e.y_max_mm) {
            return Err(ConfigError::new(
                "devices.gantry.envelope",
                format!(
                    "y_min_mm ({}) must be below y_max_mm ({})",
                    e.y_min_mm, e.y_max_mm
                ),
            ));
        }
        positive("devices.daq.timeout_s", self.devices.daq.timeout_s)?;
        let c = &self.devices.camera;
        if c.width == 0 || c.height == 0 {
            return Err(ConfigError::new(
                "devices.camera",
                "width and height must be non-zero",
            ));
        }
        for (k, v) in [
            ("devices.camera.hfov_deg", c.hfov_deg),
            ("devices.camera.vfov_deg", c.vfov_deg),
        ] {
            positive(k, v)?;
            if v >= 180.0 {
                return Err(ConfigError::new(k, format!("must be below 180 (got {v})")));
            }
        }
        self.validate_acquisition()?;
        non_negative("sim.time_scale", self.sim.time_scale)?;
        let w = &self.sim.world;
        positive("sim.world.vine_distance_mm", w.vine_distance_mm)?;
        positive("sim.world.berry_radius_mm", w.berry_radius_mm)?;
        positive("sim.world.leaf_radius_mm", w.leaf_radius_mm)?;
        non_negative("sim.world.adc_noise_counts", w.adc_noise_counts)?;
        non_negative("sim.world.fan_sway_mm", w.fan_sway_mm)?;
        for (i, f) in self.sim.faults.iter().enumerate() {
            if !["daq", "gantry", "camera", "env", "fan"].contains(&f.device.as_str()) {
                return Err(ConfigError::new(
                    format!("sim.faults[{i}].device"),
                    format!("`{}` is not one of daq, gantry, camera, env, fan", f.device),
                ));
            }
        }
        if self.recording.chunk_size_bytes == 0 {
            return Err(ConfigError::new(
                "recording.chunk_size_bytes",
                "must be non-zero",
            ));
        }
        if self.recording.queue_depth == 0 {
            return Err(ConfigError::new(
                "recording.queue_depth",
                "must be non-zero",
            ));
        }
        if self.zenoh.live_queue_depth == 0 {
            return Err(ConfigError::new(
                "zenoh.live_queue_depth",
                "must be non-zero",
            ));
        }
        if self.zenoh.enabled
            && self.zenoh.mode == ZenohMode::Client
            && self.zenoh.connect.is_empty()
        {
            return Err(ConfigError::new(
                "zenoh.connect",
                "client mode needs at least one endpoint",
            ));
        }
        self.validate_scan(&self.scan)?;
        Ok(())
    }

    fn validate_acquisition(&self) -> Result<(), ConfigError> {
        let a = &self.acquisition;
        positive("acquisition.adc_sample_rate_hz", a.adc_sample_rate_hz)?;
        positive("acquisition.adc_range_v", a.adc_range_v)?;
        positive("acquisition.dac_range_v", a.dac_range_v)?;
        if a.samples_per_channel == 0 {
            return Err(ConfigError::new(
                "acquisition.samples_per_channel",
                "must be non-zero",
            ));
        }
        if a.adc_channels == 0 {
            return Err(ConfigError::new(
                "acquisition.adc_channels",
                "must be non-zero",
            ));
        }
        if a.dac_channels == 0 {
            return Err(ConfigError::new(
                "acquisition.dac_channels",
                "must be non-zero",
            ));
        }
        let ch = &a.chirp;
        positive("acquisition.chirp.start_hz", ch.start_hz)?;
        positive("acquisition.chirp.end_hz", ch.end_hz)?;
        positive("acquisition.chirp.duration_s", ch.duration_s)?;
        positive("acquisition.chirp.sample_rate_hz", ch.sample_rate_hz)?;
        if !(ch.amplitude > 0.0 && ch.amplitude <= 1.0) {
            return Err(ConfigError::new(
                "acquisition.chirp.amplitude",
                format!("must be in (0, 1] of full scale (got {})", ch.amplitude),
            ));
        }
        let nyquist = ch.sample_rate_hz / 2.0;
        if ch.start_hz.max(ch.end_hz) >= nyquist {
            return Err(ConfigError::new(
                "acquisition.chirp",
                format!("frequencies must stay below the DAC Nyquist frequency {nyquist} Hz"),
            ));
        }
        let record_s = a.samples_per_channel as f64 / a.adc_sample_rate_hz;
        if ch.duration_s >= record_s {
            return Err(ConfigError::new(
                "acquisition.chirp.duration_s",
                format!(
                    "{} s does not fit in the {record_s} s record",
                    ch.duration_s
                ),
            ));
        }
        Ok(())
    }

    /// Checks a scan table (the config's own or one with overrides applied) against the
    /// devices: the plan itself, fan phases without a fan, depth frames without a camera.
    pub fn validate_scan(&self, scan: &ScanConfig) -> Result<ScanPlan, ConfigError> {
        let plan = ScanPlan::from_config(scan, &self.devices.gantry.envelope)?;
        if self.devices.fan.kind == FanKind::None {
            if let Some((i, p)) = scan.phases.iter().enumerate().find(|(_, p)| p.fan) {
                return Err(ConfigError::new(
                    format!("scan.phases[{i}].fan"),
                    format!(
                        "phase `{}` needs the fan but devices.fan.kind is \"none\"",
                        p.name
                    ),
                ));
            }
        }
        if self.devices.camera.kind == CameraKind::None && scan.depth_frames_per_point > 0 {
            return Err(ConfigError::new(
                "scan.depth_frames_per_point",
                "must be 0 when devices.camera.kind is \"none\"",
            ));
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Config {
        Config::with_rig("sim")
    }

    #[test]
    fn defaults_are_valid() {
        base().validate().unwrap();
    }

    #[test]
    fn bad_rig_name_names_the_key() {
        let mut c = base();
        c.rig.name = "a/b".into();
        assert_eq!(c.validate().unwrap_err().key, "rig.name");
    }

    #[test]
    fn fan_phase_without_fan_is_rejected() {
        let mut c = base();
        c.devices.fan.kind = FanKind::None;
        c.scan.phases.push(PhaseConfig {
            name: "agitated".into(),
            fan: true,
        });
        assert_eq!(c.validate().unwrap_err().key, "scan.phases[1].fan");
    }

    #[test]
    fn chirp_longer_than_record_is_rejected() {
        let mut c = base();
        c.acquisition.samples_per_channel = 100;
        assert_eq!(
            c.validate().unwrap_err().key,
            "acquisition.chirp.duration_s"
        );
    }

    #[test]
    fn overrides_replace_only_what_they_name() {
        let o = PlanOverrides {
            step_x_mm: Some(40.0),
            phases: Some(vec![
                "static".into(),
                "agitated".into(),
                "breeze+fan".into(),
            ]),
            ..Default::default()
        };
        let s = o.apply(&ScanConfig::default());
        assert_eq!(s.step_x_mm, 40.0);
        assert_eq!(s.step_y_mm, 50.0);
        assert_eq!(
            s.phases,
            vec![
                PhaseConfig {
                    name: "static".into(),
                    fan: false
                },
                PhaseConfig {
                    name: "agitated".into(),
                    fan: true
                },
                PhaseConfig {
                    name: "breeze".into(),
                    fan: true
                },
            ]
        );
    }

    #[test]
    fn unknown_keys_are_rejected_by_serde() {
        let err = serde_json::from_str::<ScanConfig>(r#"{"step_z_mm": 3}"#).unwrap_err();
        assert!(err.to_string().contains("step_z_mm"), "{err}");
    }
}
