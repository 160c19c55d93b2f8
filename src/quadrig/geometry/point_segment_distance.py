"""Distances from points to line segments."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PointSegmentDistance", "point_segment_distance"]


@dataclass(frozen=True, eq=False)
class PointSegmentDistance:
    """Closest points of segments to points (see `point_segment_distance`).

    Attributes
    ----------
    distance : (N, B) float64, distance from point n to segment b, input units.
    t : (N, B) float64 in [0, 1], the closest point is ``heads[b] + t (tails[b] − heads[b])``.
    """

    distance: np.ndarray
    t: np.ndarray


def point_segment_distance(points, heads, tails) -> PointSegmentDistance:
    """Distance from every point to every segment, and where on the segment it is closest.

    Parameters
    ----------
    points : (N, 3) float64 array-like.
    heads, tails : (B, 3) float64 array-like, segment end points (a zero-length
        segment is a point), same frame and units as ``points``.

    Returns
    -------
    PointSegmentDistance with (N, B) ``distance`` and ``t``.
    """
    X = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    h = np.asarray(heads, dtype=np.float64).reshape(-1, 3)
    tl = np.asarray(tails, dtype=np.float64).reshape(-1, 3)
    if tl.shape != h.shape:
        raise ValueError(f"tails: expected shape {h.shape} (same as heads), got {tl.shape}")
    d = tl - h
    dd = (d * d).sum(axis=1)
    XT = np.ascontiguousarray(X.T)
    # Coordinate by coordinate: (N, B) arrays only, and exact differences (no |x|² − 2x·h + |h|²).
    g = np.zeros((len(X), len(h)))
    for c in range(3):
        g += (XT[c][:, None] - h[:, c]) * d[:, c]
    t = np.clip(g / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    q = np.zeros_like(g)
    for c in range(3):
        off = XT[c][:, None] - h[:, c]
        off -= t * d[:, c]
        q += off * off
    return PointSegmentDistance(np.sqrt(q), t)
