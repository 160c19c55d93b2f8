"""Batch throughput: the whole pipeline over the real models, on Ray vs a plain loop.

For every model in ../shared/models (all 17 files) it runs fit → skin → walk/trot/gallop
clips → GLB, three ways in the same run:
- baseline: a plain sequential loop in this process (no Ray);
- Ray with 1 worker (measures Ray's overhead);
- Ray with all cores (measures the speed-up).
It prints models per minute and the speed-up over the baseline. Machines here have
2 cores, so the ideal speed-up is 2×; a cluster scales with its workers.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

# The baseline loop runs single-threaded too, like each Ray worker.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
SUFFIXES = (".glb", ".gltf", ".obj")


def model_files() -> list[Path]:
    files = []
    for d in sorted(p for p in MODELS.iterdir() if p.is_dir()):
        cands = sorted(p for p in d.iterdir() if p.suffix.lower() in SUFFIXES and "koala.obj" != p.name)
        if cands:
            files.append(cands[0])
    return files


def main() -> int:
    if not MODELS.is_dir():
        print(f"bench_batch: {MODELS} not found", file=sys.stderr)
        return 1
    from quadrig.batch import WORKER_ENV, output_names, run_batch
    from quadrig.pipeline import process_mesh

    files = model_files()
    opts = {"gaits": ("walk", "trot", "gallop"), "duration": 2.0, "report": False}
    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    rows = []
    try:
        t = time.perf_counter()
        failed = 0
        for f, name in zip(files, output_names(files)):
            try:
                process_mesh(f, tmp / "loop" / name, **opts)
            except ValueError:
                failed += 1
        rows.append(("plain loop (baseline)", 1, time.perf_counter() - t, len(files) - failed))
        import ray

        for workers in (1, os.cpu_count() or 1):
            # Start Ray and warm each worker (imports) first, so the row measures the batch.
            t = time.perf_counter()
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False,
                     runtime_env=WORKER_ENV)
            warm = ray.remote(num_cpus=1)(lambda: __import__("quadrig.pipeline") and None)
            ray.get([warm.remote() for _ in range(workers)])
            startup = time.perf_counter() - t
            r = run_batch(files, tmp / f"ray{workers}", options=opts, resume=False)
            ray.shutdown()
            rows.append((f"Ray, {workers} worker(s)", workers, r.seconds, r.ok))
            print(f"Ray start-up with {workers} warm worker(s): {startup:.1f} s (not counted below)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    base = rows[0][2]
    print(f"bench_batch: {len(files)} models from ../shared/models, 3 gait clips each, {os.cpu_count()} cores")
    print(f"{'run':<24} {'ok':>4} {'seconds':>9} {'models/min':>11} {'vs loop':>8}")
    for name, _, sec, ok in rows:
        print(f"{name:<24} {ok:>4} {sec:>9.1f} {60 * ok / sec:>11.1f} {base / sec:>7.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
