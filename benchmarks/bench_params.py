"""Throughput of control parameters → world joint positions (issue 2).

Prints updates per second on one core for three workloads:
- a slider drag: one parameter changes per update (what the viewer does);
- every parameter random at once (worst case, with both rotation edits);
- the full `apply_params` (frozen Skeleton out) for comparison,
and, as the in-run baseline, a naive forward-kinematics loop over the returned
skeleton's local transforms (what a per-frame re-evaluation would cost without
the precomputed model). The goal is ≥ 20,000 updates/s (≤ 50 µs each).
"""

from __future__ import annotations

import os
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from quadrig import PARAM_NAMES, ControlParams, Skeleton, apply_params, param_model, reference_skeleton, rest_params  # noqa: E402


def rate(fn, items, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for it in items:
            fn(it)
        best = min(best, time.perf_counter() - t)
    return len(items) / best, best / len(items) * 1e6


def main() -> None:
    sk = reference_skeleton()
    model = param_model(sk)
    rest = rest_params(sk)
    rng = np.random.default_rng(0)
    b = model.bounds(1.0)
    n = 5000
    drag = [rest.replace(pelvis_height=float(h)) for h in np.linspace(*b["pelvis_height"], n)]
    allrand = []
    for _ in range(n):
        vals = {k: float(rng.uniform(*b[k])) for k in PARAM_NAMES[1:]}
        allrand.append(ControlParams(scale=1.0, **vals))
    # What an optimiser evaluates: every parameter moved a little around a non-rest pose.
    base = rest.replace(pelvis_height=0.58, neck_bend=0.25, ankle_angle=1.15, tail_curl=0.6, body_length=0.47)
    fitlike = []
    for _ in range(n):
        vals = {k: min(max(getattr(base, k) + float(rng.normal(0, 0.02)) * (b[k][1] - b[k][0]), b[k][0]), b[k][1])
                for k in PARAM_NAMES[1:]}
        fitlike.append(ControlParams(scale=1.0, **vals))
    rows = [
        ("world_positions, slider drag (h)", rate(model.world_positions, drag)),
        ("world_positions, optimiser-like", rate(model.world_positions, fitlike)),
        ("world_positions, all params random", rate(model.world_positions, allrand)),
        ("apply_params → Skeleton, all random", rate(lambda p: apply_params(sk, p), allrand)),
        ("baseline: apply + naive FK", rate(lambda p: Skeleton(sk.names, sk.parents, *(lambda s: (s.translations, s.rotations))(apply_params(sk, p))).world_positions(), allrand[:1000])),
    ]
    print(f"bench_params: reference skeleton, {sk.num_joints} joints, one core")
    print(f"{'workload':<40} {'updates/s':>12} {'µs/update':>10}")
    for name, (r, us) in rows:
        print(f"{name:<40} {r:>12,.0f} {us:>10.1f}")
    print("goal: ≥ 20,000 updates/s (≤ 50 µs); the paper's Unity app spent a 12 ms frame per change")


if __name__ == "__main__":
    main()
