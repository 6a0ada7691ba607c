//! Fault injection shared by every simulated device: `sim.faults` entries and
//! `sim_fail_next` calls.

use crate::SimError;
use vinescan_drivers::ErrorKind;
use vinescan_protocol::config::{ConfigError, SimFault};

/// Most faults an emulator's `faults` list may hold.
pub const MAX_EMULATOR_FAULTS: usize = 64;

/// Checks an emulator's `faults` list (at most [`MAX_EMULATOR_FAULTS`], each by
/// `check`), naming `<table>.faults` or `<table>.faults[i]`.
pub(crate) fn check_fault_list<F>(
    table: &str,
    faults: &[F],
    check: impl Fn(&F) -> Result<(), String>,
) -> Result<(), ConfigError> {
    if faults.len() > MAX_EMULATOR_FAULTS {
        return Err(ConfigError::new(
            format!("{table}.faults"),
            format!(
                "at most {MAX_EMULATOR_FAULTS} faults (got {})",
                faults.len()
            ),
        ));
    }
    for (i, f) in faults.iter().enumerate() {
        check(f).map_err(|reason| ConfigError::new(format!("{table}.faults[{i}]"), reason))?;
    }
    Ok(())
}

/// Device roles that accept faults, as in `sim.faults[].device`.
pub(crate) const ROLES: [&str; 5] = ["daq", "gantry", "camera", "env", "fan"];

/// Counts one device's main operation and fails the scheduled calls, each exactly once.
#[derive(Debug, Clone)]
pub(crate) struct FaultInjector {
    device: &'static str,
    calls: u64,
    scheduled: Vec<(u64, ErrorKind)>,
    next: Option<ErrorKind>,
}

impl FaultInjector {
    /// The faults of `faults` addressed to `device`; unknown kinds or devices are errors
    /// naming the config key.
    pub(crate) fn from_config(device: &'static str, faults: &[SimFault]) -> Result<Self, SimError> {
        let mut scheduled = Vec::new();
        for (i, f) in faults.iter().enumerate() {
            if !ROLES.contains(&f.device.as_str()) {
                return Err(SimError::Config {
                    key: format!("sim.faults[{i}].device"),
                    reason: format!("`{}` is not one of {}", f.device, ROLES.join(", ")),
                });
            }
            let kind = ErrorKind::from_name(&f.kind).ok_or_else(|| SimError::Config {
                key: format!("sim.faults[{i}].kind"),
                reason: format!(
                    "`{}` is not an error kind ({})",
                    f.kind,
                    ErrorKind::ALL.map(ErrorKind::name).join(", ")
                ),
            })?;
            if f.device == device {
                scheduled.push((f.nth, kind));
            }
        }
        Ok(Self {
            device,
            calls: 0,
            scheduled,
            next: None,
        })
    }

    /// Counts a call; fails it if it is scheduled to fail.
    pub(crate) fn check(&mut self) -> Result<(), SimError> {
        let call = self.calls;
        self.calls += 1;
        let kind = self.next.take().or_else(|| {
            let i = self.scheduled.iter().position(|(n, _)| *n == call)?;
            Some(self.scheduled.swap_remove(i).1)
        });
        match kind {
            Some(kind) => Err(SimError::Injected {
                device: self.device,
                call,
                kind,
            }),
            None => Ok(()),
        }
    }

    /// Fails the next call with `kind`.
    pub(crate) fn fail_next(&mut self, kind: ErrorKind) {
        self.next = Some(kind);
    }

    /// Calls counted so far, failed ones included.
    pub(crate) fn calls(&self) -> u64 {
        self.calls
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(device: &str, nth: u64, kind: &str) -> SimFault {
        SimFault {
            device: device.into(),
            nth,
            kind: kind.into(),
        }
    }

    #[test]
    fn nth_call_fails_once() {
        let mut f = FaultInjector::from_config(
            "daq",
            &[fault("daq", 2, "timeout"), fault("gantry", 0, "alarm")],
        )
        .expect("valid faults");
        assert!(f.check().is_ok());
        assert!(f.check().is_ok());
        assert_eq!(
            f.check(),
            Err(SimError::Injected {
                device: "daq",
                call: 2,
                kind: ErrorKind::Timeout
            })
        );
        assert!(f.check().is_ok());
        f.fail_next(ErrorKind::Busy);
        assert!(matches!(
            f.check(),
            Err(SimError::Injected {
                kind: ErrorKind::Busy,
                call: 4,
                ..
            })
        ));
        assert!(f.check().is_ok());
        assert_eq!(f.calls(), 6);
    }

    #[test]
    fn unknown_kind_or_device_names_the_key() {
        let e = FaultInjector::from_config("daq", &[fault("daq", 0, "gremlins")])
            .expect_err("must fail");
        assert!(
            matches!(e, SimError::Config { ref key, .. } if key == "sim.faults[0].kind"),
            "{e}"
        );
        let e = FaultInjector::from_config("daq", &[fault("toaster", 0, "timeout")])
            .expect_err("must fail");
        assert!(
            matches!(e, SimError::Config { ref key, .. } if key == "sim.faults[0].device"),
            "{e}"
        );
    }
}
