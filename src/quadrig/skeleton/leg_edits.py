"""The parameter model's leg edits: ankle angle, bone shares and stretch (paper eqs. 8–11).

Each leg is root → upper → ankle → paw (shoulder → elbow → wrist → front paw, hip →
knee → hock → hind paw). The paw and the root stay; the ankle goes on the circle about
the paw at the wanted angle to the floor, and the upper joint is re-solved by two-bone
IK, bending the way the rest leg bends. `LegEdits.solve_one` works on one position set,
in floats; the fitter's derivative variants are a loop over it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .skeleton import Skeleton
from .two_bone import _two_bone_one

__all__ = ["LEG_PARAMS", "LegEdits"]

#: (root, upper, ankle, paw, ankle-angle, upper-bone ratio, lower-leg ratio, stretch), per leg.
LEG_PARAMS = (
    ("shoulder_l", "elbow_l", "wrist_l", "front_paw_l", "front_ankle_angle", "humerus_ratio", "metacarpus_ratio",
     "front_leg_stretch"),
    ("shoulder_r", "elbow_r", "wrist_r", "front_paw_r", "front_ankle_angle", "humerus_ratio", "metacarpus_ratio",
     "front_leg_stretch"),
    ("hip_l", "knee_l", "hock_l", "hind_paw_l", "ankle_angle", "femur_ratio", "metatarsus_ratio", "hind_leg_stretch"),
    ("hip_r", "knee_r", "hock_r", "hind_paw_r", "ankle_angle", "femur_ratio", "metatarsus_ratio", "hind_leg_stretch"),
)

#: A leg too short to reach its ankle's place stops at this fraction of its upper
#: bones' length (a bend of about 1e-6 rad, so the leg keeps a bend plane).
_REACH = 1.0 - 1e-12
#: Relative margin inside the two-bone reach (far and near) that counts as reachable.
_MARGIN = 1e-12


class Leg(NamedTuple):
    """One leg of the model: joint indices, its subtree and its parameters' names."""

    root: int
    upper: int
    ankle: int
    paw: int
    angle: str
    sub: np.ndarray
    upper_ratio: str
    lower_ratio: str
    stretch: str

    @property
    def params(self) -> tuple[str, str, str, str]:
        """The parameters the leg edit reads, in `LegEdits.solve_one`'s order: ankle angle,
        upper-bone ratio, lower-leg ratio, stretch."""
        return self.angle, self.upper_ratio, self.lower_ratio, self.stretch


def leg_lengths(l1, l2, l3, ratio, lower, stretch):
    """A leg's bone lengths once its parameters are set, from its current ones l1, l2,
    l3 (root → upper → ankle → paw): the total times ``stretch``, the lower bone
    ``lower`` of it, the upper bone ``ratio`` of the rest. Returns (l1, l2, l3, l1 + l2)."""
    total = stretch * (l1 + l2 + l3)
    l3 = lower * total
    l12 = total - l3
    return ratio * l12, (1.0 - ratio) * l12, l3, l12


