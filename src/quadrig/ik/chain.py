"""Chain IK for the neck and tail: FABRIK with cone joint limits, and a head look-at.

`fabrik` works on joint positions (the tail reaching for a point); `look_at` works
on rotations (turn the neck and head so that the head's aim axis points at a
target), spreading the turn over the chain and clamping each joint's deviation from
its input rotation. Both return an `IKResult`; an unreachable target is reached as
far as the limits allow and flagged, never raised.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .result import IKResult

__all__ = ["fabrik", "look_at"]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-15 else v


def _clamp_cone(d: np.ndarray, axis: np.ndarray, limit: float) -> np.ndarray:
    """Unit direction ``d`` turned towards unit ``axis`` until their angle is ≤ ``limit``."""
    c = float(np.clip(d @ axis, -1.0, 1.0))
    ang = np.arccos(c)
    if ang <= limit:
        return d
    perp = d - c * axis
    pn = np.linalg.norm(perp)
    if pn < 1e-12:  # d points straight back: choose any perpendicular
        h = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        perp = np.cross(axis, h)
        pn = np.linalg.norm(perp)
    return np.cos(limit) * axis + np.sin(limit) * perp / pn


def fabrik(points, target, *, max_bend=None, base_direction=None, tol: float = 1e-6, max_iter: int = 200) -> IKResult:
    """FABRIK (Aristidou & Lasenby 2011) with cone limits between consecutive bones.

    Parameters
    ----------
    points : (n + 1, 3) float64, the chain's world joint positions, root first.
        The root stays fixed; bone lengths are kept.
    target : (3,) float64, world point for the chain end.
    max_bend : None, float or (n,) radians; bone k may turn at most ``max_bend[k]``
        from bone k − 1 (bone 0 from ``base_direction``, if given). None: no limit.
    base_direction : None or (3,), the direction bone 0 is limited about (for
        example the parent bone's direction).
    tol : float, distance (skeleton units) at which the target counts as reached.
    max_iter : int, iteration cap.

    Returns
    -------
    IKResult with positions (n + 1, 3), reached, residual (distance end → target)
    and iterations.
    """
    P = np.array(points, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.isfinite(P).all():
        raise ValueError(f"points: expected a finite (n + 1, 3) array with n >= 1, got shape {P.shape}")
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"target: expected a finite (3,) point, got {t!r}")
    n = P.shape[0] - 1
    if max_bend is None:
        limits = np.full(n, np.pi)
    else:
        limits = np.broadcast_to(np.asarray(max_bend, dtype=np.float64), (n,)).copy()
        if (limits < 0).any() or not np.isfinite(limits).all():
            raise ValueError(f"max_bend: expected angles >= 0 radians, got {max_bend!r}")
    base = None if base_direction is None else _unit(np.asarray(base_direction, dtype=np.float64))
    if base is not None and base.shape != (3,):
        raise ValueError(f"base_direction: expected a (3,) vector, got shape {base.shape}")
    if tol <= 0 or max_iter < 1:
        raise ValueError(f"tol, max_iter: expected tol > 0 and max_iter >= 1, got {tol} and {max_iter}")
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    root = P[0].copy()

    def forward(P):
        P[0] = root
        prev = base
        for k in range(n):
            u = _unit(P[k + 1] - P[k])
            if prev is not None and limits[k] < np.pi:
                u = _clamp_cone(u, prev, limits[k])
            P[k + 1] = P[k] + d[k] * u
            prev = u

    it = 0
    forward(P)  # make the input itself respect the limits
    res = float(np.linalg.norm(P[-1] - t))
    while res > tol and it < max_iter:
        it += 1
        P[-1] = t
        nxt = None  # direction of bone k + 1, for the limits seen from the tip
        for k in range(n - 1, -1, -1):
            u = _unit(P[k + 1] - P[k])
            if nxt is not None and k + 1 < n and limits[k + 1] < np.pi:
                u = _clamp_cone(u, nxt, limits[k + 1])
            P[k] = P[k + 1] - d[k] * u
            nxt = u
        forward(P)
        new = float(np.linalg.norm(P[-1] - t))
        if abs(res - new) < tol * 1e-6:  # stalled (out of reach or at a limit)
            res = new
            break
        res = new
    return IKResult(P, res <= tol, res, it)


def look_at(positions, rotations, aim, target, *, max_angle=None, weights=None, tol: float = 1e-4,
            max_iter: int = 32) -> IKResult:
    """Turn a chain (neck → head) so that the last joint's aim axis points at ``target``.

    Parameters
    ----------
    positions : (n, 3) float64, world positions of the chain joints, root first.
    rotations : (n, 3, 3) float64, their world rotation matrices R_world_joint.
    aim : (3,) float64, the aim axis in the last joint's local frame (for a head,
        the rest direction head → nose expressed in the head's frame).
    target : (3,) float64, world point to look at.
    max_angle : None, float or (n,) radians, the largest deviation of each joint's
        local rotation from its input. None: π.
    weights : None or (n,), share of the remaining turn each joint takes per sweep
        (default: equal shares, the head last).
    tol : float, remaining angle (radians) at which the target counts as reached.

    Returns
    -------
    IKResult with positions (n, 3) (the chain moved by the turn), rotations (n, 4)
    the new *world* rotations xyzw, reached and residual (remaining angle, radians).
    """
    P = np.array(positions, dtype=np.float64)
    Rw = np.array(rotations, dtype=np.float64)
    n = P.shape[0] if P.ndim == 2 else 0
    if P.shape != (n, 3) or n < 1:
        raise ValueError(f"positions: expected an (n, 3) array with n >= 1, got shape {P.shape}")
    if Rw.shape != (n, 3, 3):
        raise ValueError(f"rotations: expected ({n}, 3, 3) rotation matrices, got shape {Rw.shape}")
    a = np.asarray(aim, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if a.shape != (3,) or np.linalg.norm(a) < 1e-12:
        raise ValueError(f"aim: expected a non-zero (3,) axis, got {aim!r}")
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"target: expected a finite (3,) point, got {target!r}")
    a = a / np.linalg.norm(a)
    limits = np.full(n, np.pi) if max_angle is None else np.broadcast_to(np.asarray(max_angle, float), (n,)).copy()
    if (limits < 0).any():
        raise ValueError(f"max_angle: expected angles >= 0 radians, got {max_angle!r}")
    w = np.full(n, 1.0 / n) if weights is None else np.broadcast_to(np.asarray(weights, float), (n,)).copy()
    if (w <= 0).any():
        raise ValueError(f"weights: expected positive shares, got {weights!r}")
    # Locals relative to the (fixed) parent of the chain root, whose world rotation is
    # taken as the root's input rotation times the inverse of its local: identity here,
    # so L_0 = R_0 and the chain root's deviation is measured in world.
    R_par0 = np.eye(3)
    L0 = np.empty_like(Rw)
    L0[0] = R_par0.T @ Rw[0]
    for k in range(1, n):
        L0[k] = Rw[k - 1].T @ Rw[k]
    offs = [Rw[k - 1].T @ (P[k] - P[k - 1]) for k in range(1, n)]
    L = L0.copy()

    def fk():
        Rw[0] = R_par0 @ L[0]
        for k in range(1, n):
            Rw[k] = Rw[k - 1] @ L[k]
            P[k] = P[k - 1] + Rw[k - 1] @ offs[k - 1]

    def error():
        cur = Rw[-1] @ a
        want = _unit(t - P[-1])
        return cur, want, float(np.arccos(np.clip(cur @ want, -1.0, 1.0)))

    it, (cur, want, err) = 0, error()
    while err > tol and it < max_iter:
        it += 1
        before = err
        for k in range(n):
            cur, want, err = error()
            if err <= tol:
                break
            axis = np.cross(cur, want)
            if np.linalg.norm(axis) < 1e-12:
                break
            share = w[k] / w[k:].sum()  # the rest of the chain takes the rest of the turn
            W = Rotation.from_rotvec(_unit(axis) * err * share).as_matrix()
            R_parent = R_par0 if k == 0 else Rw[k - 1]
            Lk = R_parent.T @ W @ Rw[k]
            dev = Rotation.from_matrix(L0[k].T @ Lk).as_rotvec()
            ang = np.linalg.norm(dev)
            if ang > limits[k]:
                Lk = L0[k] @ Rotation.from_rotvec(dev * (limits[k] / ang)).as_matrix()
            L[k] = Lk
            fk()
        cur, want, err = error()
        if before - err < tol * 1e-2:
            break
    q = Rotation.from_matrix(Rw).as_quat()
    return IKResult(P, err <= tol, err, it, rotations=q)
