"""Trunk pitch from the legs' junctions: can it pose the trunk of a sitting or lying animal?

Run: ``.venv/bin/python benchmarks/bench_trunk.py [--models N]``

`find_limbs` gives each leg's junction with the trunk (the free part's last centroid)
in any pose. The line from the hind pair's junctions to the fore pair's gives a trunk
axis whatever the legs do. This script measures it against the shared rigs' posed
variants (`variants.py`, ground truth from each rig's own skeleton), the orientation
given, angles in the midline plane (degrees, + = front end up):

1. Noise: on the standing variants and their rescaled copies (x0.01, x100), the angle
   between the junction axis and the shape fit's trunk (hip midpoint → shoulder
   midpoint), which lies in the body there. (A turned copy with the orientation given
   is the same canonical mesh, so it measures nothing new.)
2. Per pose: how far the shape fit's trunk and the junction axis are from the rig's own
   trunk (truth hips → shoulders), and the mean joint error (% of body length) of the
   pose stage run on the shape fit as it is and on the shape fit first turned about its
   hips onto the junction axis, when they differ by more than three times section 1's
   RMS and the junctions are at least half a fitted trunk apart.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

import variants as vr  # benchmarks/variants.py, beside this script
from quadrig.fit.auto import estimate_targets, fit_auto
from quadrig.fit.limbs import find_limbs
from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.fit.pose import LEG_CHAINS, pose_to_mesh, turn_subtree
from quadrig.geometry import mesh_from_arrays
from quadrig.skeleton import reference_skeleton

POSES = ("sitting", "lying", "play_bow")


def _pitch(u: np.ndarray, v: np.ndarray, left: np.ndarray) -> float:
    """Signed angle (degrees) from u to v (3,) about ``left`` (3,), both projected into
    the plane normal to it."""
    u, v = u - (u @ left) * left, v - (v @ left) * left
    return float(np.degrees(np.arctan2(np.cross(u, v) @ left, u @ v)))


def _mid(P: dict, joint: str) -> np.ndarray:
    return (P[joint + "_l"] + P[joint + "_r"]) / 2


def _turned_about_hips(sk, R: np.ndarray):
    """``sk`` turned as a whole by R (3, 3), file frame, about its hip midpoint."""
    r = sk.index("root")
    hips = (sk.position("hip_l") + sk.position("hip_r")) / 2
    out = turn_subtree(sk, r, R)
    t = out.translations.copy()
    t[r] += hips - (out.position("hip_l") + out.position("hip_r")) / 2
    return out.with_locals(translations=t)


def _measure(v, sk):
    """(fit trunk vs junctions, fit vs truth, junctions vs truth) in degrees, the error of
    the pose stage as it is and after the trunk turn (fractions of body length), and
    whether the junctions were far enough apart; None when a leg is missing."""
    mesh = mesh_from_arrays(v.vertices, v.faces)
    kw = dict(up=axis_name(v.up), forward=axis_name(v.forward))
    fit = fit_auto(mesh, sk, **kw)
    orient = detect_orientation(mesh, **kw)
    w = mesh.welded()
    limbs = find_limbs(orient.to_canonical(w.vertices), w.faces, trace=tuple(LEG_CHAINS))
    if not all(k in limbs.legs for k in LEG_CHAINS):
        return None
    J = {k: orient.to_file(lb.line[lb.free - 1][None])[0] for k, lb in limbs.legs.items()}
    shape = fit.standing if fit.standing is not None else fit.skeleton
    F = {n: shape.position(n) for n in ("hip_l", "hip_r", "shoulder_l", "shoulder_r")}
    left = np.asarray(v.forward, float)
    left = np.cross(np.asarray(v.up, float), left)
    left /= np.linalg.norm(left)
    a = _mid(F, "shoulder") - _mid(F, "hip")
    b = (J["front_l"] + J["front_r"]) / 2 - (J["hind_l"] + J["hind_r"]) / 2
    t = _mid(v.truth, "shoulder") - _mid(v.truth, "hip")
    est = estimate_targets(mesh, orient)
    names = [n for n in v.truth if sk.has(n)]
    body = float(np.ptp(v.vertices @ v.forward))

    def err(s):
        posed = pose_to_mesh(mesh, dataclasses.replace(fit, skeleton=s, standing=None), est, orient)
        return float(np.mean([np.linalg.norm(posed.skeleton.position(n) - v.truth[n]) for n in names])) / body

    return dict(ang=_pitch(a, b, left), fit=_pitch(t, a, left), junc=_pitch(t, b, left),
                apart=bool(np.linalg.norm(b) >= 0.5 * np.linalg.norm(a)), a=a, b=b, left=left, err=err, shape=shape)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=int, default=0, help="only the first N rigged models (0: all)")
    args = ap.parse_args(argv)
    sk = reference_skeleton()
    paths = vr.rigged_models()
    paths = paths[:args.models] if args.models else paths
    noise, rows = [], {k: [] for k in POSES}
    for path in paths:
        rig = vr.load_rig(path)
        found = {v.name.split(".", 1)[1]: v for v in vr.posed(rig)}
        for v in (found["standing"], vr.rescaled(found["standing"], 0.01), vr.rescaled(found["standing"], 100.0)):
            m = _measure(v, sk)
            if m is not None:
                noise.append(m["ang"])
        for kind in POSES:
            if kind in found and (m := _measure(found[kind], sk)) is not None:
                rows[kind].append(m)
    noise = np.array(noise)
    rms = float(np.sqrt(np.mean(noise ** 2)))
    print(f"1. junction axis vs shape-fit trunk on {len(noise)} standing meshes (rigs, x0.01, x100): "
          f"RMS {rms:.1f}°, max |{np.abs(noise).max():.1f}|°")
    gate = 3.0 * rms
    print(f"\n2. trunk pitch against the rig's (mean |°|), pose-stage error (% body length); turn when"
          f" |angle| > {gate:.1f}° and junctions apart")
    print(f"{'pose':<10} {'n':>3} {'fit°':>6} {'junc°':>6} {'turned':>7} {'error':>6} {'w/ turn':>8}")
    for kind, ms in rows.items():
        e0, e1, turned = [], [], 0
        for m in ms:
            e0.append(m["err"](m["shape"]))
            if abs(m["ang"]) > gate and m["apart"]:
                R = Rotation.from_rotvec(m["left"] * np.radians(m["ang"])).as_matrix()
                e1.append(m["err"](_turned_about_hips(m["shape"], R)))
                turned += 1
            else:
                e1.append(e0[-1])
        print(f"{kind:<10} {len(ms):>3} {np.mean([abs(m['fit']) for m in ms]):>6.1f}"
              f" {np.mean([abs(m['junc']) for m in ms]):>6.1f} {turned:>7} {100 * np.mean(e0):>6.1f} {100 * np.mean(e1):>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
