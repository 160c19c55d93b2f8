"""Files turned off the animal's axes: the automatic fit of a scan that comes turned any way.

For each rigged model of ../shared/models and each pose below, the variant is fitted as
it is (its axes on the file's, the baseline, same run) and turned by random rotations
(seeded): orientation detected both times. Printed per pose: the mean joint error over
the body length, axis-aligned against turned; how many turned fits find up within 10°
and the head end right, and how many of the others went without the CLI's warning; how often `animal_axes` turns an axis-aligned file (it should
not); CPU seconds of the fits and of `animal_axes` alone on the axis-aligned files.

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
from quadrig.fit.auto import fit_auto  # noqa: E402
from quadrig.fit.orient_confirm import WARN_BELOW  # noqa: E402
from quadrig.geometry import mesh_from_arrays  # noqa: E402
from quadrig.skeleton import reference_skeleton  # noqa: E402


def _cpu(f, *a):
    c = time.process_time()
    out = f(*a)
    return out, time.process_time() - c


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--turns", type=int, default=2, help="random rotations per variant (default 2)")
    ap.add_argument("--poses", nargs="+", default=["standing", "mid_stride", "head_turned", "sitting", "lying"])
    ap.add_argument("--models", nargs="+", help="model folder names (default: every rigged model)")
    args = ap.parse_args(argv)
    sk = reference_skeleton()
    rows = {}
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'variant':<36} {'aligned %':>9} {'turned %':>9} {'right':>6} {'cpu aligned':>11} {'cpu turned':>10}")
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
            R0, t_axes = _cpu(animal_axes, mesh)
            base, t_base = _cpu(fit_auto, mesh, sk)
            e_turned, right, t_turned, unwarned = [], 0, [], 0
            for k in range(args.turns):
                R = Rotation.random(random_state=1000 * k + len(rows)).as_matrix()
                tv = vr.turned(v, R, f"turn{k}")
                fit, t = _cpu(fit_auto, mesh_from_arrays(tv.vertices, tv.faces), sk)
                e_turned.append(err(fit, tv.truth))
                t_turned.append(t)
                up_ok = float(fit.orientation.up @ tv.up) >= np.cos(np.radians(10.0))
                ok = up_ok and float(fit.orientation.forward @ tv.forward) > 0.5
                right += ok
                unwarned += not ok and fit.orientation.confidence >= WARN_BELOW
            kind = v.name.split(".", 1)[1]
            rows.setdefault(kind, []).append((err(base, v.truth), np.mean(e_turned), right, args.turns, R0 is not None,
                                              t_base, np.median(t_turned), t_axes, unwarned))
            print(f"{v.name:<36} {100 * err(base, v.truth):9.1f} {100 * np.mean(e_turned):9.1f} {right:>3}/{args.turns:<2} "
                  f"{t_base:11.3f} {np.median(t_turned):10.3f}" + ("   (axis-aligned file turned!)" if R0 is not None else "")
                  + (f"   ({unwarned} wrong without the warning)" if unwarned else ""),
                  flush=True)
    print(f"\nper pose: mean error aligned | turned (%), turned fits with up within 10° and the head end right, "
          f"axis-aligned files that animal_axes turned; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for kind, r in rows.items():
        R = np.array(r, dtype=float)
        print(f"{kind:<16} {len(R):>3} models  {100 * R[:, 0].mean():5.1f} | {100 * R[:, 1].mean():5.1f}   "
              f"right {int(R[:, 2].sum())}/{int(R[:, 3].sum())} (wrong without the warning {int(R[:, 8].sum())})   aligned files turned {int(R[:, 4].sum())}   "
              f"cpu median: fit {statistics.median(R[:, 5]):.3f} s aligned, {statistics.median(R[:, 6]):.3f} s turned; "
              f"animal_axes on aligned {statistics.median(R[:, 7]):.3f} s")


if __name__ == "__main__":
    main()
