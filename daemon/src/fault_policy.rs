//! What the daemon does with each kind of device fault. The kinds come from the driver
//! traits; the policy lives here, not in the trait crate.
//!
//! **The policy, in order:**
//! 1. **Bounded automatic retries, for idempotent steps only.** An acoustic recording,
//!    a depth frame and an env reading can be taken again without changing anything:
//!    after a `timeout` (a hang ended by the deadline, a dropped frame), a `protocol`
//!    error (a short read, a garbled answer) or a `device_fault` (a transfer error, a
//!    missing sensor) the step is retried by itself up to `faults.retries` times
//!    (default 2, at most 10), with an event per retry. `busy` and `not_ready` are
//!    retried 3 times by any step but motion. A failed attempt is never recorded: the
//!    engine records a recording or frame only once its call returned it whole.
//! 2. **Never for motion.** A gantry fault (move, homing, the arrival check) is never
//!    retried by itself: the carriage may be anywhere.
//! 3. **Then suspend with the gantry held**: the fault is published (`/events` as a
//!    `foxglove.Log` in the MCAP and live, `/scan/status` = suspended with the fault's
//!    kind and device), the recording is checkpointed, and the engine waits for
//!    `resume` (retry the same step: no point is skipped) or `abort`. `--on-fault abort`
//!    ends unattended runs instead.
//! 4. **On resume the device is brought back**: a device that went away
//!    (`disconnected`), or a DAQ, camera or env sensor that hung (`timeout`), is re-opened (the DAQ re-configured and its
//!    waveform loaded again), a gantry that lost its position is homed, one in alarm
//!    unlocked.
//! 5. Configuration faults (`invalid_argument`, `unsupported`, `limit_violation`) fail
//!    the scan: retrying cannot help.

use crate::devices::Role;
use vinescan_drivers::ErrorKind;

/// The engine's answer to a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    /// End the scan: retrying cannot succeed (a configuration problem).
    Fail,
    /// Suspend with the gantry held until an operator resumes or aborts.
    Suspend,
}

/// How the engine answers a fault of `kind` (under the suspend policy).
pub fn response(kind: ErrorKind) -> Response {
    match kind {
        ErrorKind::InvalidArgument | ErrorKind::Unsupported | ErrorKind::LimitViolation => {
            Response::Fail
        }
        _ => Response::Suspend,
    }
}

/// Whether a step of `role` may be repeated without changing anything (a recording, a
/// frame, a reading); motion and the fan's switching may not.
pub fn idempotent(role: Role) -> bool {
    matches!(role, Role::Daq | Role::Camera | Role::Env)
}

/// How many times the engine retries a step of `role` by itself before it suspends,
/// with `retries` = `faults.retries`: module docs. An e-stop, an alarm or a disconnect
/// never is, and motion never is.
pub fn automatic_retries(role: Role, kind: ErrorKind, retries: u32) -> u32 {
    if role == Role::Gantry {
        return 0;
    }
    match kind {
        ErrorKind::NotReady | ErrorKind::Busy => 3,
        ErrorKind::Timeout | ErrorKind::Protocol | ErrorKind::DeviceFault if idempotent(role) => {
            retries
        }
        _ => 0,
    }
}

/// Whether the device of `role` must be opened again before the step is retried after
/// an operator's resume: it went away, or (a DAQ, camera or env sensor) it hung: a
/// device that stopped answering is re-opened rather than trusted. A gantry that timed
/// out is homed instead (the engine's recovery).
pub fn reopen_before_retry(role: Role, kind: ErrorKind) -> bool {
    kind == ErrorKind::Disconnected || (kind == ErrorKind::Timeout && idempotent(role))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_errors_fail_and_e_stops_are_never_retried_by_themselves() {
        assert_eq!(response(ErrorKind::LimitViolation), Response::Fail);
        assert_eq!(response(ErrorKind::Timeout), Response::Suspend);
        assert_eq!(response(ErrorKind::EStop), Response::Suspend);
        for role in [Role::Daq, Role::Gantry, Role::Camera, Role::Env, Role::Fan] {
            assert_eq!(automatic_retries(role, ErrorKind::EStop, 2), 0);
            assert_eq!(automatic_retries(role, ErrorKind::Disconnected, 2), 0);
            assert_eq!(automatic_retries(role, ErrorKind::Alarm, 2), 0);
        }
        assert_eq!(automatic_retries(Role::Fan, ErrorKind::NotReady, 2), 3);
        assert!(reopen_before_retry(Role::Gantry, ErrorKind::Disconnected));
        assert!(reopen_before_retry(Role::Daq, ErrorKind::Timeout));
        assert!(!reopen_before_retry(Role::Gantry, ErrorKind::Timeout));
        assert!(!reopen_before_retry(Role::Camera, ErrorKind::Protocol));
    }

    #[test]
    fn idempotent_steps_retry_transient_faults_and_motion_never_retries() {
        for kind in [
            ErrorKind::Timeout,
            ErrorKind::Protocol,
            ErrorKind::DeviceFault,
        ] {
            for role in [Role::Daq, Role::Camera, Role::Env] {
                assert_eq!(automatic_retries(role, kind, 2), 2, "{role:?} {kind}");
                assert_eq!(automatic_retries(role, kind, 0), 0, "{role:?} {kind}");
            }
            assert_eq!(automatic_retries(Role::Gantry, kind, 2), 0);
            assert_eq!(automatic_retries(Role::Fan, kind, 2), 0);
        }
        assert_eq!(automatic_retries(Role::Gantry, ErrorKind::NotReady, 2), 0);
        assert_eq!(automatic_retries(Role::Gantry, ErrorKind::Busy, 2), 0);
    }
}
