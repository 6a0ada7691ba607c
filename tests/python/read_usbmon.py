#!/usr/bin/env python3
"""Independent reader of usbmon pcap traces (LINKTYPE_USB_LINUX_MMAPPED, 220).

Written from the documented format (libpcap's LINKTYPE_USB_LINUX_MMAPPED, the
kernel's usbmon "binary interface" struct usbmon_packet), not from the Rust writer,
so that a layout mistake on either side shows. Standard library only.

Usage: read_usbmon.py FILE

Checks the pcap global header (magic, version 2.4, link type 220) and, for every
record, the consistency of the 64-byte header: event type, transfer type, lengths
(record lengths against the captured data length, captured against the URB length),
timestamps equal to the pcap record's, the setup flag and packet, the data flag, the
direction flag, and that each completion matches a pending submit with the same id,
endpoint, device, bus and transfer type.

Prints one JSON object on stdout:
  ok, link_type, records, submits, completes, errors (list of strings, at most 50),
  unmatched_submits, endpoints {"0x01": {direction, transfers, failed, bytes,
  statuses}}, command_codes (first byte of each OUT submit on endpoint 0x01, in
  order), command_code_counts, control_requests (one per control submit:
  bmRequestType, bRequest, wValue, wIndex, wLength, status of its completion).

Exit status: 0 when consistent, 1 when a record is inconsistent, 2 when the file
cannot be read as a usbmon pcap at all.
"""

import json
import struct
import sys

LINKTYPE_USB_LINUX_MMAPPED = 220
HEADER = struct.Struct("<QBBBBHBBqiiII8siiII")
assert HEADER.size == 64
EINPROGRESS = -115
URB_DIR_IN = 0x200
TRANSFER_TYPES = {0: "isochronous", 1: "interrupt", 2: "control", 3: "bulk"}
MAX_ERRORS = 50


def fail(message):
    print(json.dumps({"ok": False, "fatal": message}))
    sys.exit(2)


