"""Output planning and atomic writes: every output checked first, all written or none.

A command declares its inputs and outputs in one `OutputPlan` before doing any work::

    with OutputPlan(inputs={"RIGGED.glb": src}, outputs={"-o": out, "--bvh": bvh}):
        ...                        # every atomic_path / atomic_write_* inside is staged
    # leaving the block without an error renames every staged file onto its output

The plan refuses, before any work, an output that is (through symlinks and hard
links) one of the inputs or another output, an existing folder, or a path whose
folder does not exist. Inside the block, writes go to hidden temporary files beside
their outputs (``.NAME.quadrig-HOST-PID-RAND.tmp``); they are renamed together when
the block ends without an error and removed when it raises (including
KeyboardInterrupt, and SIGTERM once the CLI maps it to one). Temporary files of ours
left by a process that no longer runs (killed with SIGKILL, a power cut) are removed
when a later plan writes into the same folder.

Outside a plan, `atomic_path` is a plan of its own with one output.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import re
import signal
import socket
import tempfile
from pathlib import Path

__all__ = ["OutputPlan", "staged_path", "atomic_path", "atomic_write_bytes", "atomic_write_text", "reading", "input_label",
           "TMP_MARK"]

#: Marks our temporary files: ``.NAME`` + TMP_MARK + ``HOST-PID-RAND.tmp``.
TMP_MARK = ".quadrig-"
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40] or "host"
_STALE = re.compile(r"^\..+" + re.escape(TMP_MARK) + r"(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[^.]+\.tmp$")
_ACTIVE: contextvars.ContextVar["OutputPlan | None"] = contextvars.ContextVar("quadrig_output_plan", default=None)


def _key(path: Path) -> tuple:
    """Identity of a path for "same file" checks: device and inode when it exists, else its resolved path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        pass
    try:
        return ("path", str(path.resolve()))
    except (OSError, RuntimeError):  # a symlink loop
        return ("path", os.path.abspath(path))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove our temporary files in ``folder`` whose writing process (on this host) is gone."""
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            m = _STALE.match(entry.name)
            if m and m["host"] == _HOST and int(m["pid"]) != os.getpid() and not _pid_alive(int(m["pid"])):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
    return removed


class OutputPlan:
    """The outputs of one command: checked up front, staged in temp files, committed together.

    Parameters
    ----------
    outputs : mapping label → file path (or None, skipped); the label is the option
        that named it ("-o", "--bvh"), used in error messages.
    inputs : mapping label → file path (or None) that no output may replace.
    dirs : mapping label → folder that receives outputs whose names are chosen later
        (``--report DIR``); it must be a folder or not exist with an existing parent,
        and is created when the plan starts (and removed on failure if it was made
        for this plan and is then empty).

    A plan made while another is active joins it: its checks run at once and its
    files commit with the outer plan's.
    """

    def __init__(self, outputs=None, inputs=None, dirs=None) -> None:
        self.outputs = {k: Path(v) for k, v in dict(outputs or {}).items() if v is not None}
        self.inputs = {k: Path(v) for k, v in dict(inputs or {}).items() if v is not None}
        self.dirs = {k: Path(v) for k, v in dict(dirs or {}).items() if v is not None}
        self._staged: dict[tuple, tuple[Path, Path, str]] = {}  # key → (temp, final, label)
        self._made_dirs: list[Path] = []
        self._outer: OutputPlan | None = None
        self._token = None
        self.check()

    # -- checks ----------------------------------------------------------------------------
    def _input_keys(self) -> dict[tuple, str]:
        keys = {}
        plan = self
        while plan is not None:
            for label, p in plan.inputs.items():
                keys.setdefault(_key(p), f"input {label} {str(p)!r}")
            plan = plan._outer
        return keys

    def check(self) -> None:
        """Raise ValueError if an output is an input, another output, a folder, or has no folder."""
        inputs = self._input_keys()
        seen: dict[tuple, str] = {}
        to_make = {_key(d) for d in self.dirs.values() if not d.exists()}
        for label, p in self.outputs.items():
            what = f"{label} {str(p)!r}"
            k = _key(p)
            if k in inputs:
                raise ValueError(f"{what}: is also an input ({inputs[k]}); refusing to overwrite it")
            if k in seen:
                raise ValueError(f"{what}: is the same file as {seen[k]}; each output needs its own path")
            seen[k] = what
            if p.is_dir():
                raise ValueError(f"{what}: is a folder, expected a file path")
            _check_replaceable(p, what)
            if _key(p.parent) not in to_make:  # a folder of the plan's own is checked below
                _check_folder(p.parent if str(p.parent) else Path("."), what)
        for label, p in self.inputs.items():
            if p.exists() and not p.is_file() and not p.is_dir():  # a FIFO or device would block or never end
                raise ValueError(f"input {label} {str(p)!r}: not a regular file")
        for label, d in self.dirs.items():
            what = f"{label} {str(d)!r}"
            if d.exists() and not d.is_dir():
                raise ValueError(f"{what}: exists and is not a folder")
            if not d.exists():
                _check_folder(d.parent if str(d.parent) else Path("."), what)
            if _key(d) in inputs:
                raise ValueError(f"{what}: is an input")

    # -- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> "OutputPlan":
        self._outer = _ACTIVE.get()
        if self._outer is not None:
            self.check()  # again, now against the outer plan's inputs too
        for d in self.dirs.values():
            if not d.exists():
                d.mkdir()
                self._made_dirs.append(d)
        self._token = _ACTIVE.set(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        with _signals_held():  # a signal while handing files on or cleaning up must not orphan a temp file
            _ACTIVE.reset(self._token)
            if self._outer is not None:  # the outer plan commits our files with its own
                if exc_type is not None:
                    self.discard()
                else:
                    self._outer._staged.update(self._staged)
                    self._outer._made_dirs.extend(self._made_dirs)
                return
            if exc_type is None:
                self.commit()
            else:
                self.discard()

    def stage(self, path, inputs=()) -> Path:
        """A new temporary file that becomes ``path`` when the plan commits."""
        path = Path(path)
        extra = {_key(Path(p)): f"input {str(p)!r}" for p in inputs if p is not None}
        ins = self._input_keys() | extra
        k = _key(path)
        if k in ins:
            raise ValueError(f"output {str(path)!r}: is also an input ({ins[k]}); refusing to overwrite it")
        root = self
        while root._outer is not None:
            root = root._outer
        for plan in {id(p): p for p in (self, root)}.values():
            if k in plan._staged:
                raise ValueError(f"output {str(path)!r}: written twice by one command (as {plan._staged[k][2]})")
        if path.is_dir():
            raise ValueError(f"output {str(path)!r}: is a folder, expected a file path")
        _check_replaceable(path, f"output {str(path)!r}")
        folder = path.parent if str(path.parent) else Path(".")
        _check_folder(folder, f"output {str(path)!r}")
        remove_stale_temps(folder)
        # The name is cut so that a long (legal) output name still leaves room for the temp file's tail.
        label = next((lb for lb, p in self.outputs.items() if _key(p) == k), str(path))
        with _signals_held():  # a signal between creating and recording the temp file would leave it behind
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:120]}{TMP_MARK}{_HOST}-{os.getpid()}-",
                                       suffix=".tmp", dir=folder)
            os.close(fd)
            self._staged[k] = (Path(tmp), path, label)
        return Path(tmp)

    def commit(self) -> None:
        """Rename every staged file onto its output (on any failure the rest are discarded).

        SIGINT and SIGTERM wait until the renames are done, so a signal never leaves
        some outputs renamed and others not.
        """
        mode = 0o666 & ~_umask()
        with _signals_held():
            staged = list(self._staged.values())
            self._staged.clear()
            self._rename(staged, mode)

    @staticmethod
    def _rename(staged, mode) -> None:
        try:
            for tmp, final, _ in staged:
                os.chmod(tmp, mode)
            while staged:
                tmp, final, _ = staged[0]
                os.replace(tmp, final)
                staged.pop(0)
        finally:
            for tmp, _, _ in staged:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)

    def discard(self) -> None:
        """Remove every staged temporary file and the folders this plan made (if empty)."""
        with _signals_held():
            self._remove()

    def _remove(self) -> None:
        for tmp, _, _ in self._staged.values():
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._staged.clear()
        for d in reversed(self._made_dirs):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._made_dirs.clear()


def staged_path(path) -> Path:
    """Where ``path``'s content is now: its temporary file if the active plan staged it, else ``path``.

    Lets a later step of the same command read an output it wrote before the commit.
    """
    plan = _ACTIVE.get()
    k = _key(Path(path))
    while plan is not None:
        if k in plan._staged:
            return plan._staged[k][0]
        plan = plan._outer
    return Path(path)


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM (they are delivered when the block ends)."""
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _check_replaceable(path: Path, what: str) -> None:
    """An existing output must be a regular file: renaming onto /dev/null would replace the device."""
    if path.exists() and not path.is_file():
        raise ValueError(f"{what}: exists and is not a regular file (a device, FIFO or socket); "
                         "refusing to replace it")


