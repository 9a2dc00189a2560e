"""Receives VRChat OSC tracker messages on UDP with python-osc (PyPI `python-osc`) and prints one JSON report.

Usage: vrchat_receive.py PORT SECONDS   (prints "ready" once listening; stops SECONDS after the first datagram, or
after 5 s without one)

Each datagram is parsed by python-osc as one OSC message (`OscMessage`; its type tag string read with python-osc's
own `osc_types.get_string`). The report: per address, how many messages came, the type tag strings seen and the
last arguments; the arrival time of every `/tracking/trackers/1/position` (one per frame); anything that did not
parse as a message.
"""

import json
import socket
import sys
import time

from pythonosc.parsing import osc_types
from pythonosc.osc_message import OscMessage


def main():
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(5.0)
    print("ready", flush=True)
    addresses, problems, frames = {}, [], []
    first = None
    while True:
        try:
            d = sock.recv(65536)
        except socket.timeout:
            break
        now = time.monotonic()
        first = first or now
        try:
            m = OscMessage(d)
            _, index = osc_types.get_string(d, 0)
            tags, _ = osc_types.get_string(d, index)
        except Exception as e:  # noqa: BLE001 - every failure is a finding to report
            problems.append(f"{type(e).__name__}: {e}")
            continue
        a = addresses.setdefault(m.address, {"count": 0, "tags": [], "last": None})
        a["count"] += 1
        if tags not in a["tags"]:
            a["tags"].append(tags)
        a["last"] = list(m.params)
        if m.address == "/tracking/trackers/1/position":
            frames.append(now - first)
        if now - first > seconds:
            break
    print(json.dumps({"addresses": addresses, "frames": frames, "problems": problems}))


if __name__ == "__main__":
    main()
