//! # vinescan-grbl
//!
//! A GRBL 1.1 gantry driver over a serial port: [`GrblGantry`] implements
//! [`vinescan_drivers::Gantry`].
//!
//! ```no_run
//! use vinescan_drivers::Gantry;
//! use vinescan_grbl::{GrblConfig, GrblGantry};
//! use vinescan_protocol::capture::Position;
//!
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! let mut cfg = GrblConfig::new("/dev/ttyACM0");
//! cfg.origin_mm = [-1400.0, -1400.0]; // MPos of the rig's (0, 0) after homing
//! cfg.expect.homing = Some(true);
//! cfg.validate()?;
//! let g = GrblGantry::new(cfg); // no I/O yet
//! g.open().await?; // soft reset, banner, `$$` checked, `$#`, `G21 G90`
//! g.home().await?;
//! let at = g.move_to(Position::new(700.0, 700.0), 3000.0).await?; // idle there
//! println!("at {at}");
//! # Ok(())
//! # }
//! ```
//!
//! ## Setup
//! The user running the daemon needs read-write access to the port (on Debian and
//! Ubuntu, membership of the `dialout` group); a port locked by another program is
//! `busy`. The tests need no hardware: they run a scripted GRBL peer on a pseudo-terminal.
//!
//! ## Layout
//! - [`config`]: [`GrblConfig`], the `[devices.gantry]` keys of this driver, bounded by
//!   [`GrblConfig::validate`].
//! - [`report`]: the parser of every line GRBL 1.1 sends (pure, no I/O), and the error
//!   and alarm codes in words.
//! - [`link`]: the serial port on an OS thread of its own, streaming lines by character
//!   counting and writing real-time bytes at once.
//! - `gantry`: [`GrblGantry`], a cheap handle over the link and a polling task
//!   (`poll.rs`: sends `?`, reads the link's events, publishes the status).
//! - `error`: [`GrblError`], mapped to the shared [`vinescan_drivers::ErrorKind`].
//!
//! ## GRBL habits handled
//! - `ok` means a line was *planned*, not that the move ended: `move_to` returns once a
//!   status report shows `Idle` within `arrival_tolerance_mm` of the target.
//! - Status reports (`?`, polled at `status_poll_hz` while anything moves, else
//!   `idle_poll_hz`) interleave with replies; they never count as a reply.
//! - Lines end with `\n` only; at most 127 bytes of lines await their `ok` (GRBL's
//!   receive buffer); real-time bytes bypass the count.
//! - A soft reset (0x18, or a banner the controller sends by itself) flushes GRBL's
//!   buffers: pending lines fail, the count restarts. Most boards and every pty do not
//!   reset when the port opens, so `open` soft-resets and waits for the banner
//!   (`reset_on_open`).
//! - GRBL reports `Alarm` without a code after start-up with homing on: that is
//!   [`vinescan_drivers::AlarmCode::HomingRequired`]; an `ALARM:N` is remembered until
//!   the state leaves `Alarm`.
//! - `$H` is answered only once homed, and some boards do not answer `?` meanwhile: no
//!   stall is declared during homing (bounded by `homing_timeout_s` instead).
//! - No status report for `status_timeout_s` is a stall (`timeout`); the status watch
//!   keeps its last value, also after a disconnect.
//! - `error:N` and `ALARM:N` carry the firmware's meaning in words.
//!
//! ## Assumptions
//! - Positions are rig-frame: rig = MPos − `origin_mm`. Moves and jogs are sent in
//!   machine coordinates (`G53`), so the work offset never moves the carriage.
//! - GRBL's machine space after homing is −`$130`…0 (x) and −`$131`…0 (y), the default
//!   homing direction; the travel is that minus `origin_mm`.
//! - Only X and Y are commanded; a third axis in reports is ignored.
//! - Reports carry `MPos`, or `WPos` with a `WCO` seen earlier (until the first `WCO`,
//!   a `WPos` report updates the state but not the position).
//! - One motion at a time: `move_to`, `jog` and `home` are `busy` unless the controller
//!   is idle with nothing pending (GRBL would queue them).
//! - A reply not received within `reply_timeout_s` is taken as lost: the call fails
//!   with `timeout` and its bytes stop counting, so later replies still pair with their
//!   lines. Should that reply only have been late, it is taken for the next line's
//!   (the lesser harm); a reset or re-open clears all accounting.

pub mod config;
mod error;
mod gantry;
pub mod link;
pub mod report;
#[cfg(test)]
mod test_peer;

pub use config::{ExpectedSettings, GrblConfig};
pub use error::GrblError;
pub use gantry::GrblGantry;

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn handles_cross_tasks() {
        assert_send_sync::<GrblGantry>();
        assert_send_sync::<link::Link>();
        assert_send_sync::<GrblError>();
    }
}
