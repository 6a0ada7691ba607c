//! Byte vectors worked out by hand from the doc: 4-byte header (code, 0, 0, 0), then
//! the parameters packed, multi-byte ones big-endian.

use super::*;
use vinescan_drivers::{DriverError, ErrorKind};

fn enc(c: &Command) -> Vec<u8> {
    c.encode().unwrap()
}

#[test]
fn fx2_memory_commands_encode() {
    // code 0 | filler ×3 | address
    assert_eq!(
        enc(&Command::ReadFx2 { address: 0x92 }),
        [0x00, 0, 0, 0, 0x92]
    );
    // code 1 | filler | address | value
    assert_eq!(
        enc(&Command::WriteFx2 {
            address: 0x92,
            value: 0x01
        }),
        [0x01, 0, 0, 0, 0x92, 0x01]
    );
    // code 2 | filler | count 2 | addresses 0x10, 0x20
    assert_eq!(
        enc(&Command::ReadFx2Multi {
            addresses: vec![0x10, 0x20]
        }),
        [0x02, 0, 0, 0, 0x02, 0x10, 0x20]
    );
    // code 3 | filler | count 2 | (0x10, 0xAA) | (0x11, 0xBB)
    assert_eq!(
        enc(&Command::WriteFx2Multi {
            writes: vec![(0x10, 0xAA), (0x11, 0xBB)]
        }),
        [0x03, 0, 0, 0, 0x02, 0x10, 0xAA, 0x11, 0xBB]
    );
    let rmw = Rmw {
        address: 0x80,
        and_mask: 0xF0,
        or_value: 0x03,
    };
    // code 4 | filler | address | and-mask | or-value
    assert_eq!(
        enc(&Command::ModifyFx2(rmw)),
        [0x04, 0, 0, 0, 0x80, 0xF0, 0x03]
    );
    // code 5 | filler | count 1 | (address, and-mask, or-value)
    assert_eq!(
        enc(&Command::ModifyFx2Multi(vec![rmw])),
        [0x05, 0, 0, 0, 0x01, 0x80, 0xF0, 0x03]
    );
}

#[test]
fn i2c_commands_encode_and_the_serial_number_read_is_one_packet() {
    // code 10 = 0x0A | filler | device 0x50 (EEPROM) | register 8
    assert_eq!(
        enc(&Command::ReadI2c {
            device: 0x50,
            register: 0x08
        }),
        [0x0A, 0, 0, 0, 0x50, 0x08]
    );
    // code 11 = 0x0B | filler | device | register 14 (termination mask) | value
    assert_eq!(
        enc(&Command::WriteI2c {
            device: 0x50,
            register: 0x0E,
            value: 0xFF
        }),
        [0x0B, 0, 0, 0, 0x50, 0x0E, 0xFF]
    );
    // The doc's serial-number read: code 12 = 0x0C | filler | count 4 |
    // (0x50, 8) (0x50, 9) (0x50, 10) (0x50, 11); answered with 4 bytes.
    let serial = Command::ReadI2cMulti {
        reads: (8..12).map(|r| (0x50, r)).collect(),
    };
    assert_eq!(
        enc(&serial),
        [0x0C, 0, 0, 0, 0x04, 0x50, 0x08, 0x50, 0x09, 0x50, 0x0A, 0x50, 0x0B]
    );
    assert_eq!(serial.reply_len(), 4);
    assert_eq!(
        serial.decode_reply(&[0x12, 0x34, 0x56, 0x78]).unwrap(),
        Reply::Bytes(vec![0x12, 0x34, 0x56, 0x78])
    );
    // code 13 = 0x0D | filler | count 1 | (device, register, value)
    assert_eq!(
        enc(&Command::WriteI2cMulti {
            writes: vec![(0x50, 0x0F, 0x0F)]
        }),
        [0x0D, 0, 0, 0, 0x01, 0x50, 0x0F, 0x0F]
    );
}

