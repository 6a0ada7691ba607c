//! Intel HEX files for the EZ-USB FX2: the loader and the board firmware (`dt9836.fw`).
//!
//! Pure: [`parse`] takes the file's text (the caller reads it) and returns the bytes to
//! load as [`Segment`]s, sorted by address, contiguous records merged.
//!
//! ## Accepted
//! - Record type `00` (data) and `01` (end of file, byte count 0). The FX2 has a 16-bit
//!   address space and Cypress's tools emit only these two, so the extended-address
//!   records `02`/`04` and the start-address records `03`/`05` are refused
//!   ([`HexProblem::UnsupportedRecordType`]), not silently ignored.
//! - Every record needs its start code `:`, an even number of hex digits (upper or lower
//!   case), a byte count equal to its data length, and a checksum making the sum of
//!   its bytes 0 mod 256.
//! - Blank lines and trailing whitespace (`\r\n` files) are skipped; after the EOF record
//!   only blank lines may follow.
//! - Every data byte must lie in the address range the caller allows. The FX2's 16 KiB
//!   internal program/data RAM, [`FX2_INTERNAL_RAM`] (0x0000–0x3FFF, written with vendor
//!   request 0xA0), is the range of the loader; the board firmware may also use external
//!   RAM (written through the loader's request 0xA3), whose extent the doc does not give:
//!   the caller picks the range (at most [`FX2_ADDRESS_SPACE`]).
//! - Two records writing the same byte are refused ([`HexProblem::Overlap`]): a loader
//!   would write them in file order, and which one wins would be an accident.

use std::fmt;
use std::ops::Range;

/// The FX2's internal program/data RAM (16 KiB), the target of vendor request 0xA0.
pub const FX2_INTERNAL_RAM: Range<u32> = 0x0000..0x4000;

/// The whole 16-bit address space of the FX2's 8051.
pub const FX2_ADDRESS_SPACE: Range<u32> = 0x0000..0x1_0000;

/// Contiguous bytes to write at an address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    /// Address of the first byte.
    pub address: u16,
    /// The bytes.
    pub data: Vec<u8>,
}

impl Segment {
    /// One past the last byte's address (can be 0x10000, hence `u32`).
    pub fn end(&self) -> u32 {
        u32::from(self.address) + self.data.len() as u32
    }
}

/// A HEX file that cannot be loaded: which file, which line, what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {problem}")]
pub struct HexError {
    /// The file's name, as the caller gave it.
    pub file: String,
    /// 1-based line number (for a missing EOF record: the last line of the file, or 1
    /// for an empty file).
    pub line: usize,
    /// What is wrong.
    pub problem: HexProblem,
}

/// What is wrong with one line of a HEX file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum HexProblem {
    /// The line does not start with `:`.
    #[error("record does not start with `:`")]
    NoStartCode,
    /// A character that is not a hex digit.
    #[error("`{found}` at column {column} is not a hex digit")]
    NonHex {
        /// The character.
        found: char,
        /// 1-based column (the `:` is column 1).
        column: usize,
    },
    /// An odd number of hex digits after the `:`.
    #[error("odd number of hex digits ({digits})")]
    OddLength {
        /// How many digits.
        digits: usize,
    },
    /// Fewer than the 5 bytes every record has (count, address ×2, type, checksum).
    #[error("record of {bytes} bytes is shorter than the 5 every record has")]
    TooShort {
        /// How many bytes the line holds.
        bytes: usize,
    },
    /// The byte count field does not match the data on the line.
    #[error("byte count says {declared} data bytes, the record holds {actual}")]
    ByteCount {
        /// The record's byte count field.
        declared: usize,
        /// Data bytes present.
        actual: usize,
    },
    /// The checksum does not match.
    #[error("checksum is 0x{found:02X}, the record's bytes need 0x{expected:02X}")]
    Checksum {
        /// What the bytes need.
        expected: u8,
        /// What the record says.
        found: u8,
    },
    /// A record type other than 00 and 01.
    #[error("record type 0x{0:02X} is not supported (only 00 data and 01 end of file)")]
    UnsupportedRecordType(u8),
    /// An end-of-file record carrying data.
    #[error("end-of-file record carries {0} data bytes")]
    EofWithData(usize),
    /// Data outside the allowed addresses.
    #[error("bytes 0x{start:04X}..0x{end:04X} fall outside the allowed 0x{allowed_start:04X}..0x{allowed_end:04X}")]
    OutOfRange {
        /// First address of the record.
        start: u32,
        /// One past its last address.
        end: u32,
        /// First allowed address.
        allowed_start: u32,
        /// One past the last allowed address.
        allowed_end: u32,
    },
    /// A record writing a byte an earlier record already wrote.
    #[error("bytes from 0x{address:04X} were already written by line {earlier_line}")]
    Overlap {
        /// First address written twice.
        address: u32,
        /// The earlier record's line.
        earlier_line: usize,
    },
    /// A record after the end-of-file record.
    #[error("record after the end-of-file record")]
    RecordAfterEof,
    /// The file ends without an end-of-file record (truncated?).
    #[error("no end-of-file record (type 01): the file may be truncated")]
    MissingEof,
}

