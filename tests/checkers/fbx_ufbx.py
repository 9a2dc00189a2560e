"""Loads FBX files with ufbx (PyPI `ufbx`, Python bindings of the ufbx C loader, an FBX reader independent of
Blender's) and prints a JSON list, one report per file.

Usage: fbx_ufbx.py FRAMES FILE...   (FRAMES: comma-separated 0-based frame indices to sample)

Per file: the skeleton nodes (name, parent), the file's settings as ufbx reads them (frames per second, metres
per unit, axes), the animation stacks with their time span, and the world position of every skeleton node at
each sampled frame (time = frame / fps) from ufbx's own evaluation of the animation, in the file's own axes
(metres); each mesh's vertex and face counts and each skin deformer's cluster count. A failure is reported as `error`. ufbx is found on PYTHONPATH ($MOCAPD_CHECKERS/fbx-py).
"""

import json
import os
import sys
from importlib.metadata import version

import ufbx


# Every ufbx object stays referenced until the process leaves (see main).
KEEP = []


def report(path, frames):
    r = {"file": path, "ufbx": version("ufbx")}
    try:
        scene = ufbx.load_file(path)
        KEEP.append(scene)
        nodes = scene.nodes
        every = [nodes[i] for i in range(len(nodes))]
        KEEP.extend([nodes, every])
        # Parents by typed id (a parent's wrapper can report a stale name in these bindings).
        name = {n.typed_id: n.name for n in every}
        is_bone = {n.typed_id: n.bone is not None for n in every}
        bones = [n for n in every if is_bone[n.typed_id]]
        r["bones"] = []
        for n in bones:
            p = n.parent
            KEEP.append(p)
            parent = name[p.typed_id] if p is not None and is_bone[p.typed_id] else None
            r["bones"].append({"name": n.name, "parent": parent})
        st = scene.settings
        r["fps"] = st.frames_per_second
        r["unit_meters"] = st.unit_meters
        r["axes"] = [st.axes.right.name, st.axes.up.name, st.axes.front.name]
        r["stacks"] = [{"name": s.name, "begin": s.time_begin, "end": s.time_end} for s in scene.anim_stacks]
        r["curves"] = len(scene.anim_curves)
        meshes, skins = scene.meshes, scene.skin_deformers
        ms = [meshes[i] for i in range(len(meshes))]
        ss = [skins[i] for i in range(len(skins))]
        cs = [s.clusters for s in ss]
        KEEP.extend([meshes, skins, ms, ss, cs])
        r["meshes"] = [{"vertices": m.num_vertices, "faces": m.num_faces} for m in ms]
        r["skin_clusters"] = [len(c) for c in cs]
        r["keys"] = sorted({len(c.keyframes) for c in scene.anim_curves})
        positions = {}
        for f in frames:
            ev = scene.evaluate(scene.anim, f / st.frames_per_second)
            KEEP.append(ev)
            out = {}
            for n in bones:
                c = ev.find_node(n.name).node_to_world.c3
                out[n.name] = [c.x * st.unit_meters, c.y * st.unit_meters, c.z * st.unit_meters]
            positions[str(f)] = out
        r["positions"] = positions
    except Exception as e:  # noqa: BLE001 - every failure is a finding to report
        r["error"] = f"{type(e).__name__}: {e}"
    return r


def main():
    frames = [int(x) for x in sys.argv[1].split(",")]
    print(json.dumps([report(p, frames) for p in sys.argv[2:]]), flush=True)
    # ufbx 0.0.5's bindings crash when their scenes are freed (after the report is out):
    # leave without the teardown.
    os._exit(0)


if __name__ == "__main__":
    main()