#[test]
fn register_commands_encode_big_endian() {
    // code 20 = 0x14 | filler | address 0x0020 (version id) big-endian
    assert_eq!(
        enc(&Command::ReadRegister { address: 0x020 }),
        [0x14, 0, 0, 0, 0x00, 0x20]
    );
    // code 21 = 0x15 | filler | address 0x0005 (output control) | value 0xF800
    assert_eq!(
        enc(&Command::WriteRegister {
            address: 0x005,
            value: 0xF800
        }),
        [0x15, 0, 0, 0, 0x00, 0x05, 0xF8, 0x00]
    );
    // code 22 = 0x16 | filler | count 2 | 0x0007 (interrupt status) | 0x0181 (input
    // FIFO control)
    assert_eq!(
        enc(&Command::ReadRegisters {
            addresses: vec![0x007, 0x181]
        }),
        [0x16, 0, 0, 0, 0x02, 0x00, 0x07, 0x01, 0x81]
    );
    // code 23 = 0x17 | filler | count 2 | (0x0003 channel mask, 0x0FFF: 12 channels)
    // | (0x0009 input clock period low, 160 = 0x00A0: 225 kHz)
    assert_eq!(
        enc(&Command::WriteRegisters {
            writes: vec![(0x003, 0x0FFF), (0x009, 160)]
        }),
        [0x17, 0, 0, 0, 0x02, 0x00, 0x03, 0x0F, 0xFF, 0x00, 0x09, 0x00, 0xA0]
    );
    let rmw = Rmw {
        address: 0x010,
        and_mask: 0xFFFF,
        or_value: 0x0001,
    };
    // code 24 = 0x18 | filler | address 0x0010 | and-mask 0xFFFF | or-value 0x0001
    assert_eq!(
        enc(&Command::ModifyRegister(rmw)),
        [0x18, 0, 0, 0, 0x00, 0x10, 0xFF, 0xFF, 0x00, 0x01]
    );
    // code 25 = 0x19 | filler | count 1 | the same triple
    assert_eq!(
        enc(&Command::ModifyRegisters(vec![rmw])),
        [0x19, 0, 0, 0, 0x01, 0x00, 0x10, 0xFF, 0xFF, 0x00, 0x01]
    );
}

#[test]
fn subsystem_value_fifo_and_pot_commands_encode() {
    // code 30 = 0x1E | filler | subsystem 0 (A/D) | 3 filler | flags 0x0001
    assert_eq!(
        enc(&Command::Start {
            subsystem: Subsystem::Ad,
            flags: 0x0001
        }),
        [0x1E, 0, 0, 0, 0x00, 0, 0, 0, 0x00, 0x01]
    );
    // code 31 = 0x1F | filler | subsystem 1 (D/A) | 3 filler | flags 0x1234
    assert_eq!(
        enc(&Command::Stop {
            subsystem: Subsystem::Da,
            flags: 0x1234
        }),
        [0x1F, 0, 0, 0, 0x01, 0, 0, 0, 0x12, 0x34]
    );
    // code 32 = 0x20 | filler | channel 11
    assert_eq!(
        enc(&Command::ReadSingle { channel: 11 }),
        [0x20, 0, 0, 0, 0x0B]
    );
    // code 33 = 0x21 | filler | subsystem 1 | 3 filler (assumed) | channel 1 | 0x8000
    assert_eq!(
        enc(&Command::WriteSingle {
            subsystem: Subsystem::Da,
            channel: 1,
            value: 0x8000
        }),
        [0x21, 0, 0, 0, 0x01, 0, 0, 0, 0x01, 0x80, 0x00]
    );
    // code 34 = 0x22 | filler, no parameter (assumed)
    assert_eq!(
        enc(&Command::ReadAllChannels { channels: 12 }),
        [0x22, 0, 0, 0]
    );
    // code 41 = 0x29 | filler | 65536 as u32 big-endian
    assert_eq!(
        enc(&Command::SetDacFifoSize(0x0001_0000)),
        [0x29, 0, 0, 0, 0x00, 0x01, 0x00, 0x00]
    );
    // code 42 = 0x2A | filler | 4096 = 0x00001000
    assert_eq!(
        enc(&Command::SetAdcFifoSize(4096)),
        [0x2A, 0, 0, 0, 0x00, 0x00, 0x10, 0x00]
    );
    // code 50 = 0x32 | filler | chip 1 | pot 2 | register 3 | value 0x80
    assert_eq!(
        enc(&Command::WritePot {
            chip: 1,
            pot: 2,
            register: 3,
            value: 0x80
        }),
        [0x32, 0, 0, 0, 0x01, 0x02, 0x03, 0x80]
    );
    // code 51 = 0x33 | filler | chip | pot | register
    assert_eq!(
        enc(&Command::ReadPot {
            chip: 1,
            pot: 2,
            register: 3
        }),
        [0x33, 0, 0, 0, 0x01, 0x02, 0x03]
    );
}

