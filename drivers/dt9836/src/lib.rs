//! # vinescan-dt9836
//!
//! A driver for the Data Translation DT9836 USB DAQ (a Cypress EZ-USB FX2 behind bulk
//! endpoints), restated from what is publicly known of its protocol
//! (`docs/DT9836.md` in the shared docs): the pure codecs, the USB seam with its
//! `nusb` implementation, the firmware download and a usbmon traffic trace.
//!
//! ## Setup (Linux)
//! Install `configs/99-vinescan.rules` (the file says how) and put the user in
//! `plugdev`; otherwise opening the board fails with a permission error that points
//! at that file. The vendor's firmware file (`dt9836.fw`) and the FX2 loader are not
//! shipped: the user's config is to name them; [`firmware::Images::load`] reads them.
//!
//! ```
//! use vinescan_dt9836::command::{Command, Reply};
//! use vinescan_dt9836::{hex, registers, stream};
//!
//! // A firmware file: 3 bytes at 0x0000, then end of file.
//! let segs = hex::parse("fw.hex", ":0300000002000CEF\n:00000001FF\n", hex::FX2_INTERNAL_RAM)?;
//! assert_eq!(segs[0].data, [0x02, 0x00, 0x0C]);
//!
//! // 12 channels at 225 kHz: channel mask and clock period in one multi-write packet.
//! let period = registers::clock_period(225_000)?; // 160
//! let cmd = Command::WriteRegisters {
//!     writes: vec![
//!         (registers::INPUT_CHANNEL_MASK_LOW, registers::channel_mask(12)?),
//!         (registers::INPUT_CLOCK_PERIOD_LOW, registers::split_u32(period).0),
//!     ],
//! };
//! assert_eq!(cmd.encode()?[..5], [23, 0, 0, 0, 2]);
//!
//! // The version id answer, big-endian.
//! let version = Command::ReadRegister { address: registers::VERSION_ID };
//! assert_eq!(version.decode_reply(&[0x00, 0x04])?, Reply::Word(4));
//!
//! // One scan of 2 channels (byte order assumed, see `assumptions`).
//! let runs = stream::deinterleave(&[0x01, 0x00, 0xFF, 0xFF], 2)?;
//! assert_eq!(runs, [vec![1], vec![-1]]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Layout
//! - [`hex`]: the Intel HEX parser for the FX2 loader and the board firmware file.
//! - [`command`]: the firmware's command packets (encode, split at the 64-byte limit)
//!   and the exact-length check and decoding of their answers.
//! - [`packet`]: the board's side of the codec: a command packet back into its
//!   [`command::Command`] (exact inverse of `encode`) and a read command's answer into
//!   bytes, for the board emulator.
//! - [`eeprom`]: the board's EEPROM (identity, serial number) and its read commands.
//! - [`registers`]: the local-bus registers used, the doc's initialisation sequence,
//!   clock periods, channel masks and the interrupt status check.
//! - [`stream`]: the A/D sample stream into channel-major `i16` counts.
//! - [`assumptions`]: what the code takes for granted that the doc leaves open, in one
//!   place, to confirm on the first run with real hardware.
//! - `error`: [`Dt9836Error`], mapped to the shared [`vinescan_drivers::ErrorKind`].
//! - [`transport`]: the USB seam ([`transport::UsbBus`], [`transport::UsbDevice`]): bulk
//!   endpoints 0x01/0x81/0x82/0x06/0x88 and the vendor requests of the firmware download.
//! - [`usb_nusb`]: [`usb_nusb::NusbBus`], the seam on the pure-Rust `nusb` crate
//!   (enumeration, open and claim of interface 0, transfers under their deadlines).
//! - [`firmware`]: the FX2 two-stage download (loader with 0xA0, external RAM with the
//!   loader's 0xA3, on-chip RAM with 0xA0, CPUCS hold and release), loading the HEX
//!   files, and the wait for the board to re-enumerate as 0x3698.
//! - [`usbmon`]: USB traffic traces in the Linux usbmon pcap format (Wireshark reads
//!   them): [`usbmon::UsbTrace`], and [`usbmon::TracedBus`] / [`usbmon::TracedDevice`]
//!   recording every transfer of the bus or device they wrap.
//! - [`config`]: `[devices.daq]` keys of the driver ([`Dt9836Config`]).
//! - [`board`]: one opened board: commands with their answers, the two sample streams.
//! - [`daq`]: [`Dt9836Daq`], the [`vinescan_drivers::Daq`] implementation.
//!
//! ## Still to come
//! - the FX2 loader itself (a small 8051 program serving 0xA3): the project names a
//!   file, and its source or origin is still to be chosen;
//! - the asynchronous messages of endpoint 0x88 (their layout is not in the doc);
//! - a run on real hardware (docs/HARDWARE.md): the `nusb` transport, the download and
//!   the acquisition sequence are tested only against the emulator and scripted fakes.

pub mod assumptions;
pub mod board;
pub mod command;
pub mod config;
pub mod daq;
pub mod eeprom;
mod error;
pub mod firmware;
pub mod hex;
pub mod packet;
pub mod registers;
pub mod stream;
pub mod transport;
pub mod usb_nusb;
pub mod usbmon;

pub use config::Dt9836Config;
pub use daq::Dt9836Daq;
pub use error::Dt9836Error;

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn values_cross_tasks() {
        assert_send_sync::<Dt9836Error>();
        assert_send_sync::<command::Command>();
        assert_send_sync::<stream::Deinterleaver>();
        assert_send_sync::<hex::Segment>();
        assert_send_sync::<firmware::Images>();
        assert_send_sync::<usbmon::UsbTrace>();
        assert_send_sync::<usbmon::TracedDevice>();
        assert_send_sync::<usbmon::TracedBus>();
        assert_send_sync::<usb_nusb::NusbBus>();
    }
}
