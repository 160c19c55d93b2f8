"""Each vertex's nearest bones by Blender's normal-aware distance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.point_segment_distance import point_segment_distance

__all__ = ["NearestBones", "nearest_bones", "TIE"]

#: Bones whose normal-aware distance is within this factor of the nearest share it.
TIE = 1e-4
_BLOCK = 4096  # points per block: bounds the (block, B, 3) temporaries


@dataclass(frozen=True, eq=False)
class NearestBones:
    """Each point's nearest bones (see `nearest_bones`).

    Attributes
    ----------
    rows, bones : (c,) int64, the (point, bone) pairs within a factor 1 + `TIE` of the
        point's nearest distance (ties), sorted by point, then bone.
    t : (c,) float64, the segment parameter of each pair's closest point.
    d_near : (n,) float64, the nearest normal-aware distance, mesh units.
    closest : (n,) int64, the nearest bone (the first of a tie).
    """

    rows: np.ndarray
    bones: np.ndarray
    t: np.ndarray
    d_near: np.ndarray
    closest: np.ndarray


def nearest_bones(points: np.ndarray, normals: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> NearestBones:
    """Nearest bones of every point by normal-aware distance.

    As in Blender, the distance to a bone is divided by ½(cos θ + 1.001), θ between
    the point's normal and the direction from the bone's closest point, so a bone
    behind the surface (one the point faces away from) counts as farther.

    Parameters
    ----------
    points : (n, 3) float64; normals : (n, 3) float64 unit normals (zero is allowed).
    heads, tails : (B, 3) float64 bone segments, same frame and units.
    """
    d = tails - heads
    parts = []
    for a in range(0, len(points), _BLOCK):
        X, nu = points[a:a + _BLOCK], normals[a:a + _BLOCK]
        psd = point_segment_distance(X, heads, tails)
        # ν·(x − h − t d), without the (k, B, 3) offsets
        dot = (nu * X).sum(axis=1)[:, None] - nu @ heads.T - psd.t * (nu @ d.T)
        cos = dot / np.maximum(psd.distance, 1e-300)
        aware = psd.distance / (0.5 * (np.clip(cos, -1.0, 1.0) + 1.001))
        d_near = aware.min(axis=1)
        r, b = np.nonzero(aware <= (d_near * (1 + TIE))[:, None])
        parts.append((r + a, b, psd.t[r, b], d_near, aware.argmin(axis=1)))
    rows, bones, t, d_near, closest = (np.concatenate(x) for x in zip(*parts))
    return NearestBones(rows.astype(np.int64), bones.astype(np.int64), t, d_near, closest.astype(np.int64))
