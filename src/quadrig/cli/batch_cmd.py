"""``quadrig batch``: the whole pipeline on many meshes, distributed with Ray."""

from __future__ import annotations

import json
import sys
from pathlib import Path

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")


def add_parser(sub) -> None:
    p = sub.add_parser("batch", help="rig and animate many meshes on a Ray cluster (or locally)")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="mesh files, folders (searched recursively) or @list.txt (one path per line)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder (one subfolder per mesh)")
    p.add_argument("--address", help="Ray cluster address, e.g. 'auto' (default: start a local Ray)")
    p.add_argument("--workers", type=int, help="local Ray CPUs (default: all cores)")
    p.add_argument("--no-resume", action="store_true", help="redo meshes that an earlier run finished")
    p.add_argument("--gaits", default="walk,trot,gallop", help="comma-separated gait clips per mesh")
    p.add_argument("--fps", type=int, default=30, help="clip sampling rate (default 30)")
    p.add_argument("--json", action="store_true", help="print the batch summary as JSON")
    p.set_defaults(run=run)


def expand_inputs(specs, skip_under=None) -> list[str]:
    """Mesh paths from files, folders and @list files, in order, without duplicates.

    Files found by searching a folder are skipped when they lie under ``skip_under``
    (the batch's output folder), so a re-run never takes earlier outputs as inputs.
    """
    skip = Path(skip_under).resolve() if skip_under is not None else None
    out: list[str] = []
    for spec in specs:
        if spec.startswith("@"):
            lst = Path(spec[1:])
            if not lst.is_file():
                raise ValueError(f"input list {spec[1:]!r} does not exist")
            try:
                text = lst.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as e:
                raise ValueError(f"input list {spec[1:]!r}: cannot read it as UTF-8 text ({e})") from None
            out += [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
        elif Path(spec).is_dir():
            out += sorted(str(p) for p in Path(spec).rglob("*") if p.suffix.lower() in MESH_SUFFIXES
                          and not (skip is not None and p.resolve().is_relative_to(skip)))
        else:
            out.append(spec)
    seen: set[str] = set()
    return [p for p in out if not (p in seen or seen.add(p))]


def warning_line(item) -> str | None:
    """One stderr line naming ``item`` (a `BatchItem`) and its fit's warnings (orientation
    unsure, not a quadruped: what ``fit`` and ``rig`` print), or None when it has none."""
    notes = ((item.outputs or {}).get("fit") or {}).get("warnings") or []
    if not notes:
        return None
    head = f"{item.input}: "
    return "warning  " + head + "; ".join(n[len(head):] if n.startswith(head) else n for n in notes)


def run(args) -> int:
    import warnings

    from ..batch import run_batch
    from ..files.atomic import OutputPlan
    from ..pipeline import check_process_options

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: expected ≥ 1, got {args.workers}")
    gaits = tuple(g.strip() for g in args.gaits.split(",") if g.strip())
    if not gaits:
        raise ValueError(f"--gaits: expected comma-separated gait names, got {args.gaits!r}")
    for opt, kw in (("--gaits", {"gaits": gaits}), ("--fps", {"fps": args.fps})):
        try:
            check_process_options(**kw)
        except ValueError as e:
            raise ValueError(f"{opt}: {str(e).split(': ', 1)[-1]}") from None
    OutputPlan(dirs={"-o": args.out}).check()
    inputs = expand_inputs(args.inputs, skip_under=args.out)
    if not inputs:
        raise ValueError("no mesh files found in the inputs")

    def progress(item):
        tail = f" ({item.error})" if item.error else ""
        print(f"{item.status:>7}  {item.seconds:7.2f} s  {item.input}{tail}", file=sys.stderr)
        line = warning_line(item)
        if line:
            print(line, file=sys.stderr)

    with warnings.catch_warnings(record=True) as notes:
        warnings.simplefilter("always")
        result = run_batch(inputs, args.out, options={"gaits": gaits, "fps": args.fps}, address=args.address,
                           num_cpus=args.workers, resume=not args.no_resume, progress=progress)
    for n in notes:
        print(str(n.message), file=sys.stderr)
    if args.json:
        json.dump(result.summary(), sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
    print(f"batch: {result.ok} ok, {result.failed} failed, {result.skipped} skipped in {result.seconds:.1f} s "
          f"on {result.workers} workers; summary in {Path(args.out) / 'batch.json'}", file=sys.stderr)
    return 1 if result.failed else 0
