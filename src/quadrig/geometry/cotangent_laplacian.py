"""Cotangent Laplacian and mixed Voronoi areas of a triangle soup."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["CotangentLaplacian", "cotangent_laplacian"]


@dataclass(frozen=True, eq=False)
class CotangentLaplacian:
    """Result of `cotangent_laplacian`.

    Attributes
    ----------
    L : (n, n) scipy.sparse CSC float64, symmetric positive semi-definite, unitless:
        L_ij = −½ Σ cot of the angles facing edge ij, L_ii = −Σ_j L_ij. Its pattern
        holds every edge (an entry may be exactly 0) and the whole diagonal.
    area : (n,) float64, mixed Voronoi area of each vertex, input units squared.
    """

    L: sp.csc_matrix
    area: np.ndarray


def cotangent_laplacian(vertices, faces, mollify: float = 1e-5) -> CotangentLaplacian:
    """Cotangent Laplacian (P1 stiffness) and mixed Voronoi vertex areas.

    The Laplacian is the sum of each triangle's own stiffness matrix, so it is
    positive semi-definite for any set of triangles: non-manifold edges, duplicated
    faces and islands only add terms. Degenerate triangles are handled by intrinsic
    mollification (Sharp & Crane 2020, as in robust-laplacian): every edge length
    grows by the one ε that makes each triangle satisfy the triangle inequality with
    a margin of ``mollify`` mean edge lengths, so no cotangent is infinite. The areas
    are Meyer et al. 2002's: a non-obtuse triangle gives each corner its Voronoi
    region, an obtuse one half its area to the obtuse corner and a quarter to the others.

    Parameters
    ----------
    vertices : (n, 3) float64 array-like, any frame and units.
    faces : (m, 3) int array-like, triangles into ``vertices``.
    mollify : float ≥ 0, the triangle-inequality margin in mean edge lengths.

    Returns
    -------
    CotangentLaplacian with the (n, n) ``L`` and the (n,) ``area``.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (n, 3), got {V.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"faces: expected indices in [0, {len(V) - 1}], got [{F.min()}, {F.max()}]")
    if not mollify >= 0:
        raise ValueError(f"mollify: expected a margin >= 0, got {mollify!r}")
    n = len(V)
    f0, f1, f2 = F.T
    # Corner k faces edge k, which joins corners k+1 and k+2.
    e = np.stack([V[f2] - V[f1], V[f0] - V[f2], V[f1] - V[f0]])  # (3, m, 3)
    length = np.sqrt((e * e).sum(axis=2))  # (3, m)
    if F.size:
        slack = length.sum(axis=0) - 2 * length  # l_j + l_k − l_i
        grow = max(0.0, float((mollify * length.mean() - slack).max()))
        length += grow
    l2 = length * length
    s = 0.5 * length.sum(axis=0)
    tri_area = np.sqrt(np.maximum(s * (s - length[0]) * (s - length[1]) * (s - length[2]), 0.0))
    cot = (l2.sum(axis=0) - 2 * l2) / (4 * np.maximum(tri_area, 1e-300))  # at corner k
    w = (0.5 * cot).ravel()
    a = np.concatenate([f1, f2, f0])  # edge k joins a_k = f_{k+1} and b_k = f_{k+2}
    b = np.concatenate([f2, f0, f1])
    if (a == b).any():  # a face that repeats a vertex: its collapsed edges couple nothing
        keep = a != b
        w, a, b = w[keep], a[keep], b[keep]
    diag = np.bincount(a, weights=w, minlength=n) + np.bincount(b, weights=w, minlength=n)
    rows = np.concatenate([a, b, np.arange(n)])
    cols = np.concatenate([b, a, np.arange(n)])
    L = sp.csc_matrix((np.concatenate([-w, -w, diag]), (rows, cols)), shape=(n, n))
    L.sort_indices()
    c = l2 * cot
    voronoi = (c.sum(axis=0) - c) / 8
    neg = cot < 0
    corner = np.where(neg.any(axis=0), np.where(neg, 0.5, 0.25) * tri_area, voronoi)  # corner k at f_k
    area = np.bincount(F.T.ravel(), weights=corner.ravel(), minlength=n)
    return CotangentLaplacian(L, area)
