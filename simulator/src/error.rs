//! The simulator's error enum, mapped onto the shared [`ErrorKind`]s.

use vinescan_drivers::{DriverError, ErrorKind};

/// Everything a simulated device can fail with. Match on [`DriverError::kind`], not on the
/// variants: more may be added.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A `[sim]` setting the simulator cannot use, with its dotted key.
    #[error("{key}: {reason}")]
    Config {
        /// Dotted config key, e.g. `sim.faults[2].kind`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A fault injected by `sim.faults` or a `sim_fail_next` call.
    #[error("injected fault on {device} call #{call}: {what}")]
    Injected {
        /// Device role.
        device: &'static str,
        /// Index of the failing call, from 0.
        call: u64,
        /// The kind asked for.
        kind: ErrorKind,
        /// The fault, in words (`timeout`, `short read`, ...).
        what: &'static str,
    },
    /// A sample rate the DT9836 cannot make: its 36 MHz clock over an integer, up to the
    /// converter's maximum.
    #[error("{converter} rate {rate_hz} Hz: {reason}")]
    InvalidRate {
        /// `ADC` or `DAC`.
        converter: &'static str,
        /// The rate asked for, Hz.
        rate_hz: f64,
        /// Why it cannot be made.
        reason: String,
    },
    /// More channels than the board has, or none.
    #[error("{converter}: {requested} channels requested, the board has 1 to {max}")]
    ChannelCount {
        /// `ADC` or `DAC`.
        converter: &'static str,
        /// Channels asked for.
        requested: usize,
        /// Channels the board has.
        max: usize,
    },
    /// Any other request the device cannot carry out as asked (bad range, shape, feed).
    #[error("{0}")]
    InvalidArgument(String),
    /// `acquire` before a successful `configure` and `load_waveform`.
    #[error("not configured: configure the board and load the waveform first")]
    NotConfigured,
    /// The device was disconnected and has not been opened again.
    #[error("disconnected; open the device again")]
    Disconnected,
    /// A gantry target outside the controller's travel.
    #[error("target {axis} = {target_mm} mm outside travel [{min_mm}, {max_mm}] mm")]
    OutsideTravel {
        /// `x` or `y`.
        axis: &'static str,
        /// Requested coordinate, mm.
        target_mm: f64,
        /// Lowest reachable coordinate, mm.
        min_mm: f64,
        /// Highest reachable coordinate, mm.
        max_mm: f64,
    },
    /// The gantry is in alarm; motion is locked until it is cleared.
    #[error("in alarm ({reason}); home or clear the alarm first")]
    Alarm {
        /// Why it went into alarm.
        reason: String,
    },
    /// The gantry is not idle (moving, held); it takes no new motion.
    #[error("not idle ({state}); wait or cancel first")]
    NotIdle {
        /// The state it is in.
        state: String,
    },
    /// The GRBL emulator's pseudo-terminal could not be set up at `path`.
    #[error("pty {path}: {reason}")]
    Pty {
        /// The symlink path asked for.
        path: String,
        /// What failed.
        reason: String,
    },
    /// The task playing the simulated gantry's motion is not running: no tokio runtime
    /// to start it in, or its runtime shut down during the motion.
    #[error("the gantry's motion task is not running: {0}")]
    MotionTask(String),
}

impl DriverError for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            SimError::Injected { kind, .. } => *kind,
            SimError::Config { .. }
            | SimError::InvalidRate { .. }
            | SimError::ChannelCount { .. }
            | SimError::InvalidArgument(_)
            | SimError::NotConfigured => ErrorKind::InvalidArgument,
            SimError::OutsideTravel { .. } => ErrorKind::LimitViolation,
            SimError::Disconnected => ErrorKind::Disconnected,
            SimError::Alarm { .. } => ErrorKind::Alarm,
            SimError::NotIdle { .. } => ErrorKind::Busy,
            SimError::MotionTask(_) | SimError::Pty { .. } => ErrorKind::DeviceFault,
        }
    }
}
