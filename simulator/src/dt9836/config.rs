//! `[emulators.dt9836]`: what the emulated board looks like.

use super::faults::Dt9836Fault;
use crate::emulator_faults::EmulatorFault;
use serde::{Deserialize, Serialize};
use vinescan_protocol::config::ConfigError;

/// Configuration of the DT9836 board emulator. Every key has a default, so an empty
/// `[emulators.dt9836]` table is a fresh 12-channel board waiting for its firmware.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dt9836EmulatorConfig {
    /// The serial number in EEPROM bytes 8–11, 8 hex digits, the bytes in stored order
    /// (the form `vinescan daq info` prints and `devices.daq.serial` takes).
    #[serde(default = "default_serial")]
    pub serial: String,
    /// Whether the board starts with its firmware running (0867:3698). Default false:
    /// it enumerates pre-firmware as 0867:9836 and needs the loader and firmware.
    #[serde(default)]
    pub firmware_loaded: bool,
    /// The version id register (0x020), bits 0–2: 0x4 = 12 A/D channels with DACs,
    /// 0x6 = 6 channels with DACs (another code gives a board the driver must refuse;
    /// the emulator then models 12 channels).
    #[serde(default = "default_version")]
    pub version_id: u16,
    /// How long the board is off the bus when it re-enumerates (after its firmware
    /// download, or a `disconnect`/`reenumerate` fault), ms of tokio time (real time,
    /// or the paused clock of a test runtime). 0 to [`MAX_REENUMERATE_MS`].
    #[serde(default = "default_reenumerate")]
    pub reenumerate_ms: u64,
    /// Input FIFO depth, samples (all channels together): how far the host's reads of
    /// 0x82 may lag the conversions before the FIFO overflows. [`MIN_FIFO_SAMPLES`] to
    /// [`MAX_FIFO_SAMPLES`].
    #[serde(default = "default_fifo")]
    pub input_fifo_samples: usize,
    /// Faults to inject, each armed after its `after_transfers` transfers, or at random
    /// at each transfer with its `probability`.
    #[serde(default)]
    pub faults: Vec<EmulatorFault<Dt9836Fault>>,
}

/// Longest re-enumeration delay accepted, ms.
pub const MAX_REENUMERATE_MS: u64 = 60_000;
/// Smallest input FIFO accepted, samples.
pub const MIN_FIFO_SAMPLES: usize = 64;
/// Largest input FIFO accepted, samples.
pub const MAX_FIFO_SAMPLES: usize = 1 << 24;
/// Most faults a config may list (the same for every emulator).
pub use crate::emulator_faults::MAX_EMULATOR_FAULTS as MAX_FAULTS;

fn default_serial() -> String {
    "00123456".into()
}
fn default_version() -> u16 {
    0x4
}
fn default_reenumerate() -> u64 {
    1000
}
fn default_fifo() -> usize {
    // Assumption: the doc gives no FIFO depth; 64 Ki samples.
    65_536
}

impl Default for Dt9836EmulatorConfig {
    fn default() -> Self {
        Self {
            serial: default_serial(),
            firmware_loaded: false,
            version_id: default_version(),
            reenumerate_ms: default_reenumerate(),
            input_fifo_samples: default_fifo(),
            faults: Vec::new(),
        }
    }
}

impl Dt9836EmulatorConfig {
    /// The serial number's 4 bytes as stored.
    pub fn serial_bytes(&self) -> Result<[u8; 4], ConfigError> {
        vinescan_dt9836::config::parse_serial(&self.serial)
            .map_err(|why| ConfigError::new("emulators.dt9836.serial", why))
    }

    /// Checks every value; errors name the key as `emulators.dt9836.<key>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let key = |k: &str| format!("emulators.dt9836.{k}");
        self.serial_bytes()?;
        if self.version_id > 0x7 {
            return Err(ConfigError::new(
                key("version_id"),
                format!(
                    "only bits 0-2 are known (0x4 = 12 channels, 0x6 = 6), got 0x{:X}",
                    self.version_id
                ),
            ));
        }
        if self.reenumerate_ms > MAX_REENUMERATE_MS {
            return Err(ConfigError::new(
                key("reenumerate_ms"),
                format!(
                    "at most {MAX_REENUMERATE_MS} ms (got {})",
                    self.reenumerate_ms
                ),
            ));
        }
        if !(MIN_FIFO_SAMPLES..=MAX_FIFO_SAMPLES).contains(&self.input_fifo_samples) {
            return Err(ConfigError::new(
                key("input_fifo_samples"),
                format!(
                    "must be within [{MIN_FIFO_SAMPLES}, {MAX_FIFO_SAMPLES}] (got {})",
                    self.input_fifo_samples
                ),
            ));
        }
        crate::emulator_faults::check_fault_list("emulators.dt9836", &self.faults)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_table_is_a_fresh_board() {
        let c: Dt9836EmulatorConfig = toml::from_str("").expect("parses");
        assert_eq!(c, Dt9836EmulatorConfig::default());
        assert!(!c.firmware_loaded);
        assert_eq!((c.serial.as_str(), c.version_id), ("00123456", 4));
        assert!(c.validate().is_ok());
    }

    #[test]
    fn faults_parse_and_unknown_keys_fail() {
        let c: Dt9836EmulatorConfig = toml::from_str(
            r#"
            version_id = 6
            faults = [
              { kind = "stall", endpoint = 0x82, after_transfers = 3 },
              { kind = "short_transfer" },
              { kind = "babble" },
              { kind = "disconnect", after_transfers = 10 },
              { kind = "reenumerate" },
              { kind = "fifo_overflow" },
            ]"#,
        )
        .expect("parses");
        assert_eq!(c.faults.len(), 6);
        assert_eq!(c.faults[3].fault.after_transfers(), 10);
        assert!(c.validate().is_ok());
        assert!(toml::from_str::<Dt9836EmulatorConfig>("speed = 1").is_err());
        assert!(
            toml::from_str::<Dt9836EmulatorConfig>("faults = [{ kind = \"babble\", x = 1 }]")
                .is_err()
        );
    }

    #[test]
    fn validate_names_the_key() {
        let bad = |f: fn(&mut Dt9836EmulatorConfig)| {
            let mut c = Dt9836EmulatorConfig::default();
            f(&mut c);
            c.validate().expect_err("invalid").key
        };
        assert_eq!(bad(|c| c.version_id = 0x14), "emulators.dt9836.version_id");
        assert_eq!(
            bad(|c| c.reenumerate_ms = 3_600_000),
            "emulators.dt9836.reenumerate_ms"
        );
        assert_eq!(
            bad(|c| c.input_fifo_samples = 0),
            "emulators.dt9836.input_fifo_samples"
        );
        assert_eq!(
            bad(|c| c.faults = vec![Dt9836Fault::Stall {
                endpoint: 0x02,
                after_transfers: 0
            }
            .into()]),
            "emulators.dt9836.faults[0]"
        );
    }
}
