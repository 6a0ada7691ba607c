//! `[devices.env]` keys of the TEMPer driver (`kind = "temper"`; the table minus its
//! common keys `kind` and `timeout_s`, which the daemon reads itself).
//!
//! ```toml
//! [devices.env]
//! kind = "temper"
//! vendor_id = 0x413d        # defaults: the TEMPerHUM (TEMPerX_V3.1)
//! product_id = 0x2107
//! interface = 1
//! serial = "…"              # or path = "/dev/hidraw3"; neither: the first one found
//! read_timeout_s = 1.0
//! temperature_offset_c = -0.4
//! ```

use crate::assumptions::DEFAULT_INTERFACE;
use crate::transport::HidTarget;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use vinescan_protocol::config::bounds::{self, FloatRange};
use vinescan_protocol::config::ConfigError;

/// Prefix of every key in messages.
const KEY: &str = "devices.env";

/// The TEMPerHUM's USB vendor id.
pub const DEFAULT_VENDOR_ID: u16 = 0x413d;
/// The TEMPerHUM's USB product id.
pub const DEFAULT_PRODUCT_ID: u16 = 0x2107;

/// Deadlines of one report, s.
pub const READ_TIMEOUT_S: FloatRange = FloatRange::closed(0.05, 10.0, "s");
/// Deadlines of opening (enumeration, open, firmware query), s.
pub const OPEN_TIMEOUT_S: FloatRange = FloatRange::closed(0.1, 60.0, "s");
/// Temperature calibration offsets, °C.
pub const TEMPERATURE_OFFSET_C: FloatRange = FloatRange::closed(-10.0, 10.0, "°C");
/// Humidity calibration offsets, %RH.
pub const HUMIDITY_OFFSET_PCT: FloatRange = FloatRange::closed(-20.0, 20.0, "%");

/// The TEMPer driver's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperConfig {
    /// USB vendor id (default 0x413d, the TEMPerHUM's).
    #[serde(default = "default_vendor_id")]
    pub vendor_id: u16,
    /// USB product id (default 0x2107, the TEMPerHUM's).
    #[serde(default = "default_product_id")]
    pub product_id: u16,
    /// USB interface the sensor answers on (0 to 15; default 1; interface 0 is the
    /// stick's keyboard). hidapi's hidraw backend (Linux) reports interface numbers;
    /// a platform that does not (-1) never matches.
    #[serde(default = "default_interface")]
    pub interface: u8,
    /// Only the stick with this USB serial number string (most TEMPerHUMs have none;
    /// then use `path`). Not together with `path`.
    #[serde(default)]
    pub serial: Option<String>,
    /// Only the stick at this HID path, e.g. `/dev/hidraw3` (changes on re-plugging;
    /// a udev symlink is steadier). Not together with `serial`.
    #[serde(default)]
    pub path: Option<String>,
    /// Deadline of each report written or read, s (0.05 to 10; default 1). A reading
    /// writes one report and reads one, so keep it under half of the table's
    /// `timeout_s` (the daemon's deadline of a whole reading, default 2 s).
    #[serde(default = "default_read_timeout_s")]
    pub read_timeout_s: f64,
    /// Deadline of opening: finding the stick, opening it and reading its firmware
    /// name, s (0.1 to 60, at least twice `read_timeout_s`; default 5).
    #[serde(default = "default_open_timeout_s")]
    pub open_timeout_s: f64,
    /// Added to every temperature read, °C (−10 to 10; default 0): the calibration
    /// against a reference thermometer.
    #[serde(default)]
    pub temperature_offset_c: f64,
    /// Added to every relative humidity read, % (−20 to 20; default 0); the result is
    /// clamped to 0–100 %.
    #[serde(default)]
    pub humidity_offset_pct: f64,
}

fn default_vendor_id() -> u16 {
    DEFAULT_VENDOR_ID
}
fn default_product_id() -> u16 {
    DEFAULT_PRODUCT_ID
}
fn default_interface() -> u8 {
    DEFAULT_INTERFACE
}
fn default_read_timeout_s() -> f64 {
    1.0
}
fn default_open_timeout_s() -> f64 {
    5.0
}

impl Default for TemperConfig {
    fn default() -> Self {
        Self {
            vendor_id: DEFAULT_VENDOR_ID,
            product_id: DEFAULT_PRODUCT_ID,
            interface: DEFAULT_INTERFACE,
            serial: None,
            path: None,
            read_timeout_s: default_read_timeout_s(),
            open_timeout_s: default_open_timeout_s(),
            temperature_offset_c: 0.0,
            humidity_offset_pct: 0.0,
        }
    }
}

