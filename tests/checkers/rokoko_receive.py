"""Receives Rokoko Studio Live datagrams on UDP, decompresses each with the `lz4` package's frame decoder (PyPI
`lz4`, the module Rokoko's Blender plugin itself imports: `from lz4 import frame`) and checks the JSON against what
Rokoko's plugins parse; prints one JSON report.

Usage: rokoko_receive.py PORT SECONDS   (prints "ready" once listening; stops SECONDS after the first datagram, or
after 5 s without one)

The structure checked, from the plugins' sources: Blender's live_data_manager (`version` read as int, 3 without a
`trackers` key, `fps`, `scene.actors`, `scene.props`, `scene.timestamp`, `actor.meta.hasFace`), its animations.py
(`actor.body[bone].rotation.{w,x,y,z}`, `.position.{x,y,z}`, `actor.dimensions.hipHeight`, `actor.meta.hasGloves`),
its animation_lists.py (the bone names below), Unity's JsonLiveSerializerV3 (`meta` has hasGloves, hasLeftGlove,
hasRightGlove, hasBody, hasFace; `dimensions` totalHeight and hipHeight; BodyFrame adds toe ends and finger tips)
and its LZ4Wrapper (the decompressed size comes from the frame header's content size). Every datagram must fit
Unreal's and Blender's 32768-byte receive buffer. The report lists the problems found, every frame's actor (name,
meta, dimensions, body) and timestamp, and each datagram's arrival time.
"""

import json
import socket
import sys
import time

import lz4.frame

SIDES = ("left", "right")
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")
BODY = ["hip", "spine", "chest", "neck", "head"] + [
    f"{s}{b}" for s in SIDES for b in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpLeg", "Leg", "Foot", "Toe")
]
GLOVES = [f"{s}{f}{j}" for s in SIDES for f in FINGERS for j in ("Proximal", "Medial", "Distal")]
UNITY_EXTRA = [f"{s}ToeEnd" for s in SIDES] + [f"{s}{f}Tip" for s in SIDES for f in FINGERS]
META = ("hasGloves", "hasLeftGlove", "hasRightGlove", "hasBody", "hasFace")


def check(data, problems):
    version = data.get("version")
    if int(str(version).replace(".", ",").split(",")[0]) != 3 or "trackers" in data:
        problems.append(f"version {version!r} (or a trackers key): not read as v3")
    for k in ("fps", "scene"):
        if k not in data:
            problems.append(f"no {k}")
    scene = data["scene"]
    if not isinstance(scene.get("timestamp"), (int, float)):
        problems.append("scene.timestamp is not a number")
    if scene.get("props") != []:
        problems.append("scene.props is not an empty list")
    actors = scene["actors"]
    if len(actors) != 1:
        problems.append(f"{len(actors)} actors")
    a = actors[0]
    if not isinstance(a.get("name"), str):
        problems.append("actor name")
    for m in META:
        if not isinstance(a["meta"].get(m), bool):
            problems.append(f"meta.{m} is not a boolean")
    if a["meta"]["hasFace"] and "face" not in a:
        problems.append("hasFace without a face")
    if not (0.3 < a["dimensions"]["hipHeight"] < 2.0) or not (a["dimensions"]["totalHeight"] > a["dimensions"]["hipHeight"]):
        problems.append(f"dimensions {a['dimensions']}")
    names = BODY + (GLOVES if a["meta"]["hasGloves"] else []) + UNITY_EXTRA
    for n in names:
        j = a["body"].get(n)
        if j is None:
            problems.append(f"no body.{n}")
            continue
        r = j["rotation"]
        q = [float(r["w"]), float(r["x"]), float(r["y"]), float(r["z"])]
        if abs(sum(v * v for v in q) - 1.0) > 1e-4:
            problems.append(f"body.{n}.rotation is not a unit quaternion")
        [float(j["position"][k]) for k in "xyz"]
    extra = set(a["body"]) - set(BODY + GLOVES + UNITY_EXTRA)
    if extra:
        problems.append(f"body has names no plugin reads: {sorted(extra)}")


def main():
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(5.0)
    print("ready", flush=True)
    problems, frames, arrivals, sizes = [], [], [], []
    first = None
    while True:
        try:
            d = sock.recv(65536)
        except socket.timeout:
            break
        now = time.monotonic()
        first = first or now
        arrivals.append(now - first)
        sizes.append(len(d))
        if len(d) > 32768:
            problems.append(f"datagram of {len(d)} bytes")
        info = lz4.frame.get_frame_info(d)
        text = lz4.frame.decompress(d)
        if info.get("content_size") != len(text):
            problems.append(f"content size {info.get('content_size')} for {len(text)} bytes")
        data = json.loads(text)
        check(data, problems)
        a = data["scene"]["actors"][0]
        frames.append({"timestamp": data["scene"]["timestamp"], "fps": data["fps"], "actor": a})
        if now - first > seconds:
            break
    print(json.dumps({"lz4": lz4.__version__, "problems": sorted(set(problems)), "frames": frames,
                      "arrivals": arrivals, "max_size": max(sizes, default=0)}))


if __name__ == "__main__":
    main()
