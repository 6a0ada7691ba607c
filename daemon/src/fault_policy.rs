//! What the daemon does with each kind of device fault. The kinds come from the driver
//! traits; the policy lives here, not in the trait crate.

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

/// How many times the engine retries a step by itself before it suspends: only faults
/// that say "try again later" are retried; an e-stop never is.
pub fn automatic_retries(kind: ErrorKind) -> u32 {
    match kind {
        ErrorKind::NotReady | ErrorKind::Busy => 3,
        _ => 0,
    }
}

/// Whether the device must be opened again before the step is retried.
pub fn reopen_before_retry(kind: ErrorKind) -> bool {
    kind == ErrorKind::Disconnected
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_errors_fail_and_e_stops_are_never_retried_by_themselves() {
        assert_eq!(response(ErrorKind::LimitViolation), Response::Fail);
        assert_eq!(response(ErrorKind::Timeout), Response::Suspend);
        assert_eq!(response(ErrorKind::EStop), Response::Suspend);
        assert_eq!(automatic_retries(ErrorKind::EStop), 0);
        assert_eq!(automatic_retries(ErrorKind::NotReady), 3);
        assert!(reopen_before_retry(ErrorKind::Disconnected));
        assert!(!reopen_before_retry(ErrorKind::Timeout));
    }
}
