"""From heat weights to at most four faded, normalised influences per vertex."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TopWeights", "top_weights"]

# Small heat weights are faded out as in Blender: w < 0.025 → 0, 0.025..0.05 ramps to 0.05.
_FADE_END, _FADE_START = 0.025, 0.05
_SLOTS = 4  # glTF's JOINTS_0 / WEIGHTS_0


@dataclass(frozen=True, eq=False)
class TopWeights:
    """Result of `top_weights`.

    Attributes
    ----------
    indices : (n, 4) int64, influence columns, largest weight first; unused slots
        repeat the first with weight 0.
    weights : (n, 4) float64, each row sums to 1 where ``good``.
    good : (n,) bool, rows that kept some weight (the others are all zero).
    """

    indices: np.ndarray
    weights: np.ndarray
    good: np.ndarray


def top_weights(W: np.ndarray, k: int) -> TopWeights:
    """Fade small weights, keep the ``k`` (≤ 4) largest of each row and normalise them.

    Parameters
    ----------
    W : (n, B) float64 heat weights (NaN and ±Inf count as nothing).
    k : int in [1, 4], influences kept per row.
    """
    n, B = W.shape
    # Only weights ≥ 0.025 survive the fade: take them as a list (the fade is
    # monotonic, so the largest stay the largest).
    r, b = np.nonzero((W >= _FADE_END) & np.isfinite(W))
    v = W[r, b]
    v = np.where(v < _FADE_START, (v - _FADE_END) * (_FADE_START / (_FADE_START - _FADE_END)), v)
    # By row, then largest first (two stable sorts: lexsort is slower); equal weights keep the lower column first.
    order = np.argsort(-v, kind="stable")
    order = order[np.argsort(r[order], kind="stable")]
    r, b, v = r[order], b[order], v[order]
    starts = np.flatnonzero(np.concatenate([[True], r[1:] != r[:-1]])) if len(r) else np.zeros(0, np.int64)
    rank = np.arange(len(r)) - np.repeat(starts, np.diff(np.append(starts, len(r))))
    keep = rank < k
    r, b, v, rank = r[keep], b[keep], v[keep], rank[keep]
    s = np.bincount(r, weights=v, minlength=n)
    good = s > 1e-12
    idx = np.zeros((n, _SLOTS), dtype=np.int64)
    w = np.zeros((n, _SLOTS))
    main = np.zeros(n, dtype=np.int64)
    main[r[rank == 0]] = b[rank == 0]
    idx[:] = main[:, None]
    idx[r, rank] = b
    w[r, rank] = v / np.where(good, s, 1.0)[r]
    idx = np.where(w > 0, idx, idx[:, :1])
    return TopWeights(idx, w, good)
