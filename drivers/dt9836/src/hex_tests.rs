//! Hand-written HEX records; each checksum is worked out in the comment above it
//! (two's complement of the sum of the record's bytes, mod 256).

use super::*;

// 03 + 00 + 00 + 00 + 02 + 00 + 0C = 0x11 → checksum 0x100 − 0x11 = 0xEF.
// Three bytes at 0x0000: 02 00 0C (an 8051 `LJMP 0x000C`).
const AT_0000: &str = ":0300000002000CEF";
// 02 + 00 + 03 + 00 + AA + BB = 0x16A → low byte 0x6A → checksum 0x96.
// Two bytes at 0x0003, right after AT_0000.
const AT_0003: &str = ":02000300AABB96";
// 01 + 10 + 00 + 00 + FF = 0x110 → 0x10 → checksum 0xF0. One byte at 0x1000.
const AT_1000: &str = ":01100000FFF0";
// 00 + 00 + 00 + 01 = 0x01 → checksum 0xFF.
const EOF: &str = ":00000001FF";

fn file(lines: &[&str]) -> String {
    lines.join("\n")
}

fn problem(text: &str) -> (usize, HexProblem) {
    let e = parse("fw.hex", text, FX2_INTERNAL_RAM).unwrap_err();
    assert_eq!(e.file, "fw.hex");
    (e.line, e.problem)
}

#[test]
fn contiguous_records_merge_and_segments_sort_by_address() {
    let text = file(&[AT_1000, AT_0000, AT_0003, EOF]);
    let segs = parse("fw.hex", &text, FX2_INTERNAL_RAM).unwrap();
    assert_eq!(
        segs,
        vec![
            Segment {
                address: 0x0000,
                data: vec![0x02, 0x00, 0x0C, 0xAA, 0xBB],
            },
            Segment {
                address: 0x1000,
                data: vec![0xFF],
            },
        ]
    );
    assert_eq!(segs[0].end(), 5);
    assert_eq!(segs[1].to_string(), "0x1000..0x1001");
}

#[test]
fn crlf_lowercase_blank_lines_and_empty_data_records_are_accepted() {
    // 00 + 00 + 20 + 00 = 0x20 → checksum 0xE0: a data record without data.
    let text = format!(
        "{}\r\n\r\n:00002000E0\r\n{}\r\n\r\n",
        AT_0000.to_lowercase(),
        EOF
    );
    let segs = parse("fw.hex", &text, FX2_INTERNAL_RAM).unwrap();
    assert_eq!(
        segs,
        vec![Segment {
            address: 0,
            data: vec![0x02, 0x00, 0x0C],
        }]
    );
}

#[test]
fn a_line_without_start_code_is_refused() {
    let text = file(&[AT_0000, "0300000002000CEF", EOF]);
    assert_eq!(problem(&text), (2, HexProblem::NoStartCode));
}

#[test]
fn non_hex_characters_are_refused_with_their_column() {
    // `:` is column 1; "0300000002000" is 13 digits (columns 2–14), so `G` is column 15.
    let text = file(&[":0300000002000GEF", EOF]);
    assert_eq!(
        problem(&text),
        (
            1,
            HexProblem::NonHex {
                found: 'G',
                column: 15
            }
        )
    );
    // A space inside a record is no hex digit either.
    let text = file(&[AT_0000, ":03 00000002000CEF", EOF]);
    assert_eq!(
        problem(&text),
        (
            2,
            HexProblem::NonHex {
                found: ' ',
                column: 4
            }
        )
    );
}

#[test]
fn an_odd_number_of_digits_is_refused() {
    let text = file(&[":0300000002000CE", EOF]);
    assert_eq!(problem(&text), (1, HexProblem::OddLength { digits: 15 }));
}

#[test]
fn a_record_shorter_than_five_bytes_is_refused() {
    let text = file(&[AT_0000, ":00000001", EOF]);
    assert_eq!(problem(&text), (2, HexProblem::TooShort { bytes: 4 }));
    let text = file(&[":", EOF]);
    assert_eq!(problem(&text), (1, HexProblem::TooShort { bytes: 0 }));
}

#[test]
fn a_byte_count_that_does_not_match_the_data_is_refused() {
    // Count 04, but only three data bytes (02 00 0C) before the checksum.
    let text = file(&[":0400000002000CEE", EOF]);
    assert_eq!(
        problem(&text),
        (
            1,
            HexProblem::ByteCount {
                declared: 4,
                actual: 3
            }
        )
    );
}

