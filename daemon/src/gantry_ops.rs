//! Operator commands for the gantry ([`GantryOp`]): carried out on a [`SafeGantry`], so
//! the soft limits, the controller's travel and the idle-only rule hold for them as for
//! scans, and reported in words and as JSON. Shared by `vinescan gantry` and the control
//! plane's `control/gantry/<verb>`.

use crate::motion::SafeGantry;
use serde_json::{json, Value};
use vinescan_drivers::{DeviceError, GantryState, GantryStatus};
use vinescan_protocol::capture::Position;
use vinescan_protocol::gantry_control::GantryOp;

/// Carries out `op` (feeds default to `default_feed_mm_min`) and says what happened.
/// Moves and jogs outside the soft limits or the travel are refused before anything is
/// sent; every call is bounded by the gantry's deadlines.
pub async fn perform(
    g: &mut SafeGantry,
    op: GantryOp,
    default_feed_mm_min: f64,
) -> Result<String, DeviceError> {
    Ok(match op {
        GantryOp::Status => String::new(),
        GantryOp::Home => format!("homed at {}", g.home().await?),
        GantryOp::Unlock => {
            g.unlock().await?;
            "alarm cleared".into()
        }
        GantryOp::Move(m) => {
            let feed = m.feed_mm_min.unwrap_or(default_feed_mm_min);
            let at = g.move_to(Position::new(m.x_mm, m.y_mm), feed).await?;
            format!("arrived at {at}")
        }
        GantryOp::Jog(j) => {
            let from = g.status().await?.position;
            let target = Position::new(from.x_mm + j.dx_mm, from.y_mm + j.dy_mm);
            let feed = j.feed_mm_min.unwrap_or(default_feed_mm_min);
            let s = g.jog(target, feed).await?;
            format!("jogged from {from} to {}", s.position)
        }
        GantryOp::Hold => {
            g.emergency().hold().await?;
            "feed hold sent; `resume` continues the held motion".into()
        }
        GantryOp::Resume => {
            g.cycle_resume().await?;
            "cycle resume sent".into()
        }
        GantryOp::EStop => {
            g.emergency().estop().await?;
            ESTOP_DONE.into()
        }
    })
}

/// What an emergency stop did, and what an operator does next.
pub const ESTOP_DONE: &str =
    "emergency stop: motion halted (feed hold, then reset); home the gantry before it moves again";

/// The controller's state as one lowercase word.
pub fn state_name(state: &GantryState) -> &'static str {
    match state {
        GantryState::Idle => "idle",
        GantryState::Moving => "moving",
        GantryState::Jog => "jog",
        GantryState::Hold { .. } => "hold",
        GantryState::Homing => "homing",
        GantryState::Door => "door",
        GantryState::Sleep => "sleep",
        GantryState::Check => "check",
        GantryState::Alarm { .. } => "alarm",
    }
}

/// A status as JSON: `state`, `x_mm`, `y_mm`, `needs_homing`, and `alarm` (code and the
/// controller's words) or `hold_complete` where they apply.
pub fn status_json(s: &GantryStatus) -> Value {
    let mut v = json!({
        "state": state_name(&s.state),
        "x_mm": s.position.x_mm,
        "y_mm": s.position.y_mm,
        "needs_homing": s.state.needs_homing(),
    });
    match &s.state {
        GantryState::Alarm { code, message } => {
            v["alarm"] = json!({"code": format!("{code:?}"), "message": message});
        }
        GantryState::Hold { complete } => v["hold_complete"] = json!(complete),
        _ => {}
    }
    v
}

/// A status in words, for a terminal.
pub fn status_line(s: &GantryStatus) -> String {
    let state = match &s.state {
        GantryState::Alarm { code, message } => {
            let next = if s.state.needs_homing() {
                "home before moving"
            } else {
                "unlock or home before moving"
            };
            format!("alarm ({code:?}: {message}; {next})")
        }
        GantryState::Hold { complete: true } => "held (resume continues)".into(),
        GantryState::Hold { complete: false } => "holding (decelerating)".into(),
        other => state_name(other).into(),
    };
    format!("{state} at {}", s.position)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_drivers::AlarmCode;

    #[test]
    fn an_alarm_that_lost_the_position_says_home() {
        let s = GantryStatus {
            state: GantryState::Alarm {
                code: AlarmCode::AbortCycle,
                message: "reset while moving".into(),
            },
            position: Position::new(1.0, 2.0),
        };
        assert!(
            status_line(&s).contains("home before moving"),
            "{}",
            status_line(&s)
        );
        let v = status_json(&s);
        assert_eq!(v["state"], "alarm");
        assert_eq!(v["needs_homing"], true);
        assert_eq!(v["alarm"]["code"], "AbortCycle");
    }
}
