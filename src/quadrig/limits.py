"""Size limits: how much work one call may ask for, checked before anything is allocated.

Every size that an option or a file can make arbitrarily large goes through `check`
with the count it is about to allocate, so ``--duration 1e6`` or ``--speed 1e9``
fails at once with one line that gives the limit and the option raising it, instead
of growing until the machine runs out of memory. The defaults keep the bundled husky
under 2 GB peak at any option value (see docs/errors.md).

Raise a limit for a block of code with ``with raised(frames=10**6): ...``; the CLI's
``--max-frames`` and ``--max-samples`` do that.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math

__all__ = ["Limits", "SizeLimitError", "check", "current", "raised", "OPTIONS"]


@dataclasses.dataclass(frozen=True)
class Limits:
    """Upper bounds on work sizes.

    Attributes
    ----------
    frames : int, frames of one baked clip (duration × fps).
    samples : int, points of an internal time grid or footfall schedule (a gait's
        fine grid, footfalls per leg).
    """

    frames: int = 36_000
    samples: int = 2_000_000


#: The command-line option that raises each limit.
OPTIONS = {"frames": "--max-frames", "samples": "--max-samples"}

_LIMITS: contextvars.ContextVar[Limits] = contextvars.ContextVar("quadrig_limits", default=Limits())


class SizeLimitError(ValueError):
    """A requested size is above its limit (a ValueError: the CLI exits 2)."""


def current() -> Limits:
    """The limits in force."""
    return _LIMITS.get()


@contextlib.contextmanager
def raised(**limits):
    """Use other limits inside the block, e.g. ``raised(frames=10**6)``."""
    for k, v in limits.items():
        if k not in OPTIONS:
            raise ValueError(f"limits: unknown limit {k!r}; expected one of {sorted(OPTIONS)}")
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{OPTIONS[k]}: expected a whole number ≥ 1, got {v!r}")
    token = _LIMITS.set(dataclasses.replace(current(), **limits))
    try:
        yield current()
    finally:
        _LIMITS.reset(token)


def check(kind: str, count, what: str) -> int:
    """Return ``count`` as an int if it is within the ``kind`` limit, else raise SizeLimitError.

    Parameters
    ----------
    kind : "frames" or "samples".
    count : the size about to be allocated (a float is fine: NaN and inf are refused).
    what : what is being sized and from which values, e.g. "clip: duration 1e6 s × 60 fps".
    """
    limit = getattr(current(), kind)
    try:
        ok = math.isfinite(float(count)) and float(count) <= limit
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise SizeLimitError(f"{what}: {_fmt(count)} {kind}, above the limit of {limit:,} {kind} "
                             f"(raise it with {OPTIONS[kind]})")
    return int(count)


def _fmt(x) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError, OverflowError):
        return repr(x)
    return f"{x:,.0f}" if math.isfinite(x) and abs(x) < 1e12 else f"{x:.3g}"
