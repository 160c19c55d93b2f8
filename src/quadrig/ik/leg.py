"""Three-segment quadruped leg IK that keeps the ankle relation of the φ parameter.

A leg is root → upper → ankle → paw: hip → knee → hock → hind paw, or shoulder →
elbow → wrist → front paw. For a paw target the ankle is placed on the circle of
radius |ankle − paw| about the paw at the angle φ to the floor (paper eqs. 8–11:
the angle between the floor and the metatarsus), then the upper joint is solved by
the analytic two-bone IK with the leg's own bend direction. When that ankle is out
of the two-bone reach, φ moves to the nearest angle that the leg reaches (inside
``phi_range``); only when no angle reaches does the leg straighten towards the
target and flag ``reached = False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .result import IKResult
from .two_bone import two_bone_batch

__all__ = ["LEGS", "LegChain", "leg_chain", "leg_chains", "solve_leg"]

#: The four legs, in the order of the gait phase table (LH, LF, RH, RF):
#: key → (root, upper, ankle, paw) joint names.
LEGS: dict[str, tuple[str, str, str, str]] = {
    "LH": ("hip_l", "knee_l", "hock_l", "hind_paw_l"),
    "LF": ("shoulder_l", "elbow_l", "wrist_l", "front_paw_l"),
    "RH": ("hip_r", "knee_r", "hock_r", "hind_paw_r"),
    "RF": ("shoulder_r", "elbow_r", "wrist_r", "front_paw_r"),
}

_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class LegChain:
    """One leg measured on a rest skeleton (precomputed once, reused every frame).

    Attributes
    ----------
    key : str, "LH", "LF", "RH" or "RF".
    joints : (4,) int tuple, skeleton indices of root, upper, ankle, paw.
    lengths : (3,) float tuple, bone lengths root→upper, upper→ankle, ankle→paw (skeleton units).
    phi_rest : float, rest angle (radians) between the floor and the ankle → paw segment
        (the elevation of the ankle seen from the paw): the φ the solver keeps.
    back : (3,) float64, unit horizontal direction from the paw towards the ankle in
        the rest (world) frame; the ankle circle lies in the plane of ``back`` and +Y.
    bend : (3,) float64, rest offset upper − root (world).
    hinge : (3,) float64, unit normal of the rest leg plane (root, upper, ankle), so
        oriented that the upper joint bends towards ``(ankle − root) × hinge``: the
        knee's (elbow's) hinge axis. Bending by the hinge rather than towards a pole
        point keeps the bend side fixed however far the leg swings.
    phi_range : (lo, hi) radians, the ankle angles the solver may use.
    """

    key: str
    joints: tuple[int, int, int, int]
    lengths: tuple[float, float, float]
    phi_rest: float
    back: np.ndarray
    bend: np.ndarray
    hinge: np.ndarray
    phi_range: tuple[float, float] = (0.0, 1.75)

    @property
    def length(self) -> float:
        """Total leg length l1 + l2 + l3 (skeleton units)."""
        return float(sum(self.lengths))


def leg_chain(skeleton, key: str, phi_range: tuple[float, float] = (0.0, 1.75)) -> LegChain:
    """Measure leg ``key`` ("LH", "LF", "RH", "RF") of ``skeleton`` in its rest pose."""
    if key not in LEGS:
        raise ValueError(f"leg: expected one of {list(LEGS)}, got {key!r}")
    lo, hi = (float(v) for v in phi_range)
    if not (0.0 <= lo <= hi <= math.pi):
        raise ValueError(f"phi_range: expected 0 <= lo <= hi <= pi radians, got {phi_range!r}")
    idx = tuple(skeleton.index(n) for n in LEGS[key])
    P = skeleton.world_positions()[list(idx)]
    lengths = tuple(float(v) for v in np.linalg.norm(np.diff(P, axis=0), axis=1))
    if min(lengths) <= 0:
        raise ValueError(f"skeleton: leg {key} has a zero-length bone ({LEGS[key]})")
    v = P[2] - P[3]
    horiz = math.hypot(v[0], v[2])
    back = np.array([v[0] / horiz, 0.0, v[2] / horiz]) if horiz > 1e-12 else np.array([0.0, 0.0, -1.0])
    phi = math.atan2(v[1], horiz)
    n = np.cross(P[1] - P[0], P[2] - P[1])
    if np.linalg.norm(n) < 1e-9 * lengths[0] * lengths[1]:
        raise ValueError(f"skeleton: leg {key} is straight at rest ({LEGS[key][:3]} in line); cannot tell its bend")
    return LegChain(key, idx, lengths, phi, back, P[1] - P[0], n / np.linalg.norm(n), (lo, hi))


def leg_chains(skeleton) -> tuple[LegChain, ...]:
    """The four legs of ``skeleton`` in the order LH, LF, RH, RF."""
    return tuple(leg_chain(skeleton, k) for k in LEGS)


def _as_batch(v, n: int, label: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape == (3,):
        a = np.broadcast_to(a, (n, 3))
    if a.shape != (n, 3) or not np.isfinite(a).all():
        raise ValueError(f"{label}: expected finite (3,) or ({n}, 3) array, got shape {np.shape(v)}")
    return a


def solve_leg(chain: LegChain, root, target, *, heading=None, phi=None, hinge=None, pole=None) -> IKResult:
    """Solve one leg for paw targets, keeping the ankle angle φ where it can.

    Parameters
    ----------
    chain : LegChain from `leg_chain`.
    root : (3,) or (N, 3) float64, world position of the leg root (hip / shoulder).
    target : (3,) or (N, 3) float64, world paw targets.
    heading : None or (3, 3) or (N, 3, 3), rotation from the rest frame to the
        frame the leg works in (the animal's yaw, or the paw's planted yaw). It
        turns ``chain.back`` (where the ankle sits behind the paw) and the default
        hinge. Default identity.
    phi : None, float or (N,) radians, the wanted ankle angle; default ``chain.phi_rest``.
    hinge : None, (3,) or (N, 3) world hinge axes of the upper joint (see
        `LegChain.hinge`; for a posed body, the body's turn applied to it); default
        ``heading @ chain.hinge``.
    pole : None or (N, 3) world points the upper joint bends towards, instead of
        the hinge.

    Returns
    -------
    IKResult with positions (N, 4, 3) (root, upper, ankle, paw; (4, 3) for a single
    pose), reached (N,), residual (N,) in skeleton units and ankle_angle (N,) the φ used.
    """
    single = np.ndim(target) == 1
    n = 1 if single else int(np.shape(target)[0])
    a = _as_batch(root, n, "root")
    t = _as_batch(target, n, "target")
    if heading is None:
        H = np.broadcast_to(np.eye(3), (n, 3, 3))
    else:
        H = np.asarray(heading, dtype=np.float64)
        if H.shape == (3, 3):
            H = np.broadcast_to(H, (n, 3, 3))
        if H.shape != (n, 3, 3):
            raise ValueError(f"heading: expected (3, 3) or ({n}, 3, 3) rotation(s), got shape {np.shape(heading)}")
    want = np.full(n, chain.phi_rest) if phi is None else np.broadcast_to(np.asarray(phi, dtype=np.float64), (n,)).copy()
    if not np.isfinite(want).all():
        raise ValueError("phi: expected finite angles in radians")
    l1, l2, l3 = chain.lengths
    b = H @ chain.back
    b[:, 1] = 0.0
    bn = np.linalg.norm(b, axis=1)
    b = np.where(bn[:, None] > 1e-9, b / np.maximum(bn, 1e-12)[:, None], chain.back)
    if pole is not None:
        p = _as_batch(pole, n, "pole")
    else:
        hg = H @ chain.hinge if hinge is None else _as_batch(hinge, n, "hinge")

    # |root − ankle(φ)|² = A − 2·l3·R·cos(φ − α), the ankle on its circle about the paw.
    v = a - t
    vb = np.einsum("ij,ij->i", v, b)
    vu = v[:, 1]
    R = np.hypot(vb, vu)
    alpha = np.arctan2(vu, vb)
    A = np.einsum("ij,ij->i", v, v) + l3 * l3
    lo, hi = chain.phi_range
    safe = 2.0 * l3 * np.maximum(R, 1e-12)
    reach_max, reach_min = (l1 + l2) * (1.0 - 1e-9), abs(l1 - l2) * (1.0 + 1e-9)
    c_far = (A - reach_max**2) / safe    # need cos(φ − α) ≥ c_far
    c_near = (A - reach_min**2) / safe   # need cos(φ − α) ≤ c_near

    def feasible(ph):
        col = (slice(None),) + (None,) * (ph.ndim - 1)
        c = np.cos(ph - alpha[col])
        # The tolerance accepts candidates on the reach boundary itself (reach_max already
        # keeps a 1e-9 margin inside the two-bone reach).
        return (c >= c_far[col] - 1e-12) & (c <= c_near[col] + 1e-12) & (ph >= lo - 1e-12) & (ph <= hi + 1e-12)

    phi_used = np.clip(want, lo, hi)
    ok = feasible(phi_used)
    if not ok.all():
        # Candidate angles: the ends of the far- and near-reach intervals, clipped to the range.
        bf = np.arccos(np.clip(c_far, -1.0, 1.0))
        bnr = np.arccos(np.clip(c_near, -1.0, 1.0))
        cands = np.stack([alpha - bf, alpha + bf, alpha - bnr, alpha + bnr, np.full(n, lo), np.full(n, hi)], axis=1)
        cands = np.clip(cands, lo, hi)
        good = feasible(cands)
        dist = np.where(good, np.abs(cands - want[:, None]), np.inf)
        k = np.argmin(dist, axis=1)
        best = cands[np.arange(n), k]
        any_good = good.any(axis=1)
        # No angle reaches: point the metatarsus as straight at the root as the range allows.
        fallback = np.clip(alpha, lo, hi)
        phi_used = np.where(ok, phi_used, np.where(any_good, best, fallback))
    cphi, sphi = np.cos(phi_used), np.sin(phi_used)
    ankle_goal = t + l3 * (cphi[:, None] * b + sphi[:, None] * _UP)
    if pole is None:  # bend towards (ankle − root) × hinge
        p = a + np.cross(ankle_goal - a, hg)
    tb = two_bone_batch(a, ankle_goal, l1, l2, p)
    mid, ankle, reached = tb.mid, tb.end, tb.reached
    paw = ankle + (t - ankle_goal)
    residual = np.linalg.norm(paw - t, axis=1)
    reached = reached & (residual <= 1e-9 * max(chain.length, 1.0))
    pos = np.stack([a, mid, ankle, paw], axis=1)
    if single:
        return IKResult(pos[0], bool(reached[0]), float(residual[0]), 0, float(phi_used[0]))
    return IKResult(pos, reached, residual, 0, phi_used)
