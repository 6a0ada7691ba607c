//! `recover` on recordings cut short: at many byte offsets, with a chunk whose length is
//! garbage, and with a chunk whose data is corrupt. Every output must be a complete MCAP
//! file the `mcap` crate reads back in full.

#![allow(clippy::unwrap_used)]

use prost::Message;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;
use vinescan_protocol::proto::v1;
use vinescan_protocol::schema::descriptor_set_for;
use vinescan_protocol::topics::{ACOUSTIC, SCAN_STATUS};
use vinescan_recording::{recover, RecoverError, Recovery};

const POINTS: u32 = 12;
const RECORDINGS: u32 = 3;

/// A recording laid out as the recorder writes it: metadata and an attachment first,
/// then per point its recordings and the status that marks it complete, the chunk closed
/// after each point (the recorder's checkpoint) and when it is larger than 16 kB.
/// Each acoustic payload starts with its point's number (from 1).
fn recording() -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(16 * 1024))
        .profile("")
        .library("vinescan test")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "vinescan".into(),
        metadata: BTreeMap::from([("scan_id".to_string(), "s".to_string())]),
    })
    .unwrap();
    w.attach(&mcap::Attachment {
        log_time: 1,
        create_time: 1,
        name: "config.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Borrowed(b"[rig]"),
    })
    .unwrap();
    let channel = |w: &mut mcap::Writer<_>, s: &vinescan_protocol::topics::Stream| {
        let schema = w
            .add_schema(s.schema, "protobuf", &descriptor_set_for(s.schema).unwrap())
            .unwrap();
        w.add_channel(schema, &s.mcap_topic(), "protobuf", &BTreeMap::new())
            .unwrap()
    };
    let acoustic = channel(&mut w, &ACOUSTIC);
    let status = channel(&mut w, &SCAN_STATUS);
    let mut seq = 0;
    let mut t = 1000u64;
    let mut x: u32 = 7;
    for point in 1..=POINTS {
        for _ in 0..RECORDINGS {
            let mut data = point.to_le_bytes().to_vec();
            // Incompressible, so that chunks fill up.
            data.extend((0..6000).map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                (x >> 24) as u8
            }));
            seq += 1;
            t += 1;
            let header = mcap::records::MessageHeader {
                channel_id: acoustic,
                sequence: seq,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &data).unwrap();
        }
        let s = v1::ScanStatus {
            points_done: point,
            context: Some(v1::ScanContext {
                phase: "static".into(),
                point_index: point - 1,
                ..Default::default()
            }),
            ..Default::default()
        };
        seq += 1;
        t += 1;
        let header = mcap::records::MessageHeader {
            channel_id: status,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, &s.encode_to_vec())
            .unwrap();
        w.flush().unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// `(opcode, offset)` of every record of the data section.
fn records(bytes: &[u8]) -> Vec<(u8, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((op, at));
        if op == mcap::records::op::DATA_END {
            break;
        }
        at += 9 + len;
    }
    out
}

fn recover_bytes(
    dir: &Path,
    name: &str,
    bytes: &[u8],
) -> Result<(Recovery, Vec<u8>), RecoverError> {
    let input = dir.join(format!("{name}.mcap.part"));
    std::fs::write(&input, bytes).unwrap();
    let output = dir.join(format!("{name}.mcap"));
    let r = recover(&input, &output)?;
    assert_eq!(r.output, output);
    let out = std::fs::read(&output).unwrap();
    assert_eq!(out.len() as u64, r.output_bytes);
    Ok((r, out))
}

/// Reads the output back with the `mcap` crate: summary, statistics and every message.
/// Returns the point number of every acoustic message.
fn check_output(r: &Recovery, out: &[u8]) -> Vec<u32> {
    let summary = mcap::Summary::read(out).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, r.messages);
    assert_eq!(summary.chunk_indexes.len() as u64, r.chunks_kept);
    let mut points = Vec::new();
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    for m in mcap::MessageStream::new(out).unwrap() {
        let m = m.unwrap();
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == ACOUSTIC.mcap_topic() {
            points.push(u32::from_le_bytes(m.data[..4].try_into().unwrap()));
        }
    }
    assert_eq!(per_topic, r.topics);
    // Every message is also found through the chunk indexes.
    let mut indexed = 0;
    for c in &summary.chunk_indexes {
        indexed += summary.stream_chunk(out, c).unwrap().count();
    }
    assert_eq!(indexed as u64, r.messages);
    points
}