def _check_folder(folder: Path, what: str) -> None:
    if not folder.exists():
        raise ValueError(f"{what}: folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise ValueError(f"{what}: {str(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: folder {str(folder)!r} is not writable")


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


@contextlib.contextmanager
def atomic_path(path, inputs=()):
    """Yield a temporary path that becomes ``path`` when the work succeeds.

    Inside an active `OutputPlan` the file is staged there and renamed when the plan
    commits; otherwise it is renamed when this block ends. ``inputs`` are extra paths
    that must not be overwritten (``ValueError``).
    """
    plan = _ACTIVE.get()
    if plan is not None:
        yield plan.stage(path, inputs)
        return
    with OutputPlan(outputs={"output": path}, inputs={f"#{i}": p for i, p in enumerate(inputs)}) as own:
        yield own.stage(path)


def atomic_write_bytes(path, data: bytes, inputs=()) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    with atomic_path(path, inputs) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path, text: str, inputs=()) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), inputs)


# -- naming the input a failure came from ---------------------------------------------------
def input_label(exc: BaseException) -> str | None:
    """The ``"LABEL 'path'"`` that `reading` attached to ``exc``, or None."""
    return getattr(exc, "quadrig_input", None)


@contextlib.contextmanager
def reading(label: str, path):
    """Attach ``LABEL 'path'`` to any exception raised while reading that input.

    The CLI's error handler puts it at the head of the one-line message (unless the
    message already names the file), so a failure deep in a parser still says which
    file caused it.
    """
    try:
        yield
    except Exception as e:
        if input_label(e) is None and path is not None:
            with contextlib.suppress(AttributeError, TypeError):
                e.quadrig_input = f"{label} {str(path)!r}"
        raise


def is_our_temp(name: str) -> bool:
    """Whether a file name is one of our temporary files (any host, any process)."""
    return TMP_MARK in name and name.startswith(".") and name.endswith(".tmp")

