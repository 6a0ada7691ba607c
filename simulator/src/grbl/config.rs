//! `[emulators.grbl]`: what the emulated controller looks like.

use super::faults::GrblFault;
use crate::emulator_faults::EmulatorFault;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use vinescan_protocol::config::ConfigError;

/// Configuration of the GRBL 1.1 emulator. Every key but `pty` has a default; the
/// machine-specific `$` settings (`$20`, `$21`, `$22`, `$100`/`$101`, `$110`/`$111`,
/// `$120`/`$121`, `$130`/`$131`) start from these values, the rest from GRBL 1.1's
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrblEmulatorConfig {
    /// Where the pseudo-terminal's slave is symlinked (a stale symlink is replaced, a
    /// regular file is not).
    pub pty: PathBuf,
    /// Travel per axis, mm (`$130`, `$131`).
    #[serde(default = "default_travel")]
    pub travel_mm: [f64; 2],
    /// Steps per mm (`$100`, `$101`); positions are reported on this step grid.
    #[serde(default = "default_steps")]
    pub steps_per_mm: [f64; 2],
    /// Maximum rate per axis, mm/min (`$110`, `$111`).
    #[serde(default = "default_rate")]
    pub max_rate_mm_min: [f64; 2],
    /// Acceleration per axis, mm/s² (`$120`, `$121`).
    #[serde(default = "default_accel")]
    pub acceleration_mm_s2: [f64; 2],
    /// Homing seek rate, mm/min (`$25`; GRBL's default 500, 1 to 1000000): how fast the
    /// homing cycle runs to the switches.
    #[serde(default = "default_homing_seek")]
    pub homing_seek_mm_min: f64,
    /// Machine position of the rig frame's origin, mm. The world gets `MPos −
    /// origin_mm`. With homing to the +X+Y corner, machine space is `[−travel, 0]`.
    #[serde(default = "default_origin")]
    pub origin_mm: [f64; 2],
    /// Homing enabled (`$22`): power-up and resets after an alarm stay in `Alarm`
    /// until `$H` or `$X`.
    #[serde(default = "yes")]
    pub homing: bool,
    /// Soft limits (`$20`).
    #[serde(default = "yes")]
    pub soft_limits: bool,
    /// Hard limits (`$21`).
    #[serde(default = "yes")]
    pub hard_limits: bool,
    /// Soft-reset (banner again) whenever a client opens the port, as an Arduino's
    /// DTR reset does. Off by default: a pty has no DTR, the banner went out at start.
    #[serde(default)]
    pub reset_on_open: bool,
    /// Scale of real time against simulated time (0 = motion instantaneous in real
    /// time, the clock still advances by the full move time). Default: the clock's,
    /// i.e. the rig's `sim.time_scale`.
    #[serde(default)]
    pub time_scale: Option<f64>,
    /// Faults to inject, each armed after its `after_lines` lines, or at random after
    /// each line with its `probability`.
    #[serde(default)]
    pub faults: Vec<EmulatorFault<GrblFault>>,
}

fn default_travel() -> [f64; 2] {
    [1400.0, 1400.0]
}
fn default_steps() -> [f64; 2] {
    [40.0, 40.0]
}
fn default_rate() -> [f64; 2] {
    [6000.0, 6000.0]
}
fn default_accel() -> [f64; 2] {
    [200.0, 200.0]
}
fn default_homing_seek() -> f64 {
    500.0
}
fn default_origin() -> [f64; 2] {
    [-1400.0, -1400.0]
}
fn yes() -> bool {
    true
}

/// Most faults a config may list (the same for every emulator).
pub use crate::emulator_faults::MAX_EMULATOR_FAULTS as MAX_FAULTS;

impl GrblEmulatorConfig {
    /// A configuration with every default, serving at `pty`.
    pub fn new(pty: impl Into<PathBuf>) -> Self {
        Self {
            pty: pty.into(),
            travel_mm: default_travel(),
            steps_per_mm: default_steps(),
            max_rate_mm_min: default_rate(),
            acceleration_mm_s2: default_accel(),
            homing_seek_mm_min: default_homing_seek(),
            origin_mm: default_origin(),
            homing: true,
            soft_limits: true,
            hard_limits: true,
            reset_on_open: false,
            time_scale: None,
            faults: Vec::new(),
        }
    }