def read_global_header(data):
    if len(data) < 24:
        fail("shorter than the 24-byte pcap global header")
    magic = data[:4]
    if magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1"):
        endian = "<"
    elif magic in (b"\xa1\xb2\xc3\xd4", b"\xa1\xb2\x3c\x4d"):
        endian = ">"
    else:
        fail("not a pcap file (magic %s)" % magic.hex())
    nanos = magic in (b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d")
    major, minor, _zone, _sigfigs, snaplen, linktype = struct.unpack(
        endian + "HHiIII", data[4:24]
    )
    if (major, minor) != (2, 4):
        fail("pcap version %d.%d, expected 2.4" % (major, minor))
    if linktype != LINKTYPE_USB_LINUX_MMAPPED:
        fail("link type %d, expected %d (LINKTYPE_USB_LINUX_MMAPPED)"
             % (linktype, LINKTYPE_USB_LINUX_MMAPPED))
    return endian, nanos, snaplen, linktype


def main(path):
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        fail("cannot read %s: %s" % (path, e.strerror))
    endian, nanos, snaplen, linktype = read_global_header(data)
    header = struct.Struct(endian + HEADER.format[1:])

    errors = []
    pending = {}
    endpoints = {}
    command_codes = []
    control_requests = []
    control_by_id = {}
    counts = {"records": 0, "submits": 0, "completes": 0}

    def problem(n, text):
        if len(errors) < MAX_ERRORS:
            errors.append("record %d: %s" % (n, text))

    offset = 24
    n = 0
    while offset < len(data):
        n += 1
        if offset + 16 > len(data):
            problem(n, "truncated pcap record header")
            break
        ts_sec, ts_frac, incl, orig = struct.unpack(endian + "IIII", data[offset:offset + 16])
        offset += 16
        if offset + incl > len(data):
            problem(n, "record of %d bytes runs past the end of the file" % incl)
            break
        record = data[offset:offset + incl]
        offset += incl
        counts["records"] += 1
        if incl > snaplen:
            problem(n, "included length %d above the snapshot length %d" % (incl, snaplen))
        if orig < incl:
            problem(n, "original length %d below the included length %d" % (orig, incl))
        if incl < header.size:
            problem(n, "record of %d bytes has no full 64-byte usbmon header" % incl)
            continue
        (urb_id, ev, xfer, ep, dev, bus, flag_setup, flag_data, sec, usec, status,
         urb_len, data_len, setup, interval, start_frame, xfer_flags,
         ndesc) = header.unpack(record[:64])
        payload = record[64:]
        ev = chr(ev)
        is_in = bool(ep & 0x80)

        if ev not in "SCE":
            problem(n, "event type %r is not S, C or E" % ev)
            continue
        if xfer not in TRANSFER_TYPES:
            problem(n, "transfer type %d is unknown" % xfer)
        if data_len != len(payload):
            problem(n, "captured length field %d, %d bytes follow" % (data_len, len(payload)))
        if orig - 64 < data_len:
            problem(n, "original length %d cannot hold %d data bytes" % (orig, data_len))
        frac = ts_frac // 1000 if nanos else ts_frac
        if (sec, usec) != (ts_sec, frac):
            problem(n, "usbmon timestamp %d.%06d differs from the pcap one %d.%06d"
                    % (sec, usec, ts_sec, frac))
        if not 0 <= usec < 1_000_000:
            problem(n, "microseconds %d out of range" % usec)
        if xfer != 0 and ndesc != 0:
            problem(n, "%d isochronous descriptors on a %s transfer"
                    % (ndesc, TRANSFER_TYPES.get(xfer, "?")))
        if xfer in (2, 3) and (interval, start_frame) != (0, 0):
            problem(n, "interval/start frame %d/%d on a control or bulk transfer"
                    % (interval, start_frame))
        if xfer == 3 and bool(xfer_flags & URB_DIR_IN) != is_in:
            problem(n, "URB_DIR_IN flag disagrees with endpoint 0x%02x" % ep)
        if flag_data == 0 and data_len == 0:
            problem(n, "data flag says present, no data captured")
        if flag_data != 0 and data_len != 0:
            problem(n, "data flag %r says absent, %d bytes captured" % (chr(flag_data), data_len))

        if ev == "S":
            counts["submits"] += 1
            if status != EINPROGRESS:
                problem(n, "submit status %d, expected -EINPROGRESS (-115)" % status)
            if urb_id in pending:
                problem(n, "URB id %#x submitted twice without completion" % urb_id)
            if is_in and data_len:
                problem(n, "IN submit carries %d data bytes" % data_len)
            if data_len > urb_len:
                problem(n, "%d bytes captured, URB length %d" % (data_len, urb_len))
            if xfer == 2:
                if flag_setup != 0:
                    problem(n, "control submit without a setup packet (flag %r)" % chr(flag_setup))
                else:
                    rtype, req, value, index, length = struct.unpack("<BBHHH", setup)
                    if length != urb_len:
                        problem(n, "setup wLength %d, URB length %d" % (length, urb_len))
                    if bool(rtype & 0x80) != is_in:
                        problem(n, "setup direction disagrees with endpoint 0x%02x" % ep)
                    entry = {"bmRequestType": rtype, "bRequest": req, "wValue": value,
                             "wIndex": index, "wLength": length, "status": None}
                    control_requests.append(entry)
                    control_by_id[urb_id] = entry
            elif flag_setup == 0:
                problem(n, "setup packet on a non-control submit")
            if ep == 0x01 and xfer == 3 and payload:
                command_codes.append(payload[0])
            pending[urb_id] = (ep, dev, bus, xfer, urb_len)
        elif ev == "C":
            counts["completes"] += 1
            if flag_setup == 0:
                problem(n, "setup packet on a completion")
            if not is_in and data_len:
                problem(n, "OUT completion carries %d data bytes" % data_len)
            sub = pending.pop(urb_id, None)
            if sub is None:
                problem(n, "completion of URB id %#x that was never submitted" % urb_id)
                continue
            if sub[:4] != (ep, dev, bus, xfer):
                problem(n, "completion of %#x on ep 0x%02x dev %d bus %d type %d, submitted on "
                        "ep 0x%02x dev %d bus %d type %d" % ((urb_id, ep, dev, bus, xfer) + sub[:4]))
            if urb_len > sub[4]:
                problem(n, "completion moved %d bytes, %d were submitted" % (urb_len, sub[4]))
            if data_len > urb_len:
                problem(n, "%d bytes captured, %d transferred" % (data_len, urb_len))
            key = "0x%02x" % ep
            stats = endpoints.setdefault(key, {
                "direction": "in" if is_in else "out",
                "type": TRANSFER_TYPES.get(xfer, "?"),
                "transfers": 0, "failed": 0, "bytes": 0, "statuses": {}})
            stats["transfers"] += 1
            stats["bytes"] += urb_len
            if status != 0:
                stats["failed"] += 1
            stats["statuses"][str(status)] = stats["statuses"].get(str(status), 0) + 1
            if urb_id in control_by_id:
                control_by_id.pop(urb_id)["status"] = status
        else:
            counts["completes"] += 1  # 'E' (error on submit) ends the URB as well
            pending.pop(urb_id, None)

    for urb_id in pending:
        problem(n, "URB id %#x submitted but never completed" % urb_id)

    code_counts = {}
    for c in command_codes:
        code_counts[str(c)] = code_counts.get(str(c), 0) + 1
    out = {
        "ok": not errors,
        "link_type": linktype,
        "byte_order": "little" if endian == "<" else "big",
        **counts,
        "errors": errors,
        "unmatched_submits": len(pending),
        "endpoints": endpoints,
        "command_codes": command_codes,
        "command_code_counts": code_counts,
        "control_requests": control_requests,
    }
    print(json.dumps(out, indent=1, sort_keys=True))
    return 0 if not errors else 1


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
