//! Fault injection shared by every simulated device: `sim.faults` entries and
//! `sim_fail_next` calls.
//!
//! One vocabulary for every device ([`SimFaultKind`], `sim.faults[].kind`), each name
//! with the shared [`ErrorKind`] a driver would report for it:
//!
//! | kind | error kind | what the device does |
//! |---|---|---|
//! | `transfer_error` | `device_fault` | the call fails at once (a USB transfer or serial write failed) |
//! | `timeout` | `timeout` | the call fails at once, saying it timed out |
//! | `short_read` | `protocol` | the DAQ returns a record cut to half its samples (the engine's shape check refuses it); other devices fail with `protocol` |
//! | `frame_drop` | `timeout` | the frame or record never arrived: the call fails with `timeout` |
//! | `alarm` | `alarm` | the call fails with `alarm` |
//! | `disconnect` | `disconnected` | the device drops off: every call fails until it is opened again |
//! | `sensor_missing` | `device_fault` | the device answers without its sensor |
//! | `hang` | (none) | the call never returns: only the caller's deadline ends it |
//!
//! Every [`ErrorKind`] name (`busy`, `not_ready`, `e_stop`, ...) is accepted too and
//! fails the call at once with that kind.
//!
//! The emulators' `faults` lists speak their device's own terms and accept the shared
//! names where one applies: GRBL `hang` = `stall_status`, `disconnect` = `hang_up`,
//! `alarm`; DT9836 `transfer_error` = `stall`, `short_read` = `short_transfer`,
//! `disconnect`; TEMPer `timeout` = `no_reply`, `sensor_missing` = `sensor_absent`,
//! `hang`, `disconnect`. They fire at a line, transfer or query count, or at random with
//! `probability` and `seed` ([`crate::emulator_faults`]).
//!
//! A fault fails its device's `nth` call (from 0: the DAQ counts acquisitions, the
//! gantry moves, the camera captures, the env sensor reads, the fan switches), or, with
//! `probability`, each call at random with that probability from its own `seed`
//! (reproducible).

use crate::emulator_faults::RandomSchedule;
use crate::SimError;
use vinescan_drivers::{DriverError, ErrorKind};
use vinescan_protocol::config::SimFault;

pub use crate::emulator_faults::MAX_EMULATOR_FAULTS;

/// Device roles that accept faults, as in `sim.faults[].device`.
pub(crate) const ROLES: [&str; 5] = ["daq", "gantry", "camera", "env", "fan"];

/// What an injected fault does to the call it hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimFaultKind {
    /// The call fails at once with this kind.
    Error(ErrorKind),
    /// The DAQ returns a record cut short; other devices fail with `protocol`.
    ShortRead,
    /// The frame never arrives: the call fails with `timeout`.
    FrameDrop,
    /// The device answers without its sensor (`device_fault`).
    SensorMissing,
    /// A transfer failed (`device_fault`).
    TransferError,
    /// The call never returns; only the caller's deadline ends it.
    Hang,
}

impl SimFaultKind {
    /// The names of the shared vocabulary (module docs), besides every error kind's.
    pub const NAMES: [&'static str; 8] = [
        "transfer_error",
        "timeout",
        "short_read",
        "frame_drop",
        "alarm",
        "disconnect",
        "sensor_missing",
        "hang",
    ];

    /// Parses a `sim.faults[].kind`.
    pub fn from_name(s: &str) -> Option<Self> {
        Some(match s {
            "transfer_error" => Self::TransferError,
            "short_read" => Self::ShortRead,
            "frame_drop" => Self::FrameDrop,
            "sensor_missing" => Self::SensorMissing,
            "hang" => Self::Hang,
            "disconnect" => Self::Error(ErrorKind::Disconnected),
            other => Self::Error(ErrorKind::from_name(other)?),
        })
    }

    /// The error the call fails with (a hang has none: it never ends by itself).
    pub(crate) fn error(self, device: &'static str, call: u64) -> SimError {
        let (kind, what) = match self {
            Self::Error(k) => (k, k.name()),
            Self::ShortRead => (ErrorKind::Protocol, "short read"),
            Self::FrameDrop => (ErrorKind::Timeout, "frame dropped: nothing arrived"),
            Self::SensorMissing => (ErrorKind::DeviceFault, "sensor missing"),
            Self::TransferError => (ErrorKind::DeviceFault, "transfer error"),
            Self::Hang => (ErrorKind::Timeout, "hung"),
        };
        SimError::Injected {
            device,
            call,
            kind,
            what,
        }
    }
}

