//! `[devices.gantry]` keys of the GRBL driver (the table minus its common keys, which
//! the daemon reads itself).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use vinescan_protocol::config::bounds::{self, FloatRange, COORDINATE_MM};
use vinescan_protocol::config::ConfigError;

/// Prefix of every key in messages.
const KEY: &str = "devices.gantry";

/// Baud rates accepted (GRBL 1.1 runs at 115200; boards and emulators vary).
pub const BAUD: (u32, u32) = (1200, 4_000_000);
/// Status polling rates, Hz.
pub const POLL_HZ: FloatRange = FloatRange::closed(1.0, 100.0, "Hz");
/// Idle polling rates, Hz.
pub const IDLE_POLL_HZ: FloatRange = FloatRange::closed(0.2, 100.0, "Hz");
/// Timeouts of the driver's own waits, s.
pub const WAIT_S: FloatRange = FloatRange::closed(0.01, 3600.0, "s");
/// Arrival tolerances, mm.
pub const TOLERANCE_MM: FloatRange = FloatRange::above(0.0, 10.0, "mm");
/// Steps per millimetre (`$100`/`$101`).
pub const STEPS_PER_MM: FloatRange = FloatRange::above(0.0, 100_000.0, "steps/mm");
/// Maximum rates (`$110`/`$111`), mm/min.
pub const MAX_RATE_MM_MIN: FloatRange = FloatRange::above(0.0, 100_000.0, "mm/min");
/// Accelerations (`$120`/`$121`), mm/s².
pub const ACCELERATION_MM_S2: FloatRange = FloatRange::above(0.0, 100_000.0, "mm/s²");
/// Travels (`$130`/`$131`), mm.
pub const TRAVEL_MM: FloatRange = FloatRange::above(0.0, 10_000.0, "mm");

/// Travel assumed before open when `expect.travel_mm` is not set, mm per axis: the
/// thesis gantry's 1400 × 1400 mm.
pub const DEFAULT_TRAVEL_MM: [f64; 2] = [1400.0, 1400.0];

/// The GRBL driver's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrblConfig {
    /// Serial port path, e.g. `/dev/ttyACM0` (required).
    pub port: PathBuf,
    /// Baud rate (1200 to 4000000; default 115200, GRBL's).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Machine position (MPos) of the rig frame's origin, mm per axis (each within
    /// ±10000; default [0, 0]). Rig position = MPos − `origin_mm`. With GRBL's usual
    /// negative machine space after homing, e.g. [-1400, -1400].
    #[serde(default)]
    pub origin_mm: [f64; 2],
    /// Status polling (`?`) while anything moves, Hz (1 to 100; default 25).
    #[serde(default = "default_poll_hz")]
    pub status_poll_hz: f64,
    /// Status polling while idle, Hz (0.2 to 100; default 5).
    #[serde(default = "default_idle_poll_hz")]
    pub idle_poll_hz: f64,
    /// No status report for this long while the port is open (outside homing) means
    /// the controller stalled, s (0.01 to 3600; default 1). Must exceed the polling
    /// periods.
    #[serde(default = "default_status_timeout_s")]
    pub status_timeout_s: f64,
    /// How long a line may wait for its `ok`/`error`, s (0.01 to 3600; default 2).
    #[serde(default = "default_reply_timeout_s")]
    pub reply_timeout_s: f64,
    /// How long the homing cycle (`$H`, answered once homed) may take, s (0.01 to
    /// 3600; default 180).
    #[serde(default = "default_homing_timeout_s")]
    pub homing_timeout_s: f64,
    /// A move has arrived when the controller is idle within this distance of the
    /// target, mm (above 0, at most 10; default 0.05).
    #[serde(default = "default_tolerance")]
    pub arrival_tolerance_mm: f64,
    /// Soft-reset (0x18) after opening and wait for the banner (default true): most
    /// boards and every pty do not reset on open, so the banner went out before the
    /// port was opened.
    #[serde(default = "default_true")]
    pub reset_on_open: bool,
    /// How long to wait for the banner after a reset, or for the first status report
    /// without one, s (0.01 to 3600; default 3).
    #[serde(default = "default_banner_timeout_s")]
    pub banner_timeout_s: f64,
    /// Settings checked against `$$` after open.
    #[serde(default)]
    pub expect: ExpectedSettings,
}

