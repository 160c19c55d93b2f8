"""The trunk's pose (`quadrig.fit.trunk`): how well its reading holds, and what it gains.

Run: ``.venv/bin/python benchmarks/bench_trunk.py [--models N]``

Against the shared rigs' posed variants (`variants.py`: ground truth from each rig's own
skeleton), the orientation given, angles in the midline plane (degrees, + = front up):

1. **Noise.** `trunk_pitch`'s two readings (the head–neck and tail junctions' chord, the
   principal axis of the trunk's centre line) and their mean on the standing variants and
   their x0.01/x100 copies, whose trunk is level: RMS and largest (what `NOISE` is), how
   many the gate lets through (should be none) and how many have a folded pair of legs (none).
2. **Per pose** (the shared sitting, lying and play bow, the own `sitting_other` and the
   sitting rescaled by 0.01 and 100): the reading against the rig's own change of trunk
   pitch from standing (truth hips → shoulders), how many variants the stage fits again,
   and the mean joint error (% of body length) of `fit_auto` without the stage (the
   baseline, `levelled_fit` off) and with it, measured in the same run; CPU seconds per fit.
"""

from __future__ import annotations

import argparse
import time
from unittest import mock

import numpy as np

import variants as vr  # benchmarks/variants.py, beside this script
import quadrig.fit.pose as pose_stage
from quadrig.fit.auto import fit_auto
from quadrig.fit.limbs import find_limbs
from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.fit.bones import LEG_CHAINS
from quadrig.fit.trunk import GATE, NOISE, folded_pairs, trunk_pitch
from quadrig.geometry import mesh_from_arrays
from quadrig.skeleton import reference_skeleton

POSES = ("sitting", "lying", "play_bow", "sitting_other", "sitting.x0.01", "sitting.x100")


def _limbs(v):
    mesh = mesh_from_arrays(v.vertices, v.faces)
    o = detect_orientation(mesh, axis_name(v.up), axis_name(v.forward))
    w = mesh.welded()
    return mesh, o, find_limbs(o.to_canonical(w.vertices), w.faces, trace=tuple(LEG_CHAINS))


def _truth_pitch(v, o) -> float:
    T = {n: o.to_canonical(p) for n, p in v.truth.items()}
    d = (T["shoulder_l"] + T["shoulder_r"]) / 2 - (T["hip_l"] + T["hip_r"]) / 2
    return float(np.degrees(np.arctan2(d[1], d[2])))


def _error(fit, v) -> float:
    names = [n for n in v.truth if fit.skeleton.has(n)]
    body = float(np.ptp(v.vertices @ v.forward))
    return float(np.mean([np.linalg.norm(fit.skeleton.position(n) - v.truth[n]) for n in names])) / body


def _fit(mesh, sk, v, stage: bool):
    kw = dict(up=axis_name(v.up), forward=axis_name(v.forward))
    t = time.process_time()
    if stage:
        fit = fit_auto(mesh, sk, **kw)
    else:
        with mock.patch.object(pose_stage, "levelled_fit", lambda *a, **k: None):
            fit = fit_auto(mesh, sk, **kw)
    return fit, time.process_time() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=int, default=0, help="only the first N rigged models (0: all)")
    args = ap.parse_args(argv)
    sk = reference_skeleton()
    paths = vr.rigged_models()
    paths = paths[:args.models] if args.models else paths
    readings, gated, folded, rows = [], 0, 0, {k: [] for k in POSES}
    for path in paths:
        rig = vr.load_rig(path)
        st, sit = vr.posed(rig, ["standing", "sitting"])
        for v in (st, vr.rescaled(st, 0.01), vr.rescaled(st, 100.0)):
            _, _, limbs = _limbs(v)
            tp = trunk_pitch(limbs)
            readings.append((tp.chord, tp.axis, (tp.chord + tp.axis) / 2))
            gated += not tp.level
            folded += bool(folded_pairs(limbs))
        base = _truth_pitch(st, _limbs(st)[1])
        found = {**{v.name.split(".", 1)[1]: v for v in vr.posed(rig, ["sitting", "lying", "play_bow",
                                                                          "sitting_other"])},
                 "sitting.x0.01": vr.rescaled(sit, 0.01), "sitting.x100": vr.rescaled(sit, 100.0)}
        for kind, v in found.items():
            mesh, o, limbs = _limbs(v)
            tp = trunk_pitch(limbs)
            on = not (tp.level and not folded_pairs(limbs))
            f0, t0 = _fit(mesh, sk, v, False)
            f1, t1 = _fit(mesh, sk, v, True)
            rows[kind].append((np.degrees(tp.pitch), _truth_pitch(v, o) - base, on, _error(f0, v), _error(f1, v),
                               t0, t1))
    R = np.degrees(np.array(readings, dtype=float))
    print(f"1. trunk reading on {len(R)} standing meshes (rigs, x0.01, x100), degrees; NOISE {np.degrees(NOISE):.1f},"
          f" gate {GATE:g} x noise")
    for k, name in enumerate(("junction chord", "centre-line axis", "mean (the pitch)")):
        x = R[:, k][np.isfinite(R[:, k])]
        print(f"   {name:<18} RMS {np.sqrt(np.mean(x ** 2)):5.1f}  max |{np.abs(x).max():5.1f}|  ({len(x)} read)")
    print(f"   gate passed on {gated} (goal 0); a folded pair on {folded} (goal 0)")
    print("\n2. per pose: pitch read | rig's pitch change (mean |deg|, error of the reading), fitted again,"
          "\n   mean joint error % body length without | with the stage, CPU s per fit without | with")
    print(f"{'pose':<15} {'n':>3} {'read':>6} {'rig':>6} {'|err|':>6} {'again':>6} {'without':>8} {'with':>6}"
          f" {'cpu':>6} {'cpu+':>6}")
    for kind, rs in rows.items():
        if not rs:
            continue
        a = np.array(rs, dtype=float)
        print(f"{kind:<15} {len(a):>3} {np.mean(np.abs(a[:, 0])):>6.1f} {np.mean(np.abs(a[:, 1])):>6.1f}"
              f" {np.mean(np.abs(a[:, 0] - a[:, 1])):>6.1f} {int(a[:, 2].sum()):>6} {100 * a[:, 3].mean():>8.1f}"
              f" {100 * a[:, 4].mean():>6.1f} {a[:, 5].mean():>6.2f} {a[:, 6].mean():>6.2f}")
    print(f"load average {' '.join(f'{x:.2f}' for x in __import__('os').getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
