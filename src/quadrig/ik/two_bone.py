"""Analytic two-bone IK with a pole vector, at the level of joint positions."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TwoBoneResult", "solve_two_bone", "two_bone_mid", "two_bone_batch"]


@dataclass(frozen=True)
class TwoBoneResult:
    """Joint positions of a solved root → mid → end chain (model space, skeleton units).

    Attributes
    ----------
    mid : (3,) float64, the middle joint (knee / elbow).
    end : (3,) float64, the chain end; equals the target when ``reached``.
    reached : bool, whether the target lies within reach.
    residual : float, distance from ``end`` to the target (0 when reached).
    """

    mid: np.ndarray
    end: np.ndarray
    reached: bool
    residual: float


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


def solve_two_bone(root, target, len_upper: float, len_lower: float, pole) -> TwoBoneResult:
    """Place the middle joint of a two-bone chain so that its end meets ``target``.

    Parameters
    ----------
    root : (3,) array, the fixed chain root (hip / shoulder), model space.
    target : (3,) array, where the chain end should go, model space.
    len_upper, len_lower : float, bone lengths root → mid and mid → end (> 0).
    pole : (3,) array, a point the middle joint bends towards (for example its
        current position), model space.

    Returns
    -------
    TwoBoneResult. An unreachable target (too far or too near) is not an error: the
    chain reaches as far as it can along the root → target line and ``reached`` is False.
    """
    l1, l2 = float(len_upper), float(len_lower)
    if not (l1 > 0 and l2 > 0 and math.isfinite(l1) and math.isfinite(l2)):
        raise ValueError(f"len_upper, len_lower: expected finite lengths > 0, got {l1} and {l2}")
    vecs = [np.asarray(v, dtype=np.float64) for v in (root, target, pole)]
    for v, label in zip(vecs, ("root", "target", "pole")):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ValueError(f"{label}: expected a finite (3,) vector, got {v!r}")
    a, t, p = (tuple(v.tolist()) for v in vecs)
    mid, end, reached = two_bone_mid(a, t, l1, l2, p)
    end_a = np.array(end)
    return TwoBoneResult(np.array(mid), end_a, reached, float(np.linalg.norm(end_a - vecs[1])))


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