/// `[devices.gantry.expect]`: values the controller's `$$` must report (each optional;
/// unset is not checked). X then Y.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpectedSettings {
    /// `$100`/`$101`, steps/mm (above 0, at most 100000).
    #[serde(default)]
    pub steps_per_mm: Option<[f64; 2]>,
    /// `$110`/`$111`, mm/min (above 0, at most 100000).
    #[serde(default)]
    pub max_rate_mm_min: Option<[f64; 2]>,
    /// `$120`/`$121`, mm/s² (above 0, at most 100000).
    #[serde(default)]
    pub acceleration_mm_s2: Option<[f64; 2]>,
    /// `$130`/`$131`, mm (above 0, at most 10000); also the travel before open.
    #[serde(default)]
    pub travel_mm: Option<[f64; 2]>,
    /// `$20` soft limits.
    #[serde(default)]
    pub soft_limits: Option<bool>,
    /// `$21` hard limits.
    #[serde(default)]
    pub hard_limits: Option<bool>,
    /// `$22` homing cycle.
    #[serde(default)]
    pub homing: Option<bool>,
    /// `$10` status report mask (0 to 255; GRBL 1.1: 1 = MPos, 2 = buffer).
    #[serde(default)]
    pub status_report_mask: Option<u8>,
}

/// One expected setting in GRBL's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Expected {
    /// A number compared within a relative 1e-6 (GRBL prints 3 decimals).
    Number(f64),
    /// A flag (`0`/`1`).
    Flag(bool),
    /// An integer.
    Int(u8),
}

impl ExpectedSettings {
    /// `($N, what, expected)` for every value set.
    pub(crate) fn list(&self) -> Vec<(u16, &'static str, Expected)> {
        let mut v = Vec::new();
        let mut pair = |n: u16, what: [&'static str; 2], x: Option<[f64; 2]>| {
            if let Some([a, b]) = x {
                v.push((n, what[0], Expected::Number(a)));
                v.push((n + 1, what[1], Expected::Number(b)));
            }
        };
        pair(100, ["x steps/mm", "y steps/mm"], self.steps_per_mm);
        pair(
            110,
            ["x max rate, mm/min", "y max rate, mm/min"],
            self.max_rate_mm_min,
        );
        pair(
            120,
            ["x acceleration, mm/s²", "y acceleration, mm/s²"],
            self.acceleration_mm_s2,
        );
        pair(
            130,
            ["x max travel, mm", "y max travel, mm"],
            self.travel_mm,
        );
        for (n, what, f) in [
            (20, "soft limits", self.soft_limits),
            (21, "hard limits", self.hard_limits),
            (22, "homing cycle", self.homing),
        ] {
            if let Some(f) = f {
                v.push((n, what, Expected::Flag(f)));
            }
        }
        if let Some(m) = self.status_report_mask {
            v.push((10, "status report mask", Expected::Int(m)));
        }
        v
    }
}

impl Expected {
    /// Whether GRBL's printed `value` matches.
    pub(crate) fn matches(&self, value: &str) -> bool {
        match *self {
            Expected::Number(x) => value
                .parse::<f64>()
                .is_ok_and(|v| (v - x).abs() <= 1e-6 * x.abs().max(1.0) + 5e-4),
            Expected::Flag(f) => value.parse::<u8>().is_ok_and(|v| (v != 0) == f),
            Expected::Int(n) => value.parse::<u8>() == Ok(n),
        }
    }
}

impl std::fmt::Display for Expected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Expected::Number(x) => write!(f, "{x}"),
            Expected::Flag(b) => write!(f, "{}", u8::from(*b)),
            Expected::Int(n) => write!(f, "{n}"),
        }
    }
}

