"""``quadrig rig``: fit the skeleton (or keep the file's own), compute skin weights, write a rigged GLB.

    quadrig rig MESH -o OUT.glb [--landmarks L.json | --params P.json | --keep-skeleton]
                [--up AXIS] [--forward AXIS] [--json]

Without a fit option the skeleton is fitted automatically. ``--keep-skeleton``
re-weights the artist skeleton of a skinned glTF instead of fitting ours. The output
is written atomically and never replaces the input.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..io.gltf import write_rigged_glb
from ..io.mesh import load_mesh
from ..skeleton import Skeleton, apply_params, reference_skeleton
from ..skin import BoneHeatSolver, SkinWeights

__all__ = ["add_parser", "run", "RigResult", "rig_mesh", "skeleton_from_rig"]


def add_parser(sub) -> None:
    p = sub.add_parser("rig", help="fit, skin and write a rigged GLB",
                       description="Fit the skeleton to MESH (automatically by default), compute automatic skin "
                                   "weights and write a rigged glTF binary.")
    p.add_argument("mesh", metavar="MESH", help="input mesh (.glb, .gltf, .obj, .ply, .stl, .off)")
    p.add_argument("-o", "--out", metavar="OUT.glb", required=True, help="output GLB file")
    fit = p.add_mutually_exclusive_group()
    fit.add_argument("--landmarks", metavar="L.json", help="fit to landmark joint positions (file frame)")
    fit.add_argument("--params", metavar="P.json", help="use these control parameters (placed on the mesh)")
    fit.add_argument("--keep-skeleton", action="store_true", help="re-weight the file's own artist skeleton")
    p.add_argument("--up", metavar="AXIS", help="up axis of the file (+y, -z, ...), default: detected")
    p.add_argument("--forward", metavar="AXIS", help="forward axis of the file, default: detected")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(run=run)


@dataclass(frozen=True)
class RigResult:
    """What `rig_mesh` made.

    Attributes
    ----------
    skeleton : Skeleton in the file frame (bind pose), the joints written to the GLB.
    weights : SkinWeights indexed by the skeleton's joints.
    mode : str, "auto", "landmarks", "params" or "keep-skeleton".
    fit_seconds, weight_seconds : float, wall times of the two stages.
    """

    skeleton: Skeleton
    weights: SkinWeights
    mode: str
    fit_seconds: float
    weight_seconds: float


def skeleton_from_rig(rig) -> tuple[Skeleton, np.ndarray]:
    """A `Skeleton` (parents first) with the bind pose of an `ArtistRig`.

    Scale in the bind transforms is dropped (joint positions and orientations are
    kept). Returns the skeleton and ``order``: skeleton joint k is rig joint ``order[k]``.
    """
    J = rig.num_joints
    depth = np.zeros(J, dtype=np.int64)
    for j in range(J):
        a = rig.parents[j]
        while a >= 0:
            depth[j] += 1
            a = rig.parents[a]
    order = np.argsort(depth, kind="stable")
    where = np.empty(J, dtype=np.int64)
    where[order] = np.arange(J)
    U, _, Vt = np.linalg.svd(rig.T_bind[:, :3, :3])
    R = U @ Vt
    R[np.linalg.det(R) < 0] *= -1  # mirrored bind matrices: keep a proper rotation
    P = rig.T_bind[:, :3, 3]
    parents, t, q = [], np.zeros((J, 3)), np.zeros((J, 4))
    for k, j in enumerate(order):
        p = rig.parents[j]
        if p < 0:
            parents.append(-1)
            t[k], Rl = P[j], R[j]
        else:
            parents.append(int(where[p]))
            t[k], Rl = R[p].T @ (P[j] - P[p]), R[p].T @ R[j]
        q[k] = Rotation.from_matrix(Rl).as_quat()
    return Skeleton(tuple(rig.names[j] for j in order), tuple(parents), t, q), order


def _place_params(mesh, params_path, up, forward) -> Skeleton:
    from ..fit.landmarks import place_skeleton
    from ..fit.orient import detect_orientation
    from ..skeleton.params_io import load_params

    rest = reference_skeleton()
    params = load_params(params_path, rest)
    sk = apply_params(rest, params)  # canonical: stands on y = 0, faces +Z
    orient = detect_orientation(mesh, up, forward)
    P = sk.world_positions()
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    # Canonical mesh frame: bounding box centred on x = z = 0, floor y = 0.
    T_canon = np.eye(4)
    T_canon[:3, 3] = [-centre[0], 0.0, -centre[2]]
    T_file_canon = np.eye(4)
    T_file_canon[:3, :3] = orient.R_file_canon
    T_file_canon[:3, 3] = orient.t_file_canon
    return place_skeleton(sk, T_file_canon @ T_canon)


def rig_mesh(mesh, mode: str = "auto", landmarks=None, params=None, up=None, forward=None, progress=None) -> RigResult:
    """Fit (or read) a skeleton for ``mesh`` and compute its skin weights.

    Parameters
    ----------
    mesh : `quadrig.io.mesh.Mesh` (``load_mesh``).
    mode : "auto", "landmarks" (needs ``landmarks``, a JSON path), "params" (needs
        ``params``, a params JSON path) or "keep-skeleton" (the mesh's own glTF skin).
    up, forward : optional axis overrides for orientation detection.
    progress : passed to `BoneHeatSolver`.
    """
    t0 = time.perf_counter()
    if mode == "keep-skeleton":
        from ..io.gltf_read import read_rig

        if not mesh.path:
            raise ValueError("mesh: --keep-skeleton needs a mesh loaded from a skinned glTF file")
        rig = read_rig(mesh.path, mesh, clips=False)
        skeleton, order = skeleton_from_rig(rig)
        where = np.empty_like(order)
        where[order] = np.arange(len(order))
        bones = rig.bones()  # the deforming joints, along the artist's bone axes
        joint_index, heads, tails = where[bones.joint_index], bones.heads, bones.tails
    else:
        if mode == "landmarks":
            from ..fit.landmarks import fit_landmarks, load_landmarks
            from ..fit.orient import detect_orientation

            if landmarks is None:
                raise ValueError("landmarks: mode 'landmarks' needs a landmarks JSON path, got None")
            targets = load_landmarks(landmarks)
            skeleton = fit_landmarks(reference_skeleton(), targets,
                                     orientation=detect_orientation(mesh, up, forward)).skeleton
        elif mode == "params":
            if params is None:
                raise ValueError("params: mode 'params' needs a params JSON path, got None")
            skeleton = _place_params(mesh, params, up, forward)
        elif mode == "auto":
            from ..fit.auto import fit_auto

            skeleton = fit_auto(mesh, up=up, forward=forward).skeleton
        else:
            raise ValueError(f"mode: expected 'auto', 'landmarks', 'params' or 'keep-skeleton', got {mode!r}")
        joint_index, heads, tails = skeleton.bone_segments()
    t1 = time.perf_counter()
    w = BoneHeatSolver(mesh.vertices, mesh.faces, progress=progress).solve(heads, tails)
    w = w.to_joints(joint_index, skeleton.num_joints)
    return RigResult(skeleton, w, mode, t1 - t0, time.perf_counter() - t1)


def run(args) -> int:
    src = Path(args.mesh)
    out = Path(args.out)
    if out.suffix.lower() != ".glb":
        raise ValueError(f"--out: expected a .glb file name, got {str(out)!r}")
    mesh = load_mesh(src, up=args.up, forward=args.forward)
    mode = ("keep-skeleton" if args.keep_skeleton else "landmarks" if args.landmarks
            else "params" if args.params else "auto")
    res = rig_mesh(mesh, mode, landmarks=args.landmarks, params=args.params, up=args.up, forward=args.forward)
    t = time.perf_counter()
    write_rigged_glb(out, mesh, res.skeleton, res.weights, inputs=[src])
    write_seconds = time.perf_counter() - t
    summary = {
        "mesh": str(src), "out": str(out), "mode": mode,
        "vertices": mesh.num_vertices, "faces": int(len(mesh.faces)), "joints": res.skeleton.num_joints,
        "weighted_joints": int(len(np.unique(res.weights.indices[res.weights.weights > 0]))),
        "components": res.weights.components, "blind_components": res.weights.blind_components,
        "fallback_vertices": res.weights.fallback_vertices,
        "seconds": {"fit": round(res.fit_seconds, 3), "weights": round(res.weight_seconds, 3),
                    "write": round(write_seconds, 3)},
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{out}: {summary['vertices']} vertices, {summary['joints']} joints "
              f"({summary['weighted_joints']} weighted), {summary['components']} component(s); "
              f"fit {res.fit_seconds:.2f} s, weights {res.weight_seconds:.2f} s ({mode})")
    return 0
