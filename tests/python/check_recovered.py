#!/usr/bin/env python3
"""Independent check of a file made by `vinescan recover`.

Reads it with the Python `mcap` package (summary, chunk indexes, every message decoded
with `mcap-protobuf-support` against the schemas embedded in the file) and reports, from
the messages alone, which points are complete: a point is complete when the file holds
all its acoustic recordings (`--recordings`) and depth frames (`--depth-frames`). Also
reads the end marks the engine writes (`/scan/status` with a new `points_done` and the
point in its context). Prints one JSON object; exit 0 when the file reads back in full
and every point marked complete is complete, 1 otherwise (the failures are listed).

usage: check_recovered.py FILE --recordings R [--depth-frames F]
"""

import argparse
import json
import sys
from collections import Counter, defaultdict

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--recordings", type=int, required=True, help="recordings per point")
    ap.add_argument("--depth-frames", type=int, default=1, help="depth frames per point")
    a = ap.parse_args()

    failures = []
    topics = Counter()
    recordings = defaultdict(set)  # (phase_index, point_index) -> {recording_index}
    depth = Counter()  # (phase_index, point_index) -> depth captures
    marks = []  # (points_done, phase_index, point_index), in file order
    undecodable = 0
    with open(a.file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            failures.append("no summary section")
        elif summary.statistics is None:
            failures.append("no statistics record")
        try:
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                topics[channel.topic] += 1
                if decoded is None:
                    undecodable += 1
                    continue
                if channel.topic == "/acoustic":
                    c = decoded.context
                    recordings[(c.phase_index, c.point_index)].add(decoded.recording_index)
                elif channel.topic == "/depth/capture":
                    c = decoded.context
                    depth[(c.phase_index, c.point_index)] += 1
                elif channel.topic == "/scan/status":
                    done = decoded.points_done
                    if not marks or done > marks[-1][0]:
                        c = decoded.context
                        marks.append((done, c.phase_index, c.point_index))
        except Exception as e:  # a read error is a finding, not a crash
            failures.append(f"reading messages failed: {type(e).__name__}: {e}")
        if summary is not None and summary.statistics is not None:
            total = sum(topics.values())
            if summary.statistics.message_count != total:
                failures.append(f"statistics count {summary.statistics.message_count} messages, the file holds {total}")
            # Every chunk index points at a chunk that decodes.
            indexed = 0
            for idx in summary.chunk_indexes:
                if not idx.message_index_offsets:
                    failures.append(f"chunk at {idx.chunk_start_offset} has no message index")
            for _ in reader.iter_messages(log_time_order=True):
                indexed += 1
            if indexed != total:
                failures.append(f"{indexed} messages through the indexes, {total} in the file")
    if undecodable:
        failures.append(f"{undecodable} messages do not decode against their schema")

    def complete(key):
        return recordings.get(key, set()) == set(range(a.recordings)) and depth.get(key, 0) >= a.depth_frames

    points_complete = [list(k) for k in recordings if complete(k)]
    for done, phase, point in marks:
        if not complete((phase, point)):
            failures.append(
                f"point {point} of phase {phase} is marked complete ({done} points done) but has "
                f"{len(recordings.get((phase, point), ()))} recordings and {depth.get((phase, point), 0)} depth frames"
            )
    print(
        json.dumps(
            {
                "ok": not failures,
                "failures": failures,
                "topics": dict(topics),
                "points_done": marks[-1][0] if marks else 0,
                "last_marked": list(marks[-1][1:]) if marks else None,
                "points_complete": len(points_complete),
                "points_with_recordings": len(recordings),
            }
        )
    )
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
