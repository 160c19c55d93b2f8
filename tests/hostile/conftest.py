"""The hostile-input suite's harness: run ``quadrig`` on bad input and check what it leaves.

Every case goes through `Hostile.run`, which calls ``quadrig.cli.main`` in this
process (fast: no interpreter start) under an address-space cap of 2 GiB above what
the process uses now (`resource.setrlimit(RLIMIT_AS)`), so a size-guard regression
raises MemoryError (exit 4, a failed case) instead of eating the machine. It then
asserts the exit code, that stderr is one line without a traceback, that every input
is byte-identical, and that the watched folders hold exactly what they held before
(no output and no temporary file) when the command failed.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import resource
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HUSKY = ROOT / "src" / "quadrig" / "examples" / "Husky.glb"
CAP_BYTES = 2 << 30  # headroom above the current address space
OUT_OPTIONS = {"-o", "--out", "--bvh", "--footfall", "--report", "--sheet"}


def _digest(p: Path) -> str | None:
    try:
        return hashlib.sha256(Path(p).read_bytes()).hexdigest()
    except OSError:
        return None


def _is_file(a: str) -> bool:
    try:
        return Path(a).is_file()
    except OSError:  # a name too long for the file system
        return False


def _listing(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in Path(d).rglob("*")} if Path(d).is_dir() else set()


def _vm_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


@contextlib.contextmanager
def memory_cap(extra: int = CAP_BYTES):
    """Cap this process's address space at its current size plus ``extra`` bytes."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = _vm_bytes() + extra
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


class Hostile:
    """One case's runner; ``tmp`` is the case's own folder, watched by default."""

    def __init__(self, capsys, tmp: Path, rigged: Path) -> None:
        self.capsys = capsys
        self.tmp = tmp
        self.rigged = rigged

    def file(self, name: str, data) -> Path:
        p = self.tmp / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            p.write_text(data, encoding="utf-8")
        else:
            p.write_bytes(bytes(data))
        return p

    def copy(self, src: Path, name: str | None = None) -> Path:
        dst = self.tmp / (name or Path(src).name)
        shutil.copyfile(src, dst)
        return dst

    def run_ok_or_refused(self, *args, **kw):
        """Run a case that may work (exit 0) or be refused (exit 2), but nothing else."""
        try:
            return self.run(*args, code=0, **kw)
        except AssertionError as e:
            if not str(e).startswith("exit 2,"):
                raise
        return self.run(*args, code=2, **kw)

    def run(self, *args, code: int = 2, match: str | None = None, inputs=(), watch=None):
        """Run ``quadrig ARGS`` in-process; check exit ``code``, stderr, inputs and leftovers.

        Returns (stdout, stderr).
        """
        args = [str(a) for a in args]
        watch = [self.tmp] if watch is None else list(watch)
        ins = [Path(a) for i, a in enumerate(args) if _is_file(a) and (i == 0 or args[i - 1] not in OUT_OPTIONS)]
        ins += [Path(p) for p in inputs]
        before = {p: _digest(p) for p in ins}
        listed = {d: _listing(d) for d in watch}
        self.capsys.readouterr()
        from quadrig.cli import main

        with memory_cap(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for quiet in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
                warnings.simplefilter("ignore", quiet)  # as Python's default filters do outside tests
            try:
                rc = main(args)
            except SystemExit as e:  # argparse
                rc = e.code
        out, err = self.capsys.readouterr()
        if code != 0:  # the command line would print each warning on stderr too
            err += "".join(f"{w.category.__name__}: {w.message}\n" for w in caught)
        assert "Traceback" not in err, err
        assert rc == code, f"exit {rc}, expected {code}; stderr: {err}"
        if code != 0:
            lines = err.strip().splitlines()
            assert len(lines) == 1, f"expected one stderr line, got {len(lines)}: {err}"
            if match is not None:
                assert re.search(match, err), f"{match!r} not in {err!r}"
            for d in watch:
                assert _listing(d) == listed[d], f"{d} changed: {_listing(d) ^ listed[d]}"
        for p, h in before.items():
            assert _digest(p) == h, f"input {p} changed"
        leftovers = [n for d in watch for n in _listing(d) if ".quadrig-" in n and n.endswith(".tmp")]
        assert not leftovers, leftovers
        return out, err


@pytest.fixture(scope="session")
def rigged_husky(tmp_path_factory) -> Path:
    """The bundled husky, rigged by ``quadrig rig`` (once per session)."""
    from quadrig.cli import main

    out = tmp_path_factory.mktemp("rigged") / "husky.rigged.glb"
    assert main(["rig", str(HUSKY), "-o", str(out)]) == 0
    return out


@pytest.fixture
def hq(capsys, tmp_path, rigged_husky) -> Hostile:
    return Hostile(capsys, tmp_path, rigged_husky)


def _capped_env_and_limit(cap_bytes: int):
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (cap_bytes, cap_bytes))

    import quadrig

    src = str(Path(quadrig.__file__).resolve().parents[1])  # the quadrig under test, as imported here
    env = {**os.environ, "PYTHONPATH": src, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return env, limit


def popen_capped(args, cap_bytes: int = 3 << 30) -> subprocess.Popen:
    """Start ``python -m quadrig ARGS`` with its address space capped at ``cap_bytes``."""
    env, limit = _capped_env_and_limit(cap_bytes)
    return subprocess.Popen([sys.executable, "-m", "quadrig", *map(str, args)], preexec_fn=limit, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run_capped(args, cap_bytes: int = 3 << 30, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``python -m quadrig ARGS`` to the end with its address space capped at ``cap_bytes``."""
    env, limit = _capped_env_and_limit(cap_bytes)
    return subprocess.run([sys.executable, "-m", "quadrig", *map(str, args)], preexec_fn=limit, env=env,
                          capture_output=True, text=True, timeout=timeout)
