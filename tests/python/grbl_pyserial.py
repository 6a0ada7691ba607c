"""An independent GRBL sender: pyserial, as a lab script would use it, against whatever
serves GRBL 1.1 at the port given (the emulator, in the tests). Prints one JSON object.

usage: grbl_pyserial.py PORT
"""

import json
import re
import sys
import time

import serial

STATUS = re.compile(r"^<(?P<state>[A-Za-z]+)(?::\d)?\|MPos:(?P<x>-?\d+\.\d+),(?P<y>-?\d+\.\d+)")


def lines_until(port, done, limit_s=5.0):
    """Reads lines until done(line) is true; returns every line read."""
    seen = []
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        raw = port.readline()
        if not raw:
            continue
        line = raw.decode("ascii", errors="replace").strip()
        if line:
            seen.append(line)
            if done(line):
                return seen
    raise TimeoutError(f"no expected line within {limit_s} s; read {seen}")


def command(port, text):
    """Sends one line and returns what came back up to its ok (or error)."""
    port.write(text.encode("ascii") + b"\n")
    return lines_until(port, lambda l: l == "ok" or l.startswith("error:"))


def status(port):
    port.write(b"?")
    line = lines_until(port, lambda l: l.startswith("<"))[-1]
    m = STATUS.match(line)
    if not m:
        raise ValueError(f"unreadable status report {line!r}")
    return m["state"], float(m["x"]), float(m["y"])


def main():
    port = serial.Serial(sys.argv[1], 115200, timeout=0.1)
    # A pty (like many boards) does not reset when opened: ask for the banner.
    port.write(b"\x18")
    banner = lines_until(port, lambda l: l.startswith("Grbl "))[-1]
    settings = {}
    for line in command(port, "$$"):
        m = re.match(r"^\$(\d+)=(.*)$", line)
        if m:
            settings[int(m[1])] = float(m[2])
    locked_state = status(port)[0]
    unlock = command(port, "$X")
    bad = command(port, "G1 X-100 Y-100")  # no feed rate yet: error:22
    moved = command(port, "G1 X-700 Y-650 F6000")
    deadline = time.monotonic() + 10
    while True:
        state, x, y = status(port)
        if state == "Idle" and abs(x + 700) < 0.05 and abs(y + 650) < 0.05:
            break
        if time.monotonic() > deadline:
            raise TimeoutError(f"never idle at the target: {state} {x} {y}")
        time.sleep(0.02)
    print(
        json.dumps(
            {
                "banner": banner,
                "settings": {str(k): v for k, v in settings.items()},
                "locked_state": locked_state,
                "unlock": unlock,
                "bad": bad,
                "moved": moved,
                "final": [state, x, y],
            }
        )
    )


if __name__ == "__main__":
    main()
