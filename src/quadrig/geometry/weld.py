"""Merging a mesh's vertices by position."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WeldedMesh", "weld", "WELD_TOLERANCE"]

#: Default weld tolerance, in bounding-box diagonals: above float32 round-off (files
#: store float32 positions), far below any feature of a model.
WELD_TOLERANCE = 1e-7

# Multipliers of the cell hash (wrapping products of large odd numbers; the top 40 bits
# of the 64-bit result are used, so each coordinate needs a multiplier that carries it there).
_HASH = np.array([0x9E3779B97F4A7C15 - (1 << 64), 0x632BE59BD9B4E019, 0xC2B2AE3D27D4EB4F - (1 << 64)],
                 dtype=np.int64)


@dataclass(frozen=True, eq=False)
class WeldedMesh:
    """A mesh merged by position (see `weld`).

    Attributes
    ----------
    vertices : (W, 3) float64, unique positions, same frame as the input.
    faces : (F', 3) int64, into ``vertices``; faces that collapse when welding are dropped.
    index : (V,) int64, the welded vertex of each input vertex.
    face_index : (F',) int64, the input face of each welded face.
    """

    vertices: np.ndarray
    faces: np.ndarray
    index: np.ndarray
    face_index: np.ndarray


def weld(vertices, faces, tol: float = WELD_TOLERANCE) -> WeldedMesh:
    """Merge vertices that round to the same point of a grid (UV and normal seams).

    Parameters
    ----------
    vertices : (V, 3) float64 array-like, any frame and units.
    faces : (F, 3) int array-like, triangles into ``vertices``.
    tol : float, the grid step in bounding-box diagonals (exact duplicates always merge).

    Returns
    -------
    WeldedMesh, read-only arrays. Welded vertices are numbered in the order of their
    first input vertex and sit where it is, so the result does not depend on how the
    mesh is turned or moved.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {V.shape}")
    if not tol > 0:
        raise ValueError(f"tol: expected a positive tolerance, got {tol!r}")
    n = len(V)
    if n == 0:
        index = np.zeros(0, dtype=np.int64)
        return _frozen(WeldedMesh(V.reshape(0, 3).copy(), F[:0].copy(), index, index.copy()))
    VT = np.ascontiguousarray(V.T)
    lo, hi = VT.min(axis=1), VT.max(axis=1)
    span = float(np.sqrt(((hi - lo) ** 2).sum()))
    step = tol * (span if span > 0 else 1.0)
    key = ((VT - lo[:, None]) * (1.0 / step) + 0.5).astype(np.int64)  # (3, V), ≥ 0: truncation is rounding
    h = ((_HASH @ key) >> 24) + (1 << 39)  # 40 bits, ≥ 0 (array products wrap silently)
    order = np.argsort(h, kind="stable")
    hs = h[order]
    same = hs[1:] == hs[:-1]
    ks = key[:, order]
    pair = np.flatnonzero(same)
    if not np.array_equal(ks[:, pair], ks[:, pair + 1]):  # a hash collision: sort the cells themselves
        order = np.lexsort(key[::-1])
        ks = key[:, order]
        same = (ks[:, 1:] == ks[:, :-1]).all(axis=0)
    new = np.concatenate([[True], ~same])
    starts = np.flatnonzero(new)
    first = order[starts]  # stable sorts: the lowest input vertex of each cell
    rank = np.empty(len(starts), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(starts))
    index = np.empty(n, dtype=np.int64)
    index[order] = rank[np.cumsum(new) - 1]
    first = np.sort(first)
    wf = index[F]
    ok = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])
    return _frozen(WeldedMesh(np.ascontiguousarray(V[first]), np.ascontiguousarray(wf[ok]), index,
                              np.flatnonzero(ok).astype(np.int64)))


def _frozen(w: WeldedMesh) -> WeldedMesh:
    for a in (w.vertices, w.faces, w.index, w.face_index):
        a.flags.writeable = False
    return w
