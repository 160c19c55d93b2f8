"""Fitting benchmark: automatic and landmark fits against the artist rigs of ../shared/models.

Run: ``.venv/bin/python benchmarks/bench_fit.py [--quick]``

Every error is divided by the model's body length (the mesh's extent along its
detected forward axis) and given in percent. Sections:

1. Automatic fit per rigged model: time, mean and max error over the landmark joints,
   the worst joint; beside it the *floor*: a landmark fit to all of that model's
   landmarks, the best the control parameters can do on that rig.
1b. Leave-one-out: `fit_auto`'s constants (`AutoConstants`) are medians measured on
   these same rigs; here each model is fitted with constants calibrated on the others.
1c. Where the error comes from: the same fit with constants calibrated on the model's own
   rig (its placement conventions known exactly: what the geometric measures can do)
   and on the other rigs of its own series only (one artist's pack: Quaternius'
   farm animals, Quaternius' animals; the Fox has no sibling and keeps 1b's). A
   diagnostic of the benchmark, not something `fit_auto` can use on a new mesh.
2. Six landmarks (4 paws, head, pelvis) added to the automatic fit (`fit_auto(...,
   landmarks=, rigs=)`, the rigs that condition its constants being the other eleven:
   leave-one-out), error on the other joints; beside it the same six fitted alone, and
   the mesh alone on those joints (1b's fit): together they should beat both. As a
   diagnostic (as 1c), the same fit with the rig's own constants, per model and per joint.
3. The paper's failure case (a horse too long and narrow for the skeleton): fit to all
   landmarks with only the paper's three parameters (PARAMS_PAPER) vs with all of them.
4. Time of a full-vector landmark fit to 20 targets (goal ≤ 10 ms), synthetic
   recovery on many seeds (robustness), and the automatic fit on the 50k-vertex
   koala (goal ≤ 1 s), timed in a fresh process as a user's ``quadrig fit`` runs it.
5. Per joint, averaged over the models that map it: error of the estimated target,
   of the automatic fit (also leave-one-out), and of the floor; so one sees whether
   error comes from the estimate (geometry against rig convention), from the solve
   (the fit cannot meet its targets together) or from what the parameters can express.
6. Anatomy against the rigs: where a rig's landmark breaks the convention of
   docs/anatomy.md (outside the mesh, off its limb's axis, a paw above its ground
   contact, a pelvis on the tail base, a withers or pelvis below the trunk's middle, a
   neck base up the neck rather than over the shoulder joints).
7. Every shared file: the automatic fit's wall and CPU time in a fresh process (goals:
   ≤ 0.3 s up to 10k vertices, ≤ 1 s above), its profile's top stages (what fit_auto and its orientation
   confirmation call, by cumulative CPU time), the semantic joints it leaves outside the mesh, and how far each
   limb joint lies off its limb's middle (`_off_centre`).
8. Posed and bushy-tail variants (`benchmarks/variants.py`: each rig posed by its own
   skeleton and weights, so every pose has its ground truth): mean error per pose,
   with the orientation detected and with it given, and joints outside the mesh; beside it
   the shape fit before the pose stage, and the extra poses (other angles, a hind leg
   raised, combined poses, rescaled copies) that nothing was built on.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos),
koala by Yahoo Japan (CC BY 3.0).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from quadrig.fit.auto import DEFAULT_CONSTANTS, calibrate_constants, estimate_targets, fit_auto, measure_constants
from quadrig.fit.estimate import _leg_column, _at_height
from quadrig.fit.landmarks import fit_landmarks, load_landmarks
from quadrig.fit.orient import detect_orientation
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import PARAM_NAMES, PARAMS_PAPER, SEMANTIC_JOINTS, param_model, reference_skeleton
from quadrig.skeleton.params import LENGTH_PARAMS

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
SIX = ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r", "head", "pelvis")


def _errors(fit, truth, names, body):
    e = np.array([np.linalg.norm(fit.skeleton.position(n) - truth[n]) for n in names]) / body
    return dict(zip(names, e))


def _pct(x):
    return f"{100 * x:5.1f}"


def _recovery(seeds: int) -> int:
    """How many of ``seeds`` synthetic recoveries (tests/test_fit_landmarks.py's
    generator) bring every parameter back to 1e-6 (lengths: of the scale)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_fit_landmarks import SK, placed_targets, random_params

    ok = 0
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        truth = random_params(rng)
        targets = placed_targets(truth, SK.names, rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5, 3))
        fit = fit_landmarks(SK, targets)
        ok += all(abs(getattr(fit.params, n) - getattr(truth, n))
                  < 1e-6 * (truth.scale if n in LENGTH_PARAMS or n == "scale" else 1.0) for n in PARAM_NAMES)
    return ok


