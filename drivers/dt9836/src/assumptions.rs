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
//!
//! ## EEPROM ([`crate::eeprom`])
//! - The vendor, product and device ids (bytes 1–2, 3–4, 5–6) are stored low byte
//!   first, as in the EZ-USB "C0" boot-EEPROM format the 0xC0 marker names, not
//!   big-endian like command parameters. The serial number's 4 bytes are kept as
//!   stored, since how they make a number (or a string) is not known.
//!
//! ## Acquisition sequence ([`crate::daq`])
//! - Start and stop (30/31) take no flags ([`START_STOP_FLAGS`]); input control 0 is
//!   left at 0 ([`INPUT_CONTROL_0`]).
//! - The D/A samples written to endpoint 0x06 after the D/A subsystem is started and
//!   before it is armed wait in the output FIFO, and the whole waveform fits there.
//! - One write of I/O operation control with both soft-trigger bits (0x0080 | 0x0008)
//!   and both arm bits starts output and input on the same clock edge, so A/D sample 0
//!   is simultaneous with D/A sample 0.
//! - Samples per trigger (0x001/0x002) counts scans (one sample of every channel), not
//!   single samples; the A/D stream of one trigger is exactly that many scans.
//! - The D/A stream uses the A/D stream's byte order and coding, channel 0 first in
//!   each pair.
//! - Stopping both subsystems discards what the board still holds of a record: the
//!   next record's stream starts clean.
//!
//! ## A/D sample stream ([`crate::stream`])
//! - [`SAMPLE_BYTE_ORDER`]: each sample is 16 bits, **low byte first**. The doc states
//!   big-endian only for command parameters and register words, which the FX2's 8051
//!   handles; the sample stream reaches endpoint 0x82 through the FX2's FIFO without
//!   the 8051, and a 16-bit FIFO sends its low byte (FD\[7:0\]) first.
//! - [`SAMPLE_CODING`]: two's complement, because the driver is to set the ADC
//!   two's-complement bit (0x1) of the misc controls register (0x010).
//! - [`SCAN_ORDER`]: the stream is scan by scan; a scan holds one sample of every
//!   enabled A/D channel in ascending channel number (bit order of the channel mask,
//!   register 0x003), and nothing else (DIN, counter/timer and quadrature bits of the
//!   mask are left off).
//!
//! ## D/A sample stream (endpoint 0x06)
//! - [`DAC_SAMPLE_BYTE_ORDER`]: low byte first, for the same reason as the A/D stream
//!   (the FX2 FIFO, not the 8051, moves it).
//! - [`DAC_SAMPLE_CODING`]: two's complement, because the driver is to set the DAC
//!   two's-complement bit (0x2) of the misc controls register (0x010).
//! - Frame by frame: each frame holds one sample of every selected D/A channel (output
//!   control bits 0–3) in ascending channel number.

/// Assumed flags of the start and stop commands (30/31): none. The doc names the
/// parameter but not its bits.
pub const START_STOP_FLAGS: u16 = 0;

/// Assumed input control 0 (0x000) for the microphones: 0 = differential inputs,
/// internal clock and trigger, ±10 V range, not in standby (each bit the doc lists is
/// left clear; the reference-enable bit's need is not known).
pub const INPUT_CONTROL_0: u16 = 0;

/// Byte order of one 16-bit sample on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Low byte first.
    LittleEndian,
    /// High byte first.
    BigEndian,
}

/// How a 16-bit sample codes its value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coding {
    /// Two's complement: 0x8000 is full scale negative, 0x0000 is zero.
    TwosComplement,
    /// Offset binary: 0x0000 is full scale negative, 0x8000 is zero.
    OffsetBinary,
}

/// Order of the samples in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanOrder {
    /// Scan by scan, each scan channel 0..N in ascending order.
    InterleavedAscending,
}

/// Assumed byte order of A/D samples (unconfirmed).
pub const SAMPLE_BYTE_ORDER: ByteOrder = ByteOrder::LittleEndian;

/// Assumed coding of A/D samples (unconfirmed; follows the misc controls setting).
pub const SAMPLE_CODING: Coding = Coding::TwosComplement;

/// Assumed order of A/D samples in the stream (unconfirmed).
pub const SCAN_ORDER: ScanOrder = ScanOrder::InterleavedAscending;

/// Assumed byte order of D/A samples (unconfirmed).
pub const DAC_SAMPLE_BYTE_ORDER: ByteOrder = ByteOrder::LittleEndian;

/// Assumed coding of D/A samples (unconfirmed; follows the misc controls setting).
pub const DAC_SAMPLE_CODING: Coding = Coding::TwosComplement;

/// One sample's two bytes in wire order from its count: the inverse of [`sample`].
pub fn sample_bytes(count: i16, order: ByteOrder, coding: Coding) -> [u8; 2] {
    let twos = u16::from_ne_bytes(count.to_ne_bytes());
    let raw = match coding {
        Coding::TwosComplement => twos,
        Coding::OffsetBinary => twos ^ 0x8000,
    };
    match order {
        ByteOrder::LittleEndian => raw.to_le_bytes(),
        ByteOrder::BigEndian => raw.to_be_bytes(),
    }
}

/// One sample's count from its two bytes in wire order, under the given assumptions.
pub fn sample(bytes: [u8; 2], order: ByteOrder, coding: Coding) -> i16 {
    let raw = match order {
        ByteOrder::LittleEndian => u16::from_le_bytes(bytes),
        ByteOrder::BigEndian => u16::from_be_bytes(bytes),
    };
    let twos = match coding {
        Coding::TwosComplement => raw,
        Coding::OffsetBinary => raw ^ 0x8000,
    };
    i16::from_ne_bytes(twos.to_ne_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_bytes_is_the_inverse_of_sample() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            for coding in [Coding::TwosComplement, Coding::OffsetBinary] {
                for v in [i16::MIN, -32767, -2, -1, 0, 1, 0x1234, i16::MAX] {
                    assert_eq!(sample(sample_bytes(v, order, coding), order, coding), v);
                }
            }
        }
        assert_eq!(
            sample_bytes(-2, ByteOrder::LittleEndian, Coding::TwosComplement),
            [0xFE, 0xFF]
        );
        assert_eq!(
            sample_bytes(0, ByteOrder::BigEndian, Coding::OffsetBinary),
            [0x80, 0x00]
        );
    }

    #[test]
    fn samples_decode_under_each_assumption() {
        // 0x8001 little-endian: bytes 01 80.
        assert_eq!(
            sample(
                [0x01, 0x80],
                ByteOrder::LittleEndian,
                Coding::TwosComplement
            ),
            -32767
        );
        assert_eq!(
            sample([0x80, 0x01], ByteOrder::BigEndian, Coding::TwosComplement),
            -32767
        );
        // Offset binary: 0x8000 is zero, 0x0000 full scale negative, 0xFFFF positive.
        assert_eq!(
            sample([0x00, 0x80], ByteOrder::LittleEndian, Coding::OffsetBinary),
            0
        );
        assert_eq!(
            sample([0x00, 0x00], ByteOrder::LittleEndian, Coding::OffsetBinary),
            i16::MIN
        );
        assert_eq!(
            sample([0xFF, 0xFF], ByteOrder::BigEndian, Coding::OffsetBinary),
            i16::MAX
        );
    }
}
