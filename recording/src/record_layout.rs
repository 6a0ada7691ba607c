//! Checks an MCAP record body's length-prefixed fields against the body before the
//! `mcap` crate parses it.
//!
//! The `mcap` crate (0.26) reserves a string's or a byte array's claimed length before
//! it reads the bytes, so one corrupt length prefix in a crash's `.part` asks the
//! allocator for up to 4 GB (found by fuzzing `recover`). [`fits`] walks the record's
//! layout as the MCAP specification defines it (<https://mcap.dev/spec>) and says
//! whether every fixed field and every length-prefixed string, byte array, map and
//! array lies within the body. Bytes after the last field are allowed: the
//! specification lets later versions append fields. Unknown opcodes fit (the crate
//! keeps their body as it is).

use mcap::records::op;

/// The largest decompressed chunk a chunk record may claim (vinescan writes chunks of a
/// few MB; its chunk reader refuses more).
pub const MAX_UNCOMPRESSED_CHUNK: u64 = 1 << 30;

/// Whether the fields of a record with opcode `opcode` all lie within `body`, and a
/// chunk claims at most [`MAX_UNCOMPRESSED_CHUNK`] bytes once decompressed.
pub fn fits(opcode: u8, body: &[u8]) -> bool {
    let mut c = Fields { body, at: 0 };
    match opcode {
        op::HEADER => c.string() && c.string(),
        op::FOOTER => c.fixed(8 + 8 + 4),
        op::SCHEMA => c.fixed(2) && c.string() && c.string() && c.bytes32(),
        op::CHANNEL => c.fixed(2 + 2) && c.string() && c.string() && c.string_map(),
        op::MESSAGE => c.fixed(2 + 4 + 8 + 8),
        op::CHUNK => {
            c.fixed(8 + 8)
                && c.u64().is_some_and(|size| size <= MAX_UNCOMPRESSED_CHUNK)
                && c.fixed(4)
                && c.string()
                && c.bytes64()
        }
        op::MESSAGE_INDEX => c.fixed(2) && c.array(8 + 8),
        op::CHUNK_INDEX => {
            c.fixed(8 * 4) && c.array(2 + 8) && c.fixed(8) && c.string() && c.fixed(8 + 8)
        }
        op::ATTACHMENT => c.fixed(8 + 8) && c.string() && c.string() && c.bytes64() && c.fixed(4),
        op::ATTACHMENT_INDEX => c.fixed(8 * 5) && c.string() && c.string(),
        op::STATISTICS => c.fixed(8 + 2 + 4 * 4 + 8 + 8) && c.array(2 + 8),
        op::METADATA => c.string() && c.string_map(),
        op::METADATA_INDEX => c.fixed(8 + 8) && c.string(),
        op::SUMMARY_OFFSET => c.fixed(1 + 8 + 8),
        op::DATA_END => c.fixed(4),
        _ => true,
    }
}

