"""``quadrig demo``: run every pipeline stage on the bundled husky example."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import trimesh

from ..examples import example_path
from ..io.gltf import write_skeleton_glb
from ..skeleton import ControlParams, apply_params, reference_skeleton
from ..skeleton.params_io import save_params


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the whole pipeline on the bundled husky example")
    p.add_argument("--out", metavar="DIR", default="quadrig-demo", help="output folder (default: ./quadrig-demo)")
    p.set_defaults(run=run)


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh_path = example_path("Husky.glb")
    t0 = time.perf_counter()
    rest = reference_skeleton()
    # Stage: size the reference skeleton to the mesh (its length along +Z).
    bounds = trimesh.load(mesh_path, force="scene").bounds
    P = rest.world_positions()
    scale = float((bounds[1, 2] - bounds[0, 2]) / (P[:, 2].max() - P[:, 2].min()))
    params = ControlParams.rest(rest, scale=scale)
    skel = apply_params(rest, params)
    save_params(out / "husky.params.json", params)
    write_skeleton_glb(out / "husky.skeleton.glb", skel)
    summary = {
        "mesh": str(mesh_path),
        "outputs": sorted(str(p) for p in out.iterdir() if p.is_file()),
        "scale": scale,
        "joints": skel.num_joints,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    print(json.dumps(summary, indent=1))
    return 0 if np.isfinite(scale) else 1
