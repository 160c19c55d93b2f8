"""Gait motion against real dog motion (issue 13): dimensionless statistics per gait and model.

For the husky, a wolf-sized model (the fox) and the pug of ../shared/models (each fitted
to its landmarks, then put in the canonical frame), and the bundled reference skeleton,
every gait of the issue's table is generated at the table's Froude number (walk 0.22,
trot 1.0, gallop 2.4), 6 strides at 60 fps on a straight line, and `quadrig.anim.motion_stats`
measures the baked clip's world joint positions.

Each cell is compared with the real dog's median and spread from the issue's table.
Where the table gives a spread (stride frequency, stride length) that is used. Where it
gives only a median, the spread used here is:
- ±0.05 (absolute) for the stride fractions: duty factors, head low point, swing peak;
- ±25 % of the median for every amplitude (lengths / h and angles in degrees).
A cell is "in" when inside that spread, "50" when within ±50 % of the median.

Prints one table per model (measured value, then ``*`` in the spread, ``~`` within
±50 %, ``x`` outside both), the fraction of cells in each class, and the load average.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_motion.py [--models husky,fox,pug,reference]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from quadrig import reference_skeleton  # noqa: E402
from quadrig.anim.frame import to_canonical  # noqa: E402
from quadrig.anim.gait import G, gait_params, generate_gait, hip_height  # noqa: E402
from quadrig.anim.motion_stats import STAT_NAMES, motion_stats  # noqa: E402

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
SHARED = {"husky": ("quaternius-husky", "Husky"), "fox": ("fox", "Fox"), "pug": ("quaternius-farm-pug", "Pug")}
FROUDE = {"walk": 0.22, "trot": 1.0, "rotary_gallop": 2.4}
FRACTIONS = {"duty_hind", "duty_fore", "head_low_after_fore", "swing_peak"}

# The real dog (issue 13's table): median and, where given, [spread].
REAL = {
    "walk": {"frequency": (0.25, 0.23, 0.27), "stride": (1.77, 1.60, 1.87), "duty_hind": 0.52, "duty_fore": 0.58,
             "pelvis_vertical": 0.040, "pelvis_sway": 0.057, "chest_sway": 0.096, "pelvis_pitch": 12,
             "pelvis_roll": 9, "pelvis_yaw": 26, "spine_flexion": 15, "head_bob": 0.077, "head_low_after_fore": 0.17,
             "clearance_fore": 0.18, "clearance_hind": 0.15, "swing_peak": 0.54, "tail_lateral": 79,
             "tail_vertical": 39},
    "trot": {"frequency": (0.39, 0.38, 0.43), "stride": (2.58, 2.47, 2.71), "duty_hind": 0.30, "duty_fore": 0.38,
             "pelvis_vertical": 0.119, "pelvis_sway": 0.074, "chest_sway": 0.076, "pelvis_pitch": 6,
             "pelvis_roll": 20, "pelvis_yaw": 24, "spine_flexion": 10, "head_bob": 0.081, "head_low_after_fore": 0.21,
             "clearance_fore": 0.28, "clearance_hind": 0.20, "swing_peak": 0.50, "tail_lateral": 74,
             "tail_vertical": 13},
    "rotary_gallop": {"frequency": (0.43, 0.42, 0.44), "stride": (3.80, 3.37, 4.26), "duty_hind": 0.23,
                      "duty_fore": 0.29, "pelvis_vertical": 0.27, "pelvis_sway": 0.068, "chest_sway": 0.077,
                      "pelvis_pitch": 40, "pelvis_roll": 12, "pelvis_yaw": 13, "spine_flexion": 43, "head_bob": 0.34,
                      "head_low_after_fore": 0.11, "clearance_fore": 0.53, "clearance_hind": 0.50,
                      "swing_peak": 0.51, "tail_lateral": 68, "tail_vertical": 57},
}


def spread(name: str, ref) -> tuple[float, float, float]:
    """(median, lo, hi) of a table cell, with the spread this benchmark uses where the table gives none."""
    if isinstance(ref, tuple):
        return ref
    m = float(ref)
    d = 0.05 if name in FRACTIONS else 0.25 * m
    return m, m - d, m + d


def load_model(key: str):
    """The canonical-frame skeleton of a shared model fitted to its landmarks (or the reference)."""
    if key == "reference":
        return reference_skeleton()
    from quadrig.fit.landmarks import fit_landmarks, load_landmarks
    from quadrig.fit.orient import detect_orientation
    from quadrig.io.mesh import load_mesh

    folder, stem = SHARED[key]
    mesh = load_mesh(MODELS / folder / f"{stem}.glb")
    fit = fit_landmarks(reference_skeleton(), load_landmarks(MODELS / folder / f"{stem}.landmarks.json"),
                        orientation=detect_orientation(mesh))
    return to_canonical(fit.skeleton)[0]


def measure(sk, gait: str, strides: float = 6.0):
    """Generate ``strides`` strides of ``gait`` at the table's Froude number (g in the model's units)."""
    h = hip_height(sk)
    v = float(np.sqrt(FROUDE[gait] * G * h))
    res = generate_gait(sk, gait, v, strides / gait_params(sk, gait, v).frequency, fps=60)
    return res, motion_stats(res.clip, sk)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="husky,fox,pug,reference")
    args = ap.parse_args(argv)
    keys = [k.strip() for k in args.models.split(",") if k.strip()]
    if any(k in SHARED for k in keys) and not MODELS.is_dir():
        print(f"bench_motion: {MODELS} not found", file=sys.stderr)
        return 1
    print(f"bench_motion: load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} at start")
    total = {"in": 0, "50": 0, "n": 0}
    for key in keys:
        t0 = time.perf_counter()
        sk = load_model(key)
        rows = {g: measure(sk, g) for g in FROUDE}
        print(f"\n== {key} (hip height {hip_height(sk):.4g} units; {time.perf_counter() - t0:.1f} s)")
        print(f"  {'statistic':<20s}" + "".join(f"{g[:6]:>9s} {'real':>13s}  " for g in FROUDE))
        counts = {"in": 0, "50": 0, "n": 0}
        for name in STAT_NAMES:
            line = f"  {name:<20s}"
            for g in FROUDE:
                m, lo, hi = spread(name, REAL[g][name])
                x = rows[g][1].values[name]
                inside = lo <= x <= hi
                near = abs(x - m) <= 0.5 * abs(m)
                counts["n"] += 1
                counts["in"] += inside
                counts["50"] += near
                mark = "*" if inside else ("~" if near else "x")
                line += f"{x:8.3f}{mark} {m:5.3g} [{lo:.3g}-{hi:.3g}]".ljust(25)
            print(line)
        cyc = "  ".join(f"{g}: {rows[g][1].pelvis_vertical_cycles:.1f}" for g in FROUDE)
        slow = "  ".join(f"{g}: {'SLOWED' if rows[g][0].slowed else 'ok'}" for g in FROUDE)
        print(f"  pelvis vertical cycles per stride  {cyc}")
        print(f"  reach                              {slow}")
        print(f"  cells in the spread {counts['in']}/{counts['n']} = {counts['in'] / counts['n']:.0%}, "
              f"within ±50 % of the median {counts['50']}/{counts['n']} = {counts['50'] / counts['n']:.0%}")
        for k in total:
            total[k] += counts[k]
    print(f"\nall models: in the spread {total['in'] / total['n']:.0%}, within ±50 % {total['50'] / total['n']:.0%}; "
          f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
