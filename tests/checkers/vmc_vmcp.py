"""VMC receiver check with the third-party `vmcp` parser: python3 vmc_vmcp.py PORT FRAMES.

Prints "ready" once listening, then one JSON line: per frame (ended by /VMC/Ext/T) the bone names received,
plus root, OK and T event counts. Gives up after 30 s.
"""
import json
import sys
import time

from vmcp.osc import OSC
from vmcp.osc.backend.osc4py3 import as_eventloop as backend
from vmcp.events import BoneTransformEvent, RelativeTimeEvent, RootTransformEvent, StateEvent
from vmcp.facades import on_receive

port, want = int(sys.argv[1]), int(sys.argv[2])
frames, bones, counts = [], [], {"root": 0, "ok": 0, "t": 0}


def on_bone(e):
    bones.append(str(getattr(e.joint, "value", e.joint)))


def on_t(e):
    counts["t"] += 1
    frames.append(list(bones))
    bones.clear()


osc = OSC(backend)
with osc.open():
    rx = osc.create_receiver("127.0.0.1", port, "mocapd").open()
    on_receive(rx, BoneTransformEvent, on_bone)
    on_receive(rx, RelativeTimeEvent, on_t)
    on_receive(rx, RootTransformEvent, lambda e: counts.__setitem__("root", counts["root"] + 1))
    on_receive(rx, StateEvent, lambda e: counts.__setitem__("ok", counts["ok"] + 1))
    print("ready", flush=True)
    until = time.time() + 30
    while len(frames) < want and time.time() < until:
        osc.run()
        time.sleep(0.001)
print(json.dumps({"frames": frames, **counts}), flush=True)
