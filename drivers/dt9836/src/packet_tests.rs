//! `parse` against `encode`: every variant round trips, at one entry and at the most one
//! packet holds; bad packets give the error that says why.

use super::*;
use crate::eeprom;

fn rmw8(a: u8) -> Rmw<u8> {
    Rmw {
        address: a,
        and_mask: 0xF0,
        or_value: 0x0C,
    }
}

fn rmw16(a: u16) -> Rmw<u16> {
    Rmw {
        address: a,
        and_mask: 0xFF00,
        or_value: 0x1234,
    }
}

/// One command of every variant, with parameters that show byte swaps; multi commands
/// at `n` entries (clipped to what a packet holds).
fn every_command(n: usize) -> Vec<Command> {
    let n8 = |max: usize| (0..n.min(max)).map(|i| i as u8 + 0x40);
    let n16 = |max: usize| (0..n.min(max)).map(|i| 0x0100 * i as u16 + 0x23);
    let subsystems = [
        Subsystem::Ad,
        Subsystem::Da,
        Subsystem::Din,
        Subsystem::Dout,
        Subsystem::Serial,
        Subsystem::CounterTimer,
    ];
    let mut v = vec![
        Command::ReadFx2 { address: 0x92 },
        Command::WriteFx2 {
            address: 0x92,
            value: 0xA5,
        },
        Command::ReadFx2Multi {
            addresses: n8(59).collect(),
        },
        Command::WriteFx2Multi {
            writes: n8(29).map(|a| (a, !a)).collect(),
        },
        Command::ModifyFx2(rmw8(0x80)),
        Command::ModifyFx2Multi(n8(19).map(rmw8).collect()),
        Command::ReadI2c {
            device: 0x50,
            register: 8,
        },
        Command::WriteI2c {
            device: 0x50,
            register: 8,
            value: 0x77,
        },
        Command::ReadI2cMulti {
            reads: n8(29).map(|r| (0x50, r)).collect(),
        },
        Command::WriteI2cMulti {
            writes: n8(19).map(|r| (0x50, r, !r)).collect(),
        },
        Command::ReadRegister { address: 0x0123 },
        Command::WriteRegister {
            address: 0x0123,
            value: 0xBEEF,
        },
        Command::ReadRegisters {
            addresses: n16(29).collect(),
        },
        Command::WriteRegisters {
            writes: n16(14).map(|a| (a, !a)).collect(),
        },
        Command::ModifyRegister(rmw16(0x0006)),
        Command::ModifyRegisters(n16(9).map(rmw16).collect()),
        Command::ReadSingle { channel: 11 },
        Command::ReadAllChannels { channels: 12 },
        Command::SetDacFifoSize(0x0102_0304),
        Command::SetAdcFifoSize(0x0A0B_0C0D),
        Command::WritePot {
            chip: 1,
            pot: 2,
            register: 3,
            value: 4,
        },
        Command::ReadPot {
            chip: 1,
            pot: 2,
            register: 3,
        },
    ];
    for s in subsystems {
        v.push(Command::Start {
            subsystem: s,
            flags: 0x8001,
        });
        v.push(Command::Stop {
            subsystem: s,
            flags: 0x0102,
        });
        v.push(Command::WriteSingle {
            subsystem: s,
            channel: 1,
            value: 0xFEDC,
        });
    }
    v
}

#[test]
fn every_command_round_trips_through_encode_and_parse() {
    for n in [1, 2, 7, 64] {
        for c in every_command(n) {
            let bytes = c.encode().unwrap();
            assert_eq!(
                parse(&bytes, 12).unwrap(),
                c,
                "{} at {n}: {bytes:02X?}",
                c.name()
            );
        }
    }
    // The count of a parsed command 34 is the caller's.
    let b = Command::ReadAllChannels { channels: 12 }.encode().unwrap();
    assert_eq!(
        parse(&b, 6).unwrap(),
        Command::ReadAllChannels { channels: 6 }
    );
    // Filler bytes are ignored.
    assert_eq!(
        parse(&[20, 0xAA, 0xBB, 0xCC, 0x00, 0x20], 12).unwrap(),
        Command::ReadRegister { address: 0x020 }
    );
    assert_eq!(
        parse(&eeprom::serial_command().encode().unwrap(), 12).unwrap(),
        eeprom::serial_command()
    );
}

