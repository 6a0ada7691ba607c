#!/usr/bin/env python3
"""Independent live client of a vinescan daemon, with the Python `eclipse-zenoh` package.

Connects to the daemon's endpoint (client mode, no multicast), fetches the schemas from
the `vinescan/<rig>/schemas` queryable and builds message classes from them with
`google.protobuf` (no generated code from this repository), subscribes to the acoustic
recordings and the scan status, starts a scan through `vinescan/<rig>/control/start`,
and decodes what arrives until the status says the scan ended. Prints one JSON object of
findings; exit 0 when the checks hold.

With `--watch FILE` it starts nothing: it subscribes, creates FILE to say so, and
decodes until the status says a scan (started by someone else) ended.

usage: zenoh_client.py ENDPOINT RIG [--start JSON] [--timeout S] [--slow-ms MS] [--watch FILE]
"""

import argparse
import json
import sys
import threading
import time

import zenoh
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

ENDED = {"SCAN_STATE_FINISHED", "SCAN_STATE_ABORTED", "SCAN_STATE_FAILED"}


def query(session, key, payload=None, timeout=10.0):
    replies = session.get(key, payload=payload, timeout=timeout)
    out = []
    for r in replies:
        if r.ok is not None:
            out.append(r.ok)
        else:
            raise RuntimeError(f"{key}: error reply {r.err.payload.to_string()}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("endpoint")
    ap.add_argument("rig")
    ap.add_argument("--start", default="{}", help="JSON plan overrides for control/start")
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--slow-ms", type=float, default=0.0,
                    help="sleep this long in every recording callback (a slow subscriber)")
    ap.add_argument("--watch", metavar="FILE", default=None,
                    help="start nothing; create FILE once subscribed, follow the scan someone else starts")
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    failures = []
    prefix = f"vinescan/{a.rig}"

    # Schemas from the queryable, then message classes from them.
    fds_samples = query(session, f"{prefix}/schemas")
    if len(fds_samples) != 1:
        print(json.dumps({"ok": False, "failures": [f"{len(fds_samples)} schema replies"]}))
        return 1
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_samples[0].payload.to_bytes())
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    Recording = message_factory.GetMessageClass(pool.FindMessageTypeByName("vinescan.v1.AcousticRecording"))
    Status = message_factory.GetMessageClass(pool.FindMessageTypeByName("vinescan.v1.ScanStatus"))
    state_enum = pool.FindEnumTypeByName("vinescan.v1.ScanState")

    # A per-message schema, as a client that wants only one type would ask for it.
    one = query(session, f"{prefix}/schemas/vinescan.v1.ScanStatus")
    one_set = descriptor_pb2.FileDescriptorSet.FromString(one[0].payload.to_bytes())
    if not any(f.name == "vinescan/v1/scan.proto" for f in one_set.file):
        failures.append("per-message schema query did not return scan.proto")

    catalog = json.loads(query(session, f"{prefix}/catalog")[0].payload.to_bytes())
    keys = {row["stream"]: row["key_expr"] for row in catalog}

    lock = threading.Lock()
    got = {"recordings": 0, "bad_recordings": 0, "status": 0, "states": [], "encodings": set(),
           "points": set(), "last_status": None}
    ended = threading.Event()

    def on_recording(sample):
        with lock:
            got["encodings"].add(str(sample.encoding))
            try:
                m = Recording.FromString(sample.payload.to_bytes())
                if len(m.samples) != 2 * m.channel_count * m.samples_per_channel or m.channel_count == 0:
                    got["bad_recordings"] += 1
                got["points"].add((m.context.phase_index, m.context.point_index))
                got["recordings"] += 1
            except Exception:
                got["bad_recordings"] += 1

    def status_fields(m):
        return {"scan_id": m.scan_id, "state": state_enum.values_by_number[m.state].name,
                "points_done": m.points_done,
                "points_total": m.points_total, "recordings_done": m.recordings_done,
                "live_dropped": m.live_dropped, "message": m.message}

    def on_status(sample):
        with lock:
            got["encodings"].add(str(sample.encoding))
            fields = status_fields(Status.FromString(sample.payload.to_bytes()))
            name = fields["state"]
            got["status"] += 1
            if not got["states"] or got["states"][-1] != name:
                got["states"].append(name)
            got["last_status"] = fields
            if name in ENDED:
                ended.set()

    def latest_status():
        """The daemon's latest status (`get .../scan/status`), for a subscriber that lost it live."""
        replies = [r for r in session.get(keys["scan/status"], timeout=5.0) if r.ok is not None]
        return status_fields(Status.FromString(replies[0].ok.payload.to_bytes())) if replies else None

    stop = threading.Event()
    if a.slow_ms > 0:
        # A slow subscriber at the transport level: a 4-deep FIFO that blocks zenoh's
        # receive path when full, drained by a consumer taking slow_ms per recording.
        acoustic_sub = session.declare_subscriber(keys["acoustic"], zenoh.handlers.FifoChannel(4))

        def consume():
            while not stop.is_set():
                sample = acoustic_sub.try_recv()
                if sample is None:
                    time.sleep(0.001)
                    continue
                time.sleep(a.slow_ms / 1000.0)
                on_recording(sample)

        consumer = threading.Thread(target=consume, daemon=True)
        consumer.start()
    else:
        acoustic_sub = session.declare_subscriber(keys["acoustic"], on_recording)
    subs = [acoustic_sub, session.declare_subscriber(keys["scan/status"], on_status)]
    time.sleep(0.5)  # let the subscriptions propagate before the scan starts

    before = latest_status()  # a scan that ended before this client came, if any
    if a.watch:
        open(a.watch, "w").close()
        reply = {"ok": True}
    else:
        start = query(session, f"{prefix}/control/start", payload=a.start)
        reply = json.loads(start[0].payload.to_bytes())
    # A subscriber that cannot keep up may lose the final status live (the daemon never
    # blocks on it); every few seconds it asks for the latest one instead.
    latched = None
    if not reply.get("ok"):
        failures.append(f"control/start refused: {reply}")
    else:
        deadline = time.monotonic() + a.timeout
        while not ended.wait(3.0):
            latched = latest_status()
            ours = reply.get("scan_id") if not a.watch else None
            if (latched and latched["state"] in ENDED
                    and (latched["scan_id"] == ours if ours else latched != before)):
                break
            if time.monotonic() > deadline:
                failures.append(f"scan did not end within {a.timeout} s")
                break
        latched = latest_status()

    status_reply = json.loads(query(session, f"{prefix}/control/status")[0].payload.to_bytes())
    time.sleep(0.3)
    stop.set()
    for s in subs:
        s.undeclare()
    session.close()

    with lock:
        if got["recordings"] == 0:
            failures.append("no acoustic recording arrived live")
        if got["bad_recordings"]:
            failures.append(f"{got['bad_recordings']} live recordings did not decode or had the wrong shape")
        if got["status"] == 0:
            failures.append("no status arrived live")
        if "SCAN_STATE_RUNNING" not in got["states"]:
            failures.append(f"status never said running: {got['states']}")
        final = got["last_status"] if ended.is_set() else latched
        if not final or final["state"] != "SCAN_STATE_FINISHED":
            failures.append(f"the scan did not finish: last live states {got['states']}, latest {latched}")
        if latched and latched["state"] != "SCAN_STATE_FINISHED":
            failures.append(f"the latest status queried says {latched['state']}")
        want = {"application/protobuf;vinescan.v1.AcousticRecording", "application/protobuf;vinescan.v1.ScanStatus"}
        if got["encodings"] != want:
            failures.append(f"encodings {sorted(got['encodings'])}, expected {sorted(want)}")
        result = {
            "ok": not failures,
            "failures": failures,
            "scan_id": reply.get("scan_id"),
            "recordings_received": got["recordings"],
            "points_seen": len(got["points"]),
            "status_received": got["status"],
            "states": got["states"],
            "last_status": final,
            "final_status_seen_live": ended.is_set(),
            "latest_status_queried": latched,
            "control_status": status_reply.get("status", {}).get("state"),
        }
    print(json.dumps(result))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
