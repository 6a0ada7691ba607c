//! The simulated 2-axis gantry, a stand-in for the GRBL 1.1 controller.
//!
//! Moves follow a symmetric trapezoidal velocity profile along the straight line to the
//! target ([`trapezoid_move_time`]): accelerate at `devices.gantry.acceleration_mm_s2`
//! up to the requested feed, cruise, decelerate; short moves never reach the feed. A
//! move advances the simulated clock by its duration (and sleeps it, scaled), puts the
//! world's vine where the carriage is, and reports the position quantised to the
//! thesis gantry's 0.025 mm resolution.
//!
//! Differences from the real device:
//! - A move happens at once in the world, then the time passes: a move cancelled while
//!   sleeping leaves the carriage at its target (the real one stops in between).
//! - `status()` only ever reports `Idle` or `Alarm`: a move completes inside `move_to`.
//! - `hold()` never changes state (the carriage is never moving when it is called).
//! - Alarms come from [`SimGantry::sim_alarm`], from [`Gantry::reset`] (an e-stop, which
//!   this simulator treats as losing the position, as GRBL does when reset in motion),
//!   and from re-opening after an injected `disconnected` fault (GRBL resets when its port
//!   reopens and, with homing enabled, wants `$H`). They lock motion until
//!   [`Gantry::unlock`] (GRBL `$X`, refused when the position was lost) or
//!   [`Gantry::home`] (GRBL `$H`).
//! - Homing moves to (0, 0) at the configured feed rate, no switch search.
//! - The vine does not swing after a move.
//! - Failed calls take no simulated time.

use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use std::sync::Arc;
use vinescan_drivers::{
    AlarmCode, DeviceError, DeviceInfo, DriverError, ErrorKind, Gantry, GantryState, GantryStatus,
};
use vinescan_protocol::capture::{Envelope, Position};

/// Reported position resolution, mm (thesis ch. 3 §2.1).
pub const RESOLUTION_MM: f64 = 0.025;

const DEVICE: &str = "gantry (sim)";

pub use vinescan_protocol::preflight::trapezoid_move_time;

fn quantise(p: Position) -> Position {
    let q = |v: f64| (v / RESOLUTION_MM).round() * RESOLUTION_MM;
    Position::new(q(p.x_mm), q(p.y_mm))
}

/// A simulated gantry carrying the rig's vine.
#[derive(Debug)]
pub struct SimGantry {
    world: SharedWorld,
    clock: Arc<SimClock>,
    travel: Envelope,
    home_feed_mm_min: f64,
    accel_mm_s2: f64,
    alarm: Option<(AlarmCode, String)>,
    connected: bool,
    faults: FaultInjector,
}

