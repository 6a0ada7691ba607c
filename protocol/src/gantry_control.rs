//! Operator commands for the gantry, on the control plane
//! (`vinescan/<rig>/control/gantry/<verb>`), in `vinescan gantry` and in
//! `vinescan ctl gantry`: one vocabulary for all three.
//!
//! Bodies are JSON: `move` takes `{"x_mm": …, "y_mm": …, "feed_mm_min": …}` (rig frame;
//! feed optional, the config's `devices.gantry.feed_rate_mm_min` by default), `jog` takes
//! `{"dx_mm": …, "dy_mm": …, "feed_mm_min": …}` (relative to where the carriage is); the
//! other verbs take no body. Replies carry `ok`, a `message` or an `error` in words, and
//! the controller's `gantry` status. While a scan runs only `status`, `hold` and `estop`
//! act; the rest are refused.

use crate::config::bounds::{self, COORDINATE_MM};
use crate::config::devices::FEED_RATE_MM_MIN;
use crate::config::ConfigError;
use crate::topics::PREFIX;
use serde::{Deserialize, Serialize};

/// The gantry verbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GantryVerb {
    /// State, position and alarm.
    Status,
    /// Run the homing cycle.
    Home,
    /// Clear an alarm that kept the position (GRBL `$X`).
    Unlock,
    /// Move to a rig-frame position.
    Move,
    /// Jog by a distance.
    Jog,
    /// Feed hold: stop along the path, position kept. Acts during a scan too.
    Hold,
    /// Cycle resume after a hold.
    Resume,
    /// Emergency stop: feed hold, then reset; the controller stays in alarm until an
    /// operator re-homes (or unlocks, when the position was kept). Acts during a scan
    /// too.
    EStop,
}

impl GantryVerb {
    /// Every verb.
    pub const ALL: [GantryVerb; 8] = [
        GantryVerb::Status,
        GantryVerb::Home,
        GantryVerb::Unlock,
        GantryVerb::Move,
        GantryVerb::Jog,
        GantryVerb::Hold,
        GantryVerb::Resume,
        GantryVerb::EStop,
    ];

    /// The verb's name, the last key-expression chunk.
    pub fn name(self) -> &'static str {
        match self {
            GantryVerb::Status => "status",
            GantryVerb::Home => "home",
            GantryVerb::Unlock => "unlock",
            GantryVerb::Move => "move",
            GantryVerb::Jog => "jog",
            GantryVerb::Hold => "hold",
            GantryVerb::Resume => "resume",
            GantryVerb::EStop => "estop",
        }
    }

    /// `vinescan/<rig>/control/gantry/<verb>`.
    pub fn key_expr(self, rig: &str) -> String {
        format!("{PREFIX}/{rig}/control/gantry/{}", self.name())
    }

    /// Whether the verb acts while a scan runs (the others are refused then).
    pub fn acts_during_scan(self) -> bool {
        matches!(
            self,
            GantryVerb::Status | GantryVerb::Hold | GantryVerb::EStop
        )
    }
}

/// The body of `move`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveRequest {
    /// Target x, rig frame, mm.
    pub x_mm: f64,
    /// Target y, rig frame, mm.
    pub y_mm: f64,
    /// Feed rate, mm/min (1 to 20000; default: the config's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feed_mm_min: Option<f64>,
}

/// The body of `jog`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JogRequest {
    /// Distance in x, mm.
    pub dx_mm: f64,
    /// Distance in y, mm.
    pub dy_mm: f64,
    /// Feed rate, mm/min (1 to 20000; default: the config's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feed_mm_min: Option<f64>,
}

/// One operator command, parsed and bounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GantryOp {
    /// See [`GantryVerb::Status`].
    Status,
    /// See [`GantryVerb::Home`].
    Home,
    /// See [`GantryVerb::Unlock`].
    Unlock,
    /// See [`GantryVerb::Move`].
    Move(MoveRequest),
    /// See [`GantryVerb::Jog`].
    Jog(JogRequest),
    /// See [`GantryVerb::Hold`].
    Hold,
    /// See [`GantryVerb::Resume`].
    Resume,
    /// See [`GantryVerb::EStop`].
    EStop,
}

/// Largest accepted request body, bytes.
pub const MAX_BODY_BYTES: usize = 4096;

impl GantryOp {
    /// The op's verb.
    pub fn verb(&self) -> GantryVerb {
        match self {
            GantryOp::Status => GantryVerb::Status,
            GantryOp::Home => GantryVerb::Home,
            GantryOp::Unlock => GantryVerb::Unlock,
            GantryOp::Move(_) => GantryVerb::Move,
            GantryOp::Jog(_) => GantryVerb::Jog,
            GantryOp::Hold => GantryVerb::Hold,
            GantryOp::Resume => GantryVerb::Resume,
            GantryOp::EStop => GantryVerb::EStop,
        }
    }

