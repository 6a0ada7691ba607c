//! The daemon configuration, as written in `configs/*.toml`, one module per table.
//!
//! Every table rejects unknown keys, so a typo is an error naming the key rather than a
//! silently ignored setting. Devices are chosen by `kind`; the keys of a device table
//! that are not the daemon's belong to that driver and are checked by it ([`driver`]),
//! as are the tables of `[emulators]`. Every number
//! has a documented, finite range ([`bounds`]); [`Config::validate`] checks them all, and
//! the plan against the envelope, before anything is opened, and names the key at fault.
//! Plans with overrides (flags, `control/start`) go through [`Config::plan_for`], the
//! same checks.

pub mod acquisition;
pub mod berries;
pub mod bounds;
pub mod devices;
pub mod driver;
mod error;
pub mod faults;
pub mod file;
pub mod foxglove;
pub mod processing;
pub mod recording;
pub mod scan;
pub mod sim;
pub mod zenoh;
pub mod zenoh_security;

pub use acquisition::AcquisitionConfig;
pub use berries::{BerriesConfig, DetectorChain};
pub use devices::{CameraConfig, DaqConfig, DevicesConfig, EnvConfig, FanConfig, GantryConfig};
pub use driver::{DriverKind, DriverSettings};
pub use error::ConfigError;
pub use faults::FaultsConfig;
pub use foxglove::FoxgloveConfig;
pub use processing::{ProcessingConfig, ProcessingMode, QualityConfig, Region, VarianceMethod};
pub use recording::{Compression, RecordingConfig};
pub use scan::{PlanOverrides, ScanConfig};
pub use sim::{EchoModelKind, ShadowMotion, SimConfig, SimFault, WorldConfig};
pub use zenoh::{ZenohConfig, ZenohMode};
pub use zenoh_security::{ControlAccess, ZenohAuth, ZenohRoles, ZenohTls};

use crate::plan::ScanPlan;
use crate::topics::validate_rig_name;
use serde::{Deserialize, Serialize};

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
    /// Automatic retries after device faults.
    #[serde(default)]
    pub faults: FaultsConfig,
    /// MCAP recording.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// Zenoh live publishing and control.
    #[serde(default)]
    pub zenoh: ZenohConfig,
    /// The live view in Foxglove (off unless `listen` is set).
    #[serde(default)]
    pub foxglove: FoxgloveConfig,
    /// Acoustic processing: recordings into volumes (thesis defaults).
    #[serde(default)]
    pub processing: ProcessingConfig,
    /// Berries in the depth frames during scans.
    #[serde(default)]
    pub berries: BerriesConfig,
    /// Device emulators the daemon starts in-process before opening the devices, by
    /// name (`[emulators.grbl]`: a GRBL board on a pseudo-terminal). Each table's keys
    /// belong to its emulator, which checks them. Remove the table and the same
    /// `[devices.*]` settings drive whatever is really there.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub emulators: std::collections::BTreeMap<String, DriverSettings>,
}

/// `[rig]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Rig name, the `<rig>` in `vinescan/<rig>/...` (letters, digits, `-`, `_`).
    pub name: String,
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
            faults: FaultsConfig::default(),
            recording: RecordingConfig::default(),
            zenoh: ZenohConfig::default(),
            foxglove: FoxgloveConfig::default(),
            processing: ProcessingConfig::default(),
            berries: BerriesConfig::default(),
            emulators: Default::default(),
        }
    }

    /// Checks everything types cannot, table by table, then the default scan plan.
    /// Returns the first problem found.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_rig_name(&self.rig.name).map_err(|r| ConfigError::new("rig.name", r))?;
        self.devices.validate()?;
        self.acquisition.validate()?;
        self.sim.validate()?;
        self.faults.validate()?;
        self.recording.validate()?;
        self.zenoh.validate()?;
        self.foxglove.validate()?;
        self.processing.validate()?;
        self.berries.validate()?;
        self.plan_for(&self.scan)?;
        Ok(())
    }

    /// The plan of a scan table (the config's own or one with overrides applied),
    /// checked against the devices: the plan itself and the soft limits, fan phases
    /// without a fan, depth frames without a camera.
    pub fn plan_for(&self, scan: &ScanConfig) -> Result<ScanPlan, ConfigError> {
        let plan = scan.plan(&self.devices.gantry.envelope)?;
        if self.devices.fan.kind.is_none() {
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
        if self.devices.camera.kind.is_none() && scan.depth_frames_per_point > 0 {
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
    use crate::plan::Phase;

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
        c.devices.fan.kind = DriverKind::none();
        c.scan.phases.push(Phase {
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

    /// The values a hostile review found accepted (and then crashing or absurd): each
    /// is refused, naming its key.
    #[test]
    fn out_of_range_values_name_their_key() {
        type Edit = fn(&mut Config);
        let cases: Vec<(Edit, &str)> = vec![
            (
                |c| c.recording.queue_depth = usize::MAX,
                "recording.queue_depth",
            ),
            (|c| c.recording.queue_depth = 0, "recording.queue_depth"),
            (
                |c| c.zenoh.live_queue_depth = usize::MAX,
                "zenoh.live_queue_depth",
            ),
            (|c| c.sim.time_scale = 1e300, "sim.time_scale"),
            (
                |c| c.devices.gantry.feed_rate_mm_min = 1e-300,
                "devices.gantry.feed_rate_mm_min",
            ),
            (
                |c| c.devices.gantry.move_timeout_s = 1e300,
                "devices.gantry.move_timeout_s",
            ),
            (|c| c.devices.daq.timeout_s = 1e300, "devices.daq.timeout_s"),
            (
                |c| c.acquisition.adc_sample_rate_hz = 1e-300,
                "acquisition.adc_sample_rate_hz",
            ),
            (
                |c| c.devices.camera.width = u32::MAX,
                "devices.camera.width",
            ),
            (|c| c.sim.world.berries = u32::MAX, "sim.world.berries"),
            (
                |c| c.sim.world.temperature_c = f64::NAN,
                "sim.world.temperature_c",
            ),
            (
                |c| c.sim.world.gantry_centre_x_mm = f64::INFINITY,
                "sim.world.gantry_centre_x_mm",
            ),
            (
                |c| c.sim.world.leaf_distance_max_mm = 50.0,
                "sim.world.leaf_distance_max_mm",
            ),
            (
                |c| c.sim.world.leaf_distance_min_mm = 1000.0,
                "sim.world.leaf_distance_min_mm",
            ),
            (
                |c| c.devices.camera.mount_mm[2] = f64::NAN,
                "devices.camera.mount_mm[2]",
            ),
            (|c| c.recording.out_dir = "".into(), "recording.out_dir"),
            (
                |c| c.zenoh.listen = vec!["not-an-endpoint".into()],
                "zenoh.listen[0]",
            ),
            (
                |c| c.devices.gantry.envelope.x_max_mm = f64::NAN,
                "devices.gantry.envelope.x_max_mm",
            ),
        ];
        for (edit, key) in cases {
            let mut c = base();
            edit(&mut c);
            let e = c.validate().unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
    }
}
