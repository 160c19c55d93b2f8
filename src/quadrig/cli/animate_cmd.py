"""``quadrig animate``: add a gait (or keyframed IK) clip to a rigged GLB.

    quadrig animate RIGGED.glb [--gait G] [--speed V] [--duration S] [--path P]
                    [--terrain FILE] [--fps N] [--in-place] [--name NAME] [--look-at X,Y,Z]
                    -o OUT.glb [--bvh OUT.bvh] [--footfall OUT.png] [--sheet OUT.png] [--json]
    quadrig animate RIGGED.glb --keys spec.json -o OUT.glb [...]

The skeleton is read back from the GLB's joint nodes (names, parents, local TRS), so
any GLB with quadrig's joint names works: ``quadrig rig`` output or
``quadrig skeleton -o``. The clip is made in the canonical frame (paws on the
ground, facing +Z) and written in the file's. The output is written atomically and
never replaces the input.
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np

from ..files.atomic import OutputPlan, reading
from ._common import add_limit_options, limits_from

__all__ = ["add_parser", "run", "parse_speed"]

# Squares of larger speeds (the Froude number) overflow float64; any real speed is far below it.
_MAX_SPEED = 1e100


def add_parser(sub) -> None:
    p = sub.add_parser("animate", help="add a gait or keyframed clip to a rigged GLB",
                       description="Generate a gait with planted feet (or bake a keyframed IK spec) for the "
                                   "skeleton of RIGGED.glb and write it as a glTF animation.")
    p.add_argument("rigged", metavar="RIGGED.glb", help="GLB whose joint nodes carry quadrig's joint names")
    p.add_argument("-o", "--out", metavar="OUT.glb", required=True, help="output GLB (input plus the new clip)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--gait", metavar="G", default="auto",
                     help="walk, amble, trot, pace, canter, transverse_gallop, rotary_gallop (gallop), bound, "
                          "pronk, or auto (chosen by Froude number; default)")
    src.add_argument("--keys", metavar="spec.json", help="keyframed IK targets (JSON spec) instead of a gait")
    p.add_argument("--speed", metavar="V", default="1.0",
                   help="speed in file units per second, or V0:V1 for a ramp over the clip (default 1.0)")
    p.add_argument("--duration", metavar="S", type=float, default=4.0, help="seconds (default 4)")
    p.add_argument("--path", metavar="P", default="straight",
                   help="straight[:DEG] | circle:RADIUS (negative: turn right) | waypoints:x,z;x,z;...")
    p.add_argument("--terrain", metavar="FILE", help="ground: a mesh file or an .npz heightfield (x, z, heights)")
    p.add_argument("--fps", metavar="N", type=float, default=None, help="frames per second (default 60; keys: spec's)")
    p.add_argument("--in-place", action="store_true", help="a seamless treadmill cycle instead of root motion")
    p.add_argument("--name", metavar="NAME", help="clip name (default: the gait or the spec's name)")
    p.add_argument("--look-at", metavar="X,Y,Z", help="a point (file frame) the head looks at while it moves")
    p.add_argument("--units-per-metre", metavar="U", type=float, default=1.0,
                   help="file units per metre, for gravity in the Froude number (default 1)")
    p.add_argument("--bvh", metavar="OUT.bvh", help="also write the clip as BVH")
    p.add_argument("--footfall", metavar="OUT.png", help="also draw the footfall (Hildebrand) diagram")
    p.add_argument("--sheet", metavar="OUT.png", help="also draw a side-view contact sheet (8 phases of one stride)")
    p.add_argument("--json", action="store_true", help="print the motion metrics as JSON")
    add_limit_options(p)
    p.set_defaults(run=run)


def parse_speed(text: str):
    """``"1.5"`` → 1.5; ``"0.5:3"`` → a ramp marker (v0, v1)."""
    a, sep, b = str(text).partition(":")
    try:
        v = (float(a), float(b)) if sep else float(a)
    except ValueError:
        raise ValueError(f"--speed: expected a number or V0:V1, got {text!r}") from None
    vals = v if sep else (v,)
    if any(not (0 < x < _MAX_SPEED) for x in vals):
        raise ValueError(f"--speed: expected speeds > 0 and below {_MAX_SPEED:g}, got {text!r}")
    return v


def _options(args):
    """Check every option before any file is read; return (speed, look_at or None)."""
    if args.fps is not None and not (1 <= args.fps <= 1000):
        raise ValueError(f"--fps: expected frames per second in [1, 1000], got {args.fps:g}")
    if not (args.units_per_metre > 0 and np.isfinite(args.units_per_metre)):
        raise ValueError(f"--units-per-metre: expected a number > 0, got {args.units_per_metre:g}")
    if args.keys:
        return None, None
    v = parse_speed(args.speed)
    if not (args.duration > 0 and np.isfinite(args.duration)):
        raise ValueError(f"--duration: expected seconds > 0, got {args.duration:g}")
    speed = [(0.0, v[0]), (args.duration, v[1])] if isinstance(v, tuple) else v
    look = None
    if args.look_at:
        try:
            look = np.array([float(c) for c in args.look_at.split(",")])
        except ValueError:
            raise ValueError(f"--look-at: expected X,Y,Z numbers, got {args.look_at!r}") from None
        if look.shape != (3,) or not np.isfinite(look).all():
            raise ValueError(f"--look-at: expected three finite numbers X,Y,Z, got {args.look_at!r}")
    return speed, look


def run(args) -> int:
    speed, look = _options(args)
    inputs = {"RIGGED.glb": args.rigged, "--keys": args.keys, "--terrain": args.terrain}
    outputs = {"-o": args.out, "--bvh": args.bvh, "--footfall": args.footfall, "--sheet": args.sheet}
    with limits_from(args), OutputPlan(outputs, inputs):
        doc = _animate(args, speed, look)
    if args.json:  # after the outputs are in place
        json.dump(doc, sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0


def _animate(args, speed, look) -> dict:
    """Make the clip and write every output (staged in the active plan); the JSON summary."""
    # The animation and glTF stacks are imported here, not when the CLI builds its parser for another command.
    from ..anim.frame import clip_to_file, terrain_to_canonical, to_canonical
    from ..anim.gait import generate_gait
    from ..anim.keys import bake_keys, keys_to_canonical, load_keys
    from ..anim.metrics import footfall_diagram, motion_metrics
    from ..anim.path import parse_path
    from ..anim.terrain import load_terrain
    from ..io.bvh import write_bvh
    from ..io.gltf_anim import add_clips_to_glb, read_glb_skeleton

    with reading("RIGGED.glb", args.rigged):
        glb = read_glb_skeleton(args.rigged)
        try:
            skel, frame = to_canonical(glb.animation_rest)
        except ValueError as e:
            raise ValueError(f"RIGGED.glb {args.rigged!r}: {e}") from None
    root = skel.names[[j for j, p in enumerate(skel.parents) if p < 0][0]]
    terrain = None
    if args.terrain:
        with reading("--terrain", args.terrain):
            terrain = terrain_to_canonical(load_terrain(args.terrain), frame)
    if args.keys:
        with reading("--keys", args.keys):
            spec = keys_to_canonical(load_keys(args.keys), frame)  # positions are given in the file's frame
        res = bake_keys(skel, spec, fps=args.fps)
        clip, targets, info = res.clip, res.paw_targets, {"source": "keys", "spec": args.keys}
        if args.name:
            from ..anim.clip import Clip

            clip = Clip(args.name, clip.duration, clip.tracks, clip.ground_velocity, clip.loop)
    else:
        if look is not None:
            look = frame.R_file_canon.T @ (look - frame.origin)  # into the canonical frame
        res = generate_gait(skel, args.gait, speed, args.duration, fps=60.0 if args.fps is None else args.fps,
                            path=parse_path(args.path), terrain=terrain, in_place=args.in_place, name=args.name,
                            units_per_metre=args.units_per_metre, look_at=look)
        clip, targets = res.clip, res.paw_targets
        p = res.params
        if res.slowed:  # printed by the CLI's warning handler as one "quadrig animate: warning: ..." line
            warnings.warn(f"the legs cannot reach the {p.gait} stride at {p.requested_speed:g} units/s; "
                          f"the clip runs at {float(res.speed.min()):g} units/s with the full stride", stacklevel=2)
        info = {"source": "gait", "gait": p.gait, "speed": p.speed, "froude": p.froude, "duty_factor": p.duty,
                "duty_factor_fore": p.duty_fore,
                "stride_frequency_hz": p.frequency, "stride_length": p.stride, "stride_length_fit": p.stride_fit,
                "slowed_by_reach": bool(res.slowed), "requested_speed": p.requested_speed,
                "stance": list(p.stance), "reach": list(p.reach),
                "gaits_used": sorted(set(res.gait.tolist()))}
    metrics = motion_metrics(clip, skel, terrain, paw_targets=targets)
    file_clip = clip_to_file(clip, frame, root)
    add_clips_to_glb(args.rigged, [file_clip], args.out)
    if args.bvh:
        write_bvh(args.bvh, file_clip, glb.animation_rest)
    if args.footfall:
        footfall_diagram(metrics, args.footfall, title=f"{clip.name}: footfalls (LH, LF, RH, RF)")
    if args.sheet:
        _write_sheet(args, clip, skel, frame)
    return {"clip": clip.name, "duration": clip.duration, "frames": metrics.frames, "out": args.out, **info,
            "reached": bool(res.reached), "residual": float(res.residual),
            "metrics": metrics.to_dict()}


def _write_sheet(args, clip, skel, frame) -> None:
    """The contact sheet of ``clip`` (canonical frame) with the GLB's skinned mesh, or its bones alone."""
    from ..anim.sheet import SheetMesh, contact_sheet
    from ..io.gltf_read import read_rig
    from ..io.mesh import load_mesh

    mesh = load_mesh(args.rigged)
    try:
        rig = read_rig(args.rigged, mesh, clips=False)
    except ValueError:  # a skeleton-only GLB: the sheet shows the bones
        rig = None
    sheet_mesh = None
    if rig is not None and rig.weights is not None and len(mesh.faces):
        Rc, o = frame.R_file_canon, frame.origin
        M_inv = np.eye(4)
        M_inv[:3, :3], M_inv[:3, 3] = Rc, o  # canonical → file
        J = skel.num_joints
        W = np.zeros((len(mesh.vertices), J))
        IB = np.broadcast_to(np.eye(4), (J, 4, 4)).copy()
        dense = rig.weights.dense()
        for c, name in enumerate(rig.names):
            if skel.has(name):
                W[:, skel.index(name)] += dense[:, c]
                IB[skel.index(name)] = rig.inverse_bind[c] @ M_inv
        sheet_mesh = SheetMesh((np.asarray(mesh.vertices) - o) @ Rc, np.asarray(mesh.faces), W, IB)
    contact_sheet(clip, skel, args.sheet, mesh=sheet_mesh, title=f"{clip.name}, seen from the left")
