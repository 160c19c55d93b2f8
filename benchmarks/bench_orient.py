"""Orientation benchmark: up and head end over every shared file and variant, turned 24 ways.

Run: ``.venv/bin/python benchmarks/bench_orient.py [--quick] [--no-fit] [--own]``

1. Structural detection (`detect_orientation`) on every file of ../shared/models and on
   every posed and bushy-tail variant (`benchmarks/variants.py`), each in all 24
   axis-aligned orientations (``--quick``: 4 of them): right / wrong per file and per
   pose, and the time per detection.
2. The whole fit (`fit_auto`: structure, the limbs' head vote, the confirm by fits
   when the head is a coin toss) on each shared file and variant as it is: right or
   wrong, the orientation confidence, whether the CLI would warn (wrong and not warned
   is what must never happen; right and warned is a false alarm), how many hypotheses
   were fitted, and the wall and CPU time of the fit with the axes detected against
   the same fit with the true axes given (the baseline, in the same run).
3. Quadruped confidence on the shared files and on shapes that are not quadrupeds.
4. Own variants beyond the shared ones (``--own``): the extra poses of
   `variants.extra_variants`, thicker bushy tails (0.4), bodies inflated along their
   vertex normals by 8 % of the height (standing, sitting, lying), and a play bow turned
   by a random axis turn and rescaled by 1e-3; the detection, the limbs' head vote and
   the legs' confirmation of up (`orient_confirm._head_by_limbs`, no fits): right, wrong
   and not warned, false alarms.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0), shiba by zixisun02 (CC BY 4.0),
Spot by Keenan Crane (public domain), koala by Yahoo Japan (CC BY 3.0), cat by BillyD
(CC BY 4.0); see each folder's SOURCE.txt.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import variants  # noqa: E402

from quadrig.fit import limbs  # noqa: E402
from quadrig.fit.auto import fit_auto  # noqa: E402
from quadrig.fit.orient import axis_name, detect_orientation  # noqa: E402
from quadrig.fit.orient_confirm import QUADRUPED_WARN_BELOW, WARN_BELOW, _head_by_limbs  # noqa: E402
from quadrig.geometry import mesh_from_arrays  # noqa: E402
from quadrig.io.mesh import load_mesh  # noqa: E402

#: Up and forward of each shared file, read off its *.qa.png views (as tests/test_orient.py).
FORWARD = {"cat-billyd-thingiverse/cat-low-resolution.obj": "-x", "spot-keenan-crane/spot_triangulated.obj": "-z"}


def _axis(name: str) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(name[1])] = 1.0 if name[0] == "+" else -1.0
    return v


def shared_items():
    out = []
    for p in sorted(q for ext in ("glb", "gltf", "obj") for q in variants.MODELS.glob(f"*/*.{ext}")):
        rel = str(p.relative_to(variants.MODELS))
        m = load_mesh(p)
        out.append((rel, "file", m.vertices, m.faces, np.array([0.0, 1.0, 0.0]), _axis(FORWARD.get(rel, "+z"))))
    return out


def variant_items():
    return [(v.name, v.name.split(".")[1], v.vertices, v.faces, v.up, v.forward) for v in variants.all_variants()]


def structural(items, turns):
    per = collections.defaultdict(lambda: [0, 0])
    wrong_names = collections.Counter()
    t_total, n = 0.0, 0
    for name, group, V, F, up, fw in items:
        for R in turns:
            m = mesh_from_arrays(V @ R.T, F)
            t = time.perf_counter()
            o = detect_orientation(m)
            t_total += time.perf_counter() - t
            n += 1
            ok = np.allclose(o.up, R @ up) and np.allclose(o.forward, R @ fw)
            per[group][0] += ok
            per[group][1] += 1
            if not ok:
                wrong_names[name] += 1
    return per, wrong_names, t_total / max(n, 1)


def _timed(fn):
    """(result or the exception, wall seconds, CPU seconds of this process)."""
    limbs._ANALYSES.clear()  # no Reeb graph carried over from the other fit of the same mesh
    t, c = time.perf_counter(), time.process_time()
    try:
        out = fn()
    except (ValueError, KeyError, IndexError) as e:  # the estimator's failures are reported, not fatal
        out = e
    return out, time.perf_counter() - t, time.process_time() - c


def fits(items) -> None:
    """Section 2: each item fitted with its axes detected (structure, the limbs' head vote,
    the confirm by fits) and, as the baseline in the same run, with its true axes given."""
    print(f"\n2. fit_auto with the axes detected vs given (the baseline), each item as it is; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'item':48s} {'fit':>5s} {'conf':>5s} {'warns':>5s} {'hyp':>3s} {'wall':>6s} {'cpu':>6s} "
          f"{'given wall':>10s} {'cpu':>6s}")
    per = collections.defaultdict(lambda: np.zeros(4, dtype=int))
    times = collections.defaultdict(list)
    for name, group, V, F, up, fw in items:
        m = mesh_from_arrays(V, F)
        fit, wall, cpu = _timed(lambda: fit_auto(m))
        given, gwall, gcpu = _timed(lambda: fit_auto(mesh_from_arrays(V, F), up=axis_name(up), forward=axis_name(fw)))
        if isinstance(fit, Exception):
            print(f"  {name}: fit failed ({type(fit).__name__}: {fit})")
            ok, conf, nh = False, float("nan"), 0
        else:
            fo = fit.orientation
            ok, conf, nh = np.allclose(fo.up, up) and np.allclose(fo.forward, fw), fo.confidence, len(fo.hypotheses)
        warns = not conf >= WARN_BELOW
        per[group] += (ok, ok or warns, ok and warns, 1)
        times["large" if len(V) > 10000 else "small"].append((wall, cpu, gwall, gcpu))
        print(f"{name:48s} {'ok' if ok else 'WRONG':>5s} {conf:5.2f} {'yes' if warns else 'no':>5s} {nh:3d} "
              f"{wall:6.2f} {cpu:6.2f} {gwall:10.2f} {gcpu:6.2f}")
    print(f"\n{'group':24s} {'right':>6s} {'right or warned':>16s} {'false alarms':>13s} {'of':>4s}")
    for g, (ok, safe, fa, n) in sorted(per.items()):
        print(f"{g:24s} {ok:6d} {safe:16d} {fa:13d} {n:4d}")
    tot = sum(per.values())
    print(f"{'all':24s} {tot[0]:6d} {tot[1]:16d} {tot[2]:13d} {tot[3]:4d}   (wrong and not warned: {tot[3] - tot[1]})")
    for size, rows in sorted(times.items()):
        t = np.array(rows)
        print(f"{size} meshes ({'> 10k' if size == 'large' else '<= 10k'} vertices, {len(t)}): wall median {np.median(t[:, 0]):.3f} "
              f"max {t[:, 0].max():.3f} s, CPU median {np.median(t[:, 1]):.3f} s; axes given: wall median "
              f"{np.median(t[:, 2]):.3f} max {t[:, 2].max():.3f} s, CPU median {np.median(t[:, 3]):.3f} s")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def own_variants() -> list:
    """Section 4's variants (see the module docstring), each with its true axes."""
    import trimesh

    rng = np.random.default_rng(11)
    out = []
    for path in variants.rigged_models():
        rig = variants.load_rig(path)
        out += variants.extra_variants(rig)
        b = variants.bushy_tail(rig, False, thickness=0.4)
        if b is not None:
            out.append(replace(b, name=b.name + "_thick"))
        for v in variants.posed(rig, ["standing", "sitting", "lying"]):
            n = trimesh.Trimesh(v.vertices, v.faces, process=False).vertex_normals
            out.append(replace(v, name=v.name + "_inflated", vertices=v.vertices + 0.08 * float(np.ptp(v.vertices @ v.up)) * n))
        v = variants.posed(rig, ["play_bow"])[0]
        out.append(variants.rescaled(variants.turned(v, variants.ROTATIONS_24[int(rng.integers(24))]), 1e-3))
    return out


