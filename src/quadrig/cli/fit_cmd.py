"""``quadrig fit``: fit the skeleton to a mesh, automatically or from landmarks.

Joint positions are reported in the mesh file's own frame. ``-o`` writes a params
file (``.json``, loadable by ``quadrig skeleton --params``) or the fitted skeleton
as a GLB node hierarchy (``.glb``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..files.atomic import OutputPlan, atomic_write_text, reading

_OUT_SUFFIXES = (".json", ".glb")


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit the skeleton to a mesh (automatic, or from landmarks)")
    p.add_argument("mesh", metavar="MESH", help="mesh file: .glb, .gltf, .obj, .ply, .stl or .off")
    p.add_argument("--landmarks", metavar="L.json",
                   help="add these landmarks (and their optional \"weights\") to the automatic estimate")
    p.add_argument("--landmarks-only", action="store_true",
                   help="with --landmarks: fit the landmarks alone, without the mesh's estimate")
    p.add_argument("--up", metavar="AXIS", help="up axis of the file, e.g. +y or -z, or with --forward a direction X,Y,Z (default: detected)")
    p.add_argument("--forward", metavar="AXIS", help="forward (head) axis, e.g. +z or -x, or a direction X,Y,Z (default: detected)")
    p.add_argument("-o", "--out", metavar="OUT.json|OUT.glb", help="write the params (.json) or the skeleton (.glb)")
    p.add_argument("--truth", metavar="L.json",
                   help="compare with these joint positions (Table 1: ideal, actual, error)")
    p.add_argument("--report", metavar="DIR", help="write the error table and a PNG of three views into DIR")
    p.add_argument("--json", action="store_true", help='print {"params": {...}, "joints": {...}, "seconds": s}')
    p.set_defaults(run=run)


def run(args) -> int:
    # The fit stack is imported here, not when the CLI builds its parser for another command.
    from ..fit.auto import fit_auto
    from ..fit.landmarks import fit_landmarks, load_landmark_weights, load_landmarks
    from ..fit.orient import detect_orientation
    from ..fit.orient_confirm import orientation_lines
    from ..fit.report import truth_table
    from ..io.mesh import load_mesh
    from ..pipeline import check_landmarks, check_mesh_size
    from ..skeleton import reference_skeleton

    if args.out and Path(args.out).suffix.lower() not in _OUT_SUFFIXES:
        raise ValueError(f"-o: expected a .json (params) or .glb (skeleton) path, got {args.out!r}")
    if args.landmarks_only and not args.landmarks:
        raise ValueError("--landmarks-only: expected --landmarks L.json too")
    inputs = {"MESH": args.mesh, "--landmarks": args.landmarks, "--truth": args.truth}
    with OutputPlan({"-o": args.out}, inputs, dirs={"--report": args.report}):
        with reading("--truth", args.truth):
            truth = load_landmarks(args.truth) if args.truth else None
        with reading("--landmarks", args.landmarks):
            marks = load_landmarks(args.landmarks) if args.landmarks else None
            mark_w = load_landmark_weights(args.landmarks) if args.landmarks else None
        with reading("MESH", args.mesh):
            mesh = load_mesh(args.mesh, up=args.up, forward=args.forward)
        rest = reference_skeleton()
        if marks is not None:
            if args.landmarks_only:  # alone, they must fix the size and heading themselves
                check_landmarks(marks, mesh, f"--landmarks {args.landmarks!r}")
                fit = fit_landmarks(rest, marks, orientation=detect_orientation(mesh), regularization=1e-3)
            else:
                check_landmarks(marks, mesh, f"--landmarks {args.landmarks!r}", alone=False)
                fit = fit_auto(mesh, rest, landmarks=marks, landmark_weights=mark_w)
        else:
            check_mesh_size(mesh, "MESH")
            fit = fit_auto(mesh, rest)
        table = truth_table(fit, truth) if truth is not None else None
        if args.out and Path(args.out).suffix.lower() == ".glb":
            from ..io.gltf import write_skeleton_glb  # pygltflib: only for a .glb output

            write_skeleton_glb(args.out, fit.skeleton)
        elif args.out:
            from ..skeleton.params_io import params_document

            doc = params_document(fit.params)
            doc["units"] = "mesh units"
            atomic_write_text(args.out, json.dumps(doc, indent=2) + "\n")
        if args.report:
            from ..fit.report import write_report

            write_report(args.report, mesh, fit, truth)
    for line in orientation_lines(fit.orientation, args.mesh):
        print(line, file=sys.stderr)
    if args.json:
        json.dump(fit.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        how = "landmarks" if marks is not None else "automatic"
        print(f"{args.mesh}: {how} fit, {fit.orientation.describe()}, {fit.seconds:.3f} s; "
              f"targets Σe = {fit.total_sum:.6g}, E = {fit.total_rss:.6g}")
        if table is not None:
            print(table)
    return 0
