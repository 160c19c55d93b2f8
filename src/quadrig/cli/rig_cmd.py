"""``quadrig rig``: fit the skeleton (or keep the file's own), compute skin weights, write a rigged GLB.

    quadrig rig MESH -o OUT.glb [--landmarks L.json | --params P.json | --keep-skeleton]
                [--up AXIS] [--forward AXIS] [--json]

Without a fit option the skeleton is fitted automatically. ``--keep-skeleton``
re-weights the artist skeleton of a skinned glTF instead of fitting ours. The output
is written atomically and never replaces the input.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from ..files.atomic import OutputPlan, reading

__all__ = ["add_parser", "run"]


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
    p.add_argument("--up", metavar="AXIS", help="up axis of the file (+y, -z, ..., or with --forward a direction X,Y,Z), default: detected")
    p.add_argument("--forward", metavar="AXIS", help="forward axis of the file (or a direction X,Y,Z), default: detected")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(run=run)


def run(args) -> int:
    # The fit, skin and glTF stacks are imported here, not when the CLI builds its parser for another command.
    from ..fit.orient import detect_orientation
    from ..fit.orient_confirm import confidence_json, orientation_lines
    from ..io.gltf import write_rigged_glb
    from ..io.mesh import load_mesh
    from ..pipeline import rig_mesh

    src = Path(args.mesh)
    out = Path(args.out)
    if out.suffix.lower() != ".glb":
        raise ValueError(f"--out: expected a .glb file name, got {str(out)!r}")
    inputs = {"MESH": src, "--landmarks": args.landmarks, "--params": args.params}
    with OutputPlan({"-o": out}, inputs):
        with reading("MESH", src):
            mesh = load_mesh(src, up=args.up, forward=args.forward)
        mode = ("keep-skeleton" if args.keep_skeleton else "landmarks" if args.landmarks
                else "params" if args.params else "auto")
        with reading("--landmarks" if args.landmarks else "--params", args.landmarks or args.params):
            res = rig_mesh(mesh, mode, landmarks=args.landmarks, params=args.params, up=args.up,
                           forward=args.forward)
        t = time.perf_counter()
        write_rigged_glb(out, mesh, res.skeleton, res.weights, standing=res.standing)
        write_seconds = time.perf_counter() - t
    # The orientation the skeleton was placed by (the artist's own skeleton needs none).
    orient = (res.fit.orientation if res.fit is not None
              else detect_orientation(mesh, args.up, args.forward) if mode == "params" else None)
    if orient is not None:
        for line in orientation_lines(orient, str(src)):
            print(line, file=sys.stderr)
    summary = {
        "mesh": str(src), "out": str(out), "mode": mode,
        "vertices": mesh.num_vertices, "faces": int(len(mesh.faces)), "joints": res.skeleton.num_joints,
        "weighted_joints": int(len(np.unique(res.weights.indices[res.weights.weights > 0]))),
        "components": res.weights.components, "blind_components": res.weights.blind_components,
        "fallback_vertices": res.weights.fallback_vertices,
        "seconds": {"fit": round(res.fit_seconds, 3), "weights": round(res.weight_seconds, 3),
                    "write": round(write_seconds, 3)},
        **(confidence_json(orient) if orient is not None else {}),
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{out}: {summary['vertices']} vertices, {summary['joints']} joints "
              f"({summary['weighted_joints']} weighted), {summary['components']} component(s); "
              f"fit {res.fit_seconds:.2f} s, weights {res.weight_seconds:.2f} s ({mode})")
    return 0
