"""The distinct rows of an integer array."""

from __future__ import annotations

import numpy as np

__all__ = ["unique_rows"]


def unique_rows(rows):
    """The distinct rows of ``rows``, as ``np.unique(rows, axis=0, return_index=True,
    return_inverse=True)`` gives them (sorted lexicographically), by one stable lexsort
    (np.unique sorts the rows as opaque records, several times slower).

    Parameters
    ----------
    rows : (n, k) int array-like, k ≥ 1.

    Returns
    -------
    (unique (u, k) int64, the distinct rows in lexicographic order; first (u,) int64, the
    index of each one's first occurrence; inverse (n,) int64, the distinct row of each row).
    """
    q = np.asarray(rows)
    if q.ndim != 2 or not q.shape[1] or not np.issubdtype(q.dtype, np.integer):
        raise ValueError(f"rows: expected an (n, k) integer array with k ≥ 1, got {q.dtype} of shape {q.shape}")
    q = q.astype(np.int64, copy=False)
    if not len(q):
        return q.copy(), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.lexsort(q.T[::-1])
    s = q[order]
    new = np.empty(len(q), dtype=bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(q), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return s[new], order[new], inverse
