"""Unit normals of triangles."""

from __future__ import annotations

import numpy as np

__all__ = ["face_normals"]


def face_normals(vertices, faces) -> np.ndarray:
    """Unit normal of each triangle, right-handed in its corner order.

    Parameters
    ----------
    vertices : (V, 3) float64 array-like, any frame and units.
    faces : (F, 3) int array-like, triangles into ``vertices``.

    Returns
    -------
    (F, 3) float64 unit normals ``(p1 − p0) × (p2 − p0) / |…|``; zero for degenerate triangles.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    p0 = V[F[:, 0]]
    n = np.cross(V[F[:, 1]] - p0, V[F[:, 2]] - p0)
    length = np.sqrt((n * n).sum(axis=1))
    return n / np.maximum(length, 1e-300)[:, None]