def own(items) -> None:
    """Section 4: the structure and the limbs' head vote on own variants."""
    print(f"\n4. own variants: structure and the limbs' head vote (no fits); load average {os.getloadavg()[0]:.2f}")
    bad = unwarned = false_alarms = 0
    for v in items:
        m = mesh_from_arrays(v.vertices, v.faces)
        o = _head_by_limbs(m, detect_orientation(m))
        ok = np.allclose(o.up, v.up) and np.allclose(o.forward, v.forward)
        warns = o.confidence < WARN_BELOW
        bad += not ok
        unwarned += not ok and not warns
        false_alarms += ok and warns
        if not ok or warns:
            print(f"  {v.name:55s} {'ok' if ok else 'WRONG':>5s} confidence {o.confidence:.2f} ({o.describe()})")
    print(f"{len(items)} own variants: wrong {bad}, wrong and not warned {unwarned}, false alarms {false_alarms}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 of the 24 turns")
    ap.add_argument("--no-fit", action="store_true", help="skip section 2 (the fits)")
    ap.add_argument("--own", action="store_true", help="also section 4 (own variants)")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}")
    turns = variants.ROTATIONS_24[[0, 5, 13, 22]] if a.quick else variants.ROTATIONS_24
    shared, posed = shared_items(), variant_items()
    print(f"\n1. structural detection, {len(turns)} turns each")
    print(f"{'group':24s} {'right':>6s} {'of':>6s}")
    for label, items in (("shared files", shared), ("variants", posed)):
        per, wrong, dt = structural(items, turns)
        for g, (ok, n) in sorted(per.items()):
            print(f"{label + ': ' + g:24s} {ok:6d} {n:6d}")
        print(f"  mean {1e3 * dt:.1f} ms per detection; wrong: " + (", ".join(f"{k} ({c})" for k, c in
                                                                         sorted(wrong.items())) or "none"))
    if not a.no_fit:
        fits(shared + posed)
    print("\n3. quadruped confidence (warns below", QUADRUPED_WARN_BELOW, ")")
    import trimesh

    legs = [trimesh.creation.cylinder(0.12, 1.0).apply_translation([0, 0.5, z]) for z in (-0.4, 0.4)]
    shapes = {"sphere": trimesh.creation.icosphere(3), "box 2x1x1": trimesh.creation.box((2.0, 1.0, 1.0)),
              "capsule": trimesh.creation.capsule(height=2.0, radius=0.5),
              "biped": trimesh.util.concatenate(legs + [trimesh.creation.box((0.6, 0.8, 1.4))
                                                        .apply_translation([0, 1.3, 0])])}
    for k, s in shapes.items():
        o = detect_orientation(mesh_from_arrays(s.vertices, s.faces))
        print(f"  {k:46s} quadruped {o.quadruped_confidence:.2f}  orientation {o.confidence:.2f}")
    for name, _, V, F, _, _ in shared:
        o = detect_orientation(mesh_from_arrays(V, F))
        print(f"  {name:46s} quadruped {o.quadruped_confidence:.2f}  orientation {o.confidence:.2f} "
              f"({axis_name(o.up)}, {axis_name(o.forward)})")
    if a.own:
        own(own_variants())
    return 0


if __name__ == "__main__":
    sys.exit(main())