#[test]
fn a_wrong_checksum_is_refused() {
    // AT_0000 with its checksum EF changed to EE.
    let text = file(&[AT_0000, AT_0003, ":0300000002000CEE", EOF]);
    assert_eq!(
        problem(&text),
        (
            3,
            HexProblem::Checksum {
                expected: 0xEF,
                found: 0xEE
            }
        )
    );
}

#[test]
fn extended_address_records_are_refused() {
    // Type 04, extended linear address 0000: 02 + 00 + 00 + 04 + 00 + 00 = 0x06 → 0xFA.
    let text = file(&[":020000040000FA", AT_0000, EOF]);
    assert_eq!(problem(&text), (1, HexProblem::UnsupportedRecordType(0x04)));
    // Type 02, extended segment address 0000: 02 + 00 + 00 + 02 + 00 + 00 = 0x04 → 0xFC.
    let text = file(&[AT_0000, ":020000020000FC", EOF]);
    assert_eq!(problem(&text), (2, HexProblem::UnsupportedRecordType(0x02)));
}

#[test]
fn an_end_of_file_record_with_data_is_refused() {
    // 01 + 00 + 00 + 01 + AA = 0xAC → checksum 0x54.
    let text = file(&[AT_0000, ":01000001AA54"]);
    assert_eq!(problem(&text), (2, HexProblem::EofWithData(1)));
}

#[test]
fn bytes_outside_the_allowed_range_are_refused() {
    // 01 + 40 + 00 + 00 + FF = 0x140 → 0x40 → checksum 0xC0: one byte at 0x4000, the
    // first address past the 16 KiB internal RAM.
    let text = file(&[AT_0000, ":01400000FFC0", EOF]);
    assert_eq!(
        problem(&text),
        (
            2,
            HexProblem::OutOfRange {
                start: 0x4000,
                end: 0x4001,
                allowed_start: 0,
                allowed_end: 0x4000
            }
        )
    );
    // The same file is fine when external RAM is allowed.
    let segs = parse("fw.hex", &text, FX2_ADDRESS_SPACE).unwrap();
    assert_eq!(segs[1].address, 0x4000);
    // 02 + FF + FF + 00 + AA + BB = 0x365 → 0x65 → checksum 0x9B: two bytes at 0xFFFF,
    // running past the 16-bit space even when the caller allows more.
    let text = file(&[":02FFFF00AABB9B", EOF]);
    let e = parse("fw.hex", &text, 0..0x2_0000).unwrap_err();
    assert_eq!(
        (e.line, e.problem),
        (
            1,
            HexProblem::OutOfRange {
                start: 0xFFFF,
                end: 0x1_0001,
                allowed_start: 0,
                allowed_end: 0x2_0000
            }
        )
    );
}

#[test]
fn bytes_written_twice_are_refused() {
    // 01 + 00 + 02 + 00 + AA = 0xAD → checksum 0x53: one byte at 0x0002, inside AT_0000.
    let text = file(&[AT_0000, AT_1000, ":01000200AA53", EOF]);
    assert_eq!(
        problem(&text),
        (
            3,
            HexProblem::Overlap {
                address: 2,
                earlier_line: 1
            }
        )
    );
    // Same start address, later record first in sort order: still the later line.
    let text = file(&[AT_0000, AT_0000, EOF]);
    assert_eq!(
        problem(&text),
        (
            2,
            HexProblem::Overlap {
                address: 0,
                earlier_line: 1
            }
        )
    );
}

#[test]
fn a_record_after_end_of_file_is_refused() {
    let text = file(&[AT_0000, EOF, "", AT_1000]);
    assert_eq!(problem(&text), (4, HexProblem::RecordAfterEof));
}

#[test]
fn a_missing_end_of_file_record_is_refused() {
    let text = file(&[AT_0000, AT_0003]);
    assert_eq!(problem(&text), (2, HexProblem::MissingEof));
    assert_eq!(problem(""), (1, HexProblem::MissingEof));
}

#[test]
fn errors_name_the_file_and_line() {
    let text = file(&[AT_0000, ":0300000002000CEE", EOF]);
    let e = parse("/opt/dt/dt9836.fw", &text, FX2_INTERNAL_RAM).unwrap_err();
    assert_eq!(
        e.to_string(),
        "/opt/dt/dt9836.fw:2: checksum is 0xEE, the record's bytes need 0xEF"
    );
}
