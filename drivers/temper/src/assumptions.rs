//! What this crate takes for granted where the public descriptions of the TEMPerHUM
//! (TEMPerX) protocol are silent or disagree. Each item is a guess to confirm on the
//! first run with a real sensor; change it here, not in the modules that use it.
//!
//! ## Sources (read, not copied)
//! - urwen/temper, `temper.py` and `README.md` (MIT): the firmware query
//!   `01 86 ff 01 00 00 00 00`, the reading query `01 80 33 01 00 00 00 00`, and for
//!   firmware `TEMPerX_V3.1`/`TEMPerX_V3.3` (USB ids 413d:2107) temperature in bytes
//!   2–3 and humidity in bytes 4–5 of the first 8-byte input report, each a big-endian
//!   signed 16-bit value in hundredths, with `4e 20` meaning "no value"; an external
//!   probe's in bytes 10–11 and 12–13 (a second report).
//! - edorfaus/TEMPered, issue #51 ("A hack to support TEMPer2 / TEMPerX_V3.2 /
//!   413d:2107"): the same query, replies `80 80 09 98 4e 20 00 00` (24.56 °C, no
//!   humidity) then `80 01 07 c9 4e 20 00 00` for the external probe, bytes 2–3 high
//!   byte first, divided by 100; one query answered by two reports on that model.
//! - phseiff/MediTemp, `devices.md`: the TEMPerHUM white stick (413d:2107, firmware
//!   `TEMPerX_V3.1`, internal temperature and humidity, labelled −40…+85 °C and
//!   0–100 %RH); TEMPerGold_V3.x sticks under 413d:2107 and 1a86:e025; the stick also
//!   enumerates as a keyboard (interface 0) that types readings when its button is
//!   pressed.
//! - Public hidraw scripts querying interface 1 of 413d:2107 (e.g. haraldtux/temper-q).
//!
//! ## Assumptions
//! - [`REPORT_LEN`]: reports are 8 bytes, unnumbered (report id 0: hidapi's `write`
//!   gets a leading `00`, its `read` returns the 8 data bytes).
//! - [`DEFAULT_INTERFACE`]: the sensor answers on USB interface 1; interface 0 is the
//!   keyboard.
//! - [`DATA_MARKER`]: every data reply starts with `0x80` (all published replies do);
//!   a report starting otherwise (e.g. a late firmware-name report, ASCII) is not a
//!   reading. Byte 1 varies between sources (`80`, `01`, `04`, `20`) and is not
//!   checked.
//! - [`SCALE`]: counts are hundredths (°C, %RH) for the firmwares of
//!   [`KNOWN_FIRMWARE`]; other firmwares (TEMPerF1.4 divides by 256, older SHT/Si70xx
//!   based sticks send raw sensor words) are refused at open.
//! - [`SIGNEDNESS`]: temperature is two's complement (urwen reads it signed; the
//!   TEMPered hack reads it unsigned, which differs only below 0 °C). Humidity is read
//!   the same way; a negative value is out of range.
//! - [`ABSENT`]: `4e 20` (20000) in a value's place means "no such sensor". For the
//!   temperature it is an error; for humidity the reading has no humidity
//!   (temperature-only TEMPerGold sticks share the ids).
//! - [`TEMPERATURE_RANGE_C`], [`HUMIDITY_RANGE_PCT`]: the stick's labelled range; a value
//!   outside is a fault, not a reading.
//! - Only the first data report after a query is used; anything the device still had
//!   queued (the external-probe report of a TEMPer2, a late reply) is drained before
//!   the next query, so a reply is never taken for a later query's.
//! - The firmware name comes in consecutive 8-byte reports after its query, ASCII
//!   padded with spaces; the driver reads reports until [`FIRMWARE_GAP`] passes without
//!   one, at most [`FIRMWARE_MAX_REPORTS`].

use std::time::Duration;

/// Length of every input and output report, bytes.
pub const REPORT_LEN: usize = 8;

/// The USB interface the sensor answers on.
pub const DEFAULT_INTERFACE: u8 = 1;

/// First byte of every data reply.
pub const DATA_MARKER: u8 = 0x80;

/// Counts per unit: value = counts / `SCALE`.
pub const SCALE: f64 = 100.0;

/// How a 16-bit value codes its sign.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signedness {
    /// Two's complement.
    Signed,
    /// Unsigned.
    Unsigned,
}

/// Assumed coding of the temperature and humidity words (unconfirmed below 0 °C).
pub const SIGNEDNESS: Signedness = Signedness::Signed;

/// The word the firmware sends for a missing sensor.
pub const ABSENT: [u8; 2] = [0x4e, 0x20];

/// Temperatures accepted, °C (the stick's label).
pub const TEMPERATURE_RANGE_C: (f64, f64) = (-40.0, 85.0);

/// Relative humidities accepted, %.
pub const HUMIDITY_RANGE_PCT: (f64, f64) = (0.0, 100.0);

/// Firmware names (prefixes) whose report layout and scale are those above.
pub const KNOWN_FIRMWARE: [&str; 2] = ["TEMPerX_V3", "TEMPerGold_V3"];

/// Quiet time that ends the firmware name.
pub const FIRMWARE_GAP: Duration = Duration::from_millis(100);

/// Most reports read for the firmware name.
pub const FIRMWARE_MAX_REPORTS: usize = 4;

/// A 16-bit word from its two bytes, high byte first, under [`SIGNEDNESS`].
pub fn word(bytes: [u8; 2], signedness: Signedness) -> i32 {
    match signedness {
        Signedness::Signed => i32::from(i16::from_be_bytes(bytes)),
        Signedness::Unsigned => i32::from(u16::from_be_bytes(bytes)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_decode_under_each_assumption() {
        assert_eq!(word([0x09, 0x98], Signedness::Signed), 2456);
        assert_eq!(word([0x09, 0x98], Signedness::Unsigned), 2456);
        assert_eq!(word([0xff, 0x38], Signedness::Signed), -200);
        assert_eq!(word([0xff, 0x38], Signedness::Unsigned), 65336);
    }
}
