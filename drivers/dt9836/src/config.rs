//! `[devices.daq]` keys of the DT9836 driver (the table minus the daemon's own
//! `kind`, `timeout_s` and `setup_timeout_s`).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;
use vinescan_protocol::config::bounds::{self, FloatRange};
use vinescan_protocol::config::ConfigError;

/// Prefix of every key in messages.
const KEY: &str = "devices.daq";

/// Deadlines of one command and its answer, s.
pub const COMMAND_TIMEOUT_S: FloatRange = FloatRange::closed(0.01, 60.0, "s");
/// Margin for the A/D stream beyond the record's own duration, s.
pub const STREAM_MARGIN_S: FloatRange = FloatRange::closed(0.01, 60.0, "s");
/// How long a board may take to come back after its firmware download, s.
pub const REENUMERATE_TIMEOUT_S: FloatRange = FloatRange::closed(0.1, 120.0, "s");

/// The DT9836 driver's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dt9836Config {
    /// The board's EEPROM serial number, 8 hex digits (its 4 bytes as stored, e.g.
    /// `"00123456"`). Needed only with several boards attached; unset takes the one
    /// board there is.
    #[serde(default)]
    pub serial: Option<String>,
    /// The EZ-USB loader (Intel HEX) for a board that shows the pre-firmware product
    /// id 0x9836. The vendor's file; vinescan never ships it.
    #[serde(default)]
    pub loader: Option<PathBuf>,
    /// The board firmware (Intel HEX, the vendor's `dt9836.fw`), loaded after the
    /// loader.
    #[serde(default)]
    pub firmware: Option<PathBuf>,
    /// Deadline of one command and of its answer, s (0.01 to 60; default 5, the
    /// published driver's).
    #[serde(default = "default_command_timeout_s")]
    pub command_timeout_s: f64,
    /// How long the A/D stream may take beyond the record's duration, s (0.01 to 60;
    /// default 1).
    #[serde(default = "default_stream_margin_s")]
    pub stream_margin_s: f64,
    /// How long the board may take to re-enumerate after its firmware download, s
    /// (0.1 to 120; default 10). `devices.daq.setup_timeout_s` must cover it.
    #[serde(default = "default_reenumerate_timeout_s")]
    pub reenumerate_timeout_s: f64,
    /// Writes every USB transfer to this file in the Linux usbmon pcap format
    /// (Wireshark reads it). The command line's `--usb-trace` sets it too.
    #[serde(default)]
    pub usb_trace: Option<PathBuf>,
}

fn default_command_timeout_s() -> f64 {
    5.0
}
fn default_stream_margin_s() -> f64 {
    1.0
}
fn default_reenumerate_timeout_s() -> f64 {
    10.0
}

impl Default for Dt9836Config {
    fn default() -> Self {
        Self {
            serial: None,
            loader: None,
            firmware: None,
            command_timeout_s: default_command_timeout_s(),
            stream_margin_s: default_stream_margin_s(),
            reenumerate_timeout_s: default_reenumerate_timeout_s(),
            usb_trace: None,
        }
    }
}

impl Dt9836Config {
    /// Checks every value, naming the key (`devices.daq.serial`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let Some(s) = &self.serial {
            parse_serial(s).map_err(|why| ConfigError::new(format!("{KEY}.serial"), why))?;
        }
        for (key, path) in [("loader", &self.loader), ("firmware", &self.firmware)] {
            if path.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
                return Err(ConfigError::new(
                    format!("{KEY}.{key}"),
                    "must name an Intel HEX file (or leave the key out)",
                ));
            }
        }
        if self.loader.is_some() != self.firmware.is_some() {
            return Err(ConfigError::new(
                format!(
                    "{KEY}.{}",
                    if self.loader.is_some() {
                        "firmware"
                    } else {
                        "loader"
                    }
                ),
                "the loader and the firmware go together: name both files, or neither",
            ));
        }
        if self
            .usb_trace
            .as_ref()
            .is_some_and(|p| p.as_os_str().is_empty())
        {
            return Err(ConfigError::new(
                format!("{KEY}.usb_trace"),
                "must name a file (or leave the key out)",
            ));
        }
        bounds::float(
            &format!("{KEY}.command_timeout_s"),
            self.command_timeout_s,
            COMMAND_TIMEOUT_S,
        )?;
        bounds::float(
            &format!("{KEY}.stream_margin_s"),
            self.stream_margin_s,
            STREAM_MARGIN_S,
        )?;
        bounds::float(
            &format!("{KEY}.reenumerate_timeout_s"),
            self.reenumerate_timeout_s,
            REENUMERATE_TIMEOUT_S,
        )?;
        Ok(())
    }

    /// The serial number asked for, as its 4 stored bytes.
    pub fn serial_bytes(&self) -> Option<[u8; 4]> {
        self.serial.as_deref().and_then(|s| parse_serial(s).ok())
    }

    /// [`Dt9836Config::command_timeout_s`] (validated).
    pub fn command_timeout(&self) -> Duration {
        seconds(self.command_timeout_s)
    }

    /// [`Dt9836Config::stream_margin_s`] (validated).
    pub fn stream_margin(&self) -> Duration {
        seconds(self.stream_margin_s)
    }

    /// [`Dt9836Config::reenumerate_timeout_s`] (validated).
    pub fn reenumerate_timeout(&self) -> Duration {
        seconds(self.reenumerate_timeout_s)
    }
}

fn seconds(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(1))
}

/// The 4 bytes of a serial number written as 8 hex digits.
pub fn parse_serial(s: &str) -> Result<[u8; 4], String> {
    let digits = s.trim();
    if digits.len() != 8 || !digits.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "`{}` is not 8 hex digits (the EEPROM serial's 4 bytes, e.g. \"00123456\"; \
             `vinescan daq info` prints it)",
            s.escape_debug()
        ));
    }
    let mut out = [0u8; 4];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&digits[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// A serial number's 4 bytes as [`parse_serial`] reads them.
pub fn format_serial(bytes: [u8; 4]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_serials_round_trip() {
        Dt9836Config::default().validate().unwrap();
        assert_eq!(parse_serial("00123aBc").unwrap(), [0x00, 0x12, 0x3A, 0xBC]);
        assert_eq!(format_serial([0x00, 0x12, 0x3A, 0xBC]), "00123ABC");
        assert!(parse_serial("123").is_err());
        assert!(parse_serial("0012345g").is_err());
    }

    #[test]
    fn bad_values_name_their_key() {
        let bad = [
            Dt9836Config {
                serial: Some("xyz".into()),
                ..Default::default()
            },
            Dt9836Config {
                loader: Some("l.hex".into()),
                ..Default::default()
            },
            Dt9836Config {
                command_timeout_s: f64::NAN,
                ..Default::default()
            },
            Dt9836Config {
                reenumerate_timeout_s: 1e300,
                ..Default::default()
            },
        ];
        let keys: Vec<String> = bad.iter().map(|c| c.validate().unwrap_err().key).collect();
        assert_eq!(
            keys,
            [
                "devices.daq.serial",
                "devices.daq.firmware",
                "devices.daq.command_timeout_s",
                "devices.daq.reenumerate_timeout_s"
            ]
        );
    }

    #[test]
    fn unknown_keys_are_refused() {
        let e = toml::from_str::<Dt9836Config>("serail = \"00000001\"").unwrap_err();
        assert!(e.to_string().contains("serail"), "{e}");
    }
}