/// The recovered points claimed complete really are: each has all its recordings.
fn check_points(r: &Recovery, points: &[u32]) {
    let done = r.last_complete_point.as_ref().map_or(0, |p| p.points_done);
    for p in 1..=done {
        let n = points.iter().filter(|&&q| q == p).count() as u32;
        assert_eq!(
            n, RECORDINGS,
            "point {p} claimed complete with {n} recordings"
        );
    }
    if let Some(p) = &r.last_complete_point {
        assert_eq!(p.point_index + 1, p.points_done);
    }
    let after = points.iter().filter(|&&q| q > done).count() as u64;
    assert_eq!(after, r.recordings_after_last_point);
}

#[test]
fn a_recording_cut_anywhere_recovers_every_complete_chunk() {
    let full = recording();
    let dir = tempfile::tempdir().unwrap();
    let recs = records(&full);
    let chunks = chunk_offsets(&recs);
    let data_end = recs.last().unwrap().1;
    // The last chunk with recordings (a point's status may end up alone in a small one).
    let chunk_len = |at: usize| u64::from_le_bytes(full[at + 1..at + 9].try_into().unwrap());
    let big = chunks.iter().rposition(|&at| chunk_len(at) > 1000).unwrap();
    let last_chunk = chunks[big];
    let mut cuts: Vec<usize> = (1..50).map(|i| full.len() * i / 50).collect();
    // Inside the header record, and around and inside the last chunk.
    cuts.extend([8, 9, 12, 17, 20, 25]);
    cuts.extend([last_chunk, last_chunk + 1, last_chunk + 9, last_chunk + 40]);
    cuts.extend([data_end - 200, data_end - 1, data_end, full.len()]);
    cuts.sort_unstable();
    cuts.dedup();
    let mut last = (0, 0);
    for (i, &cut) in cuts.iter().enumerate() {
        let (r, out) = recover_bytes(dir.path(), &format!("cut{i}"), &full[..cut])
            .unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let points = check_output(&r, &out);
        check_points(&r, &points);
        assert_eq!(r.input_bytes, cut as u64);
        assert_eq!(r.chunks_dropped, 0);
        let done = r.last_complete_point.as_ref().map_or(0, |p| p.points_done);
        assert!(
            (r.messages, done) >= last && r.messages >= last.0 && done >= last.1,
            "cut at {cut}: {} messages, {done} points after {last:?}",
            r.messages
        );
        last = (r.messages, done);
        if cut >= data_end {
            assert_eq!(r.messages, u64::from(POINTS * (RECORDINGS + 1)));
            assert_eq!(done, POINTS);
        }
        if cut > 8 + 40 {
            // Past the metadata and the attachment (written first, unchunked).
            assert_eq!(r.metadata, ["vinescan"]);
            assert_eq!(r.attachments, ["config.toml"]);
        }
    }
    assert_eq!(last, (u64::from(POINTS * (RECORDINGS + 1)), POINTS));
    // A cut inside the last chunk keeps everything before it and drops its bytes.
    let (r, _) = recover_bytes(dir.path(), "inside", &full[..last_chunk + 100]).unwrap();
    assert_eq!(r.tail_bytes_dropped, 100);
    assert_eq!(r.chunks_kept as usize, big);
    assert!(
        r.tail_reason.as_deref().unwrap().contains("remain"),
        "{r:?}"
    );
}

/// Where the chunk records of `recs` start.
fn chunk_offsets(recs: &[(u8, usize)]) -> Vec<usize> {
    recs.iter()
        .filter(|(op, _)| *op == mcap::records::op::CHUNK)
        .map(|&(_, at)| at)
        .collect()
}