impl SimGantry {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        travel: Envelope,
        home_feed_mm_min: f64,
        accel_mm_s2: f64,
        faults: FaultInjector,
    ) -> Self {
        Self {
            world,
            clock,
            travel,
            home_feed_mm_min,
            accel_mm_s2,
            alarm: None,
            connected: true,
            faults,
        }
    }

    /// Puts the controller in alarm `code` with `reason` (as a limit switch would). Moves
    /// fail with `alarm` until [`Gantry::unlock`] (if the position is kept) or
    /// [`Gantry::home`].
    pub fn sim_alarm(&mut self, code: AlarmCode, reason: impl Into<String>) {
        self.alarm = Some((code, reason.into()));
    }

    /// Pulls the cable: every call fails with `disconnected` until [`Gantry::open`],
    /// after which the controller wants homing.
    pub fn sim_disconnect(&mut self) {
        self.connected = false;
    }

    /// Makes the next [`Gantry::move_to`] fail with `kind` (once).
    pub fn sim_fail_next(&mut self, kind: ErrorKind) {
        self.faults.fail_next(kind);
    }

    /// Moves attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_moves(&self) -> u64 {
        self.faults.calls()
    }

    /// The world this gantry moves.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.world)
    }

    fn check_alarm(&self) -> Result<(), SimError> {
        match &self.alarm {
            Some((_, reason)) => Err(SimError::Alarm {
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    fn check_connected(&self) -> Result<(), SimError> {
        if self.connected {
            Ok(())
        } else {
            Err(SimError::Disconnected)
        }
    }

    fn wrap(action: impl Into<String>) -> impl Fn(SimError) -> DeviceError {
        let action = action.into();
        move |e| DeviceError::from_driver(DEVICE, action.clone(), e)
    }

    fn check_travel(&self, t: Position) -> Result<(), SimError> {
        let e = &self.travel;
        for (axis, v, lo, hi) in [
            ("x", t.x_mm, e.x_min_mm, e.x_max_mm),
            ("y", t.y_mm, e.y_min_mm, e.y_max_mm),
        ] {
            if !v.is_finite() {
                return Err(SimError::InvalidArgument(format!(
                    "target {axis} = {v} is not a number"
                )));
            }
            if v < lo - 1e-9 || v > hi + 1e-9 {
                return Err(SimError::OutsideTravel {
                    axis,
                    target_mm: v,
                    min_mm: lo,
                    max_mm: hi,
                });
            }
        }
        Ok(())
    }

    /// Moves the carriage to `target` and waits the move's duration.
    async fn travel_to(&mut self, target: Position, feed_mm_min: f64) -> Position {
        let from = world::lock(&self.world).gantry_position();
        let reported = quantise(target);
        world::lock(&self.world).set_gantry_position(reported);
        let t = trapezoid_move_time(from.distance_to(&reported), feed_mm_min, self.accel_mm_s2);
        self.clock.advance(t).await;
        reported
    }
}

#[async_trait]
impl Gantry for SimGantry {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "gantry".into(),
            kind: "sim".into(),
            model: "simulated GRBL 1.1 2-axis gantry".into(),
            serial: Some("SIM-GANTRY-1".into()),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    fn travel(&self) -> Envelope {
        self.travel
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        if !self.connected {
            self.connected = true;
            self.alarm = Some((
                AlarmCode::HomingRequired,
                "reset on reconnect; home to unlock".into(),
            ));
        }
        Ok(())
    }

    async fn home(&mut self) -> Result<Position, DeviceError> {
        self.check_connected().map_err(Self::wrap("homing"))?;
        self.alarm = None;
        Ok(self
            .travel_to(Position::new(0.0, 0.0), self.home_feed_mm_min)
            .await)
    }

    async fn move_to(
        &mut self,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<Position, DeviceError> {
        let wrap = Self::wrap(format!("moving to {target}"));
        self.check_connected().map_err(&wrap)?;
        if let Err(e) = self.faults.check() {
            if e.kind() == ErrorKind::Disconnected {
                self.sim_disconnect();
            }
            return Err(wrap(e));
        }
        self.check_alarm().map_err(&wrap)?;
        self.check_travel(target).map_err(&wrap)?;
        if !(feed_mm_min.is_finite() && feed_mm_min > 0.0) {
            return Err(wrap(SimError::InvalidArgument(format!(
                "feed {feed_mm_min} mm/min must be positive"
            ))));
        }
        Ok(self.travel_to(target, feed_mm_min).await)
    }

    async fn status(&mut self) -> Result<GantryStatus, DeviceError> {
        self.check_connected()
            .map_err(Self::wrap("reading status"))?;
        let position = world::lock(&self.world).gantry_position();
        let state = match &self.alarm {
            Some((code, message)) => GantryState::Alarm {
                code: *code,
                message: message.clone(),
            },
            None => GantryState::Idle,
        };
        Ok(GantryStatus { state, position })
    }

    async fn hold(&mut self) -> Result<(), DeviceError> {
        self.check_connected().map_err(Self::wrap("holding"))
    }

    async fn unlock(&mut self) -> Result<(), DeviceError> {
        let wrap = Self::wrap("unlocking");
        self.check_connected().map_err(&wrap)?;
        match &self.alarm {
            Some((code, reason)) if code.position_lost() => Err(wrap(SimError::Alarm {
                reason: format!("{reason}: the position was lost"),
            })),
            _ => {
                self.alarm = None;
                Ok(())
            }
        }
    }

    async fn reset(&mut self) -> Result<(), DeviceError> {
        self.check_connected().map_err(Self::wrap("resetting"))?;
        self.alarm = Some((AlarmCode::EStop, "reset (emergency stop)".into()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_are_quantised_to_the_resolution() {
        let p = quantise(Position::new(10.0126, 3.0));
        assert!((p.x_mm - 10.025).abs() < 1e-12 && (p.y_mm - 3.0).abs() < 1e-12);
    }
}
