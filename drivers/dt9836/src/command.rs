//! The firmware's command packets (host → endpoint 0x01) and their answers
//! (endpoint 0x81). Pure: [`Command::encode`] gives the bytes to send,
//! [`Command::decode_reply`] checks and reads the bytes received.
//!
//! ## The packet, as the doc gives it
//! - Byte 0 is the command code, bytes 1–3 are filler (sent as 0), the parameters follow,
//!   packed without alignment. Every multi-byte parameter is big-endian.
//! - A packet is at most [`MAX_PACKET_LEN`] (64) bytes, so a multi command holds at most
//!   (64 − 4 − 1) / (size of one entry) entries after its count byte: 59 FX2 addresses,
//!   29 FX2 (address, value) pairs, 19 FX2 read-modify-write triples, 29 I2C
//!   (device, register) pairs, 19 I2C (device, register, value) triples, 29 register
//!   addresses, 14 register (address, value) pairs, 9 register read-modify-write
//!   triples. [`Command::split`] cuts a longer list into packets that fit.
//! - A read command's answer is exactly the requested length; anything shorter or
//!   longer is an error, as is an answer to a command that has none.
//!
//! ## Not stated by the doc
//! Which commands are answered, the width of the FX2 read-modify-write parameters, the
//! parameters and answers of commands 32–34: [`crate::assumptions`] lists what is
//! taken for granted.

use crate::error::Dt9836Error;

/// The command header: code and 3 filler bytes.
pub const HEADER_LEN: usize = 4;

/// The largest command packet the firmware accepts.
pub const MAX_PACKET_LEN: usize = 64;

/// Room for the entries of a multi command: the packet less the header and count byte.
const ENTRY_ROOM: usize = MAX_PACKET_LEN - HEADER_LEN - 1;

/// Most (address, value) pairs one multi-write of registers (code 23) holds.
pub const MAX_REGISTER_WRITES: usize = ENTRY_ROOM / 4;

/// A subsystem of the board, as start/stop and single-value commands name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Subsystem {
    /// A/D (the microphones).
    Ad = 0,
    /// D/A (the transmitters).
    Da = 1,
    /// Digital input.
    Din = 2,
    /// Digital output.
    Dout = 3,
    /// Serial.
    Serial = 4,
    /// Counter/timers.
    CounterTimer = 5,
}

/// One read-modify-write: `new = (old & and_mask) | or_value`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rmw<T> {
    /// What is modified.
    pub address: T,
    /// Bits kept.
    pub and_mask: T,
    /// Bits set.
    pub or_value: T,
}

/// One command of the firmware, with its parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Command {
    /// 0: read one byte of FX2 memory.
    ReadFx2 {
        /// FX2 address.
        address: u8,
    },
    /// 1: write one byte of FX2 memory.
    WriteFx2 {
        /// FX2 address.
        address: u8,
        /// The byte.
        value: u8,
    },
    /// 2: read several bytes of FX2 memory.
    ReadFx2Multi {
        /// FX2 addresses.
        addresses: Vec<u8>,
    },
    /// 3: write several bytes of FX2 memory.
    WriteFx2Multi {
        /// (address, value) pairs.
        writes: Vec<(u8, u8)>,
    },
    /// 4: read-modify-write one byte of FX2 memory.
    ModifyFx2(Rmw<u8>),
    /// 5: read-modify-write several bytes of FX2 memory.
    ModifyFx2Multi(Vec<Rmw<u8>>),
    /// 10: read one register of an I2C device.
    ReadI2c {
        /// 7-bit device address.
        device: u8,
        /// Register.
        register: u8,
    },
    /// 11: write one register of an I2C device.
    WriteI2c {
        /// 7-bit device address.
        device: u8,
        /// Register.
        register: u8,
        /// The byte.
        value: u8,
    },
    /// 12: read several I2C registers.
    ReadI2cMulti {
        /// (device, register) pairs.
        reads: Vec<(u8, u8)>,
    },
    /// 13: write several I2C registers.
    WriteI2cMulti {
        /// (device, register, value) triples.
        writes: Vec<(u8, u8, u8)>,
    },
    /// 20: read one 16-bit local-bus register.
    ReadRegister {
        /// Register address.
        address: u16,
    },
    /// 21: write one 16-bit local-bus register.
    WriteRegister {
        /// Register address.
        address: u16,
        /// The value.
        value: u16,
    },
    /// 22: read several registers.
    ReadRegisters {
        /// Register addresses.
        addresses: Vec<u16>,
    },
    /// 23: write several registers (at most [`MAX_REGISTER_WRITES`] per packet).
    WriteRegisters {
        /// (address, value) pairs.
        writes: Vec<(u16, u16)>,
    },
    /// 24: read-modify-write one register.
    ModifyRegister(Rmw<u16>),
    /// 25: read-modify-write several registers.
    ModifyRegisters(Vec<Rmw<u16>>),
    /// 30: start a subsystem.
    Start {
        /// Which.
        subsystem: Subsystem,
        /// Flags (their meaning is not known).
        flags: u16,
    },
    /// 31: stop a subsystem.
    Stop {
        /// Which.
        subsystem: Subsystem,
        /// Flags (their meaning is not known).
        flags: u16,
    },
    /// 32: read a single value from a channel.
    ReadSingle {
        /// Channel.
        channel: u8,
    },
    /// 33: write a single value to a channel.
    WriteSingle {
        /// Subsystem (D/A or DOUT).
        subsystem: Subsystem,
        /// Channel.
        channel: u8,
        /// The value.
        value: u16,
    },
    /// 34: read one value from every channel.
    ReadAllChannels {
        /// How many channels answer (12 or 6, from the version register).
        channels: u8,
    },
    /// 41: set the DAC FIFO size.
    SetDacFifoSize(u32),
    /// 42: set the ADC FIFO size.
    SetAdcFifoSize(u32),
    /// 50: write a calibration potentiometer.
    WritePot {
        /// Chip.
        chip: u8,
        /// Potentiometer on the chip.
        pot: u8,
        /// Register.
        register: u8,
        /// The value.
        value: u8,
    },
    /// 51: read a calibration potentiometer.
    ReadPot {
        /// Chip.
        chip: u8,
        /// Potentiometer on the chip.
        pot: u8,
        /// Register.
        register: u8,
    },
}

