"""``quadrig demo``: run every pipeline stage on the bundled husky example."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..examples import example_path
from ..fit.auto import fit_auto
from ..io.gltf import write_rigged_glb, write_skeleton_glb
from ..io.mesh import load_mesh
from ..skeleton import reference_skeleton
from ..skeleton.params_io import save_params
from ..skin import skin_weights


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the whole pipeline on the bundled husky example")
    p.add_argument("--out", metavar="DIR", default="quadrig-demo", help="output folder (default: ./quadrig-demo)")
    p.set_defaults(run=run)


def _animate(rigged: Path, out: Path, bvh: Path) -> dict:
    """Add walk, trot and rotary-gallop clips to ``rigged``; returns each clip's foot skating and duty factor."""
    from ..anim.frame import clip_to_file, to_canonical
    from ..anim.gait import G, generate_gait, hip_height
    from ..anim.metrics import motion_metrics
    from ..io.bvh import write_bvh
    from ..io.gltf_anim import add_clips_to_glb, read_glb_skeleton

    glb = read_glb_skeleton(rigged)
    canon, frame = to_canonical(glb.skeleton)
    h = hip_height(canon)
    upm = h / 0.5  # the mesh has no units: take the husky's hip as 0.5 m high
    clips, report = [], {}
    for name, gait, fr in (("walk", "walk", 0.15), ("trot", "trot", 0.8), ("gallop", "rotary_gallop", 3.5)):
        res = generate_gait(canon, gait, (fr * G * upm * h) ** 0.5, 3.0, name=name, units_per_metre=upm)
        m = motion_metrics(res.clip, canon, paw_targets=res.paw_targets)
        report[name] = {"foot_skating_per_hip_height": round(m.foot_skating_hip, 7),
                        "duty_factor": round(float(np.nanmean(m.duty)), 3)}
        clips.append(clip_to_file(res.clip, frame, canon.names[0]))
    add_clips_to_glb(rigged, clips, out)
    write_bvh(bvh, clips[0], glb.skeleton)
    return report


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh_path = example_path("Husky.glb")
    t0 = time.perf_counter()
    rest = reference_skeleton()
    # Stage: fit the reference skeleton to the mesh automatically (no landmarks).
    mesh = load_mesh(mesh_path)
    fit = fit_auto(mesh, rest)
    params, skel = fit.params, fit.skeleton  # skeleton in the mesh file's frame
    scale = params.scale
    save_params(out / "husky.params.json", params)
    write_skeleton_glb(out / "husky.skeleton.glb", skel)
    # Stage: automatic skin weights on the fitted bones, then the rigged GLB.
    joint_index, heads, tails = skel.bone_segments()
    weights = skin_weights(mesh.vertices, mesh.faces, heads, tails).to_joints(joint_index, skel.num_joints)
    write_rigged_glb(out / "husky.rigged.glb", mesh, skel, weights, inputs=[mesh_path])
    # Stage: walk, trot and gallop clips (planted feet, IK legs) added to the rigged GLB.
    anim = _animate(out / "husky.rigged.glb", out / "husky.animated.glb", out / "husky.walk.bvh")
    summary = {
        "mesh": str(mesh_path),
        "outputs": sorted(str(p) for p in out.iterdir() if p.is_file()),
        "scale": scale,
        "joints": skel.num_joints,
        "clips": anim,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    print(json.dumps(summary, indent=1))
    return 0 if np.isfinite(scale) else 1
