//! The board's side of the command codec: a host → board packet (as
//! [`Command::encode`] makes it) back into a [`Command`], and the answer of a read
//! command into bytes. Pure, like [`crate::command`]; its user is a board emulator
//! (`vinescan-simulator`'s `dt9836` module) and tests.
//!
//! [`parse`] is the exact inverse of [`Command::encode`]: every packet `encode`
//! makes parses back to the command it came from, and anything else is refused with
//! a [`PacketError`] saying what is wrong (unknown code, too short or too long for its
//! code, a count byte that does not match the packet, more than 64 bytes). Two
//! liberties, both because `encode` does not constrain them:
//! - The 3 filler bytes of the header (and those after the subsystem of commands 30,
//!   31 and 33) may hold anything: the firmware's compiler padding carries no meaning.
//! - Command 34 (read every channel) carries no parameter, so the channel count of the
//!   [`Command::ReadAllChannels`] it parses to is the caller's (a board knows it from
//!   its version register).

use crate::command::{Command, Reply, Rmw, Subsystem, HEADER_LEN, MAX_PACKET_LEN};
use vinescan_drivers::{DriverError, ErrorKind};

/// Why a packet is not a command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PacketError {
    /// Longer than the 64 bytes the firmware accepts.
    #[error("packet of {len} bytes: the firmware accepts at most {MAX_PACKET_LEN}")]
    TooLong {
        /// Bytes received.
        len: usize,
    },
    /// Shorter than the 4-byte header, or than its command's parameters.
    #[error("{command}: packet of {got} bytes, at least {expected} needed")]
    Truncated {
        /// The command's name (`"header"` when the header itself is short).
        command: &'static str,
        /// Bytes needed.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// Longer than its command's parameters.
    #[error("{command}: packet of {got} bytes, its parameters make {expected}")]
    TrailingBytes {
        /// The command's name.
        command: &'static str,
        /// Bytes the command takes.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// A code the firmware does not have.
    #[error("unknown command code {0}")]
    UnknownCode(u8),
    /// A multi command whose count byte does not match the rest of the packet, or
    /// which is 0 or more than one packet holds.
    #[error("{command}: count byte says {count} entries, {reason}")]
    CountMismatch {
        /// The command's name.
        command: &'static str,
        /// The count byte.
        count: u8,
        /// What does not match, in words.
        reason: String,
    },
    /// A subsystem type outside 0–5.
    #[error("{command}: unknown subsystem type {subsystem}")]
    UnknownSubsystem {
        /// The command's name.
        command: &'static str,
        /// The byte received.
        subsystem: u8,
    },
    /// An answer that does not fit the command it answers.
    #[error("{command}: {reason}")]
    ReplyMismatch {
        /// The command's name.
        command: &'static str,
        /// What does not fit, in words.
        reason: String,
    },
}

impl DriverError for PacketError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Protocol
    }
}

/// A subsystem from its type byte.
pub fn subsystem(byte: u8) -> Option<Subsystem> {
    Some(match byte {
        0 => Subsystem::Ad,
        1 => Subsystem::Da,
        2 => Subsystem::Din,
        3 => Subsystem::Dout,
        4 => Subsystem::Serial,
        5 => Subsystem::CounterTimer,
        _ => return None,
    })
}

