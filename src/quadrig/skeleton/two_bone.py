"""The two-bone law-of-cosines core on joint positions: the parameter model (its ankle
edits) and `quadrig.ik` both solve with it, so it sits in the skeleton layer."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["two_bone_mid", "two_bone_batch"]


def two_bone_mid(a, t, l1: float, l2: float, pole) -> tuple[tuple[float, float, float], tuple[float, float, float], bool]:
    """Scalar core of `solve_two_bone` on 3-tuples of floats (hot paths call this).

    Returns ``(mid, end, reached)`` as tuples.
    """
    ax, ay, az = a
    dx, dy, dz = t[0] - ax, t[1] - ay, t[2] - az
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    px, py, pz = pole[0] - ax, pole[1] - ay, pole[2] - az
    if d < 1e-12:
        n = math.sqrt(px * px + py * py + pz * pz)
        ux, uy, uz = (px / n, py / n, pz / n) if n > 1e-12 else (0.0, 0.0, 1.0)
        mid = (ax + l1 * ux, ay + l1 * uy, az + l1 * uz)
        end = (mid[0] - l2 * ux, mid[1] - l2 * uy, mid[2] - l2 * uz)
        return mid, end, abs(l1 - l2) < 1e-9
    ux, uy, uz = dx / d, dy / d, dz / d
    # Bend direction: the pole's component perpendicular to the root → target line.
    s = px * ux + py * uy + pz * uz
    wx, wy, wz = px - s * ux, py - s * uy, pz - s * uz
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn < 1e-12:
        hx, hy, hz = (1.0, 0.0, 0.0) if abs(ux) < 0.9 else (0.0, 1.0, 0.0)
        wx, wy, wz = uy * hz - uz * hy, uz * hx - ux * hz, ux * hy - uy * hx
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    wx, wy, wz = wx / wn, wy / wn, wz / wn
    d_max, d_min = l1 + l2, abs(l1 - l2)
    reached = d_min - 1e-12 <= d <= d_max + 1e-12
    dc = min(max(d, d_min), d_max)
    # Law of cosines: distance along the line to the mid joint's foot, and its offset.
    x = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc)
    y = math.sqrt(max(l1 * l1 - x * x, 0.0))
    mid = (ax + x * ux + y * wx, ay + x * uy + y * wy, az + x * uz + y * wz)
    end = (t[0], t[1], t[2]) if reached else (ax + dc * ux, ay + dc * uy, az + dc * uz)
    return mid, end, reached


def two_bone_batch(root, target, len_upper, len_lower, pole):
    """Vectorised `two_bone_mid` over many chains (the per-frame leg solves and the
    fitter's batched leg IK use this).

    Parameters
    ----------
    root, target, pole : (..., 3) float64 arrays, model space.
    len_upper, len_lower : float or (...) arrays of bone lengths (> 0, not checked here).

    Returns
    -------
    mid : (..., 3) float64, the middle joints.
    end : (..., 3) float64, the chain ends (the target where reached).
    reached : (...) bool.
    """
    a = np.asarray(root, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    p = np.asarray(pole, dtype=np.float64) - a
    l1, l2 = np.asarray(len_upper, dtype=np.float64), np.asarray(len_lower, dtype=np.float64)
    dv = t - a
    d = np.linalg.norm(dv, axis=-1)
    near = d < 1e-12
    u = dv / np.where(near, 1.0, d)[..., None]
    u[near] = (0.0, 0.0, 1.0)
    w = p - (p * u).sum(axis=-1)[..., None] * u  # summed in order, as `two_bone_mid` does
    wn = np.linalg.norm(w, axis=-1)
    flat = wn < 1e-12
    if flat.any():  # pole on the line: any perpendicular will do
        h = np.where((np.abs(u[flat, 0]) < 0.9)[:, None], (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        w[flat] = np.cross(u[flat], h)
        wn[flat] = np.linalg.norm(w[flat], axis=-1)
    w /= wn[..., None]
    d_max, d_min = l1 + l2, np.abs(l1 - l2)
    reached = (d >= d_min - 1e-12) & (d <= d_max + 1e-12)
    dc = np.clip(d, np.maximum(d_min, 1e-12), d_max)
    x = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc)
    y = np.sqrt(np.maximum(l1 * l1 - x * x, 0.0))
    mid = a + x[..., None] * u + y[..., None] * w
    end = np.where(reached[..., None], t, a + dc[..., None] * u)
    return mid, end, reached