/// When a configured fault fires.
#[derive(Debug, Clone)]
enum Schedule {
    /// At this call, once.
    Nth(u64),
    /// At every call with its probability.
    Random(RandomSchedule),
}

/// What [`FaultInjector::check`] says about a call.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Injection {
    /// The call goes on as usual.
    None,
    /// The call fails with this error.
    Fail(SimError),
    /// The DAQ's record is cut short (other devices get [`Injection::Fail`]).
    ShortRead,
    /// The call never returns.
    Hang,
}

impl Injection {
    /// Fails the call for a device that has no short reads of its own: everything but
    /// `None` and `Hang` becomes an error.
    pub(crate) fn into_result(self, device: &'static str, call: u64) -> Result<bool, SimError> {
        match self {
            Injection::None => Ok(false),
            Injection::Hang => Ok(true),
            Injection::Fail(e) => Err(e),
            Injection::ShortRead => Err(SimFaultKind::ShortRead.error(device, call)),
        }
    }
}

/// Waits forever: an injected hang, ended only by the caller's deadline.
pub(crate) async fn hang<T>() -> T {
    std::future::pending().await
}

/// Counts one device's main operation and fails the scheduled calls, each exactly once
/// (random faults at each call with their probability).
#[derive(Debug, Clone)]
pub(crate) struct FaultInjector {
    device: &'static str,
    calls: u64,
    scheduled: Vec<(Schedule, SimFaultKind)>,
    next: Option<SimFaultKind>,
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
            let kind = SimFaultKind::from_name(&f.kind).ok_or_else(|| SimError::Config {
                key: format!("sim.faults[{i}].kind"),
                reason: format!(
                    "`{}` is not a fault ({}) or an error kind ({})",
                    f.kind.escape_debug(),
                    SimFaultKind::NAMES.join(", "),
                    ErrorKind::ALL.map(ErrorKind::name).join(", ")
                ),
            })?;
            let schedule = match f.probability {
                Some(p) => Schedule::Random(RandomSchedule::new(p, f.seed).map_err(|reason| {
                    SimError::Config {
                        key: format!("sim.faults[{i}].probability"),
                        reason,
                    }
                })?),
                None => Schedule::Nth(f.nth),
            };
            if f.device == device {
                scheduled.push((schedule, kind));
            }
        }
        Ok(Self {
            device,
            calls: 0,
            scheduled,
            next: None,
        })
    }

    /// Counts a call and says what happens to it.
    pub(crate) fn check(&mut self) -> Injection {
        let call = self.calls;
        self.calls += 1;
        let kind = self.next.take().or_else(|| self.fire(call));
        match kind {
            None => Injection::None,
            Some(SimFaultKind::Hang) => Injection::Hang,
            Some(SimFaultKind::ShortRead) => Injection::ShortRead,
            Some(kind) => Injection::Fail(kind.error(self.device, call)),
        }
    }

    /// Counts a call; fails it if it is scheduled to fail (short reads fail with
    /// `protocol`); `Ok(true)` if it must hang.
    pub(crate) fn check_call(&mut self) -> Result<bool, SimError> {
        let call = self.calls;
        self.check().into_result(self.device, call)
    }

    /// The check every simple device makes before its operation: a disconnected device
    /// fails; a scheduled fault fails the call (a `disconnect` leaves `connected` false
    /// until the device is opened again) or hangs it until the caller's deadline.
    pub(crate) async fn gate(&mut self, connected: &mut bool) -> Result<(), SimError> {
        if !*connected {
            return Err(SimError::Disconnected);
        }
        match self.check_call() {
            Ok(false) => Ok(()),
            Ok(true) => hang().await,
            Err(e) => {
                *connected = e.kind() != ErrorKind::Disconnected;
                Err(e)
            }
        }
    }

    /// The fault scheduled for `call`, if any (a fixed one is used up).
    fn fire(&mut self, call: u64) -> Option<SimFaultKind> {
        let mut hit = None;
        for (i, (schedule, kind)) in self.scheduled.iter_mut().enumerate() {
            let fires = match schedule {
                Schedule::Nth(n) => *n == call,
                Schedule::Random(r) => r.fires(),
            };
            if fires && hit.is_none() {
                hit = Some((i, *kind, matches!(schedule, Schedule::Nth(_))));
            }
        }
        let (i, kind, once) = hit?;
        if once {
            self.scheduled.swap_remove(i);
        }
        Some(kind)
    }

    /// Fails the next call with `kind`.
    pub(crate) fn fail_next(&mut self, kind: ErrorKind) {
        self.next = Some(SimFaultKind::Error(kind));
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
            ..SimFault::default()
        }
    }

    #[test]
    fn nth_call_fails_once() {
        let mut f = FaultInjector::from_config(
            "daq",
            &[fault("daq", 2, "timeout"), fault("gantry", 0, "alarm")],
        )
        .expect("valid faults");
        assert_eq!(f.check(), Injection::None);
        assert_eq!(f.check(), Injection::None);
        assert_eq!(
            f.check(),
            Injection::Fail(SimError::Injected {
                device: "daq",
                call: 2,
                kind: ErrorKind::Timeout,
                what: "timeout",
            })
        );
        assert_eq!(f.check(), Injection::None);
        f.fail_next(ErrorKind::Busy);
        assert!(matches!(
            f.check(),
            Injection::Fail(SimError::Injected {
                kind: ErrorKind::Busy,
                call: 4,
                ..
            })
        ));
        assert_eq!(f.check(), Injection::None);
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

    #[test]
    fn every_name_of_the_vocabulary_is_a_fault() {
        for name in SimFaultKind::NAMES {
            let mut f = FaultInjector::from_config("camera", &[fault("camera", 0, name)])
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_ne!(f.check(), Injection::None, "{name}");
        }
        let mut f = FaultInjector::from_config("daq", &[fault("daq", 0, "short_read")]).unwrap();
        assert_eq!(f.check(), Injection::ShortRead);
        let mut f = FaultInjector::from_config("env", &[fault("env", 0, "hang")]).unwrap();
        assert_eq!(f.check_call(), Ok(true));
        let mut f = FaultInjector::from_config("env", &[fault("env", 0, "short_read")]).unwrap();
        assert!(matches!(
            f.check_call(),
            Err(SimError::Injected {
                kind: ErrorKind::Protocol,
                ..
            })
        ));
    }

    #[test]
    fn random_faults_follow_their_seed_and_probability() {
        let random = |seed| SimFault {
            device: "env".into(),
            kind: "frame_drop".into(),
            probability: Some(0.25),
            seed,
            ..SimFault::default()
        };
        let failures = |seed| {
            let mut f = FaultInjector::from_config("env", &[random(seed)]).unwrap();
            (0..2000)
                .map(|_| f.check() != Injection::None)
                .collect::<Vec<_>>()
        };
        let a = failures(7);
        assert_eq!(a, failures(7), "the same seed fails the same calls");
        assert_ne!(a, failures(8));
        let n = a.iter().filter(|x| **x).count();
        assert!((400..600).contains(&n), "{n} of 2000 at p = 0.25");
        let mut bad = random(1);
        bad.probability = Some(1.5);
        let e = FaultInjector::from_config("env", &[bad]).expect_err("p > 1");
        assert!(
            matches!(e, SimError::Config { ref key, .. } if key == "sim.faults[0].probability"),
            "{e}"
        );
    }

    #[test]
    fn the_emulators_take_the_shared_names_where_one_applies() {
        use crate::dt9836::Dt9836Fault;
        use crate::grbl::GrblFault;
        use crate::temper::{TemperFault, TemperFaultPlan};
        #[derive(serde::Deserialize)]
        struct L<T> {
            f: Vec<T>,
        }
        let g: L<GrblFault> =
            toml::from_str(r#"f = [{ kind = "hang" }, { kind = "disconnect" }]"#).unwrap();
        assert!(matches!(g.f[0], GrblFault::StallStatus { .. }));
        assert!(matches!(g.f[1], GrblFault::HangUp { reopen: true, .. }));
        let d: L<Dt9836Fault> = toml::from_str(
            r#"f = [{ kind = "transfer_error", endpoint = 0x82 }, { kind = "short_read" }]"#,
        )
        .unwrap();
        assert!(matches!(d.f[0], Dt9836Fault::Stall { endpoint: 0x82, .. }));
        assert!(matches!(d.f[1], Dt9836Fault::ShortTransfer { .. }));
        let t: L<TemperFaultPlan> =
            toml::from_str(r#"f = [{ kind = "timeout" }, { kind = "sensor_missing" }]"#).unwrap();
        assert_eq!(t.f[0].kind, TemperFault::NoReply);
        assert_eq!(t.f[1].kind, TemperFault::SensorAbsent);
    }
}
