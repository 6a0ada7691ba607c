//! `[sim]`: the simulated world, shared by every `kind = "sim"` device.

use super::bounds::{self, FloatRange, COORDINATE_MM};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Time scales, real seconds per simulated second.
pub const TIME_SCALE: FloatRange = FloatRange::closed(0.0, 10.0, "");
/// Most injected faults.
pub const MAX_FAULTS: usize = 1000;
/// Device roles that accept injected faults.
pub const FAULT_DEVICES: [&str; 5] = ["daq", "gantry", "camera", "env", "fan"];

/// `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Scale of every simulated wait (moves, settling, acquisitions), 0 to 10: 1 = real
    /// time, 0 = as fast as possible. Simulated timestamps always advance by the full,
    /// unscaled durations. Device deadlines are real time, multiplied by the scale
    /// when it is above 1.
    #[serde(default = "default_time_scale")]
    pub time_scale: f64,
    /// Seed of the world's random numbers (noise, foliage, berries).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The scene.
    #[serde(default)]
    pub world: WorldConfig,
    /// Faults to inject, for testing the scan policy (at most 1000).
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

impl SimConfig {
    /// Checks the time scale, the world and the faults' devices.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::float("sim.time_scale", self.time_scale, TIME_SCALE)?;
        self.world.validate()?;
        bounds::int("sim.faults", self.faults.len(), 0, MAX_FAULTS)?;
        for (i, f) in self.faults.iter().enumerate() {
            if !FAULT_DEVICES.contains(&f.device.as_str()) {
                return Err(ConfigError::new(
                    format!("sim.faults[{i}].device"),
                    format!(
                        "`{}` is not one of {}",
                        f.device.escape_debug(),
                        FAULT_DEVICES.join(", ")
                    ),
                ));
            }
            bounds::int(&format!("sim.faults[{i}].nth"), f.nth, 0, MAX_FAULT_NTH)?;
            if let Some(p) = f.probability {
                let key = format!("sim.faults[{i}].probability");
                bounds::float(&key, p, FloatRange::closed(0.0, 1.0, ""))?;
                if p <= 0.0 {
                    return Err(ConfigError::new(key, "must be above 0 (got 0)"));
                }
            }
        }
        Ok(())
    }
}

/// `[sim.world]`: the simulated vine in front of the array. Positions are in the rig frame:
/// the array at the origin facing +z, x to the right, y up, millimetres. The vine hangs
/// from the gantry carriage, so it moves with the gantry; `gantry_centre_*` is the gantry
/// position at which the vine's reference point sits on the array axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Distance from the array to the vine's reference plane, mm (100 to 10000; thesis:
    /// 1100).
    #[serde(default = "default_vine_distance")]
    pub vine_distance_mm: f64,
    /// Gantry x at which the vine is centred on the array axis, mm (±10000).
    #[serde(default = "default_centre_x")]
    pub gantry_centre_x_mm: f64,
    /// Gantry y at which the vine is centred on the array axis, mm (±10000).
    #[serde(default = "default_centre_y")]
    pub gantry_centre_y_mm: f64,
    /// Number of berries in the bunch (0 to 2000).
    #[serde(default = "default_berries")]
    pub berries: u32,
    /// Mean berry radius, mm (1 to 50).
    #[serde(default = "default_berry_radius")]
    pub berry_radius_mm: f64,
    /// Number of leaves (0 to 500).
    #[serde(default = "default_leaves")]
    pub leaves: u32,
    /// Mean leaf radius, mm (1 to 500).
    #[serde(default = "default_leaf_radius")]
    pub leaf_radius_mm: f64,
    /// Nearest distance of a leaf centre from the array, mm (100 to 10000, at most
    /// `leaf_distance_max_mm`; thesis: the canopy ≈ 500–900 mm, in front of the bunch).
    #[serde(default = "default_leaf_distance_min")]
    pub leaf_distance_min_mm: f64,
    /// Farthest distance of a leaf centre from the array, mm (100 to 10000).
    #[serde(default = "default_leaf_distance_max")]
    pub leaf_distance_max_mm: f64,
    /// Mean air temperature, °C (−40 to 60).
    #[serde(default = "default_temperature")]
    pub temperature_c: f64,
    /// RMS of the ADC noise, counts (0 to 10000).
    #[serde(default = "default_noise")]
    pub adc_noise_counts: f64,
    /// Leaf sway amplitude with the fan on, mm (0 to 500).
    #[serde(default = "default_sway")]
    pub fan_sway_mm: f64,
    /// The simulated DAQ's echo model: `array` (every transducer → scatterer →
    /// microphone path of the thesis's array, the default) or `simple` (a point
    /// transmitter and a Gaussian beam, faster and coarser).
    #[serde(default)]
    pub echo_model: EchoModelKind,
    /// Where the leaves' shadows on the berries are taken, `array` echo model only:
    /// `rest` (the leaves' rest positions at every recording of a point, the default) or
    /// `swaying` (where each leaf is at each recording).
    #[serde(default)]
    pub shadows: ShadowMotion,
}

/// `sim.world.shadows`: whether the berries' shadows follow the leaves' sway.
///
/// The shadow test is geometric (lines from 17 aperture points), but at 45–60 kHz a
/// 120 mm leaf 500–900 mm from the array is only a few Fresnel zones wide (√(λ·d) ≈
/// 40–70 mm), so its real shadow is blurred over several centimetres and flickers far
/// less under a 15 mm sway than lines cut by its edge do. `rest` keeps the mean shadow
/// (assumption); `swaying` shows the geometric worst case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShadowMotion {
    /// Shadows from the leaves' rest positions.
    #[default]
    Rest,
    /// Shadows from where the leaves are at each recording.
    Swaying,
}

