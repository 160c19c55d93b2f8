"""Joint position errors as in the paper's Table 1 (eq. 14 done right)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JointErrors", "joint_errors"]


@dataclass(frozen=True)
class JointErrors:
    """Per-joint Euclidean errors and their totals.

    Attributes
    ----------
    names : tuple of str, length N (joint names, or "0".."N-1" for arrays).
    per_joint : (N,) float64, eⱼ = ‖actualⱼ − idealⱼ‖, in the inputs' units.
    total_sum : float, Σeⱼ (what the paper reports as "total error").
    total_rss : float, E = √(Σeⱼ²) (paper eq. 14 with the squares it dropped).
    """

    names: tuple[str, ...]
    per_joint: np.ndarray
    total_sum: float
    total_rss: float

    def as_dict(self) -> dict:
        return {
            "per_joint": {n: float(e) for n, e in zip(self.names, self.per_joint)},
            "total_sum": self.total_sum,
            "total_rss": self.total_rss,
        }

    def table(self, actual=None, ideal=None, digits: int = 6) -> str:
        """A text table like the paper's Table 1: joint, ideal, actual, error; then Σe and E."""
        rows = [f"{'joint':<14} {'ideal (x, y, z)':>36} {'actual (x, y, z)':>36} {'error':>10}"]
        fmt = lambda v: "(" + ", ".join(f"{c:.{digits}f}" for c in v) + ")"  # noqa: E731
        for i, (n, e) in enumerate(zip(self.names, self.per_joint)):
            a = fmt(_row(actual, n, i)) if actual is not None else ""
            d = fmt(_row(ideal, n, i)) if ideal is not None else ""
            rows.append(f"{n:<14} {d:>36} {a:>36} {e:>10.{digits}f}")
        rows.append(f"{'sum e':<14} {'':>36} {'':>36} {self.total_sum:>10.{digits}f}")
        rows.append(f"{'E = rss(e)':<14} {'':>36} {'':>36} {self.total_rss:>10.{digits}f}")
        return "\n".join(rows)


def _row(points, name, i):
    return np.asarray(points[name] if isinstance(points, dict) else points[i], dtype=np.float64)


def _as_points(points, label: str, names=None):
    if isinstance(points, dict):
        keys = list(points) if names is None else names
        missing = [k for k in keys if k not in points]
        if missing:
            raise ValueError(f"{label}: missing joint(s) {missing}")
        arr = np.array([np.asarray(points[k], dtype=np.float64) for k in keys])
        return tuple(keys), arr
    arr = np.asarray(points, dtype=np.float64)
    return None, arr


def joint_errors(actual, ideal) -> JointErrors:
    """Per-joint errors between two sets of joint positions.

    Parameters
    ----------
    actual, ideal : dict name → (3,) position, or (N, 3) arrays in the same order.
        With dicts, the joints of ``ideal`` are compared and each must be in ``actual``.

    Returns
    -------
    JointErrors with ``per_joint``, ``total_sum`` (Σeⱼ) and ``total_rss`` (√Σeⱼ²).
    """
    names = None
    if isinstance(ideal, dict):
        names, I = _as_points(ideal, "ideal")
        if not isinstance(actual, dict):
            raise TypeError("actual: expected a dict of joint positions, like ideal")
        _, A = _as_points(actual, "actual", list(names))
    else:
        _, I = _as_points(ideal, "ideal")
        _, A = _as_points(actual, "actual")
    if I.ndim != 2 or I.shape[1] != 3 or I.shape[0] == 0:
        raise ValueError(f"ideal: expected (N, 3) positions with N ≥ 1, got shape {I.shape}")
    if A.shape != I.shape:
        raise ValueError(f"actual: expected shape {I.shape} like ideal, got {A.shape}")
    if not (np.isfinite(A).all() and np.isfinite(I).all()):
        raise ValueError("actual, ideal: positions must be finite")
    e = np.linalg.norm(A - I, axis=1)
    names = names or tuple(str(i) for i in range(len(e)))
    return JointErrors(tuple(names), e, float(e.sum()), float(np.sqrt((e * e).sum())))