#[test]
fn a_chunk_length_of_all_ones_ends_the_recovery_there() {
    let full = recording();
    let recs = records(&full);
    let chunks = chunk_offsets(&recs);
    let dir = tempfile::tempdir().unwrap();
    let victim = chunks[chunks.len() / 2];
    let mut bytes = full[..recs.last().unwrap().1].to_vec();
    bytes[victim + 1..victim + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    let (r, out) = recover_bytes(dir.path(), "huge", &bytes).unwrap();
    let points = check_output(&r, &out);
    check_points(&r, &points);
    assert_eq!(r.chunks_kept as usize, chunks.len() / 2);
    assert_eq!(r.tail_bytes_dropped, (bytes.len() - victim) as u64);
    assert!(
        r.tail_reason
            .as_deref()
            .unwrap()
            .contains("18446744073709551615"),
        "{r:?}"
    );
}

#[test]
fn a_metadata_string_longer_than_its_record_ends_the_recovery_there_in_words() {
    let full = recording();
    let recs = records(&full);
    let dir = tempfile::tempdir().unwrap();
    let (_, at) = *recs
        .iter()
        .find(|(op, _)| *op == mcap::records::op::METADATA)
        .unwrap();
    let mut bytes = full[..recs.last().unwrap().1].to_vec();
    // The name's length claims 4.1 GB (the fuzz finding: the mcap crate reserved it).
    bytes[at + 9..at + 13].copy_from_slice(&0xF400_0000u32.to_le_bytes());
    let (r, out) = recover_bytes(dir.path(), "metadata", &bytes).unwrap();
    check_output(&r, &out);
    assert_eq!(r.messages, 0);
    assert!(r.metadata.is_empty());
    assert_eq!(r.tail_bytes_dropped, (bytes.len() - at) as u64);
    let why = r.tail_reason.as_deref().unwrap();
    assert!(
        why.contains(&format!("byte {at}")) && why.contains("runs past"),
        "{why}"
    );
}

#[test]
fn a_corrupt_chunk_is_dropped_and_counted_and_the_next_ones_kept() {
    let full = recording();
    let recs = records(&full);
    let chunks = chunk_offsets(&recs);
    let dir = tempfile::tempdir().unwrap();
    let (whole, _) = recover_bytes(dir.path(), "whole", &full).unwrap();
    let victim = chunks[chunks.len() / 2];
    let mut bytes = full.clone();
    // A byte in the compressed data, near the chunk's end.
    let next = recs.iter().find(|&&(_, at)| at > victim).unwrap().1;
    bytes[next - 20] ^= 0x55;
    let (r, out) = recover_bytes(dir.path(), "corrupt", &bytes).unwrap();
    check_output(&r, &out);
    assert_eq!(r.chunks_dropped, 1);
    assert_eq!(r.chunks_kept, whole.chunks_kept - 1);
    assert!(r.messages < whole.messages);
    assert!(r.messages > 0);
    assert!(r.closed);
}

#[test]
fn not_an_mcap_file_and_an_existing_output_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("empty", &b""[..]),
        ("short", &mcap::MAGIC[..5]),
        ("text", b"hello world, no mcap"),
    ] {
        let e = recover_bytes(dir.path(), name, bytes).unwrap_err();
        assert!(matches!(e, RecoverError::NotMcap { .. }), "{e}");
        assert!(e.to_string().contains(name), "{e}");
        assert!(!dir.path().join(format!("{name}.mcap")).exists());
    }
    let input = dir.path().join("x.mcap.part");
    std::fs::write(&input, recording()).unwrap();
    let output = dir.path().join("x.mcap");
    std::fs::write(&output, b"old").unwrap();
    let e = recover(&input, &output).unwrap_err();
    assert!(e.to_string().contains("already exists"), "{e}");
    assert_eq!(std::fs::read(&output).unwrap(), b"old");
    assert_eq!(
        vinescan_recording::recover::default_output(&input),
        dir.path().join("x.recovered.mcap")
    );
    assert_eq!(
        vinescan_recording::recover::default_output(&dir.path().join("y.mcap.part")),
        dir.path().join("y.mcap")
    );
}