fn default_baud() -> u32 {
    115_200
}
fn default_poll_hz() -> f64 {
    25.0
}
fn default_idle_poll_hz() -> f64 {
    5.0
}
fn default_status_timeout_s() -> f64 {
    1.0
}
fn default_reply_timeout_s() -> f64 {
    2.0
}
fn default_homing_timeout_s() -> f64 {
    180.0
}
fn default_tolerance() -> f64 {
    0.05
}
fn default_true() -> bool {
    true
}
fn default_banner_timeout_s() -> f64 {
    3.0
}

impl GrblConfig {
    /// The defaults, on `port`.
    pub fn new(port: impl Into<PathBuf>) -> Self {
        Self {
            port: port.into(),
            baud: default_baud(),
            origin_mm: [0.0, 0.0],
            status_poll_hz: default_poll_hz(),
            idle_poll_hz: default_idle_poll_hz(),
            status_timeout_s: default_status_timeout_s(),
            reply_timeout_s: default_reply_timeout_s(),
            homing_timeout_s: default_homing_timeout_s(),
            arrival_tolerance_mm: default_tolerance(),
            reset_on_open: true,
            banner_timeout_s: default_banner_timeout_s(),
            expect: ExpectedSettings::default(),
        }
    }

    /// Checks every number against its range, naming the key
    /// (`devices.gantry.baud`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.port.as_os_str().is_empty() {
            return Err(ConfigError::new(
                format!("{KEY}.port"),
                "must name a serial port",
            ));
        }
        bounds::int(&format!("{KEY}.baud"), self.baud, BAUD.0, BAUD.1)?;
        for (i, v) in self.origin_mm.iter().enumerate() {
            bounds::float(&format!("{KEY}.origin_mm[{i}]"), *v, COORDINATE_MM)?;
        }
        bounds::float(
            &format!("{KEY}.status_poll_hz"),
            self.status_poll_hz,
            POLL_HZ,
        )?;
        bounds::float(
            &format!("{KEY}.idle_poll_hz"),
            self.idle_poll_hz,
            IDLE_POLL_HZ,
        )?;
        for (k, v) in [
            ("status_timeout_s", self.status_timeout_s),
            ("reply_timeout_s", self.reply_timeout_s),
            ("homing_timeout_s", self.homing_timeout_s),
            ("banner_timeout_s", self.banner_timeout_s),
        ] {
            bounds::float(&format!("{KEY}.{k}"), v, WAIT_S)?;
        }
        let slowest = 1.0 / self.status_poll_hz.min(self.idle_poll_hz);
        if self.status_timeout_s <= slowest {
            return Err(ConfigError::new(
                format!("{KEY}.status_timeout_s"),
                format!(
                    "must exceed the slowest polling period ({} s), got {} s",
                    bounds::show(slowest),
                    bounds::show(self.status_timeout_s)
                ),
            ));
        }
        bounds::float(
            &format!("{KEY}.arrival_tolerance_mm"),
            self.arrival_tolerance_mm,
            TOLERANCE_MM,
        )?;
        let e = &self.expect;
        for (k, v, r) in [
            ("steps_per_mm", e.steps_per_mm, STEPS_PER_MM),
            ("max_rate_mm_min", e.max_rate_mm_min, MAX_RATE_MM_MIN),
            (
                "acceleration_mm_s2",
                e.acceleration_mm_s2,
                ACCELERATION_MM_S2,
            ),
            ("travel_mm", e.travel_mm, TRAVEL_MM),
        ] {
            if let Some(v) = v {
                for (i, x) in v.iter().enumerate() {
                    bounds::float(&format!("{KEY}.expect.{k}[{i}]"), *x, r)?;
                }
            }
        }
        Ok(())
    }

    /// Travel per axis before open: `expect.travel_mm`, else [`DEFAULT_TRAVEL_MM`].
    pub fn assumed_travel_mm(&self) -> [f64; 2] {
        self.expect.travel_mm.unwrap_or(DEFAULT_TRAVEL_MM)
    }

    /// Status polling period while moving.
    pub(crate) fn poll_period(&self, moving: bool) -> std::time::Duration {
        let hz = if moving {
            self.status_poll_hz
        } else {
            self.idle_poll_hz
        };
        secs(1.0 / hz)
    }
}