#[test]
fn every_byte_short_or_long_is_refused() {
    for c in every_command(3) {
        let bytes = c.encode().unwrap();
        for cut in 0..bytes.len() {
            let e = parse(&bytes[..cut], 12).unwrap_err();
            assert!(
                matches!(
                    e,
                    PacketError::Truncated { .. } | PacketError::CountMismatch { .. }
                ),
                "{} cut at {cut}: {e:?}",
                c.name()
            );
        }
        if bytes.len() < MAX_PACKET_LEN {
            let mut long = bytes.clone();
            long.push(0);
            let e = parse(&long, 12).unwrap_err();
            assert!(
                matches!(
                    e,
                    PacketError::TrailingBytes { .. } | PacketError::CountMismatch { .. }
                ),
                "{} one byte long: {e:?}",
                c.name()
            );
        }
    }
}

#[test]
fn bad_packets_say_what_is_wrong() {
    assert_eq!(parse(&[6, 0, 0, 0], 12), Err(PacketError::UnknownCode(6)));
    assert_eq!(
        parse(&[20, 0], 12),
        Err(PacketError::Truncated {
            command: "header",
            expected: 4,
            got: 2
        })
    );
    let e = parse(&[20, 0, 0, 0, 0x00], 12).unwrap_err();
    assert_eq!(
        e.to_string(),
        "read register: packet of 5 bytes, at least 6 needed"
    );
    let e = parse(&[21, 0, 0, 0, 0, 5, 0, 0, 9], 12).unwrap_err();
    assert_eq!(
        e.to_string(),
        "write register: packet of 9 bytes, its parameters make 8"
    );
    // Count 3, but two pairs.
    let e = parse(&[23, 0, 0, 0, 3, 0, 1, 0, 2, 0, 3, 0, 4], 12).unwrap_err();
    assert!(
        matches!(e, PacketError::CountMismatch { count: 3, .. }),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("take 17 bytes, the packet has 13"),
        "{e}"
    );
    // Count 0, and more than a packet holds.
    assert!(matches!(
        parse(&[2, 0, 0, 0, 0], 12),
        Err(PacketError::CountMismatch { count: 0, .. })
    ));
    let mut big = vec![23, 0, 0, 0, 15];
    big.extend([0; 60]);
    assert_eq!(parse(&big, 12), Err(PacketError::TooLong { len: 65 }));
    let mut full = vec![23, 0, 0, 0, 15];
    full.extend([0; 59]);
    let e = parse(&full, 12).unwrap_err();
    assert!(e.to_string().contains("one packet holds 1 to 14"), "{e}");
    assert_eq!(
        parse(&[30, 0, 0, 0, 6, 0, 0, 0, 0, 0], 12),
        Err(PacketError::UnknownSubsystem {
            command: "start subsystem",
            subsystem: 6
        })
    );
    assert_eq!(e.kind(), vinescan_drivers::ErrorKind::Protocol);
}

#[test]
fn replies_encode_to_exactly_their_length() {
    let read = Command::ReadRegister { address: 0x020 };
    assert_eq!(encode_reply(&read, &Reply::Word(4)).unwrap(), [0x00, 0x04]);
    let multi = Command::ReadRegisters {
        addresses: vec![1, 2],
    };
    let words = Reply::Words(vec![0x1234, 0xABCD]);
    let b = encode_reply(&multi, &words).unwrap();
    assert_eq!(b, [0x12, 0x34, 0xAB, 0xCD]);
    assert_eq!(multi.decode_reply(&b).unwrap(), words);
    let serial = encode_reply(&eeprom::serial_command(), &Reply::Bytes(vec![1, 2, 3, 4]));
    assert_eq!(
        eeprom::parse_serial(&serial.unwrap()).unwrap(),
        [1, 2, 3, 4]
    );
    let none = Command::WriteRegister {
        address: 0,
        value: 0,
    };
    assert_eq!(encode_reply(&none, &Reply::None).unwrap(), Vec::<u8>::new());
    // Wrong length, wrong kind, an answer to a command without one.
    assert!(encode_reply(&multi, &Reply::Words(vec![1])).is_err());
    assert!(encode_reply(&read, &Reply::Words(vec![4])).is_err());
    assert!(encode_reply(&none, &Reply::Byte(0)).is_err());
    let e = encode_reply(&read, &Reply::Bytes(vec![1, 2, 3])).unwrap_err();
    assert_eq!(
        e.to_string(),
        "read register: answer of 3 bytes, expected 2"
    );
}
