"""Analytic two-bone IK on joint positions, batched: one chain is a batch of one.

It sits in the skeleton layer because the parameter model's ankle edits solve with it;
`quadrig.ik` re-exports it and adds the checked single-chain `solve_two_bone`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TwoBoneResult", "two_bone_batch"]

#: Distances below this (skeleton units) count as zero: target at the root, pole on the line.
_TINY = 1e-12


@dataclass(frozen=True)
class TwoBoneResult:
    """Joint positions of solved root → mid → end chains (model space, skeleton units).

    Attributes
    ----------
    mid : (..., 3) float64, the middle joints (knee / elbow).
    end : (..., 3) float64, the chain ends; equal to the targets where ``reached``.
    reached : (...) bool (a bool for one chain), whether each target lies within reach.
    residual : (...) float64 (a float for one chain), distance from ``end`` to the
        target, skeleton units (0 where reached).
    """

    mid: np.ndarray
    end: np.ndarray
    reached: np.ndarray | bool
    residual: np.ndarray | float


def two_bone_batch(root, target, len_upper, len_lower, pole) -> TwoBoneResult:
    """Place the middle joint of many two-bone chains so that their ends meet the targets.

    The mid joint bends towards the pole's component perpendicular to the root → target
    line (any perpendicular when the pole lies on it). A target too far or too near is
    not an error: the chain reaches as far as it can along the root → target line and
    ``reached`` is False. A target at the root folds the chain along the pole direction
    (+Z when the pole is at the root too).

    Parameters
    ----------
    root, target, pole : (..., 3) float64 arrays, model space (broadcast together).
    len_upper, len_lower : float or (...) arrays, bone lengths root → mid and mid → end
        (> 0; not checked here, `quadrig.ik.solve_two_bone` checks them).

    Returns
    -------
    TwoBoneResult with arrays of the broadcast batch shape.
    """
    a = np.asarray(root, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    p = np.asarray(pole, dtype=np.float64) - a
    l1, l2 = np.asarray(len_upper, dtype=np.float64), np.asarray(len_lower, dtype=np.float64)
    if not a.shape == t.shape == p.shape:
        a, t, p = np.broadcast_arrays(a, t, p)
    single = a.ndim == 1
    if single:  # a batch of one
        a, t, p = a[None], t[None], p[None]
    if l1.shape != a.shape[:-1] or l2.shape != a.shape[:-1]:
        l1, l2 = np.broadcast_to(l1, a.shape[:-1]), np.broadcast_to(l2, a.shape[:-1])
    dv = t - a
    d = np.sqrt((dv * dv).sum(axis=-1))
    near = d < _TINY
    u = dv / np.where(near, 1.0, d)[..., None]
    if near.any():  # target at the root: the chain folds along the pole direction
        pn = np.linalg.norm(p[near], axis=-1)
        u[near] = np.where((pn > _TINY)[:, None], p[near] / np.where(pn > _TINY, pn, 1.0)[:, None], (0.0, 0.0, 1.0))
    w = p - (p * u).sum(axis=-1)[..., None] * u
    wn = np.sqrt((w * w).sum(axis=-1))
    flat = wn < _TINY
    if flat.any():  # pole on the line: any perpendicular will do
        h = np.where((np.abs(u[flat, 0]) < 0.9)[:, None], (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        w[flat] = np.cross(u[flat], h)
        wn[flat] = np.linalg.norm(w[flat], axis=-1)
    w /= wn[..., None]
    d_max, d_min = l1 + l2, np.abs(l1 - l2)
    reached = (d >= d_min - _TINY) & (d <= d_max + _TINY)
    dc = np.clip(d, np.maximum(d_min, _TINY), d_max)
    # Law of cosines: distance along the line to the mid joint's foot, and its offset.
    x = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc)
    y = np.sqrt(np.maximum(l1 * l1 - x * x, 0.0))
    mid = a + x[..., None] * u + y[..., None] * w
    end = np.where(reached[..., None], t, a + dc[..., None] * u)
    if near.any():
        l1n, l2n = l1[near], l2[near]
        mid[near] = a[near] + l1n[:, None] * u[near]
        end[near] = mid[near] - l2n[:, None] * u[near]
        reached[near] = np.abs(l1n - l2n) < 1e-9
    e = end - t
    residual = np.sqrt((e * e).sum(axis=-1))
    if single:
        return TwoBoneResult(mid[0], end[0], bool(reached[0]), float(residual[0]))
    return TwoBoneResult(mid, end, reached, residual)


def _two_bone_one(a, t, l1: float, l2: float, pole):
    """`two_bone_batch` for one chain on 3-tuples of floats (the parameter model's
    evaluation); returns (mid, end) tuples."""
    ax, ay, az = a
    dx, dy, dz = t[0] - ax, t[1] - ay, t[2] - az
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    px, py, pz = pole[0] - ax, pole[1] - ay, pole[2] - az
    if d < _TINY:
        n = math.sqrt(px * px + py * py + pz * pz)
        ux, uy, uz = (px / n, py / n, pz / n) if n > _TINY else (0.0, 0.0, 1.0)
        mid = (ax + l1 * ux, ay + l1 * uy, az + l1 * uz)
        return mid, (mid[0] - l2 * ux, mid[1] - l2 * uy, mid[2] - l2 * uz)
    ux, uy, uz = dx / d, dy / d, dz / d
    s = px * ux + py * uy + pz * uz
    wx, wy, wz = px - s * ux, py - s * uy, pz - s * uz
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn < _TINY:
        hx, hy, hz = (1.0, 0.0, 0.0) if abs(ux) < 0.9 else (0.0, 1.0, 0.0)
        wx, wy, wz = uy * hz - uz * hy, uz * hx - ux * hz, ux * hy - uy * hx
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    wx, wy, wz = wx / wn, wy / wn, wz / wn
    d_max, d_min = l1 + l2, abs(l1 - l2)
    reached = d_min - _TINY <= d <= d_max + _TINY
    dc = min(max(d, d_min), d_max)
    x = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc)
    y = math.sqrt(max(l1 * l1 - x * x, 0.0))
    mid = (ax + x * ux + y * wx, ay + x * uy + y * wy, az + x * uz + y * wz)
    end = (t[0], t[1], t[2]) if reached else (ax + dc * ux, ay + dc * uy, az + dc * uz)
    return mid, end
