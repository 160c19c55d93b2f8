"""Skin weights: quadrig's bone heat against Blender's automatic weights, side by side.

    .venv/bin/python benchmarks/bench_skin.py [--quick] [--blender-timeout S] [--json OUT.json]

For every rigged model in ../shared/models, both methods weight the *artist's own
skeleton* (its joints that carry weight in the file):

- quadrig: `BoneHeatSolver` on the file as it comes (seconds include all setup);
  both on the same bone segments (`ArtistRig.bones`: Blender's importer's segments
  for rigs that keep bones on +Y, which is every Quaternius rig); best of 15 runs each;
- Blender (bpy, ``parent_set(type="ARMATURE_AUTO")``) on the file as it comes, and again
  after the usual workarounds (apply transforms, merge by distance).

Reported: (a) seconds of each; (b) failures: vertices left unweighted, and whether
Blender said "failed to find solution"; (c) deformation error against the artist's
own weights while every one of the model's clips plays (sampled at 30 fps): mean
and max vertex distance over all frames, divided by body length (the larger
horizontal extent of the bind-pose mesh). Blender's weights are used in full (all
influences, normalised, as its Armature modifier does); unweighted vertices stay at
rest, as they do in Blender.

Timing is single-threaded on both sides (see the top of the file), best of 15 runs of
each model (3 for the koala sizes), in milliseconds for the models: both tools take
1–60 ms there, and on a shared 2-core machine single runs scatter by ±30 % (with 5
runs the best still moved by 0.5 ms from one benchmark run to the next on the 1 ms
farm animals; 15 runs cost either tool under a second per model).

Then scaling: the koala (Yahoo Japan, CC BY 3.0) at 3.5k, 14k, 50k and 200k vertices
(midpoint subdivision), weighted on quadrig's automatically fitted skeleton, with
Blender's time beside ours where it finishes within the timeout, and the 50k koala with
40 bones. At each size the same heat system is also solved by SuperLU and by CHOLMOD
(cholespy), which is how `quadrig.skin.sparse_solve.CHOLMOD_MIN_SIZE` is chosen.
The load average is printed before and after (the machine may be shared).

Models: Quaternius (CC0), Fox (mesh CC0 PixelMannen, rig CC BY 4.0 @tomkranis), koala
(CC BY 3.0, Yahoo Japan / Thingiverse); see ../shared/models/*/SOURCE.txt.
"""

from __future__ import annotations

import os

# Runs per model for both tools (the best counts).
MODEL_REPEATS = 15

# Both sides single-threaded: Blender's bone heat runs on one thread, and on a small
# busy machine BLAS/OpenMP threads only fight each other. QUADRIG_BENCH_THREADS=N
# changes it (set before numpy is imported).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, os.environ.get("QUADRIG_BENCH_THREADS", "1"))

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
BLENDER_PY = ROOT / ".venv-blender" / "bin" / "python"
DRIVER = ROOT / "tools" / "blender_check.py"

sys.path.insert(0, str(ROOT / "src"))

from quadrig.io.gltf import write_rigged_glb  # noqa: E402
from quadrig.io.gltf_read import read_rig  # noqa: E402
from quadrig.geometry import mesh_from_arrays  # noqa: E402
from quadrig.io.mesh import load_mesh  # noqa: E402
from quadrig.skin import BoneHeatSolver, deform_lbs  # noqa: E402

