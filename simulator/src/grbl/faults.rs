//! Faults the emulator can inject into its serial conversation.

use serde::{Deserialize, Serialize};

/// One fault, armed once `after_lines` lines have been taken from the RX buffer (0 =
/// at once; for [`super::GrblEmulator::inject`], counted from the injection), so that
/// e.g. `drop_reply` with `after_lines = 2` loses the third line's `ok`. Each fires
/// once. In TOML: `{ kind = "alarm", code = 1, after_lines = 5 }`.
///
/// In a config's `faults` list, `probability` and `seed` instead of `after_lines` fire
/// it after each line with that probability ([`crate::emulator_faults`]), as often as
/// it is drawn: `drop_reply` and `garble_line` add up (two firings lose two `ok`s),
/// `stall_status` starts its stall anew, `alarm` is raised again (also while in alarm:
/// a critical one needs a reset each time), `hang_up` with `reopen` hangs up the fresh
/// pty again (without `reopen` the port is dead after the first).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GrblFault {
    /// The next `ok` is never sent.
    DropReply {
        /// Lines to wait for.
        #[serde(default)]
        after_lines: u64,
    },
    /// The next reply line (of any kind) is corrupted.
    GarbleLine {
        /// Lines to wait for.
        #[serde(default)]
        after_lines: u64,
    },
    /// `?` gets no answer for `duration_ms` of simulated time, or until a reset when
    /// absent. Also `hang`, its name in the shared vocabulary.
    #[serde(alias = "hang")]
    StallStatus {
        /// Lines to wait for.
        #[serde(default)]
        after_lines: u64,
        /// How long, simulated ms; none = until reset.
        #[serde(default)]
        duration_ms: Option<u64>,
    },
    /// `ALARM:code` at once: motion stops dead. Codes 1 (hard limit, shows `Pn:X`
    /// until reset) and 2 need a reset before anything but real-time commands is
    /// taken, like GRBL's critical alarms.
    Alarm {
        /// Lines to wait for.
        #[serde(default)]
        after_lines: u64,
        /// The GRBL alarm code, 1 to 9.
        code: u8,
    },
    /// The master side is closed: the client reads EOF/EIO. With `reopen` (the
    /// default) a fresh pty is symlinked at the same path at once and the firmware
    /// restarts as from power-up, as a USB adapter re-enumerating would; without, the
    /// port stays dead until the emulator stops. Also `disconnect`.
    #[serde(alias = "disconnect")]
    HangUp {
        /// Lines to wait for.
        #[serde(default)]
        after_lines: u64,
        /// Serve again on a fresh pty at the same path.
        #[serde(default = "yes")]
        reopen: bool,
    },
}

fn yes() -> bool {
    true
}

impl GrblFault {
    /// Lines to wait for.
    pub fn after_lines(&self) -> u64 {
        match self {
            GrblFault::DropReply { after_lines }
            | GrblFault::GarbleLine { after_lines }
            | GrblFault::StallStatus { after_lines, .. }
            | GrblFault::Alarm { after_lines, .. }
            | GrblFault::HangUp { after_lines, .. } => *after_lines,
        }
    }
}

impl crate::emulator_faults::CountedFault for GrblFault {
    const COUNT_KEY: &'static str = "after_lines";

    fn check(&self) -> Result<(), String> {
        match self {
            GrblFault::Alarm { code, .. } if !(1..=9).contains(code) => {
                Err(format!("alarm code must be 1 to 9 (got {code})"))
            }
            GrblFault::StallStatus {
                duration_ms: Some(d),
                ..
            } if *d > 86_400_000 => Err(format!("duration_ms at most a day (got {d})")),
            _ => Ok(()),
        }
    }
}
