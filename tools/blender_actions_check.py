"""Import a GLB with Blender and report its animations as Blender actions.

    .venv-blender/bin/python tools/blender_actions_check.py FILE.glb [--sample ACTION:SECONDS ...]

Prints one JSON object after a ``@@JSON@@`` marker line (bpy prints its own
messages to stdout)::

    {"fps": 24, "armatures": ["..."], "bones": 38,
     "actions": [{"name": "...", "frame_range": [a, b], "fcurves": n}],
     "samples": [{"action": "...", "time": t, "heads": {bone: [x, y, z]}}]}

``--sample`` plays that action on the armature at that time and reports every pose
bone's head in world space, converted back to glTF's frame (Blender's importer maps
glTF (x, y, z) to Blender (x, -z, y)), so a test can compare Blender's playback with
quadrig's forward kinematics.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys


def _fcurve_count(action) -> int:
    n = len(getattr(action, "fcurves", []) or [])
    for layer in getattr(action, "layers", []) or []:  # Blender 4.4+ layered actions
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", []) or []:
                n += len(bag.fcurves)
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--sample", action="append", default=[], metavar="ACTION:SECONDS")
    args = ap.parse_args(argv)
    import bpy

    with contextlib.redirect_stdout(io.StringIO()):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=args.file)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    out = {
        "fps": fps,
        "armatures": [a.name for a in arms],
        "bones": sum(len(a.data.bones) for a in arms),
        "actions": [{"name": a.name, "frame_range": [float(a.frame_range[0]), float(a.frame_range[1])],
                     "fcurves": _fcurve_count(a)} for a in bpy.data.actions],
        "samples": [],
    }
    for spec in args.sample:
        name, _, t = spec.rpartition(":")
        arm = arms[0]
        act = next((a for a in bpy.data.actions if a.name == name or a.name.startswith(name + "_")), None)
        if act is None:
            raise SystemExit(f"no action named {name!r}")
        ad = arm.animation_data or arm.animation_data_create()
        for track in list(ad.nla_tracks):  # play this action alone
            track.mute = True
        ad.action = act
        if hasattr(ad, "action_suitable_slots") and ad.action_suitable_slots:
            ad.action_slot = ad.action_suitable_slots[0]
        scene.frame_set(int(float(t) * fps), subframe=float(t) * fps % 1.0)
        M = arm.matrix_world
        heads = {}
        for pb in arm.pose.bones:
            h = M @ pb.head
            heads[pb.name] = [float(h.x), float(h.z), float(-h.y)]  # Blender (x, y, z) -> glTF (x, z, -y)
        out["samples"].append({"action": act.name, "time": float(t), "heads": heads})
    sys.stdout.write("@@JSON@@\n" + json.dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
