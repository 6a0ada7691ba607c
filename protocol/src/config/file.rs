//! Configuration text: parsing `configs/*.toml` into a [`Config`], with one error
//! naming the file, the key, the line and the reason. Pure: the daemon reads the file.

use super::{Config, ConfigError};
use std::fmt;
use std::path::{Path, PathBuf};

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
    // A span from the parser ends on a character boundary; step back to one if not.
    let end = (0..=offset.min(text.len()))
        .rev()
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(0);
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}