/// `sim.world.echo_model`: which echo model the simulated DAQ runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EchoModelKind {
    /// A point transmitter at the array centre, one Gaussian beam, no band-pass.
    Simple,
    /// The array: 160 transducers and 204 microphones on their rings, every path.
    #[default]
    Array,
}

/// Most berries in the simulated bunch.
pub const MAX_BERRIES: u32 = 2000;
/// Most simulated leaves.
pub const MAX_LEAVES: u32 = 500;

fn default_vine_distance() -> f64 {
    1100.0
}
fn default_centre_x() -> f64 {
    700.0
}
fn default_centre_y() -> f64 {
    700.0
}
// The default scene mirrors the thesis's experiment (ch. 5 §3; FACTS "The lab rig" and
// Table 2): a bunch of ≈ 580 mL of berries (convex hull ≈ 1200 mL) hanging 1100 mm from
// the array behind a canopy of leaves ≈ 500–900 mm from it. Assumption: the thesis
// gives neither the berry count nor their size, nor the leaves' count or size; 140
// berries of 10 mm mean radius (±10 %) give 4/3·π·10³·1.01·140 ≈ 590 mL (seed 1: 590
// mL); drawn together towards the bunch's axis, their convex hull comes to ≈ 1160 mL
// (simulator/src/scene.rs, `settle`); 20 leaves of 60 mm radius make the canopy.
fn default_berries() -> u32 {
    140
}
fn default_berry_radius() -> f64 {
    10.0
}
fn default_leaves() -> u32 {
    20
}
fn default_leaf_radius() -> f64 {
    60.0
}
fn default_leaf_distance_min() -> f64 {
    500.0
}
fn default_leaf_distance_max() -> f64 {
    900.0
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
            leaf_distance_min_mm: default_leaf_distance_min(),
            leaf_distance_max_mm: default_leaf_distance_max(),
            temperature_c: default_temperature(),
            adc_noise_counts: default_noise(),
            fan_sway_mm: default_sway(),
            echo_model: EchoModelKind::default(),
            shadows: ShadowMotion::default(),
        }
    }
}

impl WorldConfig {
    /// Checks every number of the scene.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let k = |name: &str| format!("sim.world.{name}");
        bounds::float(
            &k("vine_distance_mm"),
            self.vine_distance_mm,
            FloatRange::closed(100.0, 10_000.0, "mm"),
        )?;
        bounds::float(
            &k("gantry_centre_x_mm"),
            self.gantry_centre_x_mm,
            COORDINATE_MM,
        )?;
        bounds::float(
            &k("gantry_centre_y_mm"),
            self.gantry_centre_y_mm,
            COORDINATE_MM,
        )?;
        bounds::int(&k("berries"), self.berries, 0, MAX_BERRIES)?;
        bounds::float(
            &k("berry_radius_mm"),
            self.berry_radius_mm,
            FloatRange::closed(1.0, 50.0, "mm"),
        )?;
        bounds::int(&k("leaves"), self.leaves, 0, MAX_LEAVES)?;
        bounds::float(
            &k("leaf_radius_mm"),
            self.leaf_radius_mm,
            FloatRange::closed(1.0, 500.0, "mm"),
        )?;
        let distance = FloatRange::closed(100.0, 10_000.0, "mm");
        bounds::float(
            &k("leaf_distance_min_mm"),
            self.leaf_distance_min_mm,
            distance,
        )?;
        bounds::float(
            &k("leaf_distance_max_mm"),
            self.leaf_distance_max_mm,
            distance,
        )?;
        if self.leaf_distance_min_mm > self.leaf_distance_max_mm {
            return Err(ConfigError::new(
                k("leaf_distance_min_mm"),
                format!(
                    "{} mm is beyond sim.world.leaf_distance_max_mm ({} mm)",
                    self.leaf_distance_min_mm, self.leaf_distance_max_mm
                ),
            ));
        }
        bounds::float(
            &k("temperature_c"),
            self.temperature_c,
            FloatRange::closed(-40.0, 60.0, "°C"),
        )?;
        bounds::float(
            &k("adc_noise_counts"),
            self.adc_noise_counts,
            FloatRange::closed(0.0, 10_000.0, "counts"),
        )?;
        bounds::float(
            &k("fan_sway_mm"),
            self.fan_sway_mm,
            FloatRange::closed(0.0, 500.0, "mm"),
        )?;
        Ok(())
    }
}

/// A fault the simulator injects: the `nth` call (from 0) of `device`'s operation fails,
/// or with `probability` each call at random (the vocabulary of `kind` is in the
/// simulator's `faults` module).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFault {
    /// Device role: `daq`, `gantry`, `camera`, `env` or `fan`.
    pub device: String,
    /// Which call fails, counting that device's acquisitions (or moves, captures, reads);
    /// 0 to 10¹². Ignored with `probability`.
    #[serde(default)]
    pub nth: u64,
    /// What goes wrong: `transfer_error`, `timeout`, `short_read`, `frame_drop`, `alarm`,
    /// `disconnect`, `sensor_missing`, `hang`, or any shared error kind name.
    pub kind: String,
    /// Instead of `nth`: every call fails with this probability (above 0, at most 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// Seed of the random draws of `probability` (the same seed, the same calls fail).
    #[serde(default)]
    pub seed: u64,
}

/// The largest `sim.faults[].nth`.
pub const MAX_FAULT_NTH: u64 = 1_000_000_000_000;
