"""Coarsening a fine triangle mesh by merging its vertices on a grid."""

from __future__ import annotations

import numpy as np

from .unique_rows import unique_rows

__all__ = ["merge_on_grid"]


def merge_on_grid(V: np.ndarray, F: np.ndarray, cell: float):
    """(V, F) with the vertices of each grid cell of side ``cell`` merged into their mean
    and the triangles that collapse dropped, when the mesh is much finer than that (its
    median edge shorter than ``cell``); a coarser mesh is returned as it is.

    A dense scan keeps its shape at the scale of the cell, at a fraction of the vertices.

    Parameters
    ----------
    V : (n, 3) float array, any frame and units.
    F : (m, 3) int array, triangles into ``V``.
    cell : float > 0, the grid's cell side (units of ``V``); cells start at V's minimum corner.

    Returns
    -------
    (V' (n', 3) float64, the cells' mean vertices in the order of their cells' lexicographic
    grid index; F' (m', 3) int64, the triangles whose three corners fall in distinct cells).
    """
    e = np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)
    if float(np.median(e)) >= cell:
        return V, F
    q = np.floor((V - V.min(axis=0)) / cell).astype(np.int64)
    inv = unique_rows(q)[2]
    n = int(inv.max()) + 1
    Vc = np.stack([np.bincount(inv, V[:, k], minlength=n) for k in range(3)], axis=1) / np.bincount(inv, minlength=n)[:, None]
    Fc = inv[F]
    Fc = Fc[(Fc[:, 0] != Fc[:, 1]) & (Fc[:, 1] != Fc[:, 2]) & (Fc[:, 0] != Fc[:, 2])]
    return Vc, Fc