class LegEdits:
    """The four legs of one rest skeleton, precomputed for their edits.

    Parameters
    ----------
    skeleton : Skeleton with the joints of `LEG_PARAMS`.
    P0 : (J, 3) float64, its rest world positions.
    """

    def __init__(self, skeleton: Skeleton, P0: np.ndarray) -> None:
        ix = skeleton.index
        self.legs = [Leg(ix(r), ix(u), ix(a), ix(p), pn, skeleton.descendants(ix(r)), rn, ln, sn)
                     for r, u, a, p, pn, rn, ln, sn in LEG_PARAMS]
        self.in_leg = np.zeros(skeleton.num_joints, dtype=bool)  # the joints of the four legs
        for leg in self.legs:
            self.in_leg[leg.sub] = True
        self.ix = np.array([leg[:4] for leg in self.legs]).T  # (4 joints, 4 legs): root, upper, ankle, paw
        self.written = self.ix[1:3].T.ravel()  # each leg's upper and ankle joints, which `solve_one` writes
        #: For each of `solve_one`'s values, the parameter each leg reads.
        self.value_names = [list(names) for names in zip(*(leg.params for leg in self.legs))]
        self.params = frozenset(n for leg in self.legs for n in leg.params)
        # Each leg's rest horizontal direction paw → ankle (ankle angles are measured from
        # it), and its rest bend direction from the root → ankle line to the upper joint
        # (unit, world), which steadies the two-bone pole so that a nearly straight leg
        # bends the way its rest pose does.
        self._back1, self._bend1 = [], []
        for leg in self.legs:
            v = P0[leg.ankle] - P0[leg.paw]
            n = math.hypot(v[0], v[2])
            self._back1.append((float(v[0] / n), float(v[2] / n)) if n > 1e-12 else (0.0, -1.0))
            u = P0[leg.ankle] - P0[leg.root]
            u /= np.linalg.norm(u)
            w = P0[leg.upper] - P0[leg.root]
            w = w - (w @ u) * u
            self._bend1.append(tuple(float(x) for x in w / np.linalg.norm(w)))
        # Whether leg k is the mirror image (x → −x) of leg k − 1 in its rest data (the
        # right legs of a symmetric skeleton): `solve_one` then mirrors the solution.
        self._mirrored = [k % 2 == 1 and self.legs[k].params == self.legs[k - 1].params
                          and self._back1[k] == (-self._back1[k - 1][0], self._back1[k - 1][1])
                          and self._bend1[k] == (-self._bend1[k - 1][0],) + self._bend1[k - 1][1:]
                          for k in range(len(self.legs))]
        self._rows1 = self.ix.T.ravel().tolist()  # leg by leg

    def shape_one(self, P: np.ndarray, k: int) -> tuple[float, float, float, float]:
        """Leg ``k`` of positions P (J, 3) as `solve_one` reads it: its ankle angle to the
        floor (radians) and its bone lengths root → upper, upper → ankle, ankle → paw."""
        a, b, c, d = (P[i].tolist() for i in self.ix[:, k])
        return self._direction_one(k, c, d)[2], math.dist(a, b), math.dist(b, c), math.dist(c, d)

    def _direction_one(self, k: int, c, d) -> tuple[float, float, float]:
        """Leg ``k``'s unit horizontal direction paw → ankle (oriented like the rest pose's)
        and its ankle angle to the floor (radians, past π/2 once the ankle is over the
        paw), for ankle ``c`` and paw ``d``."""
        vx, vy, vz = c[0] - d[0], c[1] - d[1], c[2] - d[2]
        horiz = math.hypot(vx, vz)
        bx0, bz0 = self._back1[k]
        if horiz <= 1e-12:
            return bx0, bz0, math.copysign(math.pi / 2, vy)
        bx, bz = vx / horiz, vz / horiz
        if bx * bx0 + bz * bz0 < 0.0:
            bx, bz, horiz = -bx, -bz, -horiz
        return bx, bz, math.atan2(vy, horiz)

    @staticmethod
    def _interval_one(a, d, bx: float, bz: float, l12: float, l3: float, ldiff: float):
        """Ankle angles (radians) at which root ``a`` reaches its ankle: the ankle sits on
        the circle of radius ``l3`` about the paw ``d`` in the vertical plane of (bx, 0,
        bz), and the two upper bones reach from ``ldiff`` (their length difference) to
        ``l12``. Returns (lo, hi, gap_lo, gap_hi): the reachable angles are [lo, hi]
        minus the open window (gap_lo, gap_hi), where the ankle would come too close to
        the root."""
        vx, vy, vz = a[0] - d[0], a[1] - d[1], a[2] - d[2]
        vb, vu = vx * bx + vz * bz, vy
        R = math.hypot(vb, vu)
        alpha = math.atan2(vu, vb)
        A = vx * vx + vy * vy + vz * vz + l3 * l3
        if not R > 0:
            return -math.pi, math.pi, alpha, alpha
        reach, near = l12 * (1.0 - _MARGIN), ldiff * (1.0 + _MARGIN)
        cmin = (A - reach * reach) / (2.0 * l3 * R)
        cmax = (A - near * near) / (2.0 * l3 * R)
        if cmin >= 1.0:
            return alpha, alpha, alpha, alpha
        beta = math.pi if cmin <= -1.0 else math.acos(cmin)
        gap = 0.0 if cmax >= 1.0 else math.pi if cmax <= -1.0 else math.acos(cmax)
        return alpha - beta, alpha + beta, alpha - gap, alpha + gap

    def reach_one(self, P: np.ndarray, k: int, ratio: float, lower: float, stretch: float) -> tuple[float, float]:
        """(lo, hi): the ankle angles (radians) leg ``k`` of positions P (J, 3) reaches with
        these bone shares and stretch, ignoring the near window."""
        a, b, c, d = (P[i].tolist() for i in self.ix[:, k])
        bx, bz, _ = self._direction_one(k, c, d)
        _, _, l3, l12 = leg_lengths(math.dist(a, b), math.dist(b, c), math.dist(c, d), ratio, lower, stretch)
        return self._interval_one(a, d, bx, bz, l12, l3, 0.0)[:2]

    @classmethod
    def _clamp_one(cls, phi: float, a, d, bx: float, bz: float, l12: float, l3: float, ldiff: float) -> float:
        """The reachable ankle angle nearest to ``phi``, for one leg (as `solve_one` clamps)."""
        lo, hi, g0, g1 = cls._interval_one(a, d, bx, bz, l12, l3, ldiff)
        phi = min(max(phi, lo), hi)
        if g0 < phi < g1:
            phi = g0 if phi - g0 <= g1 - phi else g1
        return phi

    def solve_one(self, P: np.ndarray, values, legs=None) -> None:
        """Set each leg's ankle angle, upper-bone ratio, lower-leg share and stretch, in
        place, for positions P (J, 3); ``values`` gives each leg's (ankle angle, upper
        ratio, lower ratio, stretch), in `legs` order. Paw and root stay, the leg's bone
        length is kept (times its stretch). Out of reach, the ankle takes the nearest
        reachable angle; a leg too short to reach at all ends a hair short of straight
        towards it. ``legs``: optional (4,) bools, the legs to solve (the others are left
        as they are). On floats: an evaluation is one position set, and the fitter's
        derivative variants are a loop over them (`ParamModel.derivatives`)."""
        rows = P[self._rows1].tolist()
        idx, vals = [], []
        left = None  # the previous (left) leg's rows and solution, for its mirror image
        for k, leg in enumerate(self.legs):
            if legs is not None and not legs[k]:
                left = None
                continue
            leg_rows = rows[4 * k: 4 * k + 4]
            if self._mirrored[k] and left is not None and leg_rows == [[-q[0], q[1], q[2]] for q in left[0]]:
                # The right leg mirrors the left one: its solution is the mirror image.
                if left[1] is not None:
                    idx += (leg.upper, leg.ankle)
                    vals += [(-q[0], q[1], q[2]) for q in left[1]]
                left = None
                continue
            left = (leg_rows, None)
            phi, ratio, lower, stretch = values[k]
            a, b, c, d = leg_rows
            l1, l2, l3 = math.dist(a, b), math.dist(b, c), math.dist(c, d)
            bx, bz, phi_now = self._direction_one(k, c, d)
            if stretch == 1.0 and phi_now == phi and l1 / (l1 + l2) == ratio and l3 / (l1 + l2 + l3) == lower:
                continue
            l1, l2, l3, l12 = leg_lengths(l1, l2, l3, ratio, lower, stretch)
            tx, ty, tz = d[0] + l3 * math.cos(phi) * bx, d[1] + l3 * math.sin(phi), d[2] + l3 * math.cos(phi) * bz
            reach = math.dist(a, (tx, ty, tz))
            if reach > l12 * (1.0 - _MARGIN) or reach < abs(l1 - l2) * (1.0 + _MARGIN):
                phi = self._clamp_one(phi, a, d, bx, bz, l12, l3, abs(l1 - l2))
                tx, ty, tz = d[0] + l3 * math.cos(phi) * bx, d[1] + l3 * math.sin(phi), d[2] + l3 * math.cos(phi) * bz
                reach = math.dist(a, (tx, ty, tz))
                if reach > _REACH * l12:
                    f = _REACH * l12 / reach
                    tx, ty, tz = a[0] + f * (tx - a[0]), a[1] + f * (ty - a[1]), a[2] + f * (tz - a[2])
            ex, ey, ez = self._bend1[k]
            pole = (b[0] + l12 * ex, b[1] + l12 * ey, b[2] + l12 * ez)
            mid, end = _two_bone_one(a, (tx, ty, tz), l1, l2, pole)
            idx += (leg.upper, leg.ankle)
            vals += (mid, end)
            left = (leg_rows, (mid, end))
        if idx:
            P[idx] = vals