    /// Checks every number; errors name the key as `emulators.grbl.<key>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let key = |k: &str| format!("emulators.grbl.{k}");
        if self.pty.as_os_str().is_empty() {
            return Err(ConfigError::new(key("pty"), "must be a path"));
        }
        let ranged = |k: &str, v: [f64; 2], lo: f64, hi: f64| -> Result<(), ConfigError> {
            for (i, x) in v.iter().enumerate() {
                if !(x.is_finite() && *x >= lo && *x <= hi) {
                    return Err(ConfigError::new(
                        key(&format!("{k}[{i}]")),
                        format!("must be within [{lo}, {hi}] (got {x})"),
                    ));
                }
            }
            Ok(())
        };
        ranged("travel_mm", self.travel_mm, 1.0, 100_000.0)?;
        ranged("steps_per_mm", self.steps_per_mm, 1.0, 10_000.0)?;
        ranged("max_rate_mm_min", self.max_rate_mm_min, 1.0, 1_000_000.0)?;
        ranged(
            "acceleration_mm_s2",
            self.acceleration_mm_s2,
            1.0,
            100_000.0,
        )?;
        ranged("origin_mm", self.origin_mm, -100_000.0, 100_000.0)?;
        let seek = self.homing_seek_mm_min;
        if !(seek.is_finite() && (1.0..=1_000_000.0).contains(&seek)) {
            return Err(ConfigError::new(
                key("homing_seek_mm_min"),
                format!("must be within [1, 1000000] (got {seek})"),
            ));
        }
        if self.soft_limits && !self.homing {
            return Err(ConfigError::new(
                key("soft_limits"),
                "soft limits need homing (GRBL error:10)",
            ));
        }
        if let Some(ts) = self.time_scale {
            if !(ts.is_finite() && (0.0..=10.0).contains(&ts)) {
                return Err(ConfigError::new(
                    key("time_scale"),
                    format!("must be within [0, 10] (got {ts})"),
                ));
            }
        }
        crate::emulator_faults::check_fault_list("emulators.grbl", &self.faults)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_from_a_minimal_table() {
        let c: GrblEmulatorConfig = toml::from_str(r#"pty = "/tmp/x""#).expect("parses");
        assert_eq!(c, GrblEmulatorConfig::new("/tmp/x"));
        assert!(c.validate().is_ok());
    }

    /// A config at `/tmp/x` with the TOML list `faults`.
    fn with_faults(faults: &str) -> GrblEmulatorConfig {
        toml::from_str(&format!("pty = \"/tmp/x\"\nfaults = {faults}")).expect("parses")
    }

    #[test]
    fn faults_parse_and_unknown_keys_fail() {
        let c = with_faults(
            r#"[
              { kind = "drop_reply", after_lines = 3 },
              { kind = "alarm", code = 1, after_lines = 5 },
              { kind = "stall_status", duration_ms = 500 },
              { kind = "hang_up" },
            ]"#,
        );
        assert_eq!(c.faults.len(), 4);
        assert!(toml::from_str::<GrblEmulatorConfig>("pty = \"/x\"\nspeed = 1").is_err());
        assert!(toml::from_str::<GrblEmulatorConfig>(
            "pty = \"/x\"\nfaults = [{ kind = \"drop_reply\", bogus = 1 }]"
        )
        .is_err());
    }

    #[test]
    fn validate_names_the_key() {
        let mut c = GrblEmulatorConfig::new("/tmp/x");
        c.acceleration_mm_s2[1] = -1.0;
        let e = c.validate().expect_err("bad accel");
        assert_eq!(e.key, "emulators.grbl.acceleration_mm_s2[1]");
        let mut c = GrblEmulatorConfig::new("/tmp/x");
        c.time_scale = Some(f64::NAN);
        assert_eq!(
            c.validate().expect_err("nan").key,
            "emulators.grbl.time_scale"
        );
        let mut c = GrblEmulatorConfig::new("/tmp/x");
        c.faults.push(
            GrblFault::Alarm {
                code: 0,
                after_lines: 0,
            }
            .into(),
        );
        assert_eq!(
            c.validate().expect_err("code 0").key,
            "emulators.grbl.faults[0]"
        );
        let c = with_faults(
            r#"[
              { kind = "drop_reply", probability = 0.01 },
              { kind = "garble_line", probability = 0.5, seed = 3 },
              { kind = "alarm", code = 1, after_lines = 4, probability = 0.1 },
            ]"#,
        );
        assert_eq!(
            c.validate().expect_err("a count and a probability").key,
            "emulators.grbl.faults[2].probability"
        );
    }
}