    /// The request body to send for it (empty for verbs without one).
    pub fn body(&self) -> Vec<u8> {
        let v = match self {
            GantryOp::Move(m) => serde_json::to_vec(m),
            GantryOp::Jog(j) => serde_json::to_vec(j),
            _ => return Vec::new(),
        };
        v.unwrap_or_default()
    }

    /// Parses a request for `verb` and checks its numbers.
    pub fn parse(verb: GantryVerb, body: &[u8]) -> Result<Self, ConfigError> {
        let key = format!("gantry {}", verb.name());
        if body.len() > MAX_BODY_BYTES {
            return Err(ConfigError::new(
                key,
                format!("the body is {} bytes; at most {MAX_BODY_BYTES}", body.len()),
            ));
        }
        let empty = body.iter().all(u8::is_ascii_whitespace);
        let json = |e: serde_json::Error| ConfigError::new(key.clone(), e.to_string());
        let op = match verb {
            GantryVerb::Move if empty => {
                return Err(ConfigError::new(key, "needs {\"x_mm\": …, \"y_mm\": …}"))
            }
            GantryVerb::Jog if empty => {
                return Err(ConfigError::new(key, "needs {\"dx_mm\": …, \"dy_mm\": …}"))
            }
            GantryVerb::Move => GantryOp::Move(serde_json::from_slice(body).map_err(json)?),
            GantryVerb::Jog => GantryOp::Jog(serde_json::from_slice(body).map_err(json)?),
            _ if !empty => {
                return Err(ConfigError::new(key, "takes no body"));
            }
            GantryVerb::Status => GantryOp::Status,
            GantryVerb::Home => GantryOp::Home,
            GantryVerb::Unlock => GantryOp::Unlock,
            GantryVerb::Hold => GantryOp::Hold,
            GantryVerb::Resume => GantryOp::Resume,
            GantryVerb::EStop => GantryOp::EStop,
        };
        op.validate()?;
        Ok(op)
    }

    /// Checks every number: coordinates and distances finite and within ±10000 mm,
    /// feed 1 to 20000 mm/min. (The envelope is checked by the daemon, which knows it.)
    pub fn validate(&self) -> Result<(), ConfigError> {
        let (a, b, feed, names) = match self {
            GantryOp::Move(m) => (m.x_mm, m.y_mm, m.feed_mm_min, ["x_mm", "y_mm"]),
            GantryOp::Jog(j) => (j.dx_mm, j.dy_mm, j.feed_mm_min, ["dx_mm", "dy_mm"]),
            _ => return Ok(()),
        };
        let verb = self.verb().name();
        bounds::float(&format!("gantry {verb}.{}", names[0]), a, COORDINATE_MM)?;
        bounds::float(&format!("gantry {verb}.{}", names[1]), b, COORDINATE_MM)?;
        if let Some(f) = feed {
            bounds::float(&format!("gantry {verb}.feed_mm_min"), f, FEED_RATE_MM_MIN)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_expressions() {
        assert_eq!(
            GantryVerb::EStop.key_expr("r"),
            "vinescan/r/control/gantry/estop"
        );
    }

    #[test]
    fn bodies_round_trip() {
        let op = GantryOp::Move(MoveRequest {
            x_mm: 10.0,
            y_mm: 20.5,
            feed_mm_min: None,
        });
        assert_eq!(GantryOp::parse(GantryVerb::Move, &op.body()).unwrap(), op);
        assert_eq!(
            GantryOp::parse(GantryVerb::Hold, b"").unwrap(),
            GantryOp::Hold
        );
    }

    #[test]
    fn hostile_bodies_are_refused_with_the_key() {
        for (verb, body, key) in [
            (
                GantryVerb::Move,
                &br#"{"x_mm": 1e300, "y_mm": 0}"#[..],
                "gantry move.x_mm",
            ),
            (
                GantryVerb::Jog,
                br#"{"dx_mm": 1, "dy_mm": 1, "feed_mm_min": 1e-300}"#,
                "gantry jog.feed_mm_min",
            ),
            (GantryVerb::Move, br#"{"x_mm": 1}"#, "gantry move"),
            (
                GantryVerb::Move,
                br#"{"x_mm": 1, "y_mm": 2, "z_mm": 3}"#,
                "gantry move",
            ),
            (GantryVerb::Move, b"", "gantry move"),
            (GantryVerb::Hold, b"{}", "gantry hold"),
        ] {
            let e = GantryOp::parse(verb, body).unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
        let big = vec![b' '; MAX_BODY_BYTES + 1];
        assert!(GantryOp::parse(GantryVerb::Status, &big).is_err());
    }

    #[test]
    fn only_safe_verbs_act_during_a_scan() {
        let acting: Vec<_> = GantryVerb::ALL
            .into_iter()
            .filter(|v| v.acts_during_scan())
            .collect();
        assert_eq!(
            acting,
            [GantryVerb::Status, GantryVerb::Hold, GantryVerb::EStop]
        );
    }
}
