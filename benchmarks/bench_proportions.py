"""Proportions benchmark: the automatic fit on animals shaped unlike any shared rig.

Run: ``.venv/bin/python benchmarks/bench_proportions.py [--models NAME ...]``

quadrig is judged on animals it has never seen; its constants are medians over the
shared rigs. This script makes new animals from each standing rig by a monotone,
piecewise-linear reshaping in the animal's frame, applied to the mesh and to the rig's
joints alike, so every new shape keeps its ground truth and stays closed:

- ``long_legs`` / ``short_legs``: heights below half the lower of the shoulder and hip
  joints' heights stretched by 1.4 / 0.65 (a greyhound, a corgi);
- ``long_trunk``: depths between the hips and the shoulders stretched by 1.35 (a
  dachshund's back);
- ``dachshund``: both short legs and a long trunk;
- ``wide``: widths about the midline stretched by 1.3 (a stocky breed);
- ``slender``: widths squeezed by 0.75 and heights below the cut stretched by 1.2.

Every error is divided by the new shape's body length (extent along forward) and given
in percent. The constants are leave-one-out (calibrated on the other rigs, as
bench_fit 1b), so no figure is scored with constants its own rig shaped. The baseline,
measured in the same run, is the same rig unreshaped with the same constants. Columns:
the mean error with the orientation detected and given, the worst joint (given), the
models whose orientation is detected wrong, and the semantic joints outside the mesh.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import variants as vr  # noqa: E402  (benchmarks/variants.py, beside this script)

from quadrig.fit import estimate_targets, fit_auto  # noqa: E402
from quadrig.fit.calibrate import calibrate_constants, measure_constants  # noqa: E402
from quadrig.fit.orient import axis_name, detect_orientation  # noqa: E402
from quadrig.geometry import mesh_from_arrays  # noqa: E402
from quadrig.skeleton import reference_skeleton  # noqa: E402

#: Reshaping name → (lower-leg height factor, shoulder-to-hip depth factor, width factor).
SHAPES = {
    "long_legs": (1.4, 1.0, 1.0),
    "short_legs": (0.65, 1.0, 1.0),
    "long_trunk": (1.0, 1.35, 1.0),
    "dachshund": (0.65, 1.35, 1.0),
    "wide": (1.0, 1.0, 1.3),
    "slender": (1.2, 1.0, 0.75),
}


def _stretch(t, lo: float, hi: float, k: float):
    """t (N,) stretched by k between lo and hi, shifted beyond so the map stays continuous."""
    return np.where(t < lo, t, np.where(t < hi, lo + k * (t - lo), t + (k - 1.0) * (hi - lo)))


def reshaped(v: vr.Variant, name: str) -> vr.Variant:
    """``v`` (a standing variant) reshaped by `SHAPES[name]`, its truth and joints with it."""
    legs, trunk, width = SHAPES[name]
    left = np.cross(v.up, v.forward)
    B = np.stack([left, v.up, v.forward])  # rows: the animal's axes in the file frame
    floor = float((v.vertices @ v.up).min())
    T = v.truth
    cut = 0.5 * (min(T["shoulder_l"] @ v.up, T["hip_l"] @ v.up) - floor) + floor
    z_hip = 0.5 * float((T["hip_l"] + T["hip_r"]) @ v.forward)
    z_sh = 0.5 * float((T["shoulder_l"] + T["shoulder_r"]) @ v.forward)
    mid = float(T["pelvis"] @ left)

    def reshape(P):
        A = np.atleast_2d(P) @ B.T
        A[:, 1] = _stretch(A[:, 1], floor, cut, legs)
        A[:, 0] = mid + width * (A[:, 0] - mid)
        A[:, 2] = _stretch(A[:, 2], min(z_hip, z_sh), max(z_hip, z_sh), trunk)
        return A @ B

    return replace(v, name=f"{v.name}.{name}", vertices=reshape(v.vertices),
                   truth={n: reshape(p)[0] for n, p in T.items()}, joints=reshape(v.joints))


def _score(fit, v, names, body) -> tuple[float, str, float]:
    e = {n: float(np.linalg.norm(fit.skeleton.position(n) - v.truth[n])) / body for n in names}
    worst = max(e, key=e.get)
    return float(np.mean(list(e.values()))), worst, e[worst]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", help="model folder names (default: every rigged model)")
    args = ap.parse_args(argv)
    if not vr.MODELS.is_dir():
        print(f"models folder {vr.MODELS} not found")
        return 1
    sk = reference_skeleton()
    rigs = [vr.load_rig(p) for p in vr.rigged_models(vr.MODELS)]
    stand = [vr.posed(r, ["standing"])[0] for r in rigs]
    measured = []
    for v in stand:  # what each rig implies for the constants (bench_fit 1b)
        mesh = mesh_from_arrays(v.vertices, v.faces)
        o = detect_orientation(mesh, up=axis_name(v.up), forward=axis_name(v.forward))
        measured.append(measure_constants(estimate_targets(mesh, o), {n: o.to_canonical(p) for n, p in v.truth.items()}))
    print("proportions: leave-one-out fit_auto on reshaped standing rigs; mean error / body length (%)")
    print(f"{'shape':<12} {'models':>6} {'detected':>9} {'given':>6} {'worst (given)':<24} {'wrong':>5} {'outside':>7}")
    rows = {}
    for k, (rig, v0) in enumerate(zip(rigs, stand)):
        if args.models and rig.model not in args.models:
            continue
        constants = calibrate_constants([m for i, m in enumerate(measured) if i != k])
        for shape in ("unreshaped", *SHAPES):
            v = v0 if shape == "unreshaped" else reshaped(v0, shape)
            mesh = mesh_from_arrays(v.vertices, v.faces)
            body = float(np.ptp(v.vertices @ v.forward))
            names = [n for n in v.truth if sk.has(n)]
            det = fit_auto(mesh, sk, constants=constants)
            giv = fit_auto(mesh, sk, up=axis_name(v.up), forward=axis_name(v.forward), constants=constants)
            wrong = not (np.allclose(det.orientation.up, v.up) and np.allclose(det.orientation.forward, v.forward))
            out = int((~mesh.contains(np.array([giv.skeleton.position(n) for n in names]))).sum())
            rows.setdefault(shape, []).append((_score(det, v, names, body)[0], *_score(giv, v, names, body),
                                               wrong, out, rig.model))
    for shape, R in rows.items():
        w = max(R, key=lambda r: r[3])
        print(f"{shape:<12} {len(R):>6} {100 * np.mean([r[0] for r in R]):>9.1f} {100 * np.mean([r[1] for r in R]):>6.1f}"
              f" {w[6].replace('quaternius-', '') + ' ' + w[2] + f' {100 * w[3]:.1f}':<24} {sum(r[4] for r in R):>5}"
              f" {sum(r[5] for r in R):>7}")
    new = [r for s, R in rows.items() if s != "unreshaped" for r in R]
    base = rows.get("unreshaped", [])
    if new and base:
        print(f"reshaped {len(new)}: given {100 * np.mean([r[1] for r in new]):.1f} % against "
              f"{100 * np.mean([r[1] for r in base]):.1f} % unreshaped (same constants, same run); orientation wrong on "
              f"{sum(r[4] for r in new)}, {sum(r[5] for r in new)} joints outside")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
