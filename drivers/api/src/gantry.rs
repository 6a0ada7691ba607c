//! The 2-axis gantry.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;
use vinescan_protocol::capture::{Envelope, Position};

/// Why the controller is in alarm (GRBL 1.1 `ALARM:n` codes, plus the states GRBL
/// reports as an alarm without a code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum AlarmCode {
    /// `ALARM:1`: a hard limit switch was hit; position lost.
    HardLimit,
    /// `ALARM:2`: a target beyond the travel was refused; position kept.
    SoftLimit,
    /// `ALARM:3`: reset while in motion; position lost.
    AbortCycle,
    /// `ALARM:4`/`5`: probe failure; position kept.
    ProbeFail,
    /// `ALARM:6`–`9`: homing failed; position lost.
    HomingFail,
    /// Alarm at power-up or after a reset with homing enabled: home (`$H`) first.
    HomingRequired,
    /// The emergency stop was pressed or commanded.
    EStop,
    /// Another code.
    Other(u8),
}

impl AlarmCode {
    /// The code from GRBL's `ALARM:n`.
    pub fn from_grbl(n: u8) -> Self {
        match n {
            1 => Self::HardLimit,
            2 => Self::SoftLimit,
            3 => Self::AbortCycle,
            4 | 5 => Self::ProbeFail,
            6..=9 => Self::HomingFail,
            n => Self::Other(n),
        }
    }

    /// Whether the machine position can no longer be trusted, so that the gantry must
    /// be homed before it moves again.
    pub fn position_lost(self) -> bool {
        !matches!(self, Self::SoftLimit | Self::ProbeFail)
    }
}

/// What the motion controller is doing (GRBL 1.1's states).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GantryState {
    /// Stopped, ready for a command.
    Idle,
    /// Executing a move (GRBL `Run`).
    Moving,
    /// Jogging.
    Jog,
    /// Feed hold: motion stopping (`complete = false`) or stopped (`true`), position
    /// kept.
    Hold {
        /// Whether the carriage has come to rest.
        complete: bool,
    },
    /// Homing cycle in progress.
    Homing,
    /// Safety door open.
    Door,
    /// Asleep: a reset is needed.
    Sleep,
    /// Check mode: G-code is parsed, nothing moves.
    Check,
    /// Alarm: motion is locked until it is cleared.
    Alarm {
        /// Why.
        code: AlarmCode,
        /// The controller's words.
        message: String,
    },
}

impl GantryState {
    /// Whether the state is an alarm that lost the machine position (home first).
    pub fn needs_homing(&self) -> bool {
        matches!(self, GantryState::Alarm { code, .. } if code.position_lost())
    }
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
/// move, and moves only from `Idle`, whatever the driver.
#[async_trait]
pub trait Gantry: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// The controller's travel.
    fn travel(&self) -> Envelope;

    /// Opens the controller, or re-opens it after a disconnect. A controller that lost
    /// its position on the way (GRBL resets when its port reopens) reports an alarm
    /// with [`AlarmCode::HomingRequired`] afterwards.
    ///
    /// Cancel safety: cancel-safe.
    async fn open(&mut self) -> Result<(), DeviceError>;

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

    /// Clears an alarm whose position is still trusted (GRBL `$X`). Clearing an alarm
    /// that lost the position is refused with `alarm`: home instead.
    ///
    /// Cancel safety: cancel-safe.
    async fn unlock(&mut self) -> Result<(), DeviceError>;

    /// Emergency stop: halts motion at once (GRBL soft reset, 0x18). A stop during
    /// motion loses the position: the controller reports an alarm that needs homing.
    ///
    /// Cancel safety: cancel-safe.
    async fn reset(&mut self) -> Result<(), DeviceError>;
}
