//! Loading `configs/*.toml`: one error naming the file, the key and the reason.

use std::path::{Path, PathBuf};
pub use vinescan_protocol::config::file::{locate, parse, ConfigFileError};
use vinescan_protocol::config::Config;

/// A loaded, validated configuration with the text it came from (recorded in every MCAP).
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// Where it was read from.
    pub path: PathBuf,
    /// The file's text.
    pub text: String,
    /// The parsed configuration.
    pub config: Config,
}

/// What a recorded config shows in place of a password.
pub const REDACTED: &str = "<redacted>";

impl LoadedConfig {
    /// The file's text as it may be recorded (the MCAP's `config.toml`): with
    /// `zenoh.auth.password` replaced by [`REDACTED`] (the text re-written without its
    /// comments when it had one). Paths are kept; the files they name are never read.
    pub fn recorded_text(&self) -> String {
        let Ok(mut table) = self.text.parse::<toml::Table>() else {
            return self.text.clone();
        };
        let password = table
            .get_mut("zenoh")
            .and_then(|z| z.get_mut("auth"))
            .and_then(|a| a.as_table_mut())
            .and_then(|a| a.get_mut("password"));
        match password {
            Some(p) => {
                *p = toml::Value::String(REDACTED.into());
                toml::to_string(&table).unwrap_or_else(|_| String::new())
            }
            None => self.text.clone(),
        }
    }

    /// The config's `[scan]` with `overrides` applied, validated against the devices.
    /// An error names the file, marked `(with overrides)` when any were given.
    pub fn plan_with(
        &self,
        overrides: &vinescan_protocol::config::PlanOverrides,
    ) -> Result<vinescan_protocol::plan::ScanPlan, ConfigFileError> {
        let cfg = &self.config;
        cfg.plan_for(&overrides.apply(&cfg.scan)).map_err(|e| {
            let mut fe = ConfigFileError::from_validation(&self.path, e);
            if !overrides.is_empty() {
                fe.path = PathBuf::from(format!("{} (with overrides)", self.path.display()));
            }
            fe
        })
    }
}

/// Reads, parses and validates a configuration file.
pub fn load(path: &Path) -> Result<LoadedConfig, ConfigFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigFileError {
        path: path.to_owned(),
        key: None,
        location: None,
        reason: format!("cannot read: {e}"),
    })?;
    let config = parse(path, &text)?;
    config
        .validate()
        .and_then(|()| {
            let drivers = crate::drivers::Drivers::from_config(&config)?;
            let emulators = crate::drivers::Emulators::from_config(&config)?;
            crate::drivers::check_time_scale(&config, &drivers, &emulators)
        })
        .map_err(|e| ConfigFileError::from_validation_in(path, &text, e))?;
    Ok(LoadedConfig {
        path: path.to_owned(),
        text,
        config,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigFileError {
        parse(Path::new("x.toml"), text)
            .and_then(|c| {
                c.validate()
                    .map(|_| c)
                    .map_err(|e| ConfigFileError::from_validation(Path::new("x.toml"), e))
            })
            .unwrap_err()
    }

    #[test]
    fn unknown_key_is_named_with_its_table() {
        let e = err("[rig]\nname = \"a\"\n[scan]\nstep_z_mm = 4\n");
        let s = e.to_string();
        assert!(s.starts_with("x.toml:"), "{s}");
        assert!(s.contains("step_z_mm"), "{s}");
        assert_eq!(e.location.map(|l| l.0), Some(4), "{s}");
    }

    #[test]
    fn wrong_type_names_the_dotted_key() {
        let e = err("[rig]\nname = \"a\"\n[scan]\nstep_x_mm = \"wide\"\n");
        assert_eq!(e.key.as_deref(), Some("scan.step_x_mm"), "{e}");
        assert!(e.reason.contains("invalid type"), "{e}");
    }

    #[test]
    fn nested_wrong_type_names_the_full_path() {
        let e = err("[rig]\nname = \"a\"\n[devices.gantry.envelope]\nx_min_mm = 0\nx_max_mm = true\ny_min_mm = 0\ny_max_mm = 1\n");
        assert_eq!(
            e.key.as_deref(),
            Some("devices.gantry.envelope.x_max_mm"),
            "{e}"
        );
    }

    #[test]
    fn impossible_plan_is_a_validation_error() {
        let e = err("[rig]\nname = \"a\"\n[scan]\nstep_x_mm = 0\n");
        assert_eq!(
            e.to_string(),
            "x.toml: scan.step_x_mm: must be 0.025 to 20000 mm (got 0)"
        );
    }

    #[test]
    fn a_driver_key_out_of_range_is_named_with_its_line() {
        let text = "[rig]\nname = \"a\"\n[devices.gantry]\nkind = \"grbl\"\nport = \"/dev/x\"\n  baud = 7\n";
        let c = parse(Path::new("x.toml"), text).unwrap();
        let e = crate::drivers::Drivers::from_config(&c).unwrap_err();
        let fe = ConfigFileError::from_validation_in(Path::new("x.toml"), text, e);
        assert_eq!(fe.location, Some((6, 3)), "{fe}");
        assert!(
            fe.to_string()
                .starts_with("x.toml:6:3: devices.gantry.baud:"),
            "{fe}"
        );
        assert_eq!(locate("[a]\nb.c = 1\n", "a.b.c"), Some((2, 1)));
        assert_eq!(locate("[a]\nb = 1\n", "a.c"), None);
    }

    #[test]
    fn missing_rig_is_reported() {
        let e = err("[scan]\n");
        assert!(e.to_string().contains("rig"), "{e}");
    }

    #[test]
    fn duplicate_keys_are_named() {
        let e = err("[rig]\nname = \"a\"\n[scan]\nsettle_s = 1.0\nsettle_s = 2.0\n");
        let s = e.to_string();
        assert!(s.contains("settle_s"), "{s}");
        assert_eq!(e.location.map(|l| l.0), Some(5), "{s}");
    }

    #[test]
    fn syntax_error_has_a_location() {
        let e = err("[rig\nname = 1\n");
        assert!(e.location.is_some(), "{e}");
    }
}