/// Parses a HEX file's text into segments sorted by address, merging contiguous
/// records. `file` names the file in errors; every byte must lie in `allowed`.
pub fn parse(file: &str, text: &str, allowed: Range<u32>) -> Result<Vec<Segment>, HexError> {
    let err = |line: usize, problem: HexProblem| HexError {
        file: file.to_owned(),
        line,
        problem,
    };
    // (address, data, line) of each data record, in file order.
    let mut records: Vec<(u32, Vec<u8>, usize)> = Vec::new();
    let mut eof_seen = false;
    let mut last_line = 1;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        last_line = line;
        let rec = raw.trim_end();
        if rec.is_empty() {
            continue;
        }
        if eof_seen {
            return Err(err(line, HexProblem::RecordAfterEof));
        }
        let bytes = decode_line(rec).map_err(|p| err(line, p))?;
        let (address, kind, data) = check_record(&bytes).map_err(|p| err(line, p))?;
        match kind {
            0x00 => {
                let end = address + data.len() as u32;
                if !data.is_empty()
                    && (address < allowed.start || end > allowed.end || end > FX2_ADDRESS_SPACE.end)
                {
                    return Err(err(
                        line,
                        HexProblem::OutOfRange {
                            start: address,
                            end,
                            allowed_start: allowed.start,
                            allowed_end: allowed.end,
                        },
                    ));
                }
                if !data.is_empty() {
                    records.push((address, data.to_vec(), line));
                }
            }
            0x01 if data.is_empty() => eof_seen = true,
            0x01 => return Err(err(line, HexProblem::EofWithData(data.len()))),
            other => return Err(err(line, HexProblem::UnsupportedRecordType(other))),
        }
    }
    if !eof_seen {
        return Err(err(last_line, HexProblem::MissingEof));
    }
    merge(records).map_err(|(line, p)| err(line, p))
}

/// The bytes of one record (after the `:`).
fn decode_line(rec: &str) -> Result<Vec<u8>, HexProblem> {
    let Some(digits) = rec.strip_prefix(':') else {
        return Err(HexProblem::NoStartCode);
    };
    if let Some((i, found)) = digits.char_indices().find(|(_, c)| !c.is_ascii_hexdigit()) {
        let column = 2 + digits[..i].chars().count();
        return Err(HexProblem::NonHex { found, column });
    }
    // Only ASCII hex digits from here: one byte per character.
    if digits.len() % 2 != 0 {
        return Err(HexProblem::OddLength {
            digits: digits.len(),
        });
    }
    Ok(digits
        .as_bytes()
        .chunks_exact(2)
        .map(|pair| (nibble(pair[0]) << 4) | nibble(pair[1]))
        .collect())
}

/// The value of an ASCII hex digit (already checked to be one).
fn nibble(c: u8) -> u8 {
    match c {
        b'0'..=b'9' => c - b'0',
        b'a'..=b'f' => c - b'a' + 10,
        _ => c.wrapping_sub(b'A').wrapping_add(10),
    }
}

/// Checks length and checksum; returns (address, record type, data).
fn check_record(bytes: &[u8]) -> Result<(u32, u8, &[u8]), HexProblem> {
    let [count, hi, lo, kind, rest @ ..] = bytes else {
        return Err(HexProblem::TooShort { bytes: bytes.len() });
    };
    let Some((&found, data)) = rest.split_last() else {
        return Err(HexProblem::TooShort { bytes: bytes.len() });
    };
    if usize::from(*count) != data.len() {
        return Err(HexProblem::ByteCount {
            declared: usize::from(*count),
            actual: data.len(),
        });
    }
    let sum = bytes[..bytes.len() - 1]
        .iter()
        .fold(0u8, |s, b| s.wrapping_add(*b));
    let expected = sum.wrapping_neg();
    if expected != found {
        return Err(HexProblem::Checksum { expected, found });
    }
    Ok((u32::from(u16::from_be_bytes([*hi, *lo])), *kind, data))
}

/// Sorts records by address, refuses overlaps, merges contiguous ones.
fn merge(mut records: Vec<(u32, Vec<u8>, usize)>) -> Result<Vec<Segment>, (usize, HexProblem)> {
    records.sort_by_key(|(address, _, line)| (*address, *line));
    // The record reaching furthest so far: (its end, its line).
    let mut reach: Option<(u32, usize)> = None;
    for (address, data, line) in &records {
        if let Some((end, other)) = reach {
            if *address < end {
                // The later record in the file is the one reported.
                let (line, earlier_line) = if *line > other {
                    (*line, other)
                } else {
                    (other, *line)
                };
                return Err((
                    line,
                    HexProblem::Overlap {
                        address: *address,
                        earlier_line,
                    },
                ));
            }
        }
        reach = Some((*address + data.len() as u32, *line));
    }
    let mut out: Vec<Segment> = Vec::new();
    for (address, data, line) in records {
        if let Some(last) = out.last_mut() {
            if address == last.end() {
                last.data.extend_from_slice(&data);
                continue;
            }
        }
        // `parse` checked the range, so this cannot fail; kept typed all the same.
        let start = u16::try_from(address).map_err(|_| {
            (
                line,
                HexProblem::OutOfRange {
                    start: address,
                    end: address + data.len() as u32,
                    allowed_start: FX2_ADDRESS_SPACE.start,
                    allowed_end: FX2_ADDRESS_SPACE.end,
                },
            )
        })?;
        out.push(Segment {
            address: start,
            data,
        });
    }
    Ok(out)
}

impl fmt::Display for Segment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}..0x{:04X}", self.address, self.end())
    }
}

#[cfg(test)]
#[path = "hex_tests.rs"]
mod tests;