def _drag(quick: bool) -> None:
    """Landmark drag as the viewer runs it (`ViewerSession.fit_to_landmarks`: every
    semantic joint a target, the scale held, each fit starting from the last, the
    mirror handle moved with the dragged one as the viewer's "Mirror drags" does): the
    bundled husky fitted automatically, then one paw's handle dragged 12 % of the body
    length forward and up in small steps, one fit per step."""
    from quadrig.examples import example_path
    from quadrig.viewer.session import ViewerSession

    session = ViewerSession(load_mesh(example_path()), reference_skeleton())
    session.auto_fit()
    targets = session.landmark_targets()
    start = targets["front_paw_l"].copy()
    body = float(np.ptp(session.mesh.vertices @ session.orientation.forward))
    steps = 15 if quick else 60
    lift = session.orientation.up * 0.04 + session.orientation.forward * 0.11
    times, miss = [], []
    for k in range(1, steps + 1):
        targets["front_paw_l"] = start + (k / steps) * body * lift
        targets["front_paw_r"] = session.mirror_point(targets["front_paw_l"])
        t0 = time.perf_counter()
        fit = session.fit_to_landmarks(targets)
        times.append(time.perf_counter() - t0)
        miss.append(dict(zip(fit.errors.names, fit.errors.per_joint))["front_paw_l"] / body)
    print(f"landmark drag in the viewer ({len(targets)} targets, scale held, warm start, mirrored), {steps} steps of "
          f"{100 * 0.12 / steps:.2f} % body length: median {1e3 * statistics.median(times):.2f} ms, "
          f"p90 {1e3 * np.percentile(times, 90):.2f} ms; dragged paw off its handle by at most {_pct(max(miss)).strip()} %")


def _series(name: str) -> str:
    """The rig's series (one artist's pack), from its folder name: ``quaternius-farm``,
    ``quaternius``, or the name itself for a rig of its own."""
    return "quaternius-farm" if name.startswith("quaternius-farm-") else (
        "quaternius" if name.startswith("quaternius-") else name)


