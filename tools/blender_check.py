"""Blender driver for quadrig's checks and benchmarks; run it with the bpy venv's Python.

    .venv-blender/bin/python tools/blender_check.py check FILE.glb [--pose POSE.json]
    .venv-blender/bin/python tools/blender_check.py autoweights FILE.glb [--bones B.json] [--workarounds]

Both print one JSON object on stdout (after a ``@@JSON@@`` marker line, since bpy
prints its own messages to stdout). Every position is given back in glTF's frame
(+Y up): Blender's importer turns glTF (x, y, z) into Blender (x, -z, y).

``check`` imports the GLB and reports the armature, its bones, the mesh's vertex
groups and the rest vertex positions. With ``--pose`` (JSON ``{"rotations": {joint:
[x, y, z, w]}}``, new *glTF local* rotations of those joint nodes) it poses the
armature so each joint gets the world transform glTF forward kinematics gives,
and reports the deformed vertices (Blender's armature modifier).

``autoweights`` imports an artist-rigged GLB, throws away the artist's weights and
parents the mesh to the armature with Blender's automatic weights (bone heat,
``ARMATURE_AUTO``), as a user would (``--repeats N``: N times, the fastest reported). ``--bones`` (JSON list of names) limits the
deforming bones to those; ``--workarounds`` first applies the usual fixes (apply
transforms, merge by distance). It reports the seconds spent in the operator,
whether Blender said "failed to find solution", the vertices left unweighted, and
every vertex's position and bone weights.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import struct
import sys
import tempfile
import time

import numpy as np

# glTF (x, y, z) -> Blender (x, -z, y)
C = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
C_INV = np.linalg.inv(C)


def _to_gltf(points: np.ndarray) -> np.ndarray:
    return points @ C_INV[:3, :3].T


def _glb_json(path: str) -> dict:
    with open(path, "rb") as f:
        data = f.read()
    magic, _, _ = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        with open(path) as f:
            return json.load(f)
    n, kind = struct.unpack_from("<I4s", data, 12)
    return json.loads(data[20:20 + n])


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def _local(node: dict, rotation=None) -> np.ndarray:
    if "matrix" in node and rotation is None:
        return np.array(node["matrix"], float).reshape(4, 4).T
    M = np.eye(4)
    M[:3, :3] = _quat_matrix(rotation if rotation is not None else node.get("rotation", [0, 0, 0, 1]))
    M[:3, :3] = M[:3, :3] * np.array(node.get("scale", [1, 1, 1]), float)[None, :]
    M[:3, 3] = node.get("translation", [0, 0, 0])
    return M


def _world_matrices(doc: dict, rotations: dict) -> dict:
    """glTF world matrix of every node (by name), with some local rotations replaced."""
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    out: dict[int, np.ndarray] = {}

    def world(i):
        if i not in out:
            L = _local(nodes[i], rotations.get(nodes[i].get("name")))
            out[i] = L if i not in parent else world(parent[i]) @ L
        return out[i]

    return {nodes[i].get("name"): world(i) for i in range(len(nodes))}


def _reset_and_import(path: str):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    arm = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    # Skinned meshes only: the importer also adds a mesh for its bone display shape.
    meshes = [o for o in bpy.context.scene.objects
              if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    return bpy, arm, meshes


def _mesh_world_vertices(bpy, ob) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.zeros(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    M = np.array(ev.matrix_world)
    ev.to_mesh_clear()
    return _to_gltf(co @ M[:3, :3].T + M[:3, 3])


def _mesh_data_world_vertices(ob) -> np.ndarray:
    """Vertex positions of the mesh data (no modifiers, so no pose), glTF frame."""
    co = np.zeros(len(ob.data.vertices) * 3)
    ob.data.vertices.foreach_get("co", co)
    M = np.array(ob.matrix_world)
    return _to_gltf(co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3])


def _group_weights(ob) -> tuple[list[str], list[list[list]]]:
    names = [g.name for g in ob.vertex_groups]
    per_vertex = [[[names[g.group], float(g.weight)] for g in v.groups if g.weight > 0] for v in ob.data.vertices]
    return names, per_vertex


def cmd_check(args) -> dict:
    bpy, arms, meshes = _reset_and_import(args.file)
    if len(arms) != 1:
        raise SystemExit(f"expected one armature, found {len(arms)}")
    arm = arms[0]
    out = {"armature": arm.name, "bones": [b.name for b in arm.data.bones], "meshes": []}
    for ob in meshes:
        groups, _ = _group_weights(ob)
        weighted = sorted({ob.vertex_groups[g.group].name for v in ob.data.vertices for g in v.groups if g.weight > 0})
        mods = [m.type for m in ob.modifiers]
        out["meshes"].append({"name": ob.name, "vertex_groups": groups, "weighted_groups": weighted,
                              "modifiers": mods, "rest": _mesh_world_vertices(bpy, ob).tolist()})
    if args.pose:
        with open(args.pose) as f:
            rotations = json.load(f)["rotations"]
        doc = _glb_json(args.file)
        rest = _world_matrices(doc, {})
        posed = _world_matrices(doc, rotations)
        A = np.array(arm.matrix_world)
        A_inv = np.linalg.inv(A)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.mode_set(mode="POSE")
        # Parents first: setting pose_bone.matrix reads the parent's current pose.
        def depth(b):
            return 0 if b.parent is None else 1 + depth(b.parent)

        for pb in sorted(arm.pose.bones, key=depth):
            if pb.name not in rest:
                continue
            D = posed[pb.name] @ np.linalg.inv(rest[pb.name])  # world delta, glTF frame
            D_arm = A_inv @ C @ D @ C_INV @ A
            from mathutils import Matrix

            pb.matrix = Matrix((D_arm @ np.array(pb.bone.matrix_local)).tolist())
            bpy.context.view_layer.update()
        bpy.ops.object.mode_set(mode="OBJECT")
        for m, ob in zip(out["meshes"], meshes):
            m["posed"] = _mesh_world_vertices(bpy, ob).tolist()
    return out


@contextlib.contextmanager
def _capture_fd(fd: int):
    """Capture a file descriptor (Blender's C code writes operator reports there)."""
    saved = os.dup(fd)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        buf = io.StringIO()
        try:
            yield buf
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            buf.write(tmp.read().decode("utf-8", "replace"))


def _bone_segments(arm) -> dict:
    """{bone: [head, tail]} rest positions in the world, glTF frame, deforming bones only."""
    A = np.array(arm.matrix_world)
    out = {}
    for b in arm.data.bones:
        if b.use_deform:
            ht = np.array([list(b.head_local), list(b.tail_local)]) @ A[:3, :3].T + A[:3, 3]
            out[b.name] = _to_gltf(ht).tolist()
    return out


def _unskin(ob) -> None:
    """Throw a mesh's skinning away: no groups, no modifier, no parent (same placement)."""
    M = ob.matrix_world.copy()
    ob.parent = None
    ob.matrix_world = M
    ob.vertex_groups.clear()
    for m in list(ob.modifiers):
        ob.modifiers.remove(m)


def cmd_autoweights(args) -> dict:
    bpy, arms, meshes = _reset_and_import(args.file)
    if len(arms) != 1 or not meshes:
        raise SystemExit(f"expected one armature and a mesh, found {len(arms)} armatures and {len(meshes)} meshes")
    arm = arms[0]
    keep = set(json.load(open(args.bones))) if args.bones else None
    for b in arm.data.bones:
        if keep is not None:
            b.use_deform = b.name in keep
    for ob in meshes:
        _unskin(ob)
    bpy.ops.object.select_all(action="DESELECT")
    if len(meshes) > 1:
        for ob in meshes:
            ob.select_set(True)
        bpy.context.view_layer.objects.active = meshes[0]
        bpy.ops.object.join()
    ob = bpy.context.view_layer.objects.active if len(meshes) > 1 else meshes[0]
    merged = 0
    if args.workarounds:
        bpy.ops.object.select_all(action="DESELECT")
        ob.select_set(True)
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
        n0 = len(ob.data.vertices)
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.mesh.remove_doubles(threshold=1e-4)
        bpy.ops.object.mode_set(mode="OBJECT")
        merged = n0 - len(ob.data.vertices)
    times, cpu, log = [], [], ""
    for k in range(max(1, args.repeats)):
        if k:  # start again from an unparented, unweighted mesh
            _unskin(ob)
        bpy.ops.object.select_all(action="DESELECT")
        ob.select_set(True)
        arm.select_set(True)
        bpy.context.view_layer.objects.active = arm
        with _capture_fd(1) as out1, _capture_fd(2) as out2:
            t0, c0 = time.perf_counter(), time.process_time()
            result = bpy.ops.object.parent_set(type="ARMATURE_AUTO")
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        log += out1.getvalue() + out2.getvalue()
    seconds = min(times)
    _, per_vertex = _group_weights(ob)
    unweighted = sum(1 for v in per_vertex if not v)
    return {
        "seconds": seconds,
        "cpu_seconds": min(cpu),  # all of Blender's threads; less sensitive to a busy machine than wall time
        "result": sorted(result),
        "failed_to_find_solution": "failed to find solution" in log.lower(),
        "log": log[-2000:],
        "vertices": len(per_vertex),
        "merged_vertices": merged,
        "unweighted": unweighted,
        "bone_segments": _bone_segments(arm),
        "positions": _mesh_data_world_vertices(ob).tolist() if not args.no_positions else None,
        "weights": per_vertex if not args.no_positions else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("file")
    c.add_argument("--pose")
    a = sub.add_parser("autoweights")
    a.add_argument("file")
    a.add_argument("--bones")
    a.add_argument("--workarounds", action="store_true")
    a.add_argument("--no-positions", action="store_true")
    a.add_argument("--repeats", type=int, default=1, help="run the operator this many times, report the fastest")
    args = ap.parse_args()
    out = cmd_check(args) if args.cmd == "check" else cmd_autoweights(args)
    sys.stdout.write("\n@@JSON@@\n" + json.dumps(out) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