def blender(args, timeout: float) -> dict | None:
    """Run the Blender driver; None when it times out."""
    try:
        out = subprocess.run([str(BLENDER_PY), str(DRIVER), *map(str, args)], capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if out.returncode != 0 or "@@JSON@@" not in out.stdout:
        raise RuntimeError(f"Blender driver failed: {out.stderr[-1500:]}")
    return json.loads(out.stdout.split("@@JSON@@", 1)[1])


def ours(vertices, faces, heads, tails, repeats: int = 3):
    """Best-of-``repeats`` wall time (setup + solve), best CPU time, and the weights."""
    best, cpu, w = np.inf, np.inf, None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        w = BoneHeatSolver(vertices, faces, progress=False).solve(heads, tails)
        best, cpu = min(best, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return best, cpu, w


def solver_times(vertices, faces, heads, tails, repeats: int) -> dict:
    """CPU seconds of SuperLU and of CHOLMOD (best of ``repeats``) on the heat system that
    `BoneHeatSolver` builds for these bones, and their largest disagreement."""
    import quadrig.skin.solver as solver_module
    from quadrig.skin.sparse_solve import solve_spd

    seen = {}
    real = solver_module.solve_spd

    def capture(A, rhs):
        seen["A"], seen["rhs"] = A.tocsc(), rhs
        return real(A, rhs)

    solver_module.solve_spd = capture
    try:
        BoneHeatSolver(vertices, faces, progress=False).solve(heads, tails)
    finally:
        solver_module.solve_spd = real
    A, rhs = seen["A"], seen["rhs"]
    A.sort_indices()

    def superlu():
        return solve_spd(A, rhs, method="superlu")

    def cholmod():
        return solve_spd(A, rhs, method="cholmod")

    res = {}
    for name, fn in (("superlu", superlu), ("cholmod", cholmod)):
        best = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            X = fn()
            best = min(best, time.process_time() - t0)
        res[name] = (best, X)
    return {"superlu_s": res["superlu"][0], "cholmod_s": res["cholmod"][0],
            "solver_diff": float(np.abs(res["superlu"][1] - res["cholmod"][1]).max())}


def blender_dense(doc: dict, vertices: np.ndarray, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Blender's per-vertex group weights on our vertices (matched by position), (V, J), a
    (V,) mask of vertices Blender left unweighted, and the largest matching distance."""
    P = np.asarray(doc["positions"])
    # Blender's importer may place a skinned mesh at another scale than the glTF scene
    # graph does (the farm pug's armature node is scaled by 0.395, which Blender leaves
    # off the mesh); heat weights do not depend on scale, so match up to a similarity.
    lo_b, lo_o = P.min(axis=0), vertices.min(axis=0)
    scale = np.linalg.norm(np.ptp(vertices, axis=0)) / max(np.linalg.norm(np.ptp(P, axis=0)), 1e-300)
    P = (P - lo_b) * scale + lo_o
    col = {n: k for k, n in enumerate(names)}
    Wb = np.zeros((len(P), len(names)))
    for i, groups in enumerate(doc["weights"]):
        for name, w in groups:
            if name in col:
                Wb[i, col[name]] += w
    dist, idx = cKDTree(P).query(vertices)
    W = Wb[idx]
    s = W.sum(axis=1)
    empty = s <= 0
    W[~empty] /= s[~empty, None]
    return W, empty, float(dist.max())


def clip_errors(mesh_v, rig, W_ref, candidates: dict, body: float) -> dict:
    """Mean and max vertex distance / body length over every frame of every clip."""
    acc = {k: [0.0, 0.0, 0] for k in candidates}
    for clip in rig.clips:
        for T in clip.T_world_joint:
            ref = deform_lbs(mesh_v, W_ref, T, rig.inverse_bind)
            for k, (W, frozen) in candidates.items():
                v = deform_lbs(mesh_v, W, T, rig.inverse_bind)
                if frozen is not None and frozen.any():
                    v[frozen] = mesh_v[frozen]  # Blender leaves unweighted vertices in place
                d = np.linalg.norm(v - ref, axis=1) / body
                acc[k][0] += d.sum()
                acc[k][1] = max(acc[k][1], float(d.max()))
                acc[k][2] += len(d)
    return {k: (a[0] / max(a[2], 1), a[1]) for k, a in acc.items()}


def bench_models(timeout: float, quick: bool) -> list[dict]:
    rows = []
    files = sorted(p.with_name(p.name.replace(".landmarks.json", ".glb")) for p in MODELS.glob("*/*.landmarks.json"))
    if quick:
        files = files[:3]
    for path in files:
        mesh = load_mesh(path)
        rig = read_rig(path, mesh, fps=30)
        deforming = rig.deforming()
        bones = rig.bones()  # Blender's importer's bone segments: the same bones for both
        names = list(rig.names)
        t_ours, c_ours, w = ours(mesh.vertices, mesh.faces, bones.heads, bones.tails, repeats=MODEL_REPEATS)
        W_ours = w.to_joints(bones.joint_index, rig.num_joints).dense()
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump([names[j] for j in np.flatnonzero(deforming)], f)
            bones_file = f.name
        raw = blender(["autoweights", path, "--bones", bones_file, "--repeats", MODEL_REPEATS], timeout)
        fixed = blender(["autoweights", path, "--bones", bones_file, "--workarounds", "--repeats", MODEL_REPEATS],
                        timeout)
        Path(bones_file).unlink()
        ext = np.ptp(mesh.vertices, axis=0)
        body = float(max(ext[0], ext[2]))
        cands = {"ours": (W_ours, None)}
        row = {
            "model": f"{path.parent.name}/{path.name}", "vertices": mesh.num_vertices, "bones": len(bones.heads),
            "frames": int(sum(len(c.times) for c in rig.clips)), "clips": len(rig.clips),
            "ours_s": t_ours, "ours_cpu_s": c_ours, "ours_unweighted": int((w.weights.sum(axis=1) <= 0).sum()),
            "ours_fallback": w.fallback_vertices,
        }
        for key, doc in (("blender", raw), ("blender_fixed", fixed)):
            if doc is None:
                row.update({f"{key}_s": None, f"{key}_failed": None, f"{key}_unweighted": None})
                continue
            Wb, empty, match = blender_dense(doc, mesh.vertices, names)
            if match > 1e-4 * body:
                raise RuntimeError(f"{path}: Blender's vertices are {match / body:.1e} body lengths from ours")
            cands[key] = (Wb, empty)
            row.update({f"{key}_s": doc["seconds"], f"{key}_cpu_s": doc.get("cpu_seconds"), f"{key}_failed": doc["failed_to_find_solution"],
                        f"{key}_unweighted": int(doc["unweighted"]), f"{key}_vertices": doc["vertices"]})
        errs = clip_errors(mesh.vertices, rig, rig.weights.dense(), cands, body)
        for k, (mean, mx) in errs.items():
            row[f"{k}_err_mean"], row[f"{k}_err_max"] = mean, mx
        rows.append(row)
        print(f"  {row['model']}: ours {t_ours:.3f} s, Blender {row.get('blender_fixed_s')}", file=sys.stderr)
    return rows


def bench_scaling(timeout: float, quick: bool) -> list[dict]:
    import trimesh

    from quadrig.fit.auto import fit_auto

    base = load_mesh(MODELS / "koala-yahoojapan-thingiverse" / "koala.obj")
    low = load_mesh(MODELS / "koala-yahoojapan-thingiverse" / "koala_low_resolution.obj")
    skel = fit_auto(base).skeleton  # one skeleton for every size (same shape, same frame)
    bones = skel.bone_segments()
    ji, heads, tails = bones.joint_index, bones.heads, bones.tails

    def sub(m, times):
        v, f = m.vertices, m.faces
        for _ in range(times):
            v, f = trimesh.remesh.subdivide(v, f)
        return mesh_from_arrays(v, f)

    # 40 bones: the 11 longest of the fitted skeleton's 29 split in halves.
    longest = np.argsort(-np.linalg.norm(tails - heads, axis=1))[:40 - len(heads)]
    mid = 0.5 * (heads[longest] + tails[longest])
    heads40 = np.concatenate([heads, mid])
    tails40 = np.concatenate([tails, tails[longest]])
    tails40[longest] = mid  # first halves end at the middle, second halves start there
    sizes = [(low, 0), (low, 1), (base, 0), (base, 1)]
    if quick:
        sizes = sizes[:3]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for m0, k in sizes:
            m = sub(m0, k) if k else m0
            reps = 3 if m.num_vertices > 100_000 else 5
            t_ours, c_ours, w = ours(m.vertices, m.faces, heads, tails, repeats=reps)
            solve = solver_times(m.vertices, m.faces, heads, tails, reps)
            glb = Path(tmp) / f"koala_{m.num_vertices}.glb"
            write_rigged_glb(glb, m, skel, w.to_joints(ji, skel.num_joints))
            doc = blender(["autoweights", glb, "--no-positions", "--repeats", 1 if m.num_vertices > 100_000 else 3],
                          timeout)
            rows.append({"vertices": m.num_vertices, "bones": len(heads), "ours_s": t_ours, "ours_cpu_s": c_ours, **solve,
                         "ours_fallback": w.fallback_vertices,
                         "blender_s": None if doc is None else doc["seconds"],
                         "blender_cpu_s": None if doc is None else doc.get("cpu_seconds"),
                         "blender_failed": None if doc is None else doc["failed_to_find_solution"],
                         "blender_unweighted": None if doc is None else doc["unweighted"]})
            print(f"  koala {m.num_vertices}: ours {t_ours:.2f} s, Blender {rows[-1]['blender_s']}", file=sys.stderr)
        t40, c40, w40 = ours(base.vertices, base.faces, heads40, tails40, repeats=5)
        solve = solver_times(base.vertices, base.faces, heads40, tails40, 3)
        rows.append({"vertices": base.num_vertices, "bones": len(heads40), "ours_s": t40, "ours_cpu_s": c40, **solve,
                     "ours_fallback": w40.fallback_vertices, "blender_s": None, "blender_failed": None,
                     "blender_unweighted": None, "blender_cpu_s": None, "extra": True})
    return rows


def _f(x, fmt="{:.3f}"):
    return "—" if x is None else fmt.format(x)


def _ms(seconds):
    return "—" if seconds is None else f"{1e3 * seconds:.2f}"


def print_tables(models: list[dict], scaling: list[dict], timeout: float) -> None:
    print("\n(a) seconds, (b) failures, (c) deformation error / body length vs the artist's weights, all clips")
    print("Blender as-is = the file as it comes; Blender fixed = after apply transforms + merge by distance.\n")
    hdr = (f"{'model':34} {'verts':>6} {'bones':>5} {'frames':>6} | {'ours ms':>7} {'B as-is ms':>10}"
           f" {'B fixed ms':>10}"
           f" {'speed-up':>8} {'ours cpu':>8} {'B fix cpu':>9} {'cpu x':>6} | {'ours unw':>8} {'B as-is unw (fail)':>18} {'B fixed unw (fail)':>18} |"
           f" {'ours mean':>9} {'B fix mean':>10} {'ratio':>5} {'ours max':>8} {'B fix max':>9}")
    print(hdr)
    print("-" * len(hdr))
    for r in models:
        sp = None if r.get("blender_fixed_s") is None else r["blender_fixed_s"] / r["ours_s"]
        bc = r.get("blender_fixed_cpu_s")
        spc = None if bc is None else bc / max(r["ours_cpu_s"], 1e-9)
        ratio = (None if r.get("blender_fixed_err_mean") in (None, 0) else r["ours_err_mean"] / r["blender_fixed_err_mean"])

        def fails(k):
            if r.get(f"{k}_s") is None:
                return "timeout"
            return f"{r[f'{k}_unweighted']} ({'yes' if r[f'{k}_failed'] else 'no'})"

        print(f"{r['model']:34} {r['vertices']:>6} {r['bones']:>5} {r['frames']:>6} | {1e3 * r['ours_s']:>7.2f}"
              f" {_ms(r.get('blender_s')):>10} {_ms(r.get('blender_fixed_s')):>10} {_f(sp, '{:.1f}x'):>8}"
              f" {_ms(r['ours_cpu_s']):>8} {_ms(bc):>9} {_f(spc, '{:.1f}x'):>6} |"
              f" {r['ours_unweighted']:>8} {fails('blender'):>18} {fails('blender_fixed'):>18} |"
              f" {r['ours_err_mean']:>9.5f} {_f(r.get('blender_fixed_err_mean'), '{:.5f}'):>10}"
              f" {_f(ratio, '{:.2f}'):>5} {r['ours_err_max']:>8.4f} {_f(r.get('blender_fixed_err_max'), '{:.4f}'):>9}")
    t_o = sum(r["ours_s"] for r in models)
    fixed = [r for r in models if r.get("blender_fixed_s") is not None]
    t_b = sum(r["blender_fixed_s"] for r in fixed)
    t_o_same = sum(r["ours_s"] for r in fixed)
    n_fail = sum(bool(r.get("blender_failed")) for r in models)
    n_fail_fixed = sum(bool(r.get("blender_fixed_failed")) for r in models)
    m_o = np.mean([r["ours_err_mean"] for r in fixed]) if fixed else float("nan")
    m_b = np.mean([r["blender_fixed_err_mean"] for r in fixed]) if fixed else float("nan")
    m_raw = np.mean([r["blender_err_mean"] for r in models if r.get("blender_err_mean") is not None] or [np.nan])
    print("-" * len(hdr))
    print(f"totals: ours {t_o:.3f} s on {len(models)} models, {sum(r['ours_unweighted'] for r in models)} "
          f"unweighted vertices; Blender fixed {t_b:.3f} s (speed-up {t_b / max(t_o_same, 1e-12):.2f}x on the same models)")
    if fixed:
        per = sorted((r["blender_fixed_s"] / r["ours_s"], r["model"]) for r in fixed)
        print(f"per-model speed-up: lowest {per[0][0]:.1f}x ({per[0][1]}), median {np.median([x for x, _ in per]):.1f}x, "
              f"highest {per[-1][0]:.1f}x; {sum(x >= 3 for x, _ in per)}/{len(per)} models at 3x or more")
    print(f"Blender 'failed to find solution': {n_fail}/{len(models)} files as they come, "
          f"{n_fail_fixed}/{len(models)} after workarounds")
    print(f"mean deformation error (average over models): ours {m_o:.5f}, Blender fixed {m_b:.5f} "
          f"(ratio {m_o / m_b:.2f}), Blender as-is {m_raw:.5f}")
    ratios = [r["ours_err_mean"] / r["blender_fixed_err_mean"] for r in fixed if r["blender_fixed_err_mean"] > 0]
    if ratios:
        print(f"per-model ratio ours / Blender fixed: median {np.median(ratios):.2f}, geometric mean "
              f"{np.exp(np.mean(np.log(ratios))):.2f}, ours better on {sum(x < 1 for x in ratios)}/{len(ratios)} models")
    print(f"\nscaling on the subdivided koala (quadrig's fitted skeleton; Blender capped at {timeout:.0f} s):\n")
    print(f"{'vertices':>9} {'bones':>5} {'ours s':>8} {'us/vertex':>9} {'Blender s':>10} {'speed-up':>8}"
          f" {'ours cpu':>8} {'B cpu':>8} {'cpu x':>6} {'B unweighted':>12} | {'SuperLU cpu':>11} {'CHOLMOD cpu':>11} {'|diff|':>8}")
    solvers = "{superlu_s:>11.3f} {cholmod_s:>11.3f} {solver_diff:>8.1e}"
    for r in scaling:
        sp = None if r["blender_s"] is None else r["blender_s"] / r["ours_s"]
        bc = r.get("blender_cpu_s")
        cpu = f" {r['ours_cpu_s']:>8.3f} {_f(bc):>8} {_f(None if bc is None else bc / r['ours_cpu_s'], '{:.1f}x'):>6}"
        if r.get("extra"):
            print(f"{r['vertices']:>9} {r['bones']:>5} {r['ours_s']:>8.3f}"
                  f" {1e6 * r['ours_s'] / r['vertices']:>9.1f} {'(not run)':>10} {'':>8}" + cpu + f" {'':>12} | "
                  + solvers.format(**r) + "   (40 bones: 11 of the 29 split in halves)")
            continue
        print(f"{r['vertices']:>9} {r['bones']:>5} {r['ours_s']:>8.3f}"
              f" {1e6 * r['ours_s'] / r['vertices']:>9.1f} {_f(r['blender_s']) if r['blender_s'] is not None else 'timeout':>10} {_f(sp, '{:.1f}x'):>8}" + cpu
              + f" {_f(r['blender_unweighted'], '{}'):>12} | " + solvers.format(**r))
    grow = [r for r in scaling if not r.get("extra")]
    if len(grow) >= 2:
        n = np.log([r["vertices"] for r in grow])
        t = np.log([r["ours_s"] for r in grow])
        line = f"growth exponent of our time (log-log slope, 1 = linear): {np.polyfit(n, t, 1)[0]:.2f}"
        done = [r for r in grow if r["blender_s"] is not None]
        if len(done) >= 2:  # Blender's over the sizes it finished
            nb, tb = np.log([r["vertices"] for r in done]), np.log([r["blender_s"] for r in done])
            line += f"; Blender's {np.polyfit(nb, tb, 1)[0]:.2f} (up to {done[-1]['vertices']} vertices)"
        print(line)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three models and the three smaller koalas")
    ap.add_argument("--blender-timeout", type=float, default=300.0, help="cap per Blender run, seconds")
    ap.add_argument("--json", metavar="OUT.json", help="also write the raw figures as JSON")
    args = ap.parse_args()
    if not MODELS.is_dir():
        print(f"bench_skin: the models folder {MODELS} is missing", file=sys.stderr)
        return 2
    if not BLENDER_PY.exists():
        print(f"bench_skin: {BLENDER_PY} is missing; run `make .venv-blender/.installed`", file=sys.stderr)
        return 2
    load_before = os.getloadavg()
    models = bench_models(args.blender_timeout, args.quick)
    scaling = bench_scaling(args.blender_timeout, args.quick)
    load_after = os.getloadavg()
    print_tables(models, scaling, args.blender_timeout)
    print(f"\nload average (1, 5, 15 min): before {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}, "
          f"after {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} on {os.cpu_count()} cores")
    if args.json:
        Path(args.json).write_text(json.dumps({"models": models, "scaling": scaling, "load_before": load_before,
                                               "load_after": load_after}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
