//! A GRBL 1.1 controller emulated on a real pseudo-terminal, for the GRBL driver to talk
//! to end to end (a *wire sim*, next to the in-process [`crate::SimGantry`]).
//!
//! [`GrblEmulator::start`] opens a pty, symlinks its slave at `emulators.grbl.pty` and
//! serves it from an OS thread. The firmware itself is [`GrblCore`], a pure state
//! machine (bytes in, bytes out, [`GrblCore::advance`] for simulated time) testable
//! without a pty. Every motion step publishes the rig-frame carriage position (`MPos −
//! origin_mm`) into the shared [`crate::World`] and advances the [`crate::SimClock`] by
//! the step; real time is simulated time × `time_scale` (0: motion completes at once in
//! real time, in steps of [`crate::MOTION_STEP`], the clock still advancing by the full
//! move time).
//!
//! ## What is emulated (GRBL 1.1h)
//! - Banner `Grbl 1.1h ['$' for help]` after power-up and every soft reset, followed
//!   by `[MSG:'$H'|'$X' to unlock]` when in alarm (power-up with `$22=1`, any reset
//!   from an alarm or during motion).
//! - `$` (help), `$$`, `$N=v`, `$#`, `$G`, `$I`, `$N`, `$C` (check mode; leaving it
//!   soft-resets), `$X`, `$H`, `$J=`, `$SLP`, `$RST=$|#|*`.
//! - G-code subset of [`gcode`]: `G0 G1 G4 G10 L2/L20 G17 G20 G21 G53 G54..G59 G90
//!   G91 G92 G92.1 G94`, `M3/M4/M5/M8/M9` (no-ops), `F S T N`; GRBL's `error:N` codes.
//! - Real-time `?`, `!`, `~`, 0x18, 0x84 (safety door), 0x85 (jog cancel); other bytes
//!   ≥ 0x80 (overrides) are ignored.
//! - A 127-byte RX buffer: bytes arriving while it is full are lost. Lines leave it
//!   into a 15-block planner; `ok` is sent once a line's block is in the planner, so a
//!   sender that ignores the budget loses bytes while the planner is full. A block that
//!   moves no axis by a whole step is dropped (its line still gets `ok`), as GRBL's
//!   planner drops empty blocks.
//! - Status `<State|MPos:x,y,z|Bf:..|FS:f,s|Pn:..|WCO:..|Ov:..>` per `$10` as a mask
//!   (bit 0: MPos, else WPos; bit 1: `Bf:`), so the default `$10=1` gives MPos and no
//!   `Bf:`; `$10=3` adds it. `WCO:` on the first report after a reset or a change of
//!   the offsets and every 10th after, `Ov:100,100,100` on the report after each
//!   `WCO:`; `Pn:X` after a hard limit (until reset), `Pn:D` while the door is open.
//!   Positions on the `$100/$101` step grid, 3 decimals (4 in inches with `$13=1`); Z
//!   is reported, always 0.
//! - Motion: each block a rest-to-rest trapezoid, feed and acceleration limited per axis
//!   (`$110/$111`, `$120/$121`); G0 at the axis maxima. `Run`/`Idle`/`Jog` follow.
//! - Feed hold decelerates along the path (`Hold:1`, then `Hold:0`), `~` resumes to the
//!   target; a hold while jogging cancels the jog; `!` while idle enters `Hold:0`.
//! - Soft reset while moving, holding not yet complete or homing: `ALARM:3` (`ALARM:6`
//!   homing), position lost (state `Alarm`); buffers and planner flushed; G92 and the
//!   modal state reset; G54..G59 kept.
//! - Soft limits (`$20=1`): a G0/G1 target outside machine space `[−$130, 0] ×
//!   [−$131, 0]` raises `ALARM:2` (while moving: holds first, then the alarm, position
//!   kept); a `$J=` target outside is `error:15` without moving. Hard limits (`$21=1`):
//!   leaving machine space (possible with `$20=0`) raises `ALARM:1`. Alarms 1 and 2 are
//!   critical: `[MSG:Reset to continue]`, no line is taken until a soft reset.
//! - After every alarm the firmware pauses [`ALARM_PAUSE`](self::core::ALARM_PAUSE) (simulated time),
//!   answering `?` but taking no line.
//! - Homing `$H` (`$22=1`, else `error:5`): state `Home`, a straight seek to machine
//!   (0, 0) at `$25` (`homing_seek_mm_min`), then a pull-off to (−`$27`, −`$27`) at `$24`; ends `Idle` at
//!   MPos (−1, −1) with the defaults, rig frame `(−1, −1) − origin_mm` = (1399, 1399)
//!   with the default origin. `?` gets no answer while homing (a real habit).
//! - `\r\n` line endings give an extra `ok` for the empty line, as on real GRBL.
//! - Faults ([`GrblFault`]): `drop_reply`, `garble_line`, `stall_status`, `alarm`,
//!   `hang_up`, from the config or [`GrblEmulator::inject`].
//!
//! ## Differences from real GRBL and assumptions
//! - Two axes; `Z` words are `error:20`. No arcs, probing, G28/G30 motion, spindle,
//!   coolant, overrides (`Ov:` always 100 %), startup lines (`$N` lists two empty ones,
//!   `$Nx=` is `error:3`), EEPROM persistence (settings live as long as the emulator).
//! - No junction blending: the planner plays blocks one by one, each from rest to rest
//!   (GRBL keeps speed through junctions per `$11`). Moves take longer than GRBL's.
//! - Homing is one straight diagonal seek plus pull-off, no switch search and re-approach.
//! - A soft-limit violation gets neither `ok` nor `error`, only the alarm.
//! - The door has no switch: 0x84 opens it (`Door:2` while decelerating, `Door:1` at
//!   rest), `~` closes it and resumes at once (no `Door:3`, no `Door:0`).
//! - `G53` must come with `G0`/`G1` on its line (`error:30` otherwise).
//! - `$1xx=0` (steps, rates, accelerations) is refused with `error:4`.
//! - Sync: G4, G10 and a change of G54..G59 wait for motion to end before their `ok`;
//!   G92 does not.
//! - The pty has no DTR: opening the port does not reset the firmware unless
//!   `reset_on_open` is set. Opens and closes are noticed by polling the master for
//!   `POLLHUP` every 5 ms: a close followed by a re-open within that is one session
//!   (no reset). Output produced while no client has the slave open is
//!   discarded (the banner at start is lost, as on a real board already running).
//! - A `hang_up` fault closes the master (the client reads EOF/EIO); with `reopen` (the
//!   default) a fresh pty is symlinked at the same path at once and the firmware starts
//!   as from power-up (alarm with homing enabled, position kept physically but lost to
//!   the firmware); the client must reopen the path.
//! - `Bf:` reports 128 free RX bytes when empty (as GRBL does) though 127 are usable.

pub mod config;
pub mod core;
pub mod faults;
pub mod gcode;
pub mod motion;
mod pty;
pub mod settings;

pub use self::config::GrblEmulatorConfig;
pub use self::core::{GrblCore, State};
pub use self::faults::GrblFault;
pub use self::pty::GrblEmulator;

#[cfg(test)]
mod tests;