impl TemperConfig {
    /// Checks every value, naming the key (`devices.env.read_timeout_s`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.vendor_id == 0 {
            return Err(ConfigError::new(
                format!("{KEY}.vendor_id"),
                "must be a USB vendor id (not 0)",
            ));
        }
        if self.product_id == 0 {
            return Err(ConfigError::new(
                format!("{KEY}.product_id"),
                "must be a USB product id (not 0)",
            ));
        }
        bounds::int(&format!("{KEY}.interface"), self.interface, 0, 15)?;
        for (k, v) in [("serial", &self.serial), ("path", &self.path)] {
            if v.as_deref().is_some_and(|s| s.trim().is_empty()) {
                return Err(ConfigError::new(
                    format!("{KEY}.{k}"),
                    "must not be empty (leave it out to take the first stick found)",
                ));
            }
        }
        if self.serial.is_some() && self.path.is_some() {
            return Err(ConfigError::new(
                format!("{KEY}.path"),
                "give `serial` or `path`, not both",
            ));
        }
        bounds::float(
            &format!("{KEY}.read_timeout_s"),
            self.read_timeout_s,
            READ_TIMEOUT_S,
        )?;
        bounds::float(
            &format!("{KEY}.open_timeout_s"),
            self.open_timeout_s,
            OPEN_TIMEOUT_S,
        )?;
        if self.open_timeout_s < 2.0 * self.read_timeout_s {
            return Err(ConfigError::new(
                format!("{KEY}.open_timeout_s"),
                format!(
                    "must be at least twice read_timeout_s ({} s): opening writes and reads \
                     reports too, got {} s",
                    bounds::show(self.read_timeout_s),
                    bounds::show(self.open_timeout_s)
                ),
            ));
        }
        bounds::float(
            &format!("{KEY}.temperature_offset_c"),
            self.temperature_offset_c,
            TEMPERATURE_OFFSET_C,
        )?;
        bounds::float(
            &format!("{KEY}.humidity_offset_pct"),
            self.humidity_offset_pct,
            HUMIDITY_OFFSET_PCT,
        )?;
        Ok(())
    }

    /// The device the config names.
    pub fn target(&self) -> HidTarget {
        HidTarget {
            vendor_id: self.vendor_id,
            product_id: self.product_id,
            interface: Some(self.interface),
            serial: self.serial.clone(),
            path: self.path.clone(),
        }
    }

    /// `read_timeout_s` as a duration.
    pub fn read_timeout(&self) -> Duration {
        secs(self.read_timeout_s)
    }

    /// `open_timeout_s` as a duration.
    pub fn open_timeout(&self) -> Duration {
        secs(self.open_timeout_s)
    }
}

/// A duration from validated seconds (never panics: out of range becomes 1 s).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_table_is_the_temperhum() {
        let c: TemperConfig = toml::from_str("").unwrap();
        assert_eq!(c, TemperConfig::default());
        assert_eq!(
            (c.vendor_id, c.product_id, c.interface),
            (0x413d, 0x2107, 1)
        );
        c.validate().unwrap();
        assert_eq!(c.target().to_string(), "413d:2107 interface 1");
    }

    #[test]
    fn the_full_table_parses_with_hex_ids() {
        let c: TemperConfig = toml::from_str(
            r#"
            vendor_id = 0x1a86
            product_id = 0xe025
            interface = 1
            path = "/dev/hidraw3"
            read_timeout_s = 0.5
            open_timeout_s = 2
            temperature_offset_c = -0.4
            humidity_offset_pct = 1.5
            "#,
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(c.target().path.as_deref(), Some("/dev/hidraw3"));
        assert_eq!(c.read_timeout(), Duration::from_millis(500));
        assert!(toml::from_str::<TemperConfig>("timeout = 1").is_err());
        assert!(toml::from_str::<TemperConfig>("vendor_id = 70000").is_err());
    }

    #[test]
    fn every_value_is_bounded_by_its_full_key() {
        type Change = Box<dyn Fn(&mut TemperConfig)>;
        let cases: Vec<(&str, Change)> = vec![
            ("devices.env.vendor_id", Box::new(|c| c.vendor_id = 0)),
            ("devices.env.product_id", Box::new(|c| c.product_id = 0)),
            ("devices.env.interface", Box::new(|c| c.interface = 16)),
            (
                "devices.env.serial",
                Box::new(|c| c.serial = Some(" ".into())),
            ),
            (
                "devices.env.path",
                Box::new(|c| c.path = Some(String::new())),
            ),
            (
                "devices.env.path",
                Box::new(|c| {
                    c.serial = Some("A".into());
                    c.path = Some("/dev/hidraw0".into());
                }),
            ),
            (
                "devices.env.read_timeout_s",
                Box::new(|c| c.read_timeout_s = 0.0),
            ),
            (
                "devices.env.read_timeout_s",
                Box::new(|c| c.read_timeout_s = f64::NAN),
            ),
            (
                "devices.env.open_timeout_s",
                Box::new(|c| c.open_timeout_s = 1e9),
            ),
            (
                "devices.env.open_timeout_s",
                Box::new(|c| c.open_timeout_s = 1.5),
            ),
            (
                "devices.env.temperature_offset_c",
                Box::new(|c| c.temperature_offset_c = 11.0),
            ),
            (
                "devices.env.humidity_offset_pct",
                Box::new(|c| c.humidity_offset_pct = f64::INFINITY),
            ),
        ];
        for (key, change) in cases {
            let mut c = TemperConfig::default();
            change(&mut c);
            let e = c.validate().unwrap_err();
            assert_eq!(e.key, key, "{e:?}");
        }
    }
}
