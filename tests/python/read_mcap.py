#!/usr/bin/env python3
"""Independent reader of a vinescan MCAP file.

Reads the file with the Python `mcap` package and decodes every message with
`mcap-protobuf-support`, which builds the message classes from the FileDescriptorSet
embedded in the file (no generated code from this repository). Checks what the
walking-skeleton issue requires and prints one JSON object of findings on stdout.
Exit status 0 when every check holds, 1 otherwise (the failures are listed).

usage: read_mcap.py FILE --points N --recordings R [--depth-frames F] [--channels C] [--samples S]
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
    ap.add_argument("--points", type=int, required=True, help="points over all phases")
    ap.add_argument("--recordings", type=int, required=True, help="recordings per point")
    ap.add_argument("--depth-frames", type=int, default=1, help="depth frames per point")
    ap.add_argument("--channels", type=int, default=12)
    ap.add_argument("--samples", type=int, default=4500)
    a = ap.parse_args()

    failures = []
    topics = Counter()
    schemas = {}
    undecodable = 0
    last_log_time = None
    non_monotonic = 0
    recordings_seen = defaultdict(set)  # (phase, point) -> {recording_index}
    bad_payload_size = 0
    poses = []
    static_frames = set()
    first_log_time = None
    points_with_pose = set()
    depth_images = 0
    bad_depth_images = 0
    depth_sizes = set()
    depth_nonzero = 0
    ir_images = 0
    bad_ir_images = 0
    encodings = Counter()

    with open(a.file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            failures.append("file has no summary section (not closed validly)")
        compressions = set()
        if summary is not None:
            compressions = {c.compression for c in summary.chunk_indexes}
            if not summary.chunk_indexes:
                failures.append("file is not chunked")
        try:
            iterator = reader.iter_decoded_messages(log_time_order=False)
            for schema, channel, message, decoded in iterator:
                topics[channel.topic] += 1
                schemas[channel.topic] = schema.name if schema else None
                encodings[(schema.encoding if schema else "", channel.message_encoding)] += 1
                if first_log_time is None:
                    first_log_time = message.log_time
                if last_log_time is not None and message.log_time < last_log_time:
                    non_monotonic += 1
                last_log_time = message.log_time
                if decoded is None:
                    undecodable += 1
                    continue
                if channel.topic == "/acoustic":
                    ctx = decoded.context
                    recordings_seen[(ctx.phase_index, ctx.point_index)].add(decoded.recording_index)
                    want = a.channels * a.samples * 2
                    if (
                        len(decoded.samples) != want
                        or decoded.channel_count != a.channels
                        or decoded.samples_per_channel != a.samples
                        or decoded.waveform.samples_per_channel == 0
                        or not ctx.scan_id
                        or not ctx.phase
                        or decoded.temperature_c == 0.0
                    ):
                        bad_payload_size += 1
                    ts = decoded.timestamp.seconds * 1_000_000_000 + decoded.timestamp.nanos
                    if ts != message.log_time:
                        failures.append(f"acoustic log time {message.log_time} != acquisition time {ts}")
                elif channel.topic == "/tf_static":
                    static_frames.add((decoded.parent_frame_id, decoded.child_frame_id))
                elif channel.topic == "/gantry/pose":
                    poses.append((decoded.translation.x, decoded.translation.y))
                elif channel.topic == "/depth/image":
                    depth_images += 1
                    if decoded.encoding != "16UC1" or len(decoded.data) != decoded.height * decoded.step:
                        bad_depth_images += 1
                    else:
                        depth_sizes.add((decoded.width, decoded.height))
                        data = decoded.data
                        depth_nonzero += sum(
                            1 for i in range(0, len(data), 2) if data[i] or data[i + 1]
                        )
                elif channel.topic == "/ir/image":
                    ir_images += 1
                    if decoded.encoding != "mono16" or len(decoded.data) != decoded.height * decoded.step:
                        bad_ir_images += 1
        except Exception as e:  # a decode error is a finding, not a crash
            failures.append(f"reading messages failed: {type(e).__name__}: {e}")

        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [att.name for att in reader.iter_attachments()]

    # Viewers (Foxglove) refuse chunks without message indexes and take the file's time
    # range from the chunk indexes: every chunk must hold messages, with true times.
    if summary is not None:
        empty = [c for c in summary.chunk_indexes if not c.message_index_offsets]
        if empty:
            failures.append(f"{len(empty)} chunks have no message index (first at offset {empty[0].chunk_start_offset})")
        if summary.chunk_indexes and first_log_time is not None:
            start = min(c.message_start_time for c in summary.chunk_indexes)
            if start != first_log_time:
                failures.append(f"chunk indexes start at {start}, the first message at {first_log_time}")
        if summary.statistics is not None and first_log_time is not None:
            if summary.statistics.message_start_time != first_log_time:
                failures.append(
                    f"statistics start at {summary.statistics.message_start_time}, the first message at {first_log_time}"
                )
    for link in [("rig", "array"), ("rig", "depth_camera"), ("depth_camera", "color_camera")]:
        if link not in static_frames:
            failures.append(f"no static transform {link[0]} -> {link[1]} on /tf_static")

    expected_acoustic = a.points * a.recordings
    if topics["/acoustic"] != expected_acoustic:
        failures.append(f"/acoustic has {topics['/acoustic']} messages, expected {expected_acoustic}")
    if undecodable:
        failures.append(f"{undecodable} messages did not decode against their embedded schema")
    if non_monotonic:
        failures.append(f"{non_monotonic} messages have a log time earlier than the message before")
    if bad_payload_size:
        failures.append(f"{bad_payload_size} acoustic messages have the wrong shape or missing context")
    if len(recordings_seen) != a.points:
        failures.append(f"acoustic recordings cover {len(recordings_seen)} points, expected {a.points}")
    incomplete = [k for k, v in recordings_seen.items() if v != set(range(a.recordings))]
    if incomplete:
        failures.append(f"{len(incomplete)} points lack some recording indices, e.g. {incomplete[:3]}")
    # Live processing (on in configs/sim.toml) leaves one voxel cloud per point, one
    # volume scene and the quality of every recording.
    if topics["/acoustic/voxels"] and topics["/acoustic/voxels"] != a.points:
        failures.append(f"/acoustic/voxels has {topics['/acoustic/voxels']} messages, expected one per point ({a.points})")
    if topics["/acoustic/voxels"] and topics["/acoustic/volume"] != 1:
        failures.append(f"/acoustic/volume has {topics['/acoustic/volume']} messages, expected 1")
    if topics["/acoustic/quality"] and topics["/acoustic/quality"] != expected_acoustic:
        failures.append(f"/acoustic/quality has {topics['/acoustic/quality']} messages, expected {expected_acoustic}")
    if len(poses) != a.points:
        failures.append(f"/gantry/pose has {len(poses)} messages, expected one per point ({a.points})")
    if depth_images != a.points * a.depth_frames:
        failures.append(f"/depth/image has {depth_images} messages, expected {a.points * a.depth_frames}")
    if bad_depth_images:
        failures.append(f"{bad_depth_images} depth images are malformed")
    if bad_ir_images:
        failures.append(f"{bad_ir_images} infrared images are malformed")
    for topic, want in [
        ("/acoustic", "vinescan.v1.AcousticRecording"),
        ("/gantry/pose", "foxglove.FrameTransform"),
        ("/depth/image", "foxglove.RawImage"),
        ("/events", "foxglove.Log"),
        ("/scan/status", "vinescan.v1.ScanStatus"),
        ("/acoustic/voxels", "foxglove.PointCloud"),
        ("/acoustic/volume", "foxglove.SceneUpdate"),
        ("/acoustic/quality", "vinescan.v1.RecordingQuality"),
        ("/berries", "foxglove.SceneUpdate"),
        ("/depth/points", "foxglove.PointCloud"),
    ]:
        if topics[topic] and schemas.get(topic) != want:
            failures.append(f"{topic} has schema {schemas.get(topic)}, expected {want}")
    if any(k != ("protobuf", "protobuf") for k in encodings):
        failures.append(f"unexpected encodings {dict(encodings)}")
    if compressions and compressions != {"zstd"}:
        failures.append(f"chunk compression {compressions}, expected zstd")
    for name in ["vinescan", "scan_plan", "devices", "scan_outcome"]:
        if name not in metadata:
            failures.append(f"metadata record `{name}` missing")
    if metadata.get("scan_outcome", {}).get("state") != "finished":
        failures.append(f"scan_outcome is {metadata.get('scan_outcome')}")
    for name in ["config.toml", "scan_plan.json"]:
        if name not in attachments:
            failures.append(f"attachment `{name}` missing")

    print(
        json.dumps(
            {
                "ok": not failures,
                "failures": failures,
                "topics": dict(topics),
                "schemas": schemas,
                "compression": sorted(compressions),
                "metadata": sorted(metadata),
                "attachments": attachments,
                "points_with_recordings": len(recordings_seen),
                "depth_sizes": sorted(depth_sizes),
                "depth_nonzero_pixels": depth_nonzero,
                "ir_images": ir_images,
                "devices": metadata.get("devices", {}),
                "poses": len(poses),
                "static_transforms": sorted(f"{p}->{c}" for p, c in static_frames),
            }
        )
    )
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