/// The name and multi-entry size of a code (entry size 0: fixed parameters).
fn describe(code: u8) -> Option<(&'static str, usize)> {
    // A placeholder command of each code gives the name `encode` uses.
    let probe = |c: Command, size: usize| Some((c.name(), size));
    match code {
        0 => probe(Command::ReadFx2 { address: 0 }, 0),
        1 => probe(
            Command::WriteFx2 {
                address: 0,
                value: 0,
            },
            0,
        ),
        2 => probe(Command::ReadFx2Multi { addresses: vec![] }, 1),
        3 => probe(Command::WriteFx2Multi { writes: vec![] }, 2),
        4 => probe(Command::ModifyFx2(rmw8(&[0, 0, 0])), 0),
        5 => probe(Command::ModifyFx2Multi(vec![]), 3),
        10 => probe(
            Command::ReadI2c {
                device: 0,
                register: 0,
            },
            0,
        ),
        11 => probe(
            Command::WriteI2c {
                device: 0,
                register: 0,
                value: 0,
            },
            0,
        ),
        12 => probe(Command::ReadI2cMulti { reads: vec![] }, 2),
        13 => probe(Command::WriteI2cMulti { writes: vec![] }, 3),
        20 => probe(Command::ReadRegister { address: 0 }, 0),
        21 => probe(
            Command::WriteRegister {
                address: 0,
                value: 0,
            },
            0,
        ),
        22 => probe(Command::ReadRegisters { addresses: vec![] }, 2),
        23 => probe(Command::WriteRegisters { writes: vec![] }, 4),
        24 => probe(Command::ModifyRegister(rmw16(&[0; 6])), 0),
        25 => probe(Command::ModifyRegisters(vec![]), 6),
        30 => probe(
            Command::Start {
                subsystem: Subsystem::Ad,
                flags: 0,
            },
            0,
        ),
        31 => probe(
            Command::Stop {
                subsystem: Subsystem::Ad,
                flags: 0,
            },
            0,
        ),
        32 => probe(Command::ReadSingle { channel: 0 }, 0),
        33 => probe(
            Command::WriteSingle {
                subsystem: Subsystem::Da,
                channel: 0,
                value: 0,
            },
            0,
        ),
        34 => probe(Command::ReadAllChannels { channels: 0 }, 0),
        41 => probe(Command::SetDacFifoSize(0), 0),
        42 => probe(Command::SetAdcFifoSize(0), 0),
        50 => probe(
            Command::WritePot {
                chip: 0,
                pot: 0,
                register: 0,
                value: 0,
            },
            0,
        ),
        51 => probe(
            Command::ReadPot {
                chip: 0,
                pot: 0,
                register: 0,
            },
            0,
        ),
        _ => None,
    }
}

/// Parameter bytes of a fixed-size command.
fn fixed_len(code: u8) -> usize {
    match code {
        0 | 32 => 1,
        1 | 10 | 20 => 2,
        4 | 11 | 51 => 3,
        21 | 41 | 42 | 50 => 4,
        24 | 30 | 31 => 6,
        33 => 7,
        _ => 0,
    }
}

fn be16(b: &[u8]) -> u16 {
    u16::from_be_bytes([b[0], b[1]])
}

fn rmw8(b: &[u8]) -> Rmw<u8> {
    Rmw {
        address: b[0],
        and_mask: b[1],
        or_value: b[2],
    }
}

fn rmw16(b: &[u8]) -> Rmw<u16> {
    Rmw {
        address: be16(b),
        and_mask: be16(&b[2..]),
        or_value: be16(&b[4..]),
    }
}

