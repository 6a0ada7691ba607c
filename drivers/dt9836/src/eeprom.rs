//! The board's 16-byte EEPROM (I2C device 0x50): identity, serial number, options.
//!
//! Pure: [`read_command`] / [`serial_command`] build the multi-read I2C commands,
//! [`Eeprom::parse`] / [`parse_serial`] check and read their answers.
//!
//! Layout, as the doc gives it: 0 = 0xC0 marker, 1–2 vendor id, 3–4 product id, 5–6
//! device id, 7 FX2 config, 8–11 serial number bytes 0–3, 12 misc options, 14
//! termination mask, 15 DIN interrupt-on-change mask (13 is not described).
//! The doc does not give the byte order of the ids: they are read low byte first, the
//! EZ-USB "C0" boot-EEPROM format this marker names (see [`crate::assumptions`]).

use crate::command::{Command, Reply};
use crate::error::Dt9836Error;

/// I2C address of the EEPROM.
pub const EEPROM_DEVICE: u8 = 0x50;

/// Bytes in the EEPROM.
pub const EEPROM_LEN: usize = 16;

/// Byte 0 of a programmed EEPROM.
pub const C0_MARKER: u8 = 0xC0;

/// Data Translation's USB vendor id.
pub const VENDOR_ID: u16 = 0x0867;

/// The board's product id before firmware download.
pub const PRODUCT_ID_BOOT: u16 = 0x9836;

/// The board's product id once its firmware runs.
pub const PRODUCT_ID_RUNNING: u16 = 0x3698;

/// The EEPROM's contents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Eeprom {
    /// USB vendor id (bytes 1–2).
    pub vendor_id: u16,
    /// USB product id (bytes 3–4).
    pub product_id: u16,
    /// Device id (bytes 5–6).
    pub device_id: u16,
    /// FX2 configuration byte (7).
    pub fx2_config: u8,
    /// Serial number bytes 0–3 (8–11), as stored.
    pub serial: [u8; 4],
    /// Misc options (12).
    pub misc_options: u8,
    /// Termination mask (14).
    pub termination_mask: u8,
    /// DIN interrupt-on-change mask (15).
    pub din_interrupt_mask: u8,
}

/// Reads all 16 bytes: one multi-read I2C of (0x50, 0..16).
pub fn read_command() -> Command {
    Command::ReadI2cMulti {
        reads: (0..EEPROM_LEN as u8).map(|r| (EEPROM_DEVICE, r)).collect(),
    }
}

/// Reads the serial number the doc's way: one multi-read I2C of (0x50, 8..11).
pub fn serial_command() -> Command {
    Command::ReadI2cMulti {
        reads: (8..12).map(|r| (EEPROM_DEVICE, r)).collect(),
    }
}

/// The serial number bytes 0–3 from the answer to [`serial_command`].
pub fn parse_serial(reply: &[u8]) -> Result<[u8; 4], Dt9836Error> {
    match serial_command().decode_reply(reply)? {
        Reply::Bytes(b) => <[u8; 4]>::try_from(b.as_slice()).map_err(|_| garbage("length")),
        _ => Err(garbage("answer kind")),
    }
}

fn garbage(what: &str) -> Dt9836Error {
    Dt9836Error::Garbage {
        command: "read EEPROM",
        reason: format!("unexpected {what}"),
    }
}

impl Eeprom {
    /// Checks the length and the 0xC0 marker of the answer to [`read_command`].
    pub fn parse(reply: &[u8]) -> Result<Eeprom, Dt9836Error> {
        let Reply::Bytes(b) = read_command().decode_reply(reply)? else {
            return Err(garbage("answer kind"));
        };
        let Ok(b) = <[u8; EEPROM_LEN]>::try_from(b.as_slice()) else {
            return Err(garbage("length"));
        };
        if b[0] != C0_MARKER {
            return Err(Dt9836Error::Garbage {
                command: "read EEPROM",
                reason: format!(
                    "byte 0 is 0x{:02X}, not the 0x{C0_MARKER:02X} marker (blank or not a DT9836 EEPROM)",
                    b[0]
                ),
            });
        }
        let word = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        Ok(Eeprom {
            vendor_id: word(1),
            product_id: word(3),
            device_id: word(5),
            fx2_config: b[7],
            serial: [b[8], b[9], b[10], b[11]],
            misc_options: b[12],
            termination_mask: b[14],
            din_interrupt_mask: b[15],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_drivers::{DriverError, ErrorKind};

    /// A plausible EEPROM, byte by byte.
    const IMAGE: [u8; 16] = [
        0xC0, // marker
        0x67, 0x08, // vendor id 0x0867, low byte first (assumed)
        0x36, 0x98, // product id 0x9836
        0x01, 0x00, // device id 0x0001
        0x04, // FX2 config
        0x12, 0x34, 0x56, 0x78, // serial bytes 0–3
        0x00, // misc options
        0x00, // (not described)
        0x0F, // termination mask
        0xA5, // DIN interrupt-on-change mask
    ];

    #[test]
    fn the_read_commands_are_one_packet_each() {
        let all = read_command().encode().unwrap();
        // header 0x0C 0 0 0 | count 16 | (0x50, 0) … (0x50, 15)
        assert_eq!(&all[..7], [0x0C, 0, 0, 0, 16, 0x50, 0x00]);
        assert_eq!(&all[all.len() - 2..], [0x50, 0x0F]);
        assert_eq!(all.len(), 4 + 1 + 32);
        assert_eq!(
            serial_command().encode().unwrap(),
            [0x0C, 0, 0, 0, 4, 0x50, 8, 0x50, 9, 0x50, 10, 0x50, 11]
        );
    }

    #[test]
    fn an_eeprom_image_parses() {
        let e = Eeprom::parse(&IMAGE).unwrap();
        assert_eq!(e.vendor_id, VENDOR_ID);
        assert_eq!(e.product_id, PRODUCT_ID_BOOT);
        assert_eq!(e.device_id, 1);
        assert_eq!(e.fx2_config, 0x04);
        assert_eq!(e.serial, [0x12, 0x34, 0x56, 0x78]);
        assert_eq!(e.termination_mask, 0x0F);
        assert_eq!(e.din_interrupt_mask, 0xA5);
        assert_eq!(
            parse_serial(&[0x12, 0x34, 0x56, 0x78]).unwrap(),
            [0x12, 0x34, 0x56, 0x78]
        );
    }

    #[test]
    fn garbage_and_wrong_lengths_are_errors() {
        let mut blank = IMAGE;
        blank[0] = 0xFF;
        let e = Eeprom::parse(&blank).unwrap_err();
        assert!(matches!(e, Dt9836Error::Garbage { .. }), "{e:?}");
        assert_eq!(e.kind(), ErrorKind::Protocol);
        assert!(e.to_string().contains("0xFF, not the 0xC0 marker"), "{e}");
        assert!(matches!(
            Eeprom::parse(&IMAGE[..15]),
            Err(Dt9836Error::ReplyLength {
                expected: 16,
                got: 15,
                ..
            })
        ));
        assert!(matches!(
            parse_serial(&IMAGE),
            Err(Dt9836Error::ReplyLength {
                expected: 4,
                got: 16,
                ..
            })
        ));
    }
}