/// One command of every multi kind, with `n` entries.
fn multis(n: usize) -> Vec<Command> {
    let r8 = Rmw {
        address: 1u8,
        and_mask: 2,
        or_value: 3,
    };
    let r16 = Rmw {
        address: 1u16,
        and_mask: 2,
        or_value: 3,
    };
    vec![
        Command::ReadFx2Multi {
            addresses: vec![1; n],
        },
        Command::WriteFx2Multi {
            writes: vec![(1, 2); n],
        },
        Command::ModifyFx2Multi(vec![r8; n]),
        Command::ReadI2cMulti {
            reads: vec![(0x50, 1); n],
        },
        Command::WriteI2cMulti {
            writes: vec![(0x50, 1, 2); n],
        },
        Command::ReadRegisters {
            addresses: vec![1; n],
        },
        Command::WriteRegisters {
            writes: vec![(1, 2); n],
        },
        Command::ModifyRegisters(vec![r16; n]),
    ]
}

#[test]
fn per_packet_limits_follow_from_the_64_byte_packet() {
    // (64 − 4 − 1) / entry size: 59/1, 59/2, 59/3, 59/2, 59/3, 59/2, 59/4, 59/6.
    let max: Vec<usize> = multis(1).iter().map(|c| c.max_entries().unwrap()).collect();
    assert_eq!(max, [59, 29, 19, 29, 19, 29, 14, 9]);
    assert_eq!(MAX_REGISTER_WRITES, 14);
    assert_eq!(Command::ReadRegister { address: 0 }.max_entries(), None);
    for (i, m) in max.iter().enumerate() {
        let full = &multis(*m)[i];
        let bytes = enc(full);
        assert!(bytes.len() <= MAX_PACKET_LEN, "{}", full.name());
        assert_eq!(usize::from(bytes[4]), *m);
        let over = &multis(m + 1)[i];
        let e = over.encode().unwrap_err();
        assert_eq!(
            e,
            Dt9836Error::EntryCount {
                command: over.name(),
                given: m + 1,
                max: *m
            }
        );
        assert_eq!(e.kind(), ErrorKind::InvalidArgument);
        // An answer to a full multi read still fits a packet.
        assert!(full.reply_len() <= MAX_PACKET_LEN);
    }
    for empty in multis(0) {
        assert!(matches!(
            empty.encode(),
            Err(Dt9836Error::EntryCount { given: 0, .. })
        ));
    }
}

#[test]
fn fourteen_register_writes_fill_one_packet_and_more_are_split() {
    let writes: Vec<(u16, u16)> = (0..30).map(|i| (i, 0x1000 + i)).collect();
    let fourteen = Command::WriteRegisters {
        writes: writes[..14].to_vec(),
    };
    // 4 header + 1 count + 14 × 4 = 61 bytes.
    assert_eq!(enc(&fourteen).len(), 61);
    let parts = Command::WriteRegisters {
        writes: writes.clone(),
    }
    .split();
    let sizes: Vec<usize> = parts
        .iter()
        .map(|c| match c {
            Command::WriteRegisters { writes } => writes.len(),
            other => panic!("split made {other:?}"),
        })
        .collect();
    assert_eq!(sizes, [14, 14, 2]);
    // In order, nothing lost: the third packet holds pairs 28 and 29.
    assert_eq!(
        enc(&parts[2]),
        [0x17, 0, 0, 0, 0x02, 0x00, 0x1C, 0x10, 0x1C, 0x00, 0x1D, 0x10, 0x1D]
    );
    for p in &parts {
        assert!(p.encode().is_ok());
    }
    // Other commands, and an empty list, come back as they are.
    let one = Command::ReadRegister { address: 7 };
    assert_eq!(one.split(), vec![one.clone()]);
    let empty = Command::WriteRegisters { writes: vec![] };
    assert_eq!(empty.split(), vec![empty.clone()]);
}

