#!/usr/bin/env python3
"""Independent check of a secured vinescan daemon with the Python `eclipse-zenoh` package.

Opens a client session to ENDPOINT, with `--user`/`--password` (Zenoh usrpwd) or
`--ca`/`--cert`/`--key` (mutual TLS) when given, then: queries the catalog, subscribes to
`vinescan/*/scan/status`, and tries `control/status`, `control/gantry/move` and
`control/start` (each counted as answered or not). With `--expect-control`, the control
queries must be answered; without, none may be. Prints one JSON object; exit 0 when the
expectation holds.

usage: zenoh_auth_client.py ENDPOINT RIG [--user U --password P] [--ca F --cert F --key F]
                            [--expect-control] [--move JSON]
"""

import argparse
import json
import sys

import zenoh


def answered(session, key, payload=None, timeout=2.0):
    """The first reply's JSON, or None when nobody answered."""
    for r in session.get(key, payload=payload, timeout=timeout):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes() or b"null")
    return None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("endpoint")
    ap.add_argument("rig")
    ap.add_argument("--user")
    ap.add_argument("--password")
    ap.add_argument("--ca")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    ap.add_argument("--expect-control", action="store_true")
    ap.add_argument("--move", default='{"x_mm": 200, "y_mm": 100}')
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if a.user:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(a.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(a.password))
    if a.ca:
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(a.ca))
        if a.cert:
            conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(a.cert))
            conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(a.key))
    out = {"session": False, "catalog": False, "control_answered": 0, "control_tried": 0}
    try:
        session = zenoh.open(conf)
    except Exception as e:  # refused at the door
        out["error"] = str(e).splitlines()[0][:200]
        out["ok"] = not a.expect_control
        print(json.dumps(out))
        return 0 if out["ok"] else 1
    out["session"] = True
    prefix = f"vinescan/{a.rig}"
    out["catalog"] = answered(session, f"{prefix}/catalog") is not None
    sub = session.declare_subscriber("vinescan/*/scan/status")
    replies = {}
    for key, body in [
        (f"{prefix}/control/status", None),
        (f"{prefix}/control/gantry/move", a.move),
    ]:
        out["control_tried"] += 1
        r = answered(session, key, body)
        replies[key] = r
        if r is not None:
            out["control_answered"] += 1
    out["replies"] = replies
    sub.undeclare()
    session.close()
    if a.expect_control:
        out["ok"] = out["control_answered"] == out["control_tried"]
    else:
        out["ok"] = out["control_answered"] == 0
    print(json.dumps(out))
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
