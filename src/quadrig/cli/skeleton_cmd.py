"""``quadrig skeleton``: write the (fitted) skeleton as a glTF node hierarchy or JSON."""

from __future__ import annotations

import json
import sys

from ..files.atomic import OutputPlan, reading


def add_parser(sub) -> None:
    p = sub.add_parser("skeleton", help="reference skeleton reshaped by a params file")
    p.add_argument("--params", metavar="P.json", help="params file (default: the rest values)")
    p.add_argument("-o", "--out", metavar="skel.glb", help="write the skeleton as a GLB node hierarchy")
    p.add_argument("--json", action="store_true", help='print {"params": {...}, "joints": {name: [x, y, z]}}')
    p.set_defaults(run=run)


def run(args) -> int:
    # The skeleton and glTF stacks are imported here, not when the CLI builds its parser for another command.
    from ..io.gltf import write_skeleton_glb
    from ..skeleton import apply_params, reference_skeleton, rest_params
    from ..skeleton.params_io import load_params

    rest = reference_skeleton()
    with OutputPlan({"-o": args.out}, {"--params": args.params}):
        with reading("--params", args.params):
            params = load_params(args.params, rest) if args.params else rest_params(rest)
        skel = apply_params(rest, params)
        if args.out:
            write_skeleton_glb(args.out, skel)
    if args.json:
        json.dump({"params": params.to_dict(), "joints": skel.joint_dict()}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    elif not args.out:
        for name, pos in skel.joint_dict().items():
            print(f"{name:<14} {pos[0]: .6f} {pos[1]: .6f} {pos[2]: .6f}")
    return 0
