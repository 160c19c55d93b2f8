"""Files turned off the animal's axes: the automatic fit of a scan that comes turned any way.

For each rigged model of ../shared/models and each pose below, the variant is fitted as
it is (its axes on the file's) and turned by random rotations (seeded), the turned file
both with `animal_axes` and with its axes taken as the animal's as before (the baseline,
same run); orientation detected every time. Printed per pose: the mean joint error over
the body length, axis-aligned against turned; how many turned fits find up within 10°
and the head end right, how many of the others went without the CLI's warning, and how
many right ones were warned about all the same (false alarms, with `animal_axes`); how
often `animal_axes` turns an axis-aligned file (it should not); CPU seconds of the fits
and of `animal_axes` alone on the axis-aligned files.

Run: ``.venv/bin/python benchmarks/bench_align.py [--turns K] [--poses P ...] [--models M ...]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
import variants as vr  # noqa: E402

from quadrig.fit.align import animal_axes  # noqa: E402
import quadrig.fit.auto as auto_mod  # noqa: E402
from quadrig.fit.auto import fit_auto  # noqa: E402
from quadrig.fit.orient_confirm import WARN_BELOW  # noqa: E402
from quadrig.geometry import mesh_from_arrays  # noqa: E402
from quadrig.skeleton import reference_skeleton  # noqa: E402


def _cpu(f, *a):
    c = time.process_time()
    out = f(*a)
    return out, time.process_time() - c


def _judge(fit, tv) -> tuple[bool, bool]:
    """(right: up within 10° and the head end right, warned: the CLI prints its line)."""
    up_ok = float(fit.orientation.up @ tv.up) >= np.cos(np.radians(10.0))
    return up_ok and float(fit.orientation.forward @ tv.forward) > 0.5, fit.orientation.confidence < WARN_BELOW


def _file_axes_only(mesh, sk):
    """The fit as it was before `animal_axes`: the file's axes taken as the animal's (the baseline)."""
    saved = auto_mod.animal_axes
    auto_mod.animal_axes = lambda mesh: None
    try:
        return fit_auto(mesh, sk)
    finally:
        auto_mod.animal_axes = saved


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--turns", type=int, default=1, help="random rotations per variant (default 1)")
    ap.add_argument("--poses", nargs="+", default=["standing", "mid_stride", "head_turned", "sitting", "lying"])
    ap.add_argument("--models", nargs="+", help="model folder names (default: every rigged model)")
    args = ap.parse_args(argv)
    sk = reference_skeleton()
    rows = {}
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("turned: the fit with animal_axes; file axes: the same turned file with its axes taken as the animal's")
    print(f"{'variant':<36} {'aligned %':>9} {'turned %':>9} {'file axes %':>11} {'right':>6} {'unwarned':>8} "
          f"{'right':>6} {'unwarned':>8} {'cpu aligned':>11} {'cpu turned':>10}")
    for path in vr.rigged_models():
        if args.models and path.parent.name not in args.models:
            continue
        rig = vr.load_rig(path)
        for v in vr.posed(rig, args.poses):
            names = [n for n in v.truth if sk.has(n)]
            body = float(np.ptp(v.vertices @ v.forward))

            def err(fit, truth, names=names, body=body):
                return float(np.mean([np.linalg.norm(fit.skeleton.position(n) - truth[n]) for n in names])) / body

            mesh = mesh_from_arrays(v.vertices, v.faces)
            turn, t_axes = _cpu(animal_axes, mesh)
            base, t_base = _cpu(fit_auto, mesh, sk)
            e, right, unwarned, t_turned = np.zeros(2), np.zeros(2, int), np.zeros(2, int), []
            alarms = 0  # right with animal_axes, and warned all the same
            for k in range(args.turns):
                R = Rotation.random(random_state=1000 * k + len(rows)).as_matrix()
                tv = vr.turned(v, R, f"turn{k}")
                tmesh = mesh_from_arrays(tv.vertices, tv.faces)
                fit, t = _cpu(fit_auto, tmesh, sk)
                t_turned.append(t)
                for i, f in enumerate((fit, _file_axes_only(tmesh, sk))):
                    ok, warned = _judge(f, tv)
                    e[i] += err(f, tv.truth) / args.turns
                    right[i] += ok
                    unwarned[i] += not ok and not warned
                    alarms += i == 0 and ok and warned
            kind = v.name.split(".", 1)[1]
            rows.setdefault(kind, []).append((err(base, v.truth), *e, *right, *unwarned, turn is not None,
                                              t_base, np.median(t_turned), t_axes, alarms))
            print(f"{v.name:<36} {100 * err(base, v.truth):9.1f} {100 * e[0]:9.1f} {100 * e[1]:11.1f} "
                  f"{right[0]:>3}/{args.turns:<2} {unwarned[0]:>8} {right[1]:>3}/{args.turns:<2} {unwarned[1]:>8} "
                  f"{t_base:11.3f} {np.median(t_turned):10.3f}" + ("   (axis-aligned file turned!)" if turn else ""),
                  flush=True)
    n = args.turns
    print(f"\nper pose, {n} random turn(s) per model: mean error aligned | turned | turned with file axes (%); right "
          f"(up within 10°, head end right) and wrong without the CLI's warning, with animal_axes | file axes; "
          f"axis-aligned files that animal_axes turned; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for kind, r in rows.items():
        R = np.array(r, dtype=float)
        m = len(R) * n
        print(f"{kind:<14} {len(R):>3} models {100 * R[:, 0].mean():5.1f} | {100 * R[:, 1].mean():5.1f} | "
              f"{100 * R[:, 2].mean():5.1f}   right {int(R[:, 3].sum())}/{m} | {int(R[:, 4].sum())}/{m}   "
              f"unwarned wrong {int(R[:, 5].sum())} | {int(R[:, 6].sum())}   false alarms {int(R[:, 11].sum())}   "
              f"aligned files turned {int(R[:, 7].sum())}   "
              f"cpu median: fit {statistics.median(R[:, 8]):.3f} s aligned, {statistics.median(R[:, 9]):.3f} s turned; "
              f"animal_axes on aligned {statistics.median(R[:, 10]):.3f} s")


if __name__ == "__main__":
    main()
