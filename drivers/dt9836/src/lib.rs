//! # vinescan-dt9836
//!
//! The first, pure (no I/O) pieces of a driver for the Data Translation DT9836 USB
//! DAQ (a Cypress EZ-USB FX2 behind bulk endpoints), restated from what is publicly
//! known of its protocol (`docs/DT9836.md` in the shared docs).
//!
//! ## Layout
//! - [`hex`]: the Intel HEX parser for the FX2 loader and the board firmware file.
//! - [`command`]: the firmware's command packets (encode, split at the 64-byte limit)
//!   and the exact-length check and decoding of their answers.
//! - [`eeprom`]: the board's EEPROM (identity, serial number) and its read commands.
//! - [`registers`]: the local-bus registers used, the doc's initialisation sequence,
//!   clock periods, channel masks and the interrupt status check.
//! - [`stream`]: the A/D sample stream into channel-major `i16` counts.
//! - [`assumptions`]: what the code takes for granted that the doc leaves open, in one
//!   place, to confirm on the first run with real hardware.
//! - `error`: [`Dt9836Error`], mapped to the shared [`vinescan_drivers::ErrorKind`].
//!
//! ## Still to come (none of it exists yet)
//! - a transport trait over `nusb` (bulk endpoints 0x01/0x81/0x82/0x06/0x88, vendor
//!   requests 0xA0/0xA3 for the firmware download and re-enumeration 0x9836 → 0x3698);
//! - an emulator of the board behind that trait, for tests without hardware;
//! - the [`vinescan_drivers`] `Daq` implementation on top.

pub mod assumptions;
pub mod command;
pub mod eeprom;
mod error;
pub mod hex;
pub mod registers;
pub mod stream;

pub use error::Dt9836Error;
