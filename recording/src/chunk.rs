//! A chunk record of a crash's `.part`, decoded without trusting its lengths: the
//! records section is decompressed (zstd, or none) into exactly the size the chunk
//! claims, its CRC checked, and the records inside split with every length checked
//! against the bytes left.
//!
//! `recover` does this itself rather than through the `mcap` crate's linear reader:
//! fuzzing found that reader (0.26) subtracting with overflow on an uncompressed chunk
//! whose inner record claims more than the chunk holds.

use crate::record_layout;
use std::io::Read;

/// The records section of the chunk record `body`, decompressed and CRC-checked.
pub fn decompress(body: &[u8]) -> Result<Vec<u8>, String> {
    if !record_layout::fits(mcap::records::op::CHUNK, body) {
        return Err(format!(
            "the chunk's fields run past its {} bytes, or it claims over 1 GiB decompressed",
            body.len()
        ));
    }
    // The layout is checked: start and end times, the uncompressed size and CRC, the
    // compression string, then the records with a u64 length.
    let u64_at = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().unwrap_or([0; 8]));
    let u32_at = |at: usize| u32::from_le_bytes(body[at..at + 4].try_into().unwrap_or([0; 4]));
    let size = u64_at(16);
    let crc = u32_at(24);
    let compression_len = u32_at(28) as usize;
    let compression = &body[32..32 + compression_len];
    let records_at = 32 + compression_len;
    let records_len = u64_at(records_at) as usize;
    let data = &body[records_at + 8..records_at + 8 + records_len];
    let out = match compression {
        b"" => data.to_vec(),
        b"zstd" => {
            let mut out = Vec::new();
            zstd::stream::read::Decoder::new(data)
                .and_then(|d| d.take(size + 1).read_to_end(&mut out))
                .map_err(|e| format!("the chunk's zstd data does not decompress: {e}"))?;
            out
        }
        other => {
            return Err(format!(
                "the chunk's compression `{}` is not one vinescan writes",
                String::from_utf8_lossy(other)
            ))
        }
    };
    if out.len() as u64 != size {
        return Err(format!(
            "the chunk decompresses to {}{} bytes where it claims {size}",
            out.len().min(size as usize + 1),
            if out.len() as u64 > size {
                " or more"
            } else {
                ""
            }
        ));
    }
    if crc != 0 && crc32fast::hash(&out) != crc {
        return Err("the chunk's CRC does not match its records".into());
    }
    Ok(out)
}

/// The `(opcode, body)` of every record in a chunk's decompressed records section.
pub fn split(records: &[u8]) -> Result<Vec<(u8, &[u8])>, String> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < records.len() {
        let left = records.len() - at;
        if left < 9 {
            return Err(format!("a record inside the chunk is cut at byte {at}"));
        }
        let opcode = records[at];
        let len = u64::from_le_bytes(records[at + 1..at + 9].try_into().unwrap_or([0; 8]));
        if len > (left - 9) as u64 {
            return Err(format!(
                "a record inside the chunk (opcode {opcode:#04x}, byte {at}) claims {len} bytes where {} remain",
                left - 9
            ));
        }
        let end = at + 9 + len as usize;
        out.push((opcode, &records[at + 9..end]));
        at = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chunk record body around `records`, compressed as `compression` says.
    fn chunk(records: &[u8], compression: &str, crc: u32) -> Vec<u8> {
        let data = match compression {
            "zstd" => zstd::bulk::compress(records, 3).unwrap(),
            _ => records.to_vec(),
        };
        let mut b = Vec::new();
        b.extend_from_slice(&1u64.to_le_bytes());
        b.extend_from_slice(&2u64.to_le_bytes());
        b.extend_from_slice(&(records.len() as u64).to_le_bytes());
        b.extend_from_slice(&crc.to_le_bytes());
        b.extend_from_slice(&(compression.len() as u32).to_le_bytes());
        b.extend_from_slice(compression.as_bytes());
        b.extend_from_slice(&(data.len() as u64).to_le_bytes());
        b.extend_from_slice(&data);
        b
    }

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    #[test]
    fn chunks_decompress_check_their_crc_and_split_into_records() {
        let mut records = record(0x05, &[7; 30]);
        records.extend(record(0x05, &[8; 22]));
        let crc = crc32fast::hash(&records);
        for compression in ["", "zstd"] {
            let out = decompress(&chunk(&records, compression, crc)).unwrap();
            assert_eq!(out, records);
            let split = split(&out).unwrap();
            assert_eq!(split, vec![(0x05, &[7u8; 30][..]), (0x05, &[8u8; 22][..])]);
            // No CRC (0) is accepted; a wrong one is not.
            assert!(decompress(&chunk(&records, compression, 0)).is_ok());
            let e = decompress(&chunk(&records, compression, crc ^ 1)).unwrap_err();
            assert!(e.contains("CRC"), "{e}");
        }
        let e = decompress(&chunk(&records, "lz4", 0)).unwrap_err();
        assert!(e.contains("`lz4`"), "{e}");
    }

    #[test]
    fn a_chunk_whose_records_claim_more_than_it_holds_is_refused_in_words() {
        // The fuzz finding: an uncompressed chunk whose inner record claims 0x2d bytes
        // more than the chunk holds.
        let mut records = record(0x05, &[1; 10]);
        records[1..9].copy_from_slice(&0x2d_u64.to_le_bytes());
        let out = decompress(&chunk(&records, "", 0)).unwrap();
        let e = split(&out).unwrap_err();
        assert!(e.contains("claims 45 bytes where 10 remain"), "{e}");
        assert!(split(&out[..5]).unwrap_err().contains("cut"));
        // A chunk claiming a different decompressed size than its data has.
        let mut c = chunk(&records, "zstd", 0);
        c[16..24].copy_from_slice(&5u64.to_le_bytes());
        let e = decompress(&c).unwrap_err();
        assert!(e.contains("claims 5"), "{e}");
        c[16..24].copy_from_slice(&500u64.to_le_bytes());
        assert!(decompress(&c).unwrap_err().contains("claims 500"));
        // Cut fields.
        assert!(decompress(&c[..20]).unwrap_err().contains("run past"));
    }
}
