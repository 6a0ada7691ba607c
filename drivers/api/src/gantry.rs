//! The 2-axis gantry.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;
use vinescan_protocol::capture::{Envelope, Position};

/// What the motion controller is doing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GantryState {
    /// Stopped, ready for a command.
    Idle,
    /// Executing a move.
    Moving,
    /// Feed hold: motion stopped, position kept.
    Hold,
    /// Homing cycle in progress.
    Homing,
    /// Alarm: motion is locked until it is cleared (GRBL `ALARM:n`).
    Alarm(String),
}

/// Controller state and position.
#[derive(Debug, Clone, PartialEq)]
pub struct GantryStatus {
    /// State.
    pub state: GantryState,
    /// Reported machine position.
    pub position: Position,
}

/// A 2-axis motion controller (GRBL 1.1 on the lab rig). Drivers report the controller's
/// own limits and alarms; the daemon also enforces its configured soft limits on every
/// move, whatever the driver.
#[async_trait]
pub trait Gantry: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// The controller's travel.
    fn travel(&self) -> Envelope;

    /// Runs the homing cycle; returns the position once idle.
    ///
    /// Cancel safety: not cancel-safe; call [`Gantry::hold`] after cancelling.
    async fn home(&mut self) -> Result<Position, DeviceError>;

    /// Moves to `target` at `feed_mm_min` and returns only once the controller reports
    /// idle at the target, with the position it reports. An alarm during the move is an
    /// `alarm` error.
    ///
    /// Cancel safety: not cancel-safe: the controller may still be moving when the future
    /// is dropped; call [`Gantry::hold`] after cancelling.
    async fn move_to(
        &mut self,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<Position, DeviceError>;

    /// Current state and position.
    ///
    /// Cancel safety: cancel-safe.
    async fn status(&mut self) -> Result<GantryStatus, DeviceError>;

    /// Stops motion promptly and keeps the position (feed hold). Idempotent.
    ///
    /// Cancel safety: cancel-safe.
    async fn hold(&mut self) -> Result<(), DeviceError>;
}