/// A decoded answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// The command has no answer.
    None,
    /// One byte (FX2, I2C, potentiometer reads).
    Byte(u8),
    /// One byte per entry (multi FX2 and I2C reads).
    Bytes(Vec<u8>),
    /// One 16-bit word (register read, single value).
    Word(u16),
    /// One 16-bit word per entry (multi register read, every channel).
    Words(Vec<u16>),
}

impl Command {
    /// The command code (byte 0 of the packet).
    pub fn code(&self) -> u8 {
        match self {
            Command::ReadFx2 { .. } => 0,
            Command::WriteFx2 { .. } => 1,
            Command::ReadFx2Multi { .. } => 2,
            Command::WriteFx2Multi { .. } => 3,
            Command::ModifyFx2(_) => 4,
            Command::ModifyFx2Multi(_) => 5,
            Command::ReadI2c { .. } => 10,
            Command::WriteI2c { .. } => 11,
            Command::ReadI2cMulti { .. } => 12,
            Command::WriteI2cMulti { .. } => 13,
            Command::ReadRegister { .. } => 20,
            Command::WriteRegister { .. } => 21,
            Command::ReadRegisters { .. } => 22,
            Command::WriteRegisters { .. } => 23,
            Command::ModifyRegister(_) => 24,
            Command::ModifyRegisters(_) => 25,
            Command::Start { .. } => 30,
            Command::Stop { .. } => 31,
            Command::ReadSingle { .. } => 32,
            Command::WriteSingle { .. } => 33,
            Command::ReadAllChannels { .. } => 34,
            Command::SetDacFifoSize(_) => 41,
            Command::SetAdcFifoSize(_) => 42,
            Command::WritePot { .. } => 50,
            Command::ReadPot { .. } => 51,
        }
    }