/// A cursor over a record body; each step says whether its field lies within it.
struct Fields<'a> {
    body: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    /// Skips `n` bytes.
    fn fixed(&mut self, n: u64) -> bool {
        let left = (self.body.len() - self.at) as u64;
        if n > left {
            return false;
        }
        self.at += n as usize;
        true
    }

    /// Reads a little-endian integer of `N` bytes.
    fn le<const N: usize>(&mut self) -> Option<[u8; N]> {
        let bytes = self.body.get(self.at..self.at + N)?;
        self.at += N;
        bytes.try_into().ok()
    }

    fn u64(&mut self) -> Option<u64> {
        self.le::<8>().map(u64::from_le_bytes)
    }

    fn u32(&mut self) -> Option<u64> {
        self.le::<4>().map(|b| u64::from(u32::from_le_bytes(b)))
    }

    /// A string or byte array with a u32 length.
    fn string(&mut self) -> bool {
        self.u32().is_some_and(|n| self.fixed(n))
    }

    /// Bytes with a u32 length (a schema's data).
    fn bytes32(&mut self) -> bool {
        self.string()
    }

    /// Bytes with a u64 length (a chunk's records, an attachment's data).
    fn bytes64(&mut self) -> bool {
        self.u64().is_some_and(|n| self.fixed(n))
    }

    /// An array of fixed-size `elem` entries with a u32 byte length.
    fn array(&mut self, elem: u64) -> bool {
        self.u32().is_some_and(|n| n % elem == 0 && self.fixed(n))
    }

    /// A map of strings to strings with a u32 byte length: every key and value inside it.
    fn string_map(&mut self) -> bool {
        let Some(n) = self.u32() else {
            return false;
        };
        let start = self.at;
        if !self.fixed(n) {
            return false;
        }
        let mut inner = Fields {
            body: &self.body[start..self.at],
            at: 0,
        };
        while inner.at < inner.body.len() {
            if !(inner.string() && inner.string()) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;
    use std::collections::BTreeMap;

    /// Every record of a file the `mcap` writer made, with its opcode.
    fn records_of(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
        let mut at = mcap::MAGIC.len();
        let mut out = Vec::new();
        while at + 9 <= bytes.len() - mcap::MAGIC.len() {
            let opcode = bytes[at];
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            out.push((opcode, bytes[at + 9..at + 9 + len].to_vec()));
            at += 9 + len;
        }
        out
    }

    /// A small file with a record of every kind the writer makes.
    fn sample_file() -> Vec<u8> {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .profile("vinescan")
            .create(&mut buf)
            .unwrap();
        let schema = w
            .add_schema("vinescan.v1.Thing", "protobuf", b"descriptor bytes")
            .unwrap();
        let channel = w
            .add_channel(
                schema,
                "/thing",
                "protobuf",
                &BTreeMap::from([("k".to_string(), "v".to_string())]),
            )
            .unwrap();
        for i in 0..3u64 {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: i as u32,
                    log_time: i,
                    publish_time: i,
                },
                b"payload",
            )
            .unwrap();
        }
        w.write_metadata(&mcap::records::Metadata {
            name: "scan".into(),
            metadata: BTreeMap::from([("id".to_string(), "s1".to_string())]),
        })
        .unwrap();
        w.attach(&mcap::Attachment {
            log_time: 1,
            create_time: 2,
            name: "config.toml".into(),
            media_type: "text/plain".into(),
            data: Cow::Borrowed(b"[rig]"),
        })
        .unwrap();
        w.finish().unwrap();
        drop(w);
        buf.into_inner()
    }

    #[test]
    fn every_record_the_writer_makes_fits_and_every_cut_of_its_fields_does_not() {
        let records = records_of(&sample_file());
        let opcodes: Vec<u8> = records.iter().map(|(o, _)| *o).collect();
        for expected in [
            op::HEADER,
            op::SCHEMA,
            op::CHANNEL,
            op::CHUNK,
            op::MESSAGE_INDEX,
            op::CHUNK_INDEX,
            op::ATTACHMENT,
            op::ATTACHMENT_INDEX,
            op::STATISTICS,
            op::METADATA,
            op::METADATA_INDEX,
            op::SUMMARY_OFFSET,
            op::DATA_END,
            op::FOOTER,
        ] {
            assert!(opcodes.contains(&expected), "no record {expected:#04x}");
        }
        for (opcode, body) in &records {
            assert!(fits(*opcode, body), "{opcode:#04x} does not fit");
            // Every record's last field ends at the body's end, so a shorter body
            // cuts a field.
            for cut in 0..body.len() {
                assert!(
                    !fits(*opcode, &body[..cut]),
                    "{opcode:#04x} cut to {cut} of {} bytes still fits",
                    body.len()
                );
            }
        }
    }

    #[test]
    fn a_length_prefix_beyond_the_body_does_not_fit() {
        let records = records_of(&sample_file());
        let (_, metadata) = records
            .iter()
            .find(|(o, _)| *o == op::METADATA)
            .expect("a metadata record");
        assert!(fits(op::METADATA, metadata));
        // The name's length claims 4.1 GB (the fuzz finding).
        let mut bad = metadata.clone();
        bad[0..4].copy_from_slice(&0xF400_0000u32.to_le_bytes());
        assert!(!fits(op::METADATA, &bad));
        // A map key inside the map overruns the map (but not the body).
        let mut bad = metadata.clone();
        bad.extend_from_slice(&[0; 16]);
        let name_len = u32::from_le_bytes(bad[0..4].try_into().unwrap()) as usize;
        let key_at = 4 + name_len + 4;
        bad[key_at..key_at + 4].copy_from_slice(&40u32.to_le_bytes());
        assert!(!fits(op::METADATA, &bad));
        // Trailing bytes after the last field are allowed.
        let mut longer = metadata.clone();
        longer.extend_from_slice(b"later field");
        assert!(fits(op::METADATA, &longer));
        assert!(fits(0x80, b"anything"));
    }

    #[test]
    fn a_chunk_claiming_more_than_a_gigabyte_decompressed_does_not_fit() {
        let records = records_of(&sample_file());
        let (_, chunk) = records
            .iter()
            .find(|(o, _)| *o == op::CHUNK)
            .expect("a chunk");
        let mut bad = chunk.clone();
        bad[16..24].copy_from_slice(&(MAX_UNCOMPRESSED_CHUNK + 1).to_le_bytes());
        assert!(!fits(op::CHUNK, &bad));
        bad[16..24].copy_from_slice(&MAX_UNCOMPRESSED_CHUNK.to_le_bytes());
        assert!(fits(op::CHUNK, &bad));
    }
}
