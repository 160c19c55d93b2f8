"""Distributed batches on Ray: one pipeline run per mesh, thousands at a time.

Each input mesh becomes one Ray task that runs a *job* (by default
`quadrig.pipeline.process_mesh`: fit → skin → animate → export) into its own output
folder. A bad input fails its own item with the one-line message the CLI would
print; it never stops the batch. Worker crashes are retried by Ray. Finished items
are skipped on a re-run (``resume``), so a batch that was interrupted can simply be
started again. The summary ``batch.json`` is written atomically at the end and
after every finished item.

Ray is an optional extra (``pip install quadrig[cluster]``), imported lazily.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import time
import traceback
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .files.atomic import OutputPlan, atomic_write_text

__all__ = ["BatchItem", "BatchResult", "run_batch", "output_names", "item_key", "DEFAULT_JOB"]

DEFAULT_JOB = "quadrig.pipeline:process_mesh"
# One task per core: keep each worker's numeric libraries single-threaded, or the
# workers' thread pools fight over the same cores.
WORKER_ENV = {"env_vars": {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}
_DONE = "done.json"


def _ray():
    try:
        import ray
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError("quadrig batch needs Ray: pip install 'quadrig[cluster]'") from e
    return ray


@dataclass(frozen=True)
class BatchItem:
    """Outcome of one input.

    Attributes
    ----------
    input : str, the mesh path.
    out_dir : str, its output folder.
    status : "ok", "failed" or "skipped" (already done by an earlier run).
    seconds : float, wall time of the job (0 when skipped).
    outputs : dict, what the job returned (file paths and figures).
    error : str or None, one line naming the problem when failed.
    """

    input: str
    out_dir: str
    status: str
    seconds: float = field(default=0.0, compare=False)
    outputs: dict = field(default_factory=dict)
    error: str | None = None


@dataclass(frozen=True)
class BatchResult:
    """All items of a batch and its totals (``summary`` is what ``batch.json`` holds)."""

    items: tuple[BatchItem, ...]
    seconds: float = field(compare=False)
    workers: int

    @property
    def ok(self) -> int:
        return sum(i.status == "ok" for i in self.items)

    @property
    def failed(self) -> int:
        return sum(i.status == "failed" for i in self.items)

    @property
    def skipped(self) -> int:
        return sum(i.status == "skipped" for i in self.items)

    def summary(self) -> dict:
        return {
            "ok": self.ok, "failed": self.failed, "skipped": self.skipped, "seconds": round(self.seconds, 3),
            "workers": self.workers, "items": [asdict(i) for i in self.items],
        }


def output_names(inputs) -> list[str]:
    """A unique, readable folder name per input: the file stem, prefixed by its parent
    folders where stems collide (``quaternius-cow/Cow.glb`` vs ``quaternius-farm-cow/Cow.glb``)."""
    paths = [Path(p) for p in inputs]
    names = [p.stem for p in paths]
    depth = 1
    while len(set(names)) < len(names) and depth < 8:
        counts = {n: names.count(n) for n in names}
        names = ["_".join([*p.parent.parts[-depth:], p.stem]) if counts[n] > 1 else n for p, n in zip(paths, names)]
        depth += 1
    if len(set(names)) < len(names):
        names = [f"{n}_{i}" for i, n in enumerate(names)]
    return names


def _resolve_job(job: str):
    mod, _, fn = job.partition(":")
    if not mod or not fn:
        raise ValueError(f"job: expected 'module:function', got {job!r}")
    return getattr(importlib.import_module(mod), fn)


def item_key(input_path, job: str, options: dict) -> str:
    """What makes an item's outputs: the SHA-256 of the input file's bytes, the job and its options."""
    h = hashlib.sha256()
    with open(input_path, "rb") as f:
        h.update(hashlib.file_digest(f, "sha256").digest())
    h.update(json.dumps([job, options], sort_keys=True, default=str).encode("utf-8"))
    return h.hexdigest()


def _finished(marker: Path, key: str):
    """The outputs an earlier run recorded in ``marker`` for this ``key``, or None (warning if unreadable)."""
    if not marker.is_file():
        return None
    try:
        prev = json.loads(marker.read_text(encoding="utf-8"))
        if not isinstance(prev, dict):
            raise ValueError(f"expected a JSON object, got {type(prev).__name__}")
    except (OSError, ValueError, RecursionError) as e:
        warnings.warn(f"batch: finished-marker {str(marker)!r} is unreadable ({type(e).__name__}: {e}); "
                      "redoing that item", stacklevel=3)
        return None
    return prev.get("outputs", {}) if prev.get("key") == key else None


def _run_one(job: str, input_path: str, out_dir: str, options: dict, key: str = "") -> dict:
    """Run one job; user errors come back as data, not exceptions (so Ray does not retry them)."""
    t = time.perf_counter()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    try:
        outputs = _resolve_job(job)(input_path, out_dir, **options)
    except (ValueError, TypeError, KeyError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        return {"status": "failed", "error": f"{type(e).__name__}: {msg}".replace("\n", " "),
                "seconds": time.perf_counter() - t}
    except Exception as e:  # an unexpected bug in one item must not sink the batch
        last = traceback.extract_tb(e.__traceback__)[-1]
        return {"status": "failed", "error": f"internal error {type(e).__name__}: {e} "
                f"(at {Path(last.filename).name}:{last.lineno})".replace("\n", " "),
                "seconds": time.perf_counter() - t}
    seconds = time.perf_counter() - t
    atomic_write_text(Path(out_dir) / _DONE, json.dumps({"input": input_path, "key": key, "outputs": outputs},
                                                        default=str))
    return {"status": "ok", "outputs": outputs, "seconds": seconds}


def run_batch(inputs, out_dir, options: dict | None = None, job: str = DEFAULT_JOB, address: str | None = None,
              num_cpus: int | None = None, resume: bool = True, max_retries: int = 2, progress=None) -> BatchResult:
    """Run ``job`` on every input mesh as Ray tasks.

    Parameters
    ----------
    inputs : sequence of mesh paths.
    out_dir : folder; each input gets ``out_dir/<name>/`` (see `output_names`) and the
        summary goes to ``out_dir/batch.json``.
    options : keyword arguments for the job (for `quadrig.pipeline.process_mesh`:
        gaits, speed, fps, …).
    job : ``"module:function"`` with signature ``(input_path, out_dir, **options) -> dict``.
        If the function has a ``check_options`` attribute, it is called with the
        options once, before Ray starts, so a bad option fails the batch at once.
    address : Ray cluster address (``"auto"`` to join a running cluster); None starts
        a local Ray with ``num_cpus`` workers.
    resume : skip inputs whose folder holds a finished-marker from an earlier run of
        the same input bytes, job and options (`item_key`); an unreadable marker is
        warned about (``warnings.warn``) and its item redone.
    max_retries : Ray retries of a task whose worker died.
    progress : optional callable(BatchItem) called as each item finishes.

    Returns
    -------
    BatchResult.
    """
    inputs = [str(p) for p in inputs]
    if not inputs:
        raise ValueError("inputs: expected at least one mesh path, got none")
    missing = [p for p in inputs if not Path(p).is_file()]
    out = Path(out_dir)
    options = dict(options or {})
    fn = _resolve_job(job)  # fail fast on a bad job name or options, before starting Ray
    if hasattr(fn, "check_options"):
        fn.check_options(**options)
    OutputPlan(dirs={"out_dir": out}).check()
    out.mkdir(exist_ok=True)
    names = output_names(inputs)
    items: dict[int, BatchItem] = {}
    todo = []
    for i, (src, name) in enumerate(zip(inputs, names)):
        d = out / name
        if src in missing:
            items[i] = BatchItem(src, str(d), "failed", error=f"FileNotFoundError: no such file {src!r}")
            continue
        try:
            key = item_key(src, job, options)
        except OSError as e:
            items[i] = BatchItem(src, str(d), "failed", error=f"{type(e).__name__}: cannot read {src!r} ({e.strerror})")
            continue
        prev = _finished(d / _DONE, key) if resume else None
        if prev is not None:
            items[i] = BatchItem(src, str(d), "skipped", outputs=prev)
        else:
            todo.append((i, src, str(d), key))
    if progress is not None:
        for i in sorted(items):
            progress(items[i])

    t0 = time.perf_counter()
    workers = 0
    if todo:
        ray = _ray()
        started = False
        if not ray.is_initialized():
            kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False,
                  "runtime_env": WORKER_ENV}
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=num_cpus or os.cpu_count(), **kw)
            started = True
        try:
            workers = int(ray.cluster_resources().get("CPU", 1))
            remote = ray.remote(num_cpus=1, max_retries=max_retries)(_run_one)
            pending = {remote.remote(job, src, d, options, key): (i, src, d) for i, src, d, key in todo}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                i, src, d = pending.pop(done[0])
                try:
                    r = ray.get(done[0])
                except Exception as e:  # the worker died for good, after its retries
                    r = {"status": "failed", "error": f"worker failed: {type(e).__name__}: {e}".replace("\n", " ")}
                items[i] = BatchItem(src, d, r["status"], r.get("seconds", 0.0), r.get("outputs", {}), r.get("error"))
                if progress is not None:
                    progress(items[i])
                _write_summary(out, items, inputs, time.perf_counter() - t0, workers)
        finally:
            if started:
                ray.shutdown()
    result = BatchResult(tuple(items[i] for i in range(len(inputs))), time.perf_counter() - t0, workers)
    atomic_write_text(out / "batch.json", json.dumps(result.summary(), indent=1, default=str) + "\n")
    return result


def _write_summary(out: Path, items: dict, inputs: list, seconds: float, workers: int) -> None:
    partial = BatchResult(tuple(items[i] for i in sorted(items)), seconds, workers)
    doc = partial.summary() | {"pending": len(inputs) - len(items)}
    atomic_write_text(out / "batch.json", json.dumps(doc, indent=1, default=str) + "\n")
