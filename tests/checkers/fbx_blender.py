"""Imports FBX files with Blender's own importer (PyPI `bpy`, `bpy.ops.import_scene.fbx`) and prints a JSON list,
one report per file.

Usage: fbx_blender.py FRAMES FILE...   (FRAMES: comma-separated 0-based frame indices to sample, e.g. 0,100,500)

Per file, what Blender made of it: the armature's bones (name, parent), the scene's frame rate
(render.fps / fps_base, which the importer sets from the file's TimeMode/CustomFrameRate), the action's key count
per F-curve (one key per exported frame) and its first key's frame, and the world position (Blender's Z-up world,
metres) of every bone's head at each sampled frame, counted from the first key; per mesh its vertex and polygon
counts, vertex groups, armature modifier and every 25th vertex as the armature deforms it at those frames. The Rust test
(tests/it/fbx.rs) compares them with our BVH export of the same take. A failure is reported as `error`.
bpy is found on PYTHONPATH ($MOCAPD_CHECKERS/fbx-py, installed by .ci/install-checkers).
"""

import contextlib
import json
import sys

import bpy


def report(path, frames):
    r = {"file": path, "blender": bpy.app.version_string}
    try:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        res = bpy.ops.import_scene.fbx(filepath=path)
        r["result"] = sorted(res)
        arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
        r["armatures"] = len(arms)
        arm = arms[0]
        r["bones"] = [{"name": b.name, "parent": b.parent.name if b.parent else None} for b in arm.data.bones]
        scene = bpy.context.scene
        r["fps"] = scene.render.fps / scene.render.fps_base
        action = arm.animation_data.action if arm.animation_data else None
        counts = sorted({len(fc.keyframe_points) for fc in action.fcurves}) if action else []
        r["key_counts"] = counts
        r["fcurves"] = len(action.fcurves) if action else 0
        first = min(fc.keyframe_points[0].co[0] for fc in action.fcurves) if action else 0.0
        last = max(fc.keyframe_points[-1].co[0] for fc in action.fcurves) if action else 0.0
        r["first_key"] = first
        r["last_key"] = last
        meshes = [o for o in scene.objects if o.type == "MESH"]
        r["meshes"] = [
            {
                "name": o.name,
                "vertices": len(o.data.vertices),
                "polygons": len(o.data.polygons),
                "groups": sorted(g.name for g in o.vertex_groups),
                "armature": [m.object.name for m in o.modifiers if m.type == "ARMATURE" and m.object],
                "deformed": {},
            }
            for o in meshes
        ]
        positions = {}
        for f in frames:
            scene.frame_set(int(round(first)) + f)
            bpy.context.view_layer.update()
            positions[str(f)] = {
                pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones
            }
            # Every 25th vertex of each mesh as the armature modifier deforms it (world frame).
            deps = bpy.context.evaluated_depsgraph_get()
            for o, m in zip(meshes, r["meshes"]):
                ev = o.evaluated_get(deps)
                me = ev.to_mesh()
                m["deformed"][str(f)] = [list(ev.matrix_world @ me.vertices[i].co) for i in range(0, len(me.vertices), 25)]
                ev.to_mesh_clear()
        r["positions"] = positions
    except Exception as e:  # noqa: BLE001 - every failure is a finding to report
        r["error"] = f"{type(e).__name__}: {e}"
    return r


def main():
    frames = [int(x) for x in sys.argv[1].split(",")]
    # The importer prints its progress on stdout: keep stdout for the JSON.
    with contextlib.redirect_stdout(sys.stderr):
        reports = [report(p, frames) for p in sys.argv[2:]]
    print(json.dumps(reports))


if __name__ == "__main__":
    main()