/// A duration from validated seconds (never panics: out of range becomes 1 s).
pub(crate) fn secs(s: f64) -> std::time::Duration {
    std::time::Duration::try_from_secs_f64(s).unwrap_or(std::time::Duration::from_secs(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_port_is_required() {
        let c: GrblConfig = toml::from_str(r#"port = "/dev/ttyACM0""#).unwrap();
        assert_eq!(c, GrblConfig::new("/dev/ttyACM0"));
        assert_eq!(c.baud, 115_200);
        assert!(c.reset_on_open);
        c.validate().unwrap();
        assert!(toml::from_str::<GrblConfig>("baud = 9600").is_err());
        assert!(toml::from_str::<GrblConfig>("port = \"/dev/x\"\nbaudrate = 1").is_err());
    }

    #[test]
    fn the_full_table_parses() {
        let c: GrblConfig = toml::from_str(
            r#"
            port = "/dev/ttyUSB0"
            baud = 250000
            origin_mm = [-1400.0, -1400.0]
            status_poll_hz = 50
            idle_poll_hz = 2
            status_timeout_s = 0.8
            reply_timeout_s = 1.0
            homing_timeout_s = 60
            arrival_tolerance_mm = 0.1
            reset_on_open = false
            banner_timeout_s = 2
            [expect]
            steps_per_mm = [80, 80]
            max_rate_mm_min = [5000, 5000]
            acceleration_mm_s2 = [200, 200]
            travel_mm = [1400, 1400]
            soft_limits = true
            hard_limits = true
            homing = true
            status_report_mask = 1
            "#,
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(c.expect.list().len(), 12);
        assert!(toml::from_str::<GrblConfig>("port = \"x\"\n[expect]\nhoming_x = 1").is_err());
    }

    #[test]
    fn every_number_is_bounded_by_its_full_key() {
        let ok = GrblConfig::new("/dev/ttyACM0");
        type Change = Box<dyn Fn(&mut GrblConfig)>;
        let cases: Vec<(&str, Change)> = vec![
            ("devices.gantry.baud", Box::new(|c| c.baud = 0)),
            (
                "devices.gantry.origin_mm[1]",
                Box::new(|c| c.origin_mm[1] = f64::NAN),
            ),
            (
                "devices.gantry.status_poll_hz",
                Box::new(|c| c.status_poll_hz = 1000.0),
            ),
            (
                "devices.gantry.idle_poll_hz",
                Box::new(|c| c.idle_poll_hz = 0.0),
            ),
            (
                "devices.gantry.status_timeout_s",
                Box::new(|c| c.status_timeout_s = 0.0),
            ),
            (
                "devices.gantry.status_timeout_s",
                Box::new(|c| c.status_timeout_s = 0.1),
            ),
            (
                "devices.gantry.reply_timeout_s",
                Box::new(|c| c.reply_timeout_s = 1e9),
            ),
            (
                "devices.gantry.homing_timeout_s",
                Box::new(|c| c.homing_timeout_s = -1.0),
            ),
            (
                "devices.gantry.banner_timeout_s",
                Box::new(|c| c.banner_timeout_s = f64::INFINITY),
            ),
            (
                "devices.gantry.arrival_tolerance_mm",
                Box::new(|c| c.arrival_tolerance_mm = 0.0),
            ),
            (
                "devices.gantry.expect.travel_mm[0]",
                Box::new(|c| c.expect.travel_mm = Some([0.0, 1.0])),
            ),
            (
                "devices.gantry.expect.steps_per_mm[1]",
                Box::new(|c| c.expect.steps_per_mm = Some([1.0, -1.0])),
            ),
            ("devices.gantry.port", Box::new(|c| c.port = PathBuf::new())),
        ];
        for (key, change) in cases {
            let mut c = ok.clone();
            change(&mut c);
            let e = c.validate().unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
    }

    #[test]
    fn expected_values_compare_as_grbl_prints_them() {
        assert!(Expected::Number(80.0).matches("80.000"));
        assert!(!Expected::Number(80.0).matches("80.100"));
        assert!(Expected::Flag(true).matches("1"));
        assert!(!Expected::Flag(true).matches("0"));
        assert!(Expected::Int(1).matches("1"));
        assert!(!Expected::Int(1).matches("x"));
    }
}
