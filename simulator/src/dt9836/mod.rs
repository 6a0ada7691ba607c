//! A Data Translation DT9836 board emulated behind the USB seam of `vinescan-dt9836`
//! ([`UsbBus`](vinescan_dt9836::transport::UsbBus) /
//! [`UsbDevice`](vinescan_dt9836::transport::UsbDevice)): a *wire sim* the DT9836
//! driver talks to as it would to the board, next to the in-process [`crate::SimDaq`].
//!
//! [`Dt9836Emulator::new`] builds the board from a [`Dt9836EmulatorConfig`]
//! (`[emulators.dt9836]`), the shared [`crate::World`] and [`crate::SimClock`], and a
//! seed; [`Dt9836Emulator::bus`] is the bus it sits on. Sim-only controls carry a
//! `sim_` prefix; [`Dt9836Emulator::inject`] arms a [`Dt9836Fault`].
//!
//! ```
//! use std::sync::{Arc, Mutex};
//! use std::time::Duration;
//! use vinescan_dt9836::command::{Command, Reply};
//! use vinescan_dt9836::transport::Endpoint;
//! use vinescan_protocol::config::WorldConfig;
//! use vinescan_protocol::time::Timestamp;
//! use vinescan_simulator::{Dt9836Emulator, Dt9836EmulatorConfig, SimClock, World};
//!
//! let world = Arc::new(Mutex::new(World::new(&WorldConfig::default(), 1, Timestamp(0))));
//! let clock = Arc::new(SimClock::new(Timestamp(0), 0.0));
//! let cfg = Dt9836EmulatorConfig { firmware_loaded: true, ..Default::default() };
//! let emu = Dt9836Emulator::new(cfg, world, clock, 1)?;
//! let rt = tokio::runtime::Builder::new_current_thread().enable_time().build()?;
//! let version = rt.block_on(async {
//!     let bus = emu.bus();
//!     let found = bus.find(0x0867).await?;
//!     assert_eq!(found[0].product_id, 0x3698);
//!     let mut dev = bus.open(&found[0]).await?;
//!     let read = Command::ReadRegister { address: 0x020 };
//!     let t = Duration::from_secs(5);
//!     dev.bulk_out(Endpoint::Command, &read.encode()?, t).await?;
//!     let answer = dev.bulk_in(Endpoint::Reply, read.reply_len(), t).await?;
//!     Ok::<_, Box<dyn std::error::Error>>(read.decode_reply(&answer)?)
//! })?;
//! assert_eq!(version, Reply::Word(0x4));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## What is emulated
//! - **Enumeration.** Vendor 0x0867 on bus 1. A fresh board (`firmware_loaded =
//!   false`) is 0x9836 and its bulk endpoints stall. Vendor request 0xA0 writes FX2
//!   internal RAM (0x0000..0x4000, CPU held only) or CPUCS (0xE600, one byte: 0x01
//!   holds the CPU in reset, 0x00 releases it); 0xA3 writes anywhere in the 64 KiB
//!   space, only while the loader runs. The bytes written between two releases are
//!   one image ([`Dt9836Emulator::sim_downloads`]). The first image released is the
//!   loader; releasing the second (the firmware) kills every open handle
//!   (`TransportError::Disconnected`) and after `reenumerate_ms` of tokio time the
//!   board is back at the next device address as 0x3698 with its firmware running.
//!   Opening a [`UsbId`](vinescan_dt9836::transport::UsbId) of an older enumeration
//!   fails.
//! - **Commands** on 0x01 are parsed with `vinescan_dt9836::packet` (a packet that
//!   does not parse halts 0x01: `Stall` until `clear_halt`); the answer of a read
//!   command waits on 0x81 with exactly its length (one transfer per answer, answers
//!   not yet read queue in order; reading
//!   it with a smaller `max_len` is `Babble`, as on USB). Every command is carried out:
//!   FX2 memory (256 bytes, byte addresses), I2C (the EEPROM at 0x50; another device
//!   reads 0xFF), registers and their read-modify-writes, start/stop, single values,
//!   FIFO sizes (accepted, no effect), calibration pots (stored).
//! - **EEPROM** (16 bytes): 0xC0, vendor id, product id 0x9836, device id 1 (all low
//!   byte first), FX2 config 0x04, `serial` in bytes 8–11 (in the order its hex digits give), the rest 0.
//! - **Registers**: a 16-bit file over the whole address space, 0 at firmware start.
//!   Version id (0x020) reads `version_id` and ignores writes; interrupt status
//!   (0x007) is write-1-to-clear; the read-only bits (input active 0x2000 of input
//!   control 0, output active 0x0400 of output control, output/input active
//!   0x0400/0x0200 of I/O operation control) read the emulator's state and ignore
//!   writes; the strobes of I/O operation control (0x8000, 0x0080, 0x0040, 0x0010,
//!   0x0008, 0x0001) act when written and read back as 0, the arms (0x0100, 0x0020)
//!   read back as written.
//! - **Acquisition.** D/A samples sent on 0x06 are appended to the output buffer.
//!   Output arm (0x0100) and input scan arm (0x0020) arm; output soft trigger (0x0080)
//!   turns the buffer's whole frames (D/A channels 0–1 as selected by output control
//!   bits 0–1, interleaved) into a [`Waveform`](vinescan_protocol::waveform::Waveform)
//!   at 36 MHz / output period (volts = counts × 10 V / 32768, no chirp attached), and
//!   the buffer is emptied unless waveform generator mode (0x0020) keeps it for the
//!   next trigger. Input soft trigger (0x0008) starts the record once the output has
//!   been triggered since the input arm (before, in the same write, or later; at once
//!   if the output is not armed, transmitting silence then): the channels of the mask (0x003, bits 0–11, or
//!   0–5 on a 6-channel board), `samples per trigger` (0x001/0x002) scans at 36 MHz /
//!   input period (0x009/0x00A). The record is synthesized exactly as [`crate::SimDaq`]
//!   does it ([`crate::echo`]: a world snapshot at `clock.now()`, the same seed), and
//!   the clock advances by the record's duration. A SimDaq given the same world,
//!   clock start, seed and waveform *without its chirp* records the same counts,
//!   sample for sample; with the chirp attached SimDaq samples the analytic chirp
//!   where the emulator, which only has the D/A counts, interpolates them linearly
//!   (≈ 5 % apart on the direct coupling, the noise and echo delays identical). The stream on 0x82 is scan by scan,
//!   ascending channels, 16-bit little-endian two's complement (the exact inverse of
//!   `vinescan_dt9836::stream::Deinterleaver` under `assumptions`), served in
//!   transfers of at most the asked length.
//! - **Pacing and FIFO.** With the clock's `time_scale` > 0 the scans are converted at
//!   the sample rate in scaled real time (tokio time: a scan every `time_scale / rate`
//!   s); a read waits for `max_len` bytes (or what remains), or returns what there is at
//!   its deadline, or times out with nothing. When the bytes converted but not yet read
//!   exceed `input_fifo_samples` samples, the input FIFO overflow bit (0x01) is set and
//!   the stream stops (later reads time out). With `time_scale` = 0 the whole record is
//!   there at once and never overflows by itself.
//! - **Status bits.** Output done (0x08) once the waveform has played (at the trigger
//!   with `time_scale` 0); output FIFO underflow (0x04) when the output is triggered
//!   with no D/A sample loaded or with a last frame short of a sample for a selected
//!   channel (assumption: the emulator cannot know how long the host meant the
//!   waveform to be, so an empty or ragged buffer is its underflow); ADC over-sample
//!   (0x02) for an input period of 0 or a rate above 225 kHz; DAC over-sample (0x10)
//!   for an output period of 0 or a rate above 500 kHz.
//! - **Discarding.** A new input arm, an input scan stop (0x0010) or a start/stop (30/31)
//!   of the A/D subsystem discards what remains of the record (stop and 0x0010 also
//!   disarm the input); a start/stop of the D/A subsystem forgets the waveform played,
//!   a stop also empties the output buffer and disarms the output. Start/stop flags
//!   are ignored (their meaning is not public).
//! - **Active bits** read 1 from an input trigger until the record's last scan is
//!   converted (or it is discarded), and from an output trigger until output done.
//! - **Faults** ([`Dt9836Fault`], from `faults` in the config or `inject`): `stall`,
//!   `short_transfer`, `babble`, `disconnect`, `reenumerate`, `fifo_overflow`; each
//!   documented on its variant.
//!
//! ## Differences from the real board, and assumptions
//! - The FX2 boot code is a model of the Cypress procedure, not of the chip: 0xA0 to
//!   internal RAM stalls while the CPU runs (the chip would take it), the loader is
//!   whatever image is released first and is never executed; CPUCS writes other than
//!   one byte at 0xE600 stall. After firmware, any vendor request stalls.
//! - No string descriptors: `UsbId::serial` is `None`; the serial number is only in the
//!   EEPROM. Endpoint 0x88 (asynchronous messages) never sends anything: its layout is
//!   not public.
//! - Separate output and input triggers count as one: sample 0 of the record is the
//!   first D/A sample whatever the time between the two writes. An input triggered
//!   while the output is armed but never triggered waits (input active) until it is.
//! - Only the soft triggers; external triggers and clocks, triggered scans,
//!   retrigger, pre-trigger, DIN/counter/quadrature entries of the mask, the 2 V range
//!   bit, gains, calibration and the misc control codings are stored, not acted on
//!   (the A/D and D/A streams always follow `vinescan_dt9836::assumptions`: 16-bit
//!   little-endian two's complement, whatever the misc controls say).
//!   The FIFO control/flag registers are plain storage.
//! - A record is synthesized in full at the trigger and played out; at most 2²⁰ scans
//!   (the SimDaq memory guard), a larger `samples per trigger` is cut.
//! - Commands 32 and 34 answer 0 counts; 41/42 (FIFO sizes) have no effect (the input
//!   FIFO is `input_fifo_samples`).
//! - A transfer's timeout bounds its wait; OUT transfers never wait. Time is tokio's, so
//!   a test with a paused runtime skips the waits.
//! - The doc gives no input FIFO depth: 64 Ki samples by default.
//! - A power cycle (`disconnect` fault) clears RAM, registers and EEPROM writes; the
//!   downloads log and the acquisition count are kept for tests.

mod board;
mod boot;
pub mod config;
pub mod faults;
mod record;
mod usb;

pub use self::config::Dt9836EmulatorConfig;
pub use self::faults::Dt9836Fault;
pub use self::usb::{Dt9836Emulator, EmulatedBus, EmulatedDevice, BUS};

#[cfg(test)]
mod tests;
