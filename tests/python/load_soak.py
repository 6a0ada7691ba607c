#!/usr/bin/env python3
"""Load and soak of one vinescan daemon, measured from outside with the Python
`eclipse-zenoh` and `mcap` packages. Not part of `cargo test` (it takes minutes).

Starts `vinescan daemon --config CONFIG --out DIR`, then runs SCANS scans one after
another through `vinescan/<rig>/control/start`, polling `control/status` until each
ends. The first scan runs with no live subscriber (the baseline); before the second,
SUBSCRIBERS subscriber processes (each its own Zenoh session, client mode) subscribe to
every live key of the rig (`vinescan/<rig>/**` less control), one of them deliberately
slow: a 4-deep FIFO drained at SLOW_MS per sample, so that its backlog reaches the
daemon's transport.

Per scan it reports: the daemon's RSS, peak RSS, threads and live Tokio tasks after the
scan (the `daemon` object of `control/status`), the scan's duration, and from the MCAP
controlling session's own live `scan/status` subscription the longest and median
wall-clock interval between consecutive completed points (an acquisition stall shows as a
longer interval than the baseline's), from the MCAP file the recordings on disk
and the daemon's count of live messages dropped. Each subscriber reports what it
received. Prints a table and one JSON object; exit 0 when every scan finished.

usage: load_soak.py VINESCAN CONFIG [--scans N] [--subscribers K] [--slow-ms MS]
                    [--start JSON] [--endpoint E] [--rig R] [--out DIR]
"""

import argparse
import json
import multiprocessing as mp
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

ENDED = {"finished", "aborted", "failed"}


def client_session(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def get_json(session, key, payload=None, timeout=10.0):
    for r in session.get(key, payload=payload, timeout=timeout):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes())
        raise RuntimeError(f"{key}: error reply {r.err.payload.to_string()}")
    raise RuntimeError(f"{key}: no reply within {timeout} s")


def subscriber(endpoint, rig, slow_ms, ready, stop, results, index):
    """One live subscriber process: counts samples per key group until `stop`."""
    session = client_session(endpoint)
    counts = {}
    lock = threading.Lock()

    def on_sample(sample):
        key = str(sample.key_expr)
        if "/control/" in key:
            return
        group = key.split("/", 2)[2] if key.count("/") >= 2 else key
        with lock:
            counts[group] = counts.get(group, 0) + 1

    keyexpr = f"vinescan/{rig}/**"
    if slow_ms > 0:
        sub = session.declare_subscriber(keyexpr, zenoh.handlers.FifoChannel(4))

        def consume():
            while not stop.is_set():
                sample = sub.try_recv()
                if sample is None:
                    time.sleep(0.001)
                    continue
                time.sleep(slow_ms / 1000.0)
                on_sample(sample)

        threading.Thread(target=consume, daemon=True).start()
    else:
        sub = session.declare_subscriber(keyexpr, on_sample)
    ready.set()
    stop.wait()
    time.sleep(0.2)
    with lock:
        results[index] = {"slow_ms": slow_ms, "samples": sum(counts.values()), "by_key": dict(counts)}
    sub.undeclare()
    session.close()


def on_disk(path):
    """The acoustic recordings and the completed points in a closed recording."""
    recordings, points = 0, 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == "/acoustic":
                recordings += 1
            elif channel.topic == "/scan/status":
                points = max(points, decoded.points_done)
    return recordings, points


