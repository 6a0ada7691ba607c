//! What this crate assumes where the public description of the DT9836 protocol is
//! silent. Each item is a guess to confirm on the first run with real hardware (the
//! bring-up notes list them); change it here, not in the modules that use it.
//!
//! ## Commands ([`crate::command`])
//! - FX2 memory addresses in commands 0–5 are one byte wide (as the doc's table says).
//! - Commands 4/5 (FX2) take one-byte address, and-mask and or-value; 24/25 (registers)
//!   two-byte ones; the multi variants 5 and 25 start with a count byte.
//! - Only the read commands (0, 2, 10, 12, 20, 22, 32, 34, 51) are answered on 0x81.
//! - Command 32 (read single value) answers one big-endian `u16`.
//! - Command 34 (read every channel) takes no parameter and answers one big-endian
//!   `u16` per channel; the channel count comes from the version register (0x020).
//! - Command 33 (write single value) is subsystem, 3 filler bytes, channel, value:
//!   the "filler" taken to be the same 3 bytes as in start/stop (30/31).
//! - A command packet is sent at its own length, not padded to 64 bytes.