/// A host → board packet back into its [`Command`]. `all_channels` is the channel
/// count given to a parsed [`Command::ReadAllChannels`] (its packet has none).
pub fn parse(packet: &[u8], all_channels: u8) -> Result<Command, PacketError> {
    if packet.len() > MAX_PACKET_LEN {
        return Err(PacketError::TooLong { len: packet.len() });
    }
    if packet.len() < HEADER_LEN {
        return Err(PacketError::Truncated {
            command: "header",
            expected: HEADER_LEN,
            got: packet.len(),
        });
    }
    let code = packet[0];
    let (name, entry) = describe(code).ok_or(PacketError::UnknownCode(code))?;
    let p = &packet[HEADER_LEN..];
    // Entry size 0 (no division) is a command of fixed parameters.
    let expected = match (MAX_PACKET_LEN - HEADER_LEN - 1).checked_div(entry) {
        None => HEADER_LEN + fixed_len(code),
        Some(max) => {
            let Some(&count) = p.first() else {
                return Err(PacketError::Truncated {
                    command: name,
                    expected: HEADER_LEN + 1,
                    got: packet.len(),
                });
            };
            let mismatch = |reason: String| PacketError::CountMismatch {
                command: name,
                count,
                reason,
            };
            if count == 0 || usize::from(count) > max {
                return Err(mismatch(format!("one packet holds 1 to {max}")));
            }
            let need = HEADER_LEN + 1 + usize::from(count) * entry;
            if packet.len() != need {
                return Err(mismatch(format!(
                    "which take {need} bytes, the packet has {}",
                    packet.len()
                )));
            }
            need
        }
    };
    if packet.len() < expected {
        return Err(PacketError::Truncated {
            command: name,
            expected,
            got: packet.len(),
        });
    }
    if packet.len() > expected {
        return Err(PacketError::TrailingBytes {
            command: name,
            expected,
            got: packet.len(),
        });
    }
    // Multi entries, after the count byte.
    let entries = |size: usize| p[1..].chunks_exact(size);
    let sub = |byte: u8| {
        subsystem(byte).ok_or(PacketError::UnknownSubsystem {
            command: name,
            subsystem: byte,
        })
    };
    Ok(match code {
        0 => Command::ReadFx2 { address: p[0] },
        1 => Command::WriteFx2 {
            address: p[0],
            value: p[1],
        },
        2 => Command::ReadFx2Multi {
            addresses: p[1..].to_vec(),
        },
        3 => Command::WriteFx2Multi {
            writes: entries(2).map(|e| (e[0], e[1])).collect(),
        },
        4 => Command::ModifyFx2(rmw8(p)),
        5 => Command::ModifyFx2Multi(entries(3).map(rmw8).collect()),
        10 => Command::ReadI2c {
            device: p[0],
            register: p[1],
        },
        11 => Command::WriteI2c {
            device: p[0],
            register: p[1],
            value: p[2],
        },
        12 => Command::ReadI2cMulti {
            reads: entries(2).map(|e| (e[0], e[1])).collect(),
        },
        13 => Command::WriteI2cMulti {
            writes: entries(3).map(|e| (e[0], e[1], e[2])).collect(),
        },
        20 => Command::ReadRegister { address: be16(p) },
        21 => Command::WriteRegister {
            address: be16(p),
            value: be16(&p[2..]),
        },
        22 => Command::ReadRegisters {
            addresses: entries(2).map(be16).collect(),
        },
        23 => Command::WriteRegisters {
            writes: entries(4).map(|e| (be16(e), be16(&e[2..]))).collect(),
        },
        24 => Command::ModifyRegister(rmw16(p)),
        25 => Command::ModifyRegisters(entries(6).map(rmw16).collect()),
        30 => Command::Start {
            subsystem: sub(p[0])?,
            flags: be16(&p[4..]),
        },
        31 => Command::Stop {
            subsystem: sub(p[0])?,
            flags: be16(&p[4..]),
        },
        32 => Command::ReadSingle { channel: p[0] },
        33 => Command::WriteSingle {
            subsystem: sub(p[0])?,
            channel: p[4],
            value: be16(&p[5..]),
        },
        34 => Command::ReadAllChannels {
            channels: all_channels,
        },
        41 => Command::SetDacFifoSize(u32::from_be_bytes([p[0], p[1], p[2], p[3]])),
        42 => Command::SetAdcFifoSize(u32::from_be_bytes([p[0], p[1], p[2], p[3]])),
        50 => Command::WritePot {
            chip: p[0],
            pot: p[1],
            register: p[2],
            value: p[3],
        },
        51 => Command::ReadPot {
            chip: p[0],
            pot: p[1],
            register: p[2],
        },
        _ => return Err(PacketError::UnknownCode(code)),
    })
}

/// The bytes a board sends on 0x81 for `reply` to `command`: words big-endian, exactly
/// [`Command::reply_len`] bytes, so that [`Command::decode_reply`] takes them back.
/// A reply of the wrong kind or length for the command is refused; a command without
/// answer takes [`Reply::None`] and gives no bytes.
pub fn encode_reply(command: &Command, reply: &Reply) -> Result<Vec<u8>, PacketError> {
    let bytes = match reply {
        Reply::None => Vec::new(),
        Reply::Byte(b) => vec![*b],
        Reply::Bytes(b) => b.clone(),
        Reply::Word(w) => w.to_be_bytes().to_vec(),
        Reply::Words(w) => w.iter().flat_map(|w| w.to_be_bytes()).collect(),
    };
    let mismatch = |reason: String| PacketError::ReplyMismatch {
        command: command.name(),
        reason,
    };
    match command.decode_reply(&bytes) {
        Ok(back) if back == *reply => Ok(bytes),
        Ok(back) => Err(mismatch(format!(
            "answer {reply:?} would be read as {back:?}"
        ))),
        Err(_) => Err(mismatch(format!(
            "answer of {} bytes, expected {}",
            bytes.len(),
            command.reply_len()
        ))),
    }
}

#[cfg(test)]
#[path = "packet_tests.rs"]
mod tests;