class PointClock:
    """Wall-clock arrival of each completed point, from a live `scan/status` subscription
    of the controlling session (decoded with the schema the daemon serves): an
    acquisition stall shows as a longer gap than the baseline scan's."""

    def __init__(self, session, rig):
        fds = descriptor_pb2.FileDescriptorSet.FromString(
            next(iter(session.get(f"vinescan/{rig}/schemas", timeout=10.0))).ok.payload.to_bytes())
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        self.status = message_factory.GetMessageClass(pool.FindMessageTypeByName("vinescan.v1.ScanStatus"))
        self.lock = threading.Lock()
        self.arrivals = []
        self.last_done = 0
        self.sub = session.declare_subscriber(f"vinescan/{rig}/scan/status", self.on_status)

    def on_status(self, sample):
        m = self.status.FromString(sample.payload.to_bytes())
        with self.lock:
            if m.points_done > self.last_done:
                self.arrivals.append(time.monotonic())
            self.last_done = m.points_done

    def take_gaps(self):
        """Seconds between consecutive points since the last call; starts a new scan."""
        with self.lock:
            t, self.arrivals, self.last_done = self.arrivals, [], 0
        return [b - a for a, b in zip(t, t[1:])]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("vinescan")
    ap.add_argument("config")
    ap.add_argument("--scans", type=int, default=10)
    ap.add_argument("--subscribers", type=int, default=8)
    ap.add_argument("--slow-ms", type=float, default=200.0)
    ap.add_argument("--start", default="{}", help="JSON plan overrides for every control/start")
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    ap.add_argument("--rig", default="sim")
    ap.add_argument("--out", default=None)
    ap.add_argument("--timeout", type=float, default=900.0, help="per scan, seconds")
    a = ap.parse_args()
    if not 1 <= a.scans <= 100 or not 0 <= a.subscribers <= 64:
        print("load_soak: --scans must be 1 to 100 and --subscribers 0 to 64", file=sys.stderr)
        return 2

    out = a.out or tempfile.mkdtemp(prefix="vinescan-soak-")
    os.makedirs(out, exist_ok=True)
    log = open(os.path.join(out, "daemon.log"), "w")
    daemon = subprocess.Popen([a.vinescan, "daemon", "--config", a.config, "--out", out],
                              stdout=log, stderr=subprocess.STDOUT)
    session = None
    ctx = mp.get_context("spawn")  # a forked child would inherit zenoh's threads broken
    procs, stop, results = [], ctx.Event(), ctx.Manager().dict()
    rows, failures = [], []
    try:
        deadline = time.time() + 60
        while True:
            try:
                session = session or client_session(a.endpoint)
                get_json(session, f"vinescan/{a.rig}/control/status", timeout=2.0)
                break
            except Exception as e:  # the daemon is still opening its devices
                if time.time() > deadline or daemon.poll() is not None:
                    raise RuntimeError(f"the daemon did not answer within 60 s: {e}")
                time.sleep(0.5)
        clock = PointClock(session, a.rig)
        for i in range(a.scans):
            if i == 1 and a.subscribers:
                for k in range(a.subscribers):
                    ready = ctx.Event()
                    slow = a.slow_ms if k == a.subscribers - 1 else 0.0
                    p = ctx.Process(target=subscriber,
                                   args=(a.endpoint, a.rig, slow, ready, stop, results, k))
                    p.start()
                    procs.append(p)
                    if not ready.wait(30):
                        raise RuntimeError(f"subscriber {k} did not start")
                time.sleep(1.0)
            t0 = time.time()
            reply = get_json(session, f"vinescan/{a.rig}/control/start", payload=a.start)
            if not reply.get("ok"):
                raise RuntimeError(f"scan {i + 1}: start refused: {reply}")
            while True:
                time.sleep(0.5)
                st = get_json(session, f"vinescan/{a.rig}/control/status")
                if st["status"]["state"] in ENDED:
                    break
                if time.time() - t0 > a.timeout:
                    raise RuntimeError(f"scan {i + 1} did not end within {a.timeout} s")
            seconds = time.time() - t0
            time.sleep(1.0)  # the file is renamed once closed
            st = get_json(session, f"vinescan/{a.rig}/control/status")
            path = os.path.join(out, f"{reply['scan_id']}.mcap")
            recordings, points = on_disk(path)
            gaps = clock.take_gaps()
            s, d = st["status"], st["daemon"]
            row = {
                "scan": i + 1,
                "subscribers": a.subscribers if i >= 1 else 0,
                "state": s["state"],
                "seconds": round(seconds, 1),
                "points": points,
                "recordings_on_disk": recordings,
                "recordings_reported": s.get("recordings_done"),
                "live_dropped": s.get("live_dropped"),
                "point_gap_median_s": round(statistics.median(gaps), 3) if gaps else None,
                "point_gap_max_s": round(max(gaps), 3) if gaps else None,
                "rss_mib": d.get("rss_mib") and round(d["rss_mib"], 1),
                "peak_rss_mib": d.get("peak_rss_mib") and round(d["peak_rss_mib"], 1),
                "threads": d.get("threads"),
                "tasks_alive": d.get("tasks_alive"),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            if s["state"] != "finished":
                failures.append(f"scan {i + 1} ended {s['state']}")
            if recordings != s.get("recordings_done"):
                failures.append(f"scan {i + 1}: {recordings} recordings on disk, "
                                f"{s.get('recordings_done')} reported")
    except Exception as e:
        failures.append(str(e))
    finally:
        stop.set()
        for p in procs:
            p.join(30)
        if session is not None:
            session.close()
        daemon.send_signal(signal.SIGTERM)
        try:
            daemon.wait(60)
        except subprocess.TimeoutExpired:
            daemon.kill()
            failures.append("the daemon did not exit within 60 s of SIGTERM")
        log.close()
    subs = [results.get(k) for k in range(len(procs))]
    print(json.dumps({"ok": not failures, "failures": failures, "out": out,
                      "scans": rows, "subscribers": subs}))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