def _convention_diagnostic(sk, cases, loo) -> None:
    """Section 1c: the automatic fit with each rig's own constants and with its series'."""
    print("\n1c. where the error comes from: constants from the rig itself, from its series only (%)")
    print(f"{'model':<24} {'own mean':>9} {'own max':>8} {'series mean':>12} {'series max':>11}  "
          f"{'(all others: mean':>18} {'max)':>5}")
    rows = []
    for k, (name, mesh, truth, names, body, measured, _, _) in enumerate(cases):
        own = calibrate_constants([measured, measured])  # MIN_RIGS = 2: the rig's own values
        sib = [c[5] for i, c in enumerate(cases) if i != k and _series(c[0]) == _series(name)]
        others = sib or [c[5] for i, c in enumerate(cases) if i != k]
        e_own = _errors(fit_auto(mesh, sk, constants=own), truth, names, body)
        e_sib = _errors(fit_auto(mesh, sk, constants=calibrate_constants(others)), truth, names, body)
        rows.append([np.mean(list(e_own.values())), max(e_own.values()),
                     np.mean(list(e_sib.values())), max(e_sib.values())])
        print(f"{name:<24} {_pct(rows[-1][0]):>9} {_pct(rows[-1][1]):>8} {_pct(rows[-1][2]):>12} "
              f"{_pct(rows[-1][3]):>11}  {_pct(loo[k][0]):>18} {_pct(loo[k][1]):>5}")
    R = np.array(rows)
    print(f"{'average':<24} {_pct(R[:, 0].mean()):>9} {_pct(R[:, 1].mean()):>8} {_pct(R[:, 2].mean()):>12} "
          f"{_pct(R[:, 3].mean()):>11}  {_pct(loo[:, 0].mean()):>18} {_pct(loo[:, 1].mean()):>5}")
    print(f"models with max ≤ 8 %: own constants {int((R[:, 1] <= 0.08).sum())}/{len(R)}, "
          f"series {int((R[:, 3] <= 0.08).sum())}/{len(R)}, all others {int((loo[:, 1] <= 0.08).sum())}/{len(R)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer timing repeats")
    ap.add_argument("--seeds", type=int, default=100, help="synthetic recoveries in section 4")
    ap.add_argument("--fresh-fit", nargs=3, metavar=("MESH", "HOLED", "REPS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.fresh_fit:
        path, holed, reps = args.fresh_fit
        print(json.dumps(_timed_fits(Path(path), holed == "1", int(reps))))
        return 0
    if not MODELS.is_dir():
        print(f"models folder {MODELS} not found")
        return 1
    sk = reference_skeleton()
    rigged = sorted(MODELS.glob("*/*.landmarks.json"))
    per_joint = {n: {"target": [], "auto": [], "loo": [], "floor": []} for n in SEMANTIC_JOINTS}
    rows, six_rows, loo_cases, anatomy_rows, six_joints = [], [], [], [], {}
    print("1. automatic fit vs artist landmarks (error / body length, %)")
    # CPU time beside wall time: on a shared machine the wall time includes waiting.
    print(f"{'model':<24} {'verts':>6} {'sec':>6} {'cpu':>6} {'mean':>6} {'max':>6}  {'worst joint':<16}"
          f"{'floor mean':>11} {'floor max':>10}")
    for lm in rigged:
        name = lm.parent.name
        mesh = load_mesh(lm.with_name(lm.name.replace(".landmarks.json", ".glb")))
        truth = load_landmarks(lm)
        names = [n for n in truth if sk.has(n)]
        orient = detect_orientation(mesh)
        body = float(np.ptp(mesh.vertices @ orient.forward))
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            fit = fit_auto(mesh, sk)
            sec, cpu = time.perf_counter() - t0, time.process_time() - c0
        except ValueError as e:  # reported, not hidden: the acceptance says no model errors out
            print(f"{name:<24} ERROR {e}")
            continue
        ea = _errors(fit, truth, names, body)
        # What this rig implies for fit_auto's constants (its geometric measures do not
        # depend on the constants), for the leave-one-out figure below.
        est = estimate_targets(mesh, orient)
        measured = measure_constants(est, {n: orient.to_canonical(p) for n, p in truth.items()})
        loo_cases.append((name, mesh, truth, names, body, measured, np.mean(list(ea.values())), max(ea.values())))
        floor = fit_landmarks(sk, truth, orientation=orient, regularization=1e-3)
        ef = _errors(floor, truth, names, body)
        for n in names:
            per_joint[n]["auto"].append(ea[n])
            per_joint[n]["floor"].append(ef[n])
            q = fit.targets.get(n)
            per_joint[n]["target"].append(np.nan if q is None else np.linalg.norm(q - truth[n]) / body)
        worst = max(ea, key=ea.get)
        rows.append((np.mean(list(ea.values())), max(ea.values()), np.mean(list(ef.values())), max(ef.values()), sec))
        print(f"{name:<24} {len(mesh.vertices):>6} {sec:6.3f} {cpu:6.3f} {_pct(rows[-1][0]):>6} {_pct(rows[-1][1]):>6}  "
              f"{worst + ' ' + _pct(ea[worst]).strip():<16}{_pct(rows[-1][2]):>11} {_pct(rows[-1][3]):>10}")
        anatomy_rows.append((name, _anatomy_flags(mesh, orient, est, truth)))
    R = np.array(rows)
    print(f"{'average over ' + str(len(R)) + ' models':<45} {_pct(R[:, 0].mean()):>6} {_pct(R[:, 1].mean()):>6}  "
          f"{'(worst ' + _pct(R[:, 1].max()).strip() + ')':<16}{_pct(R[:, 2].mean()):>11} {_pct(R[:, 3].mean()):>10}")
    print(f"every model's max ≤ 10 % -> {'met' if R[:, 1].max() <= 0.10 else 'NOT met'}; "
          f"slowest auto fit {R[:, 4].max():.3f} s (the mean's goal is leave-one-out, 1b)")

    print("\n1b. leave-one-out: fit_auto's constants calibrated (medians) on the other rigs, error on this one (%)")
    print(f"{'model':<24} {'mean':>6} {'max':>6}  {'worst joint':<16} {'(with defaults: mean':>21} {'max)':>5}")
    loo, loo_errors = [], []
    for k, (name, mesh, truth, names, body, _, d_mean, d_max) in enumerate(loo_cases):
        c = calibrate_constants([case[5] for i, case in enumerate(loo_cases) if i != k])
        e = _errors(fit_auto(mesh, sk, constants=c), truth, names, body)
        for n in names:
            per_joint[n]["loo"].append(e[n])
        worst = max(e, key=e.get)
        loo.append((np.mean(list(e.values())), max(e.values())))
        loo_errors.append(e)
        print(f"{name:<24} {_pct(loo[-1][0]):>6} {_pct(loo[-1][1]):>6}  {worst + ' ' + _pct(e[worst]).strip():<16} "
              f"{_pct(d_mean):>21} {_pct(d_max):>5}")
    Lo = np.array(loo)
    print(f"{'average (leave-one-out)':<24} {_pct(Lo[:, 0].mean()):>6} {_pct(Lo[:, 1].mean()):>6}  "
          f"{'(worst ' + _pct(Lo[:, 1].max()).strip() + ')':<16}")
    print(f"goals: leave-one-out mean ≤ 3.2 % -> {'met' if Lo[:, 0].mean() <= 0.032 else 'NOT met'}; every model's "
          f"worst joint ≤ 10 % -> {'met' if Lo[:, 1].max() <= 0.10 else 'NOT met'} "
          f"({int((Lo[:, 1] <= 0.10).sum())}/{len(Lo)} models)")
    full = calibrate_constants([case[5] for case in loo_cases])
    drift = max([abs(a - b) for n in full.torso for a, b in zip(full.torso[n], DEFAULT_CONSTANTS.torso[n])]
                + [abs(a - b) for n in full.leg for a, b in zip(full.leg[n], DEFAULT_CONSTANTS.leg[n])]
                + [abs(getattr(full, f) - getattr(DEFAULT_CONSTANTS, f)) for f in ("head_arc", "neck_arc", "paw_lift", "knee_top")])
    print(f"defaults vs a calibration on all {len(loo_cases)} rigs: largest difference {drift:.3f} (rounding)")
    _convention_diagnostic(sk, loo_cases, Lo)

    # 2. Six landmarks, the rigs that condition the constants being the other ones (leave-one-out).
    for k, (name, mesh, truth, names, body, own, _, _) in enumerate(loo_cases):
        six = {n: truth[n] for n in SIX if n in truth}
        rest = [n for n in names if n not in six]
        others = [case[5] for i, case in enumerate(loo_cases) if i != k]
        e6 = _errors(fit_auto(mesh, sk, landmarks=six, rigs=others), truth, rest, body)
        # The same fit with the rig's own constants (its conventions known exactly; a
        # diagnostic, as 1c): what is left of the gap is the rigs' conventions, not the measures.
        e6own = _errors(fit_auto(mesh, sk, landmarks=six, rigs=[own, own]), truth, rest, body)
        for n in rest:
            six_joints.setdefault(n.removesuffix("_l").removesuffix("_r"), []).append((e6[n], e6own[n]))
        alone = _errors(fit_landmarks(sk, six, orientation=detect_orientation(mesh), regularization=1e-2), truth, rest,
                        body)
        six_rows.append((name, len(six), np.mean(list(e6.values())), max(e6.values()), max(e6, key=e6.get),
                         np.mean(list(alone.values())), max(alone.values()),
                         np.mean([loo_errors[k][n] for n in rest]), np.mean(list(e6own.values()))))
    print("\n2. 6 landmarks (4 paws, head, pelvis) added to the automatic fit: error on the other joints (%);")
    print("   constants from the other rigs nearest the landmarks' conventions (conditioned_constants, leave-one-out)")
    print("   beside it the mesh alone on the same joints: 1b's leave-one-out fit, without the landmarks")
    print(f"{'model':<24} {'given':>5} {'mean':>6} {'max':>6}  {'worst':<12} {'(landmarks alone: mean':>23} {'max)':>5}"
          f" {'(mesh alone: mean)':>19} {'(own constants: mean)':>22}")
    for name, k, mean, mx, worst, a_mean, a_max, m_mean, o_mean in six_rows:
        print(f"{name:<24} {k:>5} {_pct(mean):>6} {_pct(mx):>6}  {worst:<12} {_pct(a_mean):>23} {_pct(a_max):>5}"
              f" {_pct(m_mean):>19} {_pct(o_mean):>22}")
    print(f"{'average':<24} {'':>5} {_pct(np.mean([r[2] for r in six_rows])):>6} "
          f"{_pct(np.mean([r[3] for r in six_rows])):>6}  {'':<12} {_pct(np.mean([r[5] for r in six_rows])):>23} "
          f"{_pct(np.mean([r[6] for r in six_rows])):>5} {_pct(np.mean([r[7] for r in six_rows])):>19} "
          f"{_pct(np.mean([r[8] for r in six_rows])):>22}")
    print("per joint, conditioned | own constants: " + ", ".join(
        f"{n} {_pct(np.mean([a for a, _ in v])).strip()} | {_pct(np.mean([b for _, b in v])).strip()}"
        for n, v in sorted(six_joints.items(), key=lambda kv: -np.mean([a - b for a, b in kv[1]]))))
    better = sum(r[2] < min(r[5], r[7]) for r in six_rows)
    print(f"landmarks and mesh together beat both alone on {better}/{len(six_rows)} models")
    six_mean = np.mean([r[2] for r in six_rows])
    print(f"goal: other joints ≤ 2.5 % -> {'met' if six_mean <= 0.025 else 'NOT met'} ({_pct(six_mean).strip()} %)")

    print("\n3. the paper's failure case: fit to all landmarks, paper's 3 params vs all params (%)")
    print(f"{'model':<24} {'params':<8} {'mean':>6} {'max':>6} {'Σe':>8} {'E':>8}")
    for folder, file in (("quaternius-farm-horse", "Horse"), ("quaternius-horse", "Horse")):
        lm = MODELS / folder / f"{file}.landmarks.json"
        if not lm.exists():
            continue
        mesh = load_mesh(lm.with_name(f"{file}.glb"))
        truth = load_landmarks(lm)
        orient = detect_orientation(mesh)
        body = float(np.ptp(mesh.vertices @ orient.forward))
        for label, free in (("paper 3", PARAMS_PAPER), ("all", None)):
            fit = fit_landmarks(sk, truth, free=free, orientation=orient)
            e = _errors(fit, truth, list(truth), body)
            print(f"{folder:<24} {label:<8} {_pct(np.mean(list(e.values()))):>6} {_pct(max(e.values())):>6} "
                  f"{fit.total_sum / body:8.4f} {fit.total_rss / body:8.4f}")
    print("(Σe and E also divided by body length; 'paper 3' keeps the scale of the best similarity fit)")

    print(f"\n4. timing (load average {' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    model = param_model(sk)
    rng = np.random.default_rng(0)
    twenty = SEMANTIC_JOINTS[:20]
    times, cpu, evals = [], [], []
    reps = 10 if args.quick else 40
    for i in range(reps):
        s = float(rng.uniform(0.5, 5.0))
        b = model.bounds(s)
        p = model.rest_params(s).replace(**{n: float(rng.uniform(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo)))
                                            for n, (lo, hi) in b.items() if n not in ("scale", "ankle_angle",
                                                                                       "front_ankle_angle")})
        P = model.world_positions(p)
        targets = {n: P[sk.index(n)] + rng.normal(0, 0.01 * s, 3) for n in twenty}
        t0, c0 = time.perf_counter(), time.process_time()
        fit = fit_landmarks(sk, targets, tol=1e-8)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        evals.append(fit.iterations)
    # CPU time beside wall time: on a shared machine the wall time includes waiting.
    print(f"landmark fit, all {len(model.rest_params().to_dict())} params + placement, 20 targets: "
          f"median {1e3 * statistics.median(times):.2f} ms, p90 {1e3 * np.percentile(times, 90):.2f} ms "
          f"(CPU median {1e3 * statistics.median(cpu):.2f} ms; {sum(evals)} evaluations in all, a Jacobian counting one, "
          f"which the load does not change) over {reps} fits (goal ≤ 10 ms)")
    # The shape fit's Jacobian: exact through the linear and rotation edits, the leg IK
    # (`LegEdits.solve_one`) differenced once per variant that moves or shapes a leg.
    shape = [n for n in PARAM_NAMES if n != "scale"]
    v = np.array(model.rest_params(1.0).to_vector())
    steps = np.full(len(shape), 1e-7)
    jac = []
    for _ in range(50 if args.quick else 200):
        c0 = time.process_time()
        model.derivatives(v, shape, steps)
        jac.append(time.process_time() - c0)
    print(f"Jacobian of the shape fit (ParamModel.derivatives, {len(shape)} parameters, "
          f"{len(model._derivative_plan(tuple(shape)).ik_variants)} leg-IK variants): "
          f"CPU median {1e6 * statistics.median(jac):.0f} us")
    _drag(args.quick)
    # The landmark fit's robustness: the unit test's synthetic recovery on many seeds.
    print(f"synthetic recovery (random valid params, every joint a target, random placement): "
          f"{_recovery(args.seeds)} of {args.seeds} seeds recover every parameter to 1e-6")
    koala = MODELS / "koala-yahoojapan-thingiverse" / "koala.obj"
    if koala.exists():
        mesh = load_mesh(koala)
        sec, cpu = _fresh_fit(koala, 1)
        print(f"automatic fit on koala.obj ({len(mesh.vertices)} vertices): {sec:.3f} s "
              f"(CPU {cpu:.3f} s; goal ≤ 1 s, {_FRESH})")
        # The same mesh with a hole: not watertight, so inside tests use the winding number.
        sec, cpu = _fresh_fit(koala, 1, holed=True)
        print(f"automatic fit on koala.obj with 10 triangles removed (open mesh): {sec:.3f} s "
              f"(CPU {cpu:.3f} s; goal ≤ 1 s, {_FRESH}; load average now "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})")

    print("\n5. per joint, mean over the models that map it (error / body length, %)")
    print("   target: the estimated target itself; auto: the automatic fit; loo: the same, leave-one-out;")
    print("   floor: a fit to all the rig's landmarks (what the parameters can do)")
    print(f"{'joint':<14} {'models':>6} {'target':>7} {'auto':>6} {'loo':>6} {'floor':>6}   where the error comes from")
    for n, d in per_joint.items():
        if not d["auto"]:
            continue
        t, a, lo, f = (float(np.nanmean(d[k])) for k in ("target", "auto", "loo", "floor"))
        # The estimate's own error, what the solve adds to it (the targets cannot all be
        # met at once) and what the parameters cannot express (the floor), largest first.
        parts = sorted([(100 * t, "estimate"), (100 * (a - t), "solve"), (100 * f, "parameters")], reverse=True)
        why = ", ".join(f"{name} {v:+.1f}" if name == "solve" else f"{name} {v:.1f}" for v, name in parts)
        print(f"{n:<14} {len(d['auto']):>6} {_pct(t):>7} {_pct(a):>6} {_pct(lo):>6} {_pct(f):>6}   {why}")

    print("\n6. anatomy (docs/anatomy.md) against the rigs: landmarks that break the convention")
    for name, flags in anatomy_rows:
        print(f"{name:<24} " + ("; ".join(flags) if flags else "none"))
    _per_file(sk, args.quick)
    _variants(sk)
    return 0


def _variants(sk) -> None:
    """Section 8: the automatic fit on every posed and bushy-tail variant, and on the extra
    poses (`variants.EXTRA_POSES`, `variants.TRUNK_POSES`, rescaled copies); with the
    orientation given, also the shape fit before the pose stage (`FitResult.standing`)."""
    try:
        import variants as vr  # benchmarks/variants.py, beside this script
    except ImportError:
        print("\n8. variants: benchmarks/variants.py not found, section skipped")
        return
    from quadrig.fit.orient import axis_name

    print("\n8. posed and bushy-tail variants: mean error / body length (%), orientation detected | given;"
          "\n   'shape' is the same given-orientation fit before the pose stage (the standing shape unposed)")
    per, wrong, outside, outside0, count, extra_kinds = {}, 0, 0, 0, 0, set()
    for path in vr.rigged_models(MODELS):
        rig = vr.load_rig(path)
        found = vr.posed(rig) + [v for v in (vr.bushy_tail(rig, False), vr.bushy_tail(rig, True)) if v is not None]
        sit = next(v for v in found if v.name.endswith(".sitting"))
        extra = vr.extra_variants(rig) + vr.posed(rig, list(vr.TRUNK_POSES)) + [vr.rescaled(sit, 0.01),
                                                                                vr.rescaled(sit, 100.0)]
        extra_ids = {id(v) for v in extra}
        for v in found + extra:
            mesh = mesh_from_arrays(v.vertices, v.faces)
            body = float(np.ptp(v.vertices @ v.forward))
            kind = v.name.split(".", 1)[1]
            if id(v) in extra_ids:
                extra_kinds.add(kind)
            names = [n for n in v.truth if sk.has(n)]
            row = []
            for given in (False, True):
                kw = dict(up=axis_name(v.up), forward=axis_name(v.forward)) if given else {}
                fit = fit_auto(mesh, sk, **kw)
                row.append(float(np.mean([np.linalg.norm(fit.skeleton.position(n) - v.truth[n]) for n in names])) / body)
                if not given:
                    wrong += not (np.allclose(fit.orientation.up, v.up) and np.allclose(fit.orientation.forward, v.forward))
                elif id(v) not in extra_ids:
                    outside += int((~mesh.contains(np.array([fit.skeleton.position(n) for n in names]))).sum())
            shape = fit.standing if fit.standing is not None else fit.skeleton
            row.append(float(np.mean([np.linalg.norm(shape.position(n) - v.truth[n]) for n in names])) / body)
            if id(v) not in extra_ids:
                outside0 += int((~mesh.contains(np.array([shape.position(n) for n in names]))).sum())
                count += 1
            per.setdefault(kind, []).append(row)
    print(f"{'variant':<24} {'models':>6} {'detected':>9} {'given':>6} {'shape':>6}")
    for kind, rows in per.items():
        R = np.array(rows)
        print(f"{kind:<24} {len(R):>6} {_pct(R[:, 0].mean()):>9} {_pct(R[:, 1].mean()):>6} {_pct(R[:, 2].mean()):>6}")
    shared = [r for k, rows in per.items() if k not in extra_kinds and not k.startswith("bushy") and k != "standing"
              for r in rows]
    posed = np.array(shared)
    print(f"{'posed (not standing)':<24} {len(posed):>6} {_pct(posed[:, 0].mean()):>9} {_pct(posed[:, 1].mean()):>6}"
          f" {_pct(posed[:, 2].mean()):>6}   (goal mean ≤ 4.5 %)")
    more = np.array([r for k, rows in per.items() if k in extra_kinds for r in rows])
    print(f"{'extra poses, rescaled':<24} {len(more):>6} {_pct(more[:, 0].mean()):>9} {_pct(more[:, 1].mean()):>6}"
          f" {_pct(more[:, 2].mean()):>6}")
    print(f"{count} shared variants: orientation wrong on {wrong} (extras included); with it given, {outside} semantic "
          f"joints outside the mesh ({outside0} before the pose stage)")


def _anatomy_flags(mesh, orient, est, truth) -> list[str]:
    """Where the rig's landmarks (file frame) break docs/anatomy.md's convention, as
    short phrases; measured against the mesh and the estimate's limb axes."""
    L, H, b = est.body_length, est.height, est.body
    T = {n: orient.to_canonical(p) for n, p in truth.items()}
    names = list(T)
    flags = []
    inside = mesh.contains(np.array([truth[n] for n in names]))
    out = [n for n, ok in zip(names, inside) if not ok]
    if out:
        flags.append("outside the mesh: " + ", ".join(out))
    off = []
    for n, p in T.items():
        base, side = (n[:-2], n[-1]) if n.endswith(("_l", "_r")) else (n, "")
        rows = _leg_column(est, base, side) if side else None
        if rows is None or base.endswith("paw"):
            continue
        xz = _at_height(rows, p[1])
        r = float(np.interp(p[1], rows[:, 0], rows[:, 3]))
        d = float(np.hypot(p[0] - xz[0], p[2] - xz[1]))
        if p[1] <= rows[-1, 0] and d > 0.6 * max(r, 1e-12):
            off.append(f"{n} {d / L * 100:.1f}%")
    if off:
        flags.append("off its leg's axis: " + ", ".join(off))
    high = [f"{n} at {T[n][1] / H * 100:.0f}% of the height" for n in names
            if n.endswith(("paw_l", "paw_r")) and T[n][1] > 0.05 * H]
    if high:
        flags.append("paw above its ground contact: " + ", ".join(high))
    if "pelvis" in T and "tail_base" in T and np.linalg.norm(T["pelvis"] - T["tail_base"]) < 0.01 * L:
        flags.append("pelvis on the tail base (two joints apart in the animal)")
    for n, side in (("withers", "front"), ("pelvis", "hind")):
        if n in T:
            mid = 0.5 * (b[f"belly_{side}"] + b[f"back_{side}"])
            if T[n][1] < mid:
                flags.append(f"{n} below the trunk's middle ({(T[n][1] - b[f'belly_{side}']) / max(b[f'back_{side}'] - b[f'belly_{side}'], 1e-12) * 100:.0f}% of its depth; the convention: upper third)")
    if "neck_base" in T and "shoulder_l" in T and "shoulder_r" in T:
        ahead = (T["neck_base"][2] - 0.5 * (T["shoulder_l"][2] + T["shoulder_r"][2])) / L
        if ahead > 0.05:
            flags.append(f"neck_base up the neck, {100 * ahead:.0f}% of the body length ahead of the shoulder joints "
                         "(C7/T1 is over them)")
    if "neck_base" in T and len(est.head_line) >= 2:
        d = float(np.min(np.linalg.norm(est.head_line * [0.0, 1.0, 1.0] - T["neck_base"], axis=1)))
        if d > 0.05 * L:
            flags.append(f"neck_base {d / L * 100:.1f}% off the neck's centreline")
    return flags


#: Semantic joints that sit in a limb's cross-section (the legs below their roots, the
#: neck, head and tail): section 7 measures how far off its middle each one lies.
_LIMB_JOINTS = ("elbow", "wrist", "front_paw", "knee", "hock", "hind_paw", "neck_base", "head", "nose",
                "tail_base", "tail_tip")


def _off_centre(mesh, fit) -> dict:
    """For each limb joint of ``fit`` (see `_LIMB_JOINTS`): how far off its limb's middle
    it lies across its bone (parent → joint), laterally (the horizontal axis ⊥ the bone)
    and in the bone's vertical plane (the other axis ⊥ it): name → (lateral, sagittal),
    each |t₊ − t₋| / (t₊ + t₋) with t± the distances to the first surface hit each way
    (embree rays): 0 at the chord's middle, 1 on the surface or outside."""
    sk = fit.skeleton
    P = sk.world_positions()
    names = [n for n in SEMANTIC_JOINTS if n.removesuffix("_l").removesuffix("_r") in _LIMB_JOINTS]
    up = fit.orientation.up
    origins, dirs = [], []
    for n in names:
        j = sk.index(n)
        b = P[j] - P[sk.parents[j]]
        b /= np.linalg.norm(b)
        d1 = np.cross(b, up if abs(b @ up) < 0.9 else fit.orientation.forward)
        d1 /= np.linalg.norm(d1)
        d2 = np.cross(b, d1)
        origins += [P[j]] * 4
        dirs += [d1, -d1, d2, -d2]
    origins, dirs = np.array(origins), np.array(dirs)
    loc, ray, _ = mesh.trimesh().ray.intersects_location(origins, dirs, multiple_hits=False)
    t = np.full(len(origins), np.inf)
    t[ray] = np.linalg.norm(loc - origins[ray], axis=1)
    t = t.reshape(len(names), 2, 2)
    with np.errstate(invalid="ignore"):
        off = np.abs(t[..., 0] - t[..., 1]) / (t[..., 0] + t[..., 1])
    off = np.where(np.isfinite(off), off, 1.0)
    off[~mesh.contains(P[[sk.index(n) for n in names]])] = 1.0
    return {n: (float(a), float(b)) for n, (a, b) in zip(names, off)}


#: The functions through which `fit_auto` reaches its stages: itself (a turned file is
#: fitted by fit_auto turned), the orientation confirmation, the fit in one orientation
#: and the lambda between them, as (file name, function name).
_THROUGH = {("auto.py", "fit_auto"), ("auto.py", "_fit_oriented"), ("auto.py", "<lambda>"),
            ("orient_confirm.py", "confirmed_fit")}


def _stages(prof, top: int = 4) -> list:
    """The ``top`` stages of ``fit_auto`` in a cProfile, (seconds, name) by cumulative
    time: the quadrig functions that it calls directly or through `_THROUGH` (the
    orientation confirmation fits each hypothesis), so the confirmation's own stages (the
    detection, the limb analysis of its head vote) count beside the fit's; a stage called
    on both levels counts its calls on both."""
    import pstats

    st = pstats.Stats(prof).stats
    callers = {f for f in st if (Path(f[0]).name, f[2]) in _THROUGH}
    rows = []
    for f, v in st.items():
        if "quadrig" in f[0] and f not in callers:
            cum = sum(v[4][a][3] for a in callers if a in v[4])
            if cum > 0:
                rows.append((cum, f[2]))
    return sorted(rows, reverse=True)[:top]


def _forget_limbs() -> None:
    """Empty `find_limbs`' memo of the last meshes, so that a timed fit is a user's first."""
    from quadrig.fit import limbs

    getattr(limbs, "_ANALYSES", {}).clear()


#: How `_fresh_fit` times: what the timing lines say of it.
_FRESH = "first fit in a fresh process after a warm-up fit on the bundled example, loading excluded"


def _holed(mesh):
    """``mesh`` welded with its first 10 triangles removed: an open mesh (section 4)."""
    w = mesh.welded()
    return mesh_from_arrays(w.vertices, w.faces[10:])


def _timed_fits(path: Path, holed: bool, reps: int) -> list:
    """In this process: one warm-up fit on the bundled example (imports, one-time setup),
    then ``reps`` first fits of the mesh at ``path`` (each freshly loaded, the limbs memo
    emptied; ``holed``: `_holed`), [(wall s, CPU s)] per fit, loading excluded."""
    from quadrig.examples import example_path

    sk = reference_skeleton()
    fit_auto(load_mesh(example_path()), sk)
    runs = []
    for _ in range(reps):
        mesh = load_mesh(path)
        mesh = _holed(mesh) if holed else mesh
        _forget_limbs()
        t0, c0 = time.perf_counter(), time.process_time()
        fit_auto(mesh, sk)
        runs.append((time.perf_counter() - t0, time.process_time() - c0))
    return runs


def _fresh_fit(path: Path, reps: int, holed: bool = False) -> tuple[float, float]:
    """Median (wall s, CPU s) of `_timed_fits` run in a fresh interpreter with this
    process's quadrig: as a user's ``quadrig fit MESH`` runs, whatever state the earlier sections leave here."""
    import quadrig

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(quadrig.__file__).resolve().parents[1])]
                                        + [p for p in [env.get("PYTHONPATH")] if p])
    run = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--fresh-fit", str(path), "1" if holed else "0",
                          str(reps)], env=env, capture_output=True, text=True)
    if run.returncode != 0:  # the child's own error, not only its exit code
        raise RuntimeError(f"fresh-process fit of {path} failed (exit {run.returncode}): {run.stderr.strip()[-2000:]}")
    runs = json.loads(run.stdout.splitlines()[-1])
    return tuple(statistics.median(r[k] for r in runs) for k in (0, 1))


