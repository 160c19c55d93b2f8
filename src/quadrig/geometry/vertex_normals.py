"""Unit vertex normals of a triangle mesh."""

from __future__ import annotations

import numpy as np

from .face_normals import face_normals

__all__ = ["vertex_normals"]


def vertex_normals(vertices, faces) -> np.ndarray:
    """Unit normal of each vertex: the normalised sum of the unit normals of its faces.

    Each face counts once whatever its size (trimesh's ``mean_vertex_normals``,
    libigl's uniform weighting), so slivers at seams tilt no normal more than a
    regular neighbour does.

    Parameters
    ----------
    vertices : (V, 3) float64 array-like, any frame and units.
    faces : (F, 3) int array-like, triangles into ``vertices``.

    Returns
    -------
    (V, 3) float64 unit normals; zero for vertices in no face (or whose faces cancel).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    fn = face_normals(V, F)
    corners = F.T.ravel()  # corner 0 of every face, then 1, then 2
    acc = np.stack([np.bincount(corners, weights=np.tile(fn[:, c], 3), minlength=len(V)) for c in range(3)], axis=1)
    length = np.sqrt((acc * acc).sum(axis=1))
    return acc / np.maximum(length, 1e-300)[:, None]