#[test]
fn answers_decode_at_their_exact_length() {
    let cases: Vec<(Command, Vec<u8>, Reply)> = vec![
        (
            Command::ReadFx2 { address: 0x92 },
            vec![0x5A],
            Reply::Byte(0x5A),
        ),
        (
            Command::ReadFx2Multi {
                addresses: vec![1, 2],
            },
            vec![0xAA, 0xBB],
            Reply::Bytes(vec![0xAA, 0xBB]),
        ),
        (
            Command::ReadI2c {
                device: 0x50,
                register: 0,
            },
            vec![0xC0],
            Reply::Byte(0xC0),
        ),
        // version id 0x0004: 12 A/D channels with DACs; big-endian
        (
            Command::ReadRegister { address: 0x020 },
            vec![0x00, 0x04],
            Reply::Word(4),
        ),
        (
            Command::ReadRegisters {
                addresses: vec![0x007, 0x181],
            },
            vec![0x00, 0x01, 0x01, 0x10],
            Reply::Words(vec![0x0001, 0x0110]),
        ),
        (
            Command::ReadSingle { channel: 0 },
            vec![0xFF, 0xFE],
            Reply::Word(0xFFFE),
        ),
        (
            Command::ReadAllChannels { channels: 2 },
            vec![0x12, 0x34, 0x80, 0x00],
            Reply::Words(vec![0x1234, 0x8000]),
        ),
        (
            Command::ReadPot {
                chip: 0,
                pot: 0,
                register: 0,
            },
            vec![0x7F],
            Reply::Byte(0x7F),
        ),
        (
            Command::WriteRegister {
                address: 0,
                value: 0,
            },
            vec![],
            Reply::None,
        ),
    ];
    for (cmd, bytes, reply) in cases {
        assert_eq!(cmd.reply_len(), bytes.len(), "{}", cmd.name());
        assert_eq!(cmd.decode_reply(&bytes).unwrap(), reply, "{}", cmd.name());
    }
}

#[test]
fn short_long_and_unexpected_answers_are_errors() {
    let read = Command::ReadRegister { address: 0x020 };
    let short = read.decode_reply(&[0x00]).unwrap_err();
    assert_eq!(
        short,
        Dt9836Error::ReplyLength {
            command: "read register",
            expected: 2,
            got: 1
        }
    );
    assert_eq!(short.kind(), ErrorKind::Protocol);
    assert_eq!(
        short.to_string(),
        "read register: answer of 1 bytes, expected 2"
    );
    assert!(matches!(
        read.decode_reply(&[0, 4, 0]),
        Err(Dt9836Error::ReplyLength {
            expected: 2,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        read.decode_reply(&[]),
        Err(Dt9836Error::ReplyLength { got: 0, .. })
    ));
    // An odd number of bytes for words: garbage, not a truncated last word.
    let regs = Command::ReadRegisters {
        addresses: vec![1, 2],
    };
    assert!(matches!(
        regs.decode_reply(&[1, 2, 3]),
        Err(Dt9836Error::ReplyLength {
            expected: 4,
            got: 3,
            ..
        })
    ));
    // A write is not answered: any byte is an error.
    let write = Command::WriteRegister {
        address: 0x005,
        value: 0xF800,
    };
    assert!(matches!(
        write.decode_reply(&[0x00]),
        Err(Dt9836Error::ReplyLength {
            expected: 0,
            got: 1,
            ..
        })
    ));
}

#[test]
fn no_answer_of_any_length_panics() {
    let garbage: Vec<u8> = (0..=64u8).map(|i| i.wrapping_mul(37)).collect();
    let mut cmds = multis(3);
    cmds.extend([
        Command::ReadFx2 { address: 0 },
        Command::ReadI2c {
            device: 0,
            register: 0,
        },
        Command::ReadRegister { address: 0 },
        Command::ReadSingle { channel: 0 },
        Command::ReadAllChannels { channels: 12 },
        Command::ReadPot {
            chip: 0,
            pot: 0,
            register: 0,
        },
        Command::Start {
            subsystem: Subsystem::Ad,
            flags: 0,
        },
    ]);
    for cmd in &cmds {
        for n in 0..=garbage.len() {
            let r = cmd.decode_reply(&garbage[..n]);
            assert_eq!(r.is_ok(), n == cmd.reply_len(), "{} with {n}", cmd.name());
        }
    }
}
