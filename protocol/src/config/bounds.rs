//! The ranges of every number a config, a flag or a `control/start` request can set.
//!
//! Each range is finite and sane for the rig (the thesis's gantry, DAQ and camera), so
//! that no value from outside can overflow a clock, exhaust memory or make a scan that
//! cannot be stopped. Every check goes through [`float`] or [`int`], which name the key,
//! the range and the value.

use super::ConfigError;
use std::fmt::Display;

/// An inclusive range of an `f64` setting, with its unit for messages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloatRange {
    /// Lowest accepted value.
    pub min: f64,
    /// Highest accepted value.
    pub max: f64,
    /// Whether `min` itself is excluded (a strictly positive quantity).
    pub min_exclusive: bool,
    /// Unit, e.g. `mm` or `s` (empty for none).
    pub unit: &'static str,
}

impl FloatRange {
    /// `min ..= max`.
    pub const fn closed(min: f64, max: f64, unit: &'static str) -> Self {
        Self {
            min,
            max,
            min_exclusive: false,
            unit,
        }
    }

    /// `min < v <= max`.
    pub const fn above(min: f64, max: f64, unit: &'static str) -> Self {
        Self {
            min,
            max,
            min_exclusive: true,
            unit,
        }
    }

    /// Whether `v` lies in the range (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && v <= self.max
            && if self.min_exclusive {
                v > self.min
            } else {
                v >= self.min
            }
    }
}

impl Display for FloatRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        };
        if self.min_exclusive {
            write!(
                f,
                "above {} and at most {}{unit}",
                show(self.min),
                show(self.max)
            )
        } else {
            write!(f, "{} to {}{unit}", show(self.min), show(self.max))
        }
    }
}

/// A number as people write it: `1e300` rather than three hundred digits.
pub fn show(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e9).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Checks `v` against `range`, naming `key`.
pub fn float(key: &str, v: f64, range: FloatRange) -> Result<f64, ConfigError> {
    if range.contains(v) {
        Ok(v)
    } else {
        Err(ConfigError::new(
            key,
            format!("must be {range} (got {})", show(v)),
        ))
    }
}

/// Checks an optional `v` against `range` when it is set, naming `key`.
pub fn optional_float(
    key: &str,
    v: Option<f64>,
    range: FloatRange,
) -> Result<Option<f64>, ConfigError> {
    v.map(|v| float(key, v, range)).transpose()
}

/// Checks an integer `v` against `min ..= max`, naming `key`.
pub fn int<T>(key: &str, v: T, min: T, max: T) -> Result<T, ConfigError>
where
    T: PartialOrd + Display + Copy,
{
    if v >= min && v <= max {
        Ok(v)
    } else {
        Err(ConfigError::new(
            key,
            format!("must be {min} to {max} (got {v})"),
        ))
    }
}

/// Seconds of a device deadline: 1 ms to 1 hour.
pub const DEADLINE_S: FloatRange = FloatRange::closed(0.001, 3600.0, "s");
/// A coordinate on the rig: ±10 m.
pub const COORDINATE_MM: FloatRange = FloatRange::closed(-10_000.0, 10_000.0, "mm");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_refuse_nan_infinity_and_the_exclusive_bound() {
        let r = FloatRange::above(0.0, 10.0, "s");
        assert!(r.contains(10.0) && r.contains(1e-9));
        for v in [0.0, -1.0, 10.1, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!r.contains(v), "{v}");
        }
        let e = float("a.b", 1e300, r).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.b: must be above 0 and at most 10 s (got 1e300)"
        );
        assert_eq!(
            int("n", 5u32, 1, 4).unwrap_err().to_string(),
            "n: must be 1 to 4 (got 5)"
        );
    }
}
