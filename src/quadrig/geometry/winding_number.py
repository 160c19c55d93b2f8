"""Generalized winding number of a triangle soup (Jacobson et al. 2013), through libigl."""

from __future__ import annotations

import numpy as np

__all__ = ["WindingNumberTree", "winding_number"]


class WindingNumberTree:
    """Precomputes libigl's fast-winding-number hierarchy of a triangle soup once
    (Barill et al. 2018); `__call__` evaluates it at query points.

    Parameters
    ----------
    vertices : (V, 3) float64 array-like, any frame and units.
    faces : (F, 3) int array-like, triangles into ``vertices``.
    """

    def __init__(self, vertices, faces) -> None:
        import igl

        V, F = _check(vertices, faces)
        self.num_faces = len(F)
        self._bvh = None
        if len(F):
            self._bvh = igl.FastWindingNumberBVH()
            self._bvh.init(V, F)

    def __call__(self, points) -> np.ndarray:
        """(N,) float64 winding numbers at ``points``, (N, 3) or (3,) in the mesh's frame."""
        Q = _points(points)
        if self._bvh is None or len(Q) == 0:
            return np.zeros(len(Q))
        return np.asarray(self._bvh.winding_number(Q), dtype=np.float64)


def winding_number(vertices, faces, points, exact: bool = False) -> np.ndarray:
    """Generalized winding number of the triangles at each query point.

    About 1 inside a closed, outward-oriented surface and 0 outside; it degrades
    gracefully with holes, cracks, self-intersections and several parts, so its
    0.5 level set is an inside test for meshes that are not watertight.

    Parameters
    ----------
    vertices : (V, 3) float64 array-like, any frame and units.
    faces : (F, 3) int array-like, triangles into ``vertices``.
    points : (N, 3) or (3,) float64 array-like, query points in the same frame.
    exact : bool, sum every triangle's signed solid angle (libigl ``winding_number``)
        instead of the Barnes–Hut hierarchy (`WindingNumberTree`, errors of order
        1e-3, largest next to the surface).

    Returns
    -------
    (N,) float64 winding numbers.
    """
    if not exact:
        return WindingNumberTree(vertices, faces)(points)
    import igl

    V, F = _check(vertices, faces)
    Q = _points(points)
    if len(Q) == 0 or len(F) == 0:
        return np.zeros(len(Q))
    return np.asarray(igl.winding_number(V, F, Q), dtype=np.float64)


def _check(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {V.shape}")
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces: expected shape (F, 3), got {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"faces: expected indices in [0, {len(V) - 1}], got [{F.min()}, {F.max()}]")
    return V, F


def _points(points) -> np.ndarray:
    Q = np.asarray(points, dtype=np.float64)
    if Q.shape[-1:] != (3,) or Q.ndim > 2:
        raise ValueError(f"points: expected shape (N, 3) or (3,), got {Q.shape}")
    return np.ascontiguousarray(Q.reshape(-1, 3))
