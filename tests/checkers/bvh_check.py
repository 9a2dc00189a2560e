"""Loads BVH files with `bvhio` and prints a JSON list, one report per file.

Usage: bvh_check.py FILE...

Per file: the frame count and frame time bvhio read, its joint count, the root's channels, and the world
position of every joint at the first and last frame from bvhio's own forward kinematics (readAsHierarchy +
loadPose), so the Rust test (tests/it/retarget.rs) can compare them with its own. An exception is reported as
`error`. bvhio is found on PYTHONPATH ($MOCAPD_CHECKERS/py, installed by .ci/install-checkers).
"""

import json
import sys
from importlib.metadata import version

import bvhio


def report(path):
    r = {"file": path, "bvhio": version("bvhio")}
    try:
        bvh = bvhio.readAsBvh(path)
        r["frames"] = bvh.FrameCount
        r["frame_time"] = bvh.FrameTime
        r["root_channels"] = list(bvh.Root.Channels)
        joints = bvh.Root.layout()
        r["joints"] = len(joints)
        root = bvhio.readAsHierarchy(path)
        positions = {}
        for frame in (0, bvh.FrameCount - 1):
            root.loadPose(frame)
            positions[str(frame)] = {
                j.Name: [float(j.PositionWorld.x), float(j.PositionWorld.y), float(j.PositionWorld.z)]
                for j, _, _ in root.layout()
            }
        r["positions"] = positions
    except Exception as e:  # noqa: BLE001 - every failure is a finding to report
        r["error"] = f"{type(e).__name__}: {e}"
    return r


print(json.dumps([report(p) for p in sys.argv[1:]]))
