//! Loading `configs/*.toml`: one error naming the file, the key and the reason.

use std::fmt;
use std::path::{Path, PathBuf};
use vinescan_protocol::config::{Config, ConfigError};

/// A configuration file that cannot be used.
#[derive(Debug)]
pub struct ConfigFileError {
    /// The file.
    pub path: PathBuf,
    /// The dotted key at fault, if one can be named.
    pub key: Option<String>,
    /// Line and column (1-based) of the fault, if known.
    pub location: Option<(usize, usize)>,
    /// Why.
    pub reason: String,
}

impl fmt::Display for ConfigFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some((line, col)) = self.location {
            write!(f, ":{line}:{col}")?;
        }
        match &self.key {
            Some(k) => write!(f, ": {k}: {}", self.reason),
            None => write!(f, ": {}", self.reason),
        }
    }
}

impl std::error::Error for ConfigFileError {}

impl ConfigFileError {
    /// Attaches the file to a validation error.
    pub fn from_validation(path: &Path, e: ConfigError) -> Self {
        Self {
            path: path.to_owned(),
            key: Some(e.key),
            location: None,
            reason: e.reason,
        }
    }

    /// Attaches the file to a validation error, with the line of its key in `text`
    /// when it can be found.
    pub fn from_validation_in(path: &Path, text: &str, e: ConfigError) -> Self {
        let location = locate(text, &e.key);
        Self {
            location,
            ..Self::from_validation(path, e)
        }
    }
}

/// Line and column (1-based) of the dotted `key` in TOML `text`: `a.b.c` is `c = …`
/// under `[a.b]`, or `b.c = …` under `[a]`, or `a.b.c = …` at the top. Keys with an
/// array index, and keys written in other ways (inline tables), are not found.
pub fn locate(text: &str, key: &str) -> Option<(usize, usize)> {
    if key.contains('[') || key.contains(' ') {
        return None;
    }
    let mut table = String::new();
    for (n, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(h) = t.strip_prefix('[') {
            let h = h.trim_start_matches('[');
            table = h.split(']').next().unwrap_or("").trim().to_owned();
            continue;
        }
        let Some((lhs, _)) = t.split_once('=') else {
            continue;
        };
        let lhs = lhs.trim();
        let full = if table.is_empty() {
            lhs.to_owned()
        } else {
            format!("{table}.{lhs}")
        };
        if full == key {
            return Some((n + 1, line.len() - t.len() + 1));
        }
    }
    None
}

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

impl LoadedConfig {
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

/// Parses configuration text (no validation beyond types and unknown keys).
pub fn parse(path: &Path, text: &str) -> Result<Config, ConfigFileError> {
    let fail = |key: Option<String>, span: Option<std::ops::Range<usize>>, reason: String| {
        ConfigFileError {
            path: path.to_owned(),
            key,
            location: span.map(|s| line_col(text, s.start)),
            reason,
        }
    };
    let de = toml::Deserializer::parse(text).map_err(|e| {
        let mut reason = e.message().trim().to_owned();
        // Name the key a duplicate-key error points at.
        if let Some(span) = e.span() {
            let key = text.get(span.clone()).unwrap_or("").trim();
            if reason.contains("duplicate") && !key.is_empty() && !reason.contains(key) {
                reason = format!("{reason} `{key}`");
            }
        }
        fail(None, e.span(), reason)
    })?;
    serde_path_to_error::deserialize::<_, Config>(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        let key = (path != ".").then_some(path);
        fail(key, inner.span(), inner.message().trim().to_owned())
    })
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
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