    /// The command's name, for errors and logs.
    pub fn name(&self) -> &'static str {
        match self {
            Command::ReadFx2 { .. } => "read FX2 memory",
            Command::WriteFx2 { .. } => "write FX2 memory",
            Command::ReadFx2Multi { .. } => "multi read FX2 memory",
            Command::WriteFx2Multi { .. } => "multi write FX2 memory",
            Command::ModifyFx2(_) => "read-modify-write FX2 memory",
            Command::ModifyFx2Multi(_) => "multi read-modify-write FX2 memory",
            Command::ReadI2c { .. } => "read I2C",
            Command::WriteI2c { .. } => "write I2C",
            Command::ReadI2cMulti { .. } => "multi read I2C",
            Command::WriteI2cMulti { .. } => "multi write I2C",
            Command::ReadRegister { .. } => "read register",
            Command::WriteRegister { .. } => "write register",
            Command::ReadRegisters { .. } => "read registers",
            Command::WriteRegisters { .. } => "write registers",
            Command::ModifyRegister(_) => "read-modify-write register",
            Command::ModifyRegisters(_) => "read-modify-write registers",
            Command::Start { .. } => "start subsystem",
            Command::Stop { .. } => "stop subsystem",
            Command::ReadSingle { .. } => "read single value",
            Command::WriteSingle { .. } => "write single value",
            Command::ReadAllChannels { .. } => "read every channel",
            Command::SetDacFifoSize(_) => "set DAC FIFO size",
            Command::SetAdcFifoSize(_) => "set ADC FIFO size",
            Command::WritePot { .. } => "write calibration pot",
            Command::ReadPot { .. } => "read calibration pot",
        }
    }

    /// For a multi command: (entries, bytes per entry). `None` for the others.
    fn entries(&self) -> Option<(usize, usize)> {
        match self {
            Command::ReadFx2Multi { addresses } => Some((addresses.len(), 1)),
            Command::WriteFx2Multi { writes } => Some((writes.len(), 2)),
            Command::ModifyFx2Multi(v) => Some((v.len(), 3)),
            Command::ReadI2cMulti { reads } => Some((reads.len(), 2)),
            Command::WriteI2cMulti { writes } => Some((writes.len(), 3)),
            Command::ReadRegisters { addresses } => Some((addresses.len(), 2)),
            Command::WriteRegisters { writes } => Some((writes.len(), 4)),
            Command::ModifyRegisters(v) => Some((v.len(), 6)),
            _ => None,
        }
    }

    /// Most entries one packet of this command holds (`None` if not a multi command).
    pub fn max_entries(&self) -> Option<usize> {
        self.entries().map(|(_, size)| ENTRY_ROOM / size)
    }

    /// The packet to send. A multi command needs 1 to [`Command::max_entries`] entries
    /// (see [`Command::split`]).
    pub fn encode(&self) -> Result<Vec<u8>, Dt9836Error> {
        if let Some((given, size)) = self.entries() {
            let max = ENTRY_ROOM / size;
            if given == 0 || given > max {
                return Err(Dt9836Error::EntryCount {
                    command: self.name(),
                    given,
                    max,
                });
            }
        }
        let mut p = vec![self.code(), 0, 0, 0];
        // Entry counts were bounded above (≤ 59), so they fit in the count byte.
        let count = |n: usize| u8::try_from(n).unwrap_or(u8::MAX);
        match self {
            Command::ReadFx2 { address } => p.push(*address),
            Command::WriteFx2 { address, value } => p.extend([*address, *value]),
            Command::ReadFx2Multi { addresses } => {
                p.push(count(addresses.len()));
                p.extend(addresses);
            }
            Command::WriteFx2Multi { writes } => {
                p.push(count(writes.len()));
                p.extend(writes.iter().flat_map(|(a, v)| [*a, *v]));
            }
            Command::ModifyFx2(r) => p.extend([r.address, r.and_mask, r.or_value]),
            Command::ModifyFx2Multi(v) => {
                p.push(count(v.len()));
                p.extend(v.iter().flat_map(|r| [r.address, r.and_mask, r.or_value]));
            }
            Command::ReadI2c { device, register } => p.extend([*device, *register]),
            Command::WriteI2c {
                device,
                register,
                value,
            } => p.extend([*device, *register, *value]),
            Command::ReadI2cMulti { reads } => {
                p.push(count(reads.len()));
                p.extend(reads.iter().flat_map(|(d, r)| [*d, *r]));
            }
            Command::WriteI2cMulti { writes } => {
                p.push(count(writes.len()));
                p.extend(writes.iter().flat_map(|(d, r, v)| [*d, *r, *v]));
            }
            Command::ReadRegister { address } => p.extend(address.to_be_bytes()),
            Command::WriteRegister { address, value } => {
                p.extend(address.to_be_bytes());
                p.extend(value.to_be_bytes());
            }
            Command::ReadRegisters { addresses } => {
                p.push(count(addresses.len()));
                p.extend(addresses.iter().flat_map(|a| a.to_be_bytes()));
            }
            Command::WriteRegisters { writes } => {
                p.push(count(writes.len()));
                for (a, v) in writes {
                    p.extend(a.to_be_bytes());
                    p.extend(v.to_be_bytes());
                }
            }
            Command::ModifyRegister(r) => push_rmw16(&mut p, r),
            Command::ModifyRegisters(v) => {
                p.push(count(v.len()));
                for r in v {
                    push_rmw16(&mut p, r);
                }
            }
            Command::Start { subsystem, flags } | Command::Stop { subsystem, flags } => {
                p.extend([*subsystem as u8, 0, 0, 0]);
                p.extend(flags.to_be_bytes());
            }
            Command::ReadSingle { channel } => p.push(*channel),
            Command::WriteSingle {
                subsystem,
                channel,
                value,
            } => {
                p.extend([*subsystem as u8, 0, 0, 0, *channel]);
                p.extend(value.to_be_bytes());
            }
            Command::ReadAllChannels { .. } => {}
            Command::SetDacFifoSize(n) | Command::SetAdcFifoSize(n) => {
                p.extend(n.to_be_bytes());
            }
            Command::WritePot {
                chip,
                pot,
                register,
                value,
            } => p.extend([*chip, *pot, *register, *value]),
            Command::ReadPot {
                chip,
                pot,
                register,
            } => p.extend([*chip, *pot, *register]),
        }
        Ok(p)
    }

    /// Cuts a multi command into commands of at most [`Command::max_entries`] entries
    /// each, in order; any other command (and an empty multi command) is returned as is.
    pub fn split(&self) -> Vec<Command> {
        fn chunks<T: Clone>(v: &[T], max: usize, f: impl Fn(Vec<T>) -> Command) -> Vec<Command> {
            v.chunks(max).map(|c| f(c.to_vec())).collect()
        }
        let Some(max) = self.max_entries() else {
            return vec![self.clone()];
        };
        let out = match self {
            Command::ReadFx2Multi { addresses } => chunks(addresses, max, |addresses| {
                Command::ReadFx2Multi { addresses }
            }),
            Command::WriteFx2Multi { writes } => {
                chunks(writes, max, |writes| Command::WriteFx2Multi { writes })
            }
            Command::ModifyFx2Multi(v) => chunks(v, max, Command::ModifyFx2Multi),
            Command::ReadI2cMulti { reads } => {
                chunks(reads, max, |reads| Command::ReadI2cMulti { reads })
            }
            Command::WriteI2cMulti { writes } => {
                chunks(writes, max, |writes| Command::WriteI2cMulti { writes })
            }
            Command::ReadRegisters { addresses } => chunks(addresses, max, |addresses| {
                Command::ReadRegisters { addresses }
            }),
            Command::WriteRegisters { writes } => {
                chunks(writes, max, |writes| Command::WriteRegisters { writes })
            }
            Command::ModifyRegisters(v) => chunks(v, max, Command::ModifyRegisters),
            _ => Vec::new(),
        };
        if out.is_empty() {
            vec![self.clone()]
        } else {
            out
        }
    }

    /// How many bytes the answer on 0x81 has (0: no answer).
    pub fn reply_len(&self) -> usize {
        match self {
            Command::ReadFx2 { .. } | Command::ReadI2c { .. } | Command::ReadPot { .. } => 1,
            Command::ReadFx2Multi { addresses } => addresses.len(),
            Command::ReadI2cMulti { reads } => reads.len(),
            Command::ReadRegister { .. } | Command::ReadSingle { .. } => 2,
            Command::ReadRegisters { addresses } => 2 * addresses.len(),
            Command::ReadAllChannels { channels } => 2 * usize::from(*channels),
            _ => 0,
        }
    }

    /// Checks an answer's length against [`Command::reply_len`] exactly and decodes it
    /// (words are big-endian). For a command without answer only an empty slice is
    /// accepted ([`Reply::None`]): any byte received is an error.
    pub fn decode_reply(&self, bytes: &[u8]) -> Result<Reply, Dt9836Error> {
        let expected = self.reply_len();
        if bytes.len() != expected {
            return Err(Dt9836Error::ReplyLength {
                command: self.name(),
                expected,
                got: bytes.len(),
            });
        }
        let words = || -> Vec<u16> {
            bytes
                .chunks_exact(2)
                .map(|w| u16::from_be_bytes([w[0], w[1]]))
                .collect()
        };
        Ok(match self {
            Command::ReadFx2 { .. } | Command::ReadI2c { .. } | Command::ReadPot { .. } => {
                Reply::Byte(bytes[0])
            }
            Command::ReadFx2Multi { .. } | Command::ReadI2cMulti { .. } => {
                Reply::Bytes(bytes.to_vec())
            }
            Command::ReadRegister { .. } | Command::ReadSingle { .. } => {
                Reply::Word(u16::from_be_bytes([bytes[0], bytes[1]]))
            }
            Command::ReadRegisters { .. } | Command::ReadAllChannels { .. } => {
                Reply::Words(words())
            }
            _ => Reply::None,
        })
    }
}

/// Appends a 16-bit read-modify-write entry: address, and-mask, or-value.
fn push_rmw16(p: &mut Vec<u8>, r: &Rmw<u16>) {
    p.extend(r.address.to_be_bytes());
    p.extend(r.and_mask.to_be_bytes());
    p.extend(r.or_value.to_be_bytes());
}

#[cfg(test)]
#[path = "command_tests.rs"]
mod tests;