def _per_file(sk, quick: bool) -> None:
    """Section 7: fit_auto's time on every shared file, its profile's top stages, and
    whether every joint ends inside the mesh and centred in its limb."""
    import cProfile

    files = sorted(p for p in MODELS.glob("*/*") if p.suffix in (".glb", ".gltf", ".obj"))
    reps = 1 if quick else 3
    print(f"\n7. fit_auto per shared file: wall and CPU s (median of {reps}, each a {_FRESH}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}), the profile's top stages (cumulative CPU s under cProfile in this process, of the profiled fit's CPU s: the profiler's own cost inflates both), "
          f"semantic joints outside the mesh, limb joints off their limb's middle by more than 0.5 laterally and in the bone's vertical plane (_off_centre)")
    print(f"{'file':<46} {'verts':>6} {'wall':>6} {'cpu':>6} {'out':>4} {'lat':>4} {'sag':>4} "
          f"{'worst lateral':<18} top stages")
    worst = {"small": (0.0, ""), "large": (0.0, "")}
    for path in files:
        mesh = load_mesh(path)
        wall, cpu = _fresh_fit(path, reps)
        _forget_limbs()
        prof = cProfile.Profile(time.process_time)
        c0 = time.process_time()
        prof.enable()
        fit = fit_auto(mesh, sk)
        prof.disable()
        profiled = time.process_time() - c0
        P = np.array([fit.skeleton.position(n) for n in SEMANTIC_JOINTS])
        out = int((~mesh.contains(P)).sum())
        off = _off_centre(mesh, fit)
        far = max(off, key=lambda n: off[n][0])
        size = "small" if len(mesh.vertices) <= 10_000 else "large"
        worst[size] = max(worst[size], (wall, path.name))
        stages = f"(of {profiled:.3f}) " + ", ".join(f"{name} {cum:.3f}" for cum, name in _stages(prof))
        print(f"{path.parent.name + '/' + path.name:<46} {len(mesh.vertices):>6} {wall:6.3f} {cpu:6.3f} {out:>4} "
              f"{sum(a > 0.5 for a, _ in off.values()):>4} {sum(b > 0.5 for _, b in off.values()):>4} "
              f"{far + f' {off[far][0]:.2f}':<18} {stages}")
    (s_t, s_n), (l_t, l_n) = worst["small"], worst["large"]
    print(f"goals: ≤ 0.3 s up to 10k vertices -> {'met' if s_t <= 0.3 else 'NOT met'} (slowest {s_n} {s_t:.3f} s); "
          f"≤ 1 s above -> {'met' if l_t <= 1.0 else 'NOT met'} (slowest {l_n or '-'} {l_t:.3f} s); load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    raise SystemExit(main())
