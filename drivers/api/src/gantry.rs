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
    /// Reported position, rig frame.
    pub position: Position,
}

/// A 2-axis motion controller (GRBL 1.1 on the lab rig). Drivers report the controller's
/// own limits and alarms; the daemon also enforces its configured soft limits on every
/// move, and moves only from `Idle`, whatever the driver.
///
/// ## A handle over the controller
/// Every method takes `&self`: a driver is a cheap handle over a task that owns the port
/// (or, in the simulator, the simulated motion), so GRBL's real-time commands — feed
/// hold `!`, cycle resume `~`, status `?`, soft reset 0x18, jog cancel 0x85 — can be sent
/// while a [`Gantry::move_to`] is in flight, from another task or from the same one
/// (`tokio::select!`, or a pinned move future polled alongside). The task keeps the
/// controller's command accounting (GRBL's `ok` per line), so a caller dropping a
/// future can never desynchronise it; [`Gantry::watch_status`] always has the latest
/// state and position, updated while the carriage moves.
///
/// ## Positions
/// Every position in and out of this trait — targets, reports, [`Gantry::travel`] — is
/// in the rig frame (the config's `devices.gantry.envelope`, 0…1400 mm on the lab rig).
/// A driver whose controller counts in another machine frame maps between the two
/// (GRBL homes to a corner and often reports negative machine coordinates: the GRBL
/// driver subtracts its configured `origin_mm`, the machine position of the rig
/// frame's origin). The work offset [`Gantry::set_work_offset`] sets only matters to
/// G-code sent in work coordinates, which these methods never send.
///
/// ## Cancel safety
/// Each method states it. No method leaves the controller inconsistent when its future
/// is dropped: motion that was started goes on until [`Gantry::hold`],
/// [`Gantry::jog_cancel`] or [`Gantry::reset`] stops it, and the next call works.
#[async_trait]
pub trait Gantry: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// The controller's travel (rig frame).
    fn travel(&self) -> Envelope;

    /// The latest status, updated as the controller reports it (while moving, at the
    /// driver's polling rate; the simulator on every motion step). A new receiver sees
    /// the current value at once. Reading it never talks to the controller; the value
    /// is kept (not updated) while the controller is disconnected.
    fn watch_status(&self) -> tokio::sync::watch::Receiver<GantryStatus>;

    /// Opens the controller, or re-opens it after a disconnect. A controller that lost
    /// its position on the way (GRBL resets when its port reopens) reports an alarm
    /// with [`AlarmCode::HomingRequired`] afterwards.
    ///
    /// Cancel safety: cancel-safe.
    async fn open(&self) -> Result<(), DeviceError>;

    /// Runs the homing cycle (GRBL `$H`, from `Idle` or an alarm, which it clears);
    /// returns the position once idle at home. The state is `Homing` meanwhile.
    ///
    /// Cancel safety: cancel-safe in the sense of [`Gantry::move_to`]: dropping the
    /// future does not stop the cycle; [`Gantry::hold`] or [`Gantry::reset`] does.
    async fn home(&self) -> Result<Position, DeviceError>;

    /// Moves to `target` (rig frame) at `feed_mm_min` and returns only once
    /// the controller reports idle at the target, with the position it reports. Refused
    /// with `busy` unless the controller is `Idle`, `alarm` in alarm, `limit_violation`
    /// outside the travel. An alarm or reset during the move is an `alarm` error; a feed
    /// hold does not end the call: it returns once [`Gantry::cycle_resume`] has taken the
    /// carriage to the target.
    ///
    /// Cancel safety: cancel-safe in the sense that dropping the future leaves the
    /// controller consistent: the move goes on (the state stays `Moving`) until it ends
    /// or [`Gantry::hold`] / [`Gantry::reset`] stops it, and every later call works
    /// (another `move_to` is `busy` until the controller is idle again). The daemon
    /// holds after cancelling.
    async fn move_to(&self, target: Position, feed_mm_min: f64) -> Result<Position, DeviceError>;

    /// Current state and position, asked of the controller (GRBL `?`).
    ///
    /// Cancel safety: cancel-safe.
    async fn status(&self) -> Result<GantryStatus, DeviceError>;

    /// Feed hold (GRBL `!`): motion decelerates to a stop along its path and the
    /// position is kept; the state goes `Hold { complete: false }`, then `Hold {
    /// complete: true }` once the carriage rests. Returns once the controller took the
    /// hold, not once the carriage stopped (watch the status for that). Idempotent; a
    /// no-op when nothing moves. A hold during a jog cancels the jog (GRBL), ending
    /// `Idle`.
    ///
    /// Cancel safety: cancel-safe.
    async fn hold(&self) -> Result<(), DeviceError>;

    /// Cycle resume (GRBL `~`): a completed hold continues to the held motion's target
    /// (a pending [`Gantry::move_to`] then returns). Ignored in any other state,
    /// including a hold that is still decelerating.
    ///
    /// Cancel safety: cancel-safe.
    async fn cycle_resume(&self) -> Result<(), DeviceError>;

    /// Jogs to `target` (rig frame; GRBL `$J=G53 X.. Y.. F..`) from `Idle`.
    /// Returns once the controller accepted the jog, not once it ends: the state is
    /// `Jog` until the carriage is idle at the target or where [`Gantry::jog_cancel`]
    /// stopped it. A target outside the travel is refused with `limit_violation`
    /// without moving (GRBL `error:15`); a jog in alarm is `alarm`, and `busy` unless
    /// idle.
    ///
    /// Cancel safety: cancel-safe.
    async fn jog(&self, target: Position, feed_mm_min: f64) -> Result<(), DeviceError>;

    /// Jog cancel (GRBL 0x85): a jog decelerates to a stop and the controller ends
    /// `Idle` with the position kept. A no-op when not jogging.
    ///
    /// Cancel safety: cancel-safe.
    async fn jog_cancel(&self) -> Result<(), DeviceError>;

    /// Sets the work offset (G54, GRBL `G10 L20 P1 X.. Y..`) so that the current machine
    /// position reads as `work_position` in work coordinates. Positions reported by
    /// this trait stay rig-frame positions; only G-code in work coordinates (not sent by
    /// these methods) is affected. From `Idle` only (`busy` otherwise, `alarm` in alarm).
    ///
    /// Cancel safety: cancel-safe.
    async fn set_work_offset(&self, work_position: Position) -> Result<(), DeviceError>;

    /// Clears an alarm whose position is still trusted (GRBL `$X`). Clearing an alarm
    /// that lost the position is refused with `alarm`: home instead. A no-op when not
    /// in alarm.
    ///
    /// Cancel safety: cancel-safe.
    async fn unlock(&self) -> Result<(), DeviceError>;

    /// Emergency stop: halts motion at once (GRBL soft reset, 0x18) and ends any pending
    /// [`Gantry::move_to`] with `alarm`. A stop during motion loses the position: the
    /// controller reports an alarm that needs homing ([`AlarmCode::AbortCycle`]); at
    /// rest, read [`GantryState::needs_homing`] from the status afterwards.
    ///
    /// Cancel safety: cancel-safe.
    async fn reset(&self) -> Result<(), DeviceError>;
}
