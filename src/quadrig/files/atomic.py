"""Atomic file writes: a failed run leaves no half-written file and never touches inputs."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_path"]


@contextlib.contextmanager
def atomic_path(path, inputs=()):
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    Parameters
    ----------
    path : str or Path, the final output.
    inputs : iterable of paths that must not be overwritten (``ValueError`` if ``path``
        is one of them).
    """
    path = Path(path)
    for src in inputs:
        with contextlib.suppress(OSError):
            if Path(src).resolve() == path.resolve():
                raise ValueError(f"output {str(path)!r} is also an input; refusing to overwrite it")
    if path.is_dir():
        raise ValueError(f"output {str(path)!r} is a directory, expected a file path")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"output folder {str(parent)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, data: bytes, inputs=()) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    with atomic_path(path, inputs) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path, text: str, inputs=()) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), inputs)
