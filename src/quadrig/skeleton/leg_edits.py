"""The parameter model's leg edits: ankle angle, bone shares and stretch (paper eqs. 8–11).

Each leg is root → upper → ankle → paw (shoulder → elbow → wrist → front paw, hip →
knee → hock → hind paw). The paw and the root stay; the ankle goes on the circle about
the paw at the wanted angle to the floor, and the upper joint is re-solved by two-bone
IK, bending the way the rest leg bends. `LegEdits.solve` works on batches of position
sets (k, J, 3), the fitter's derivative variants; `LegEdits.solve_one` on one, in floats.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .skeleton import Skeleton
from .two_bone import _two_bone_one, two_bone_batch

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
        """The parameters the leg edit reads, in `LegEdits.solve`'s order: ankle angle,
        upper-bone ratio, lower-leg ratio, stretch."""
        return self.angle, self.upper_ratio, self.lower_ratio, self.stretch


class LegShape(NamedTuple):
    """A batch of legs measured as the leg edit measures them; each field (k, 4) (k
    position sets, 4 legs), points (k, 4, 3)."""

    a: np.ndarray  # roots
    b: np.ndarray  # upper joints
    c: np.ndarray  # ankles
    d: np.ndarray  # paws
    l1: np.ndarray  # bone lengths root → upper, upper → ankle, ankle → paw
    l2: np.ndarray
    l3: np.ndarray
    bx: np.ndarray  # unit horizontal direction paw → ankle, oriented like the rest pose's
    bz: np.ndarray
    phi: np.ndarray  # ankle angle to the floor, radians (past π/2 once the ankle is over the paw)


def _norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norms along the last axis (np.linalg.norm's arithmetic, without its dispatch)."""
    return np.sqrt((x * x).sum(axis=-1))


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
        self.written = self.ix[1:3].T.ravel()  # each leg's upper and ankle joints, which `solve` writes
        #: For each of `solve`'s value rows, the parameter each leg reads.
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
        self.back = np.array(self._back1)  # (4, 2) x, z
        self.bend = np.array(self._bend1)  # (4, 3)

    def measure(self, X: np.ndarray) -> LegShape:
        """The legs of k position sets X (k, J, 3), as `solve` reads them."""
        R, U, A, D = self.ix
        a, b, c, d = X[:, R], X[:, U], X[:, A], X[:, D]
        l1 = _norm(a - b)
        l2 = _norm(b - c)
        l3 = _norm(c - d)
        v = c - d
        horiz = np.hypot(v[..., 0], v[..., 2])
        bx0, bz0 = self.back[:, 0], self.back[:, 1]
        flat = horiz <= 1e-12
        hs = np.where(flat, 1.0, horiz)
        bx, bz = np.where(flat, bx0, v[..., 0] / hs), np.where(flat, bz0, v[..., 2] / hs)
        flip = ~flat & (bx * bx0 + bz * bz0 < 0.0)
        bx, bz, horiz = np.where(flip, -bx, bx), np.where(flip, -bz, bz), np.where(flip, -horiz, horiz)
        phi = np.where(flat, np.copysign(math.pi / 2, v[..., 1]), np.arctan2(v[..., 1], horiz))
        return LegShape(a, b, c, d, l1, l2, l3, bx, bz, phi)

    @staticmethod
    def reach_interval(s: LegShape, l12, l3, ldiff):
        """Ankle angles (radians) at which each root reaches its ankle: the ankle sits on
        the circle of radius ``l3`` about the paw in the vertical plane of (bx, 0, bz),
        and the two upper bones reach from ``ldiff`` (their length difference) to ``l12``.

        Returns ``(lo, hi, gap_lo, gap_hi)``, each (k, 4): the reachable angles are
        [lo, hi] minus the open window (gap_lo, gap_hi), where the ankle would come too
        close to the root (empty when gap_lo == gap_hi).
        """
        w = s.a - s.d
        # |root − ankle(φ)|² = A − 2·l3·R·cos(φ − α), with the ankle on a circle about the paw.
        vb, vu = w[..., 0] * s.bx + w[..., 2] * s.bz, w[..., 1]
        Rr = np.hypot(vb, vu)
        alpha = np.arctan2(vu, vb)
        Aa = (w * w).sum(axis=-1) + l3 * l3
        some = Rr > 0
        den = np.where(some, 2.0 * l3 * Rr, 1.0)
        cmin = (Aa - (l12 * (1.0 - _MARGIN)) ** 2) / den
        cmax = (Aa - (ldiff * (1.0 + _MARGIN)) ** 2) / den
        none = cmin >= 1.0  # not even straight towards the root reaches
        beta = np.where(none, 0.0, np.arccos(np.clip(cmin, -1.0, 1.0)))
        gap = np.where(none, 0.0, np.arccos(np.clip(cmax, -1.0, 1.0)))
        lo = np.where(some, alpha - beta, -math.pi)
        hi = np.where(some, alpha + beta, math.pi)
        gap = np.where(some, gap, 0.0)
        return lo, hi, alpha - gap, alpha + gap

    def solve(self, X: np.ndarray, phi, ratio, lower, stretch) -> None:
        """Set each leg's ankle angle, upper-bone ratio, lower-leg share and stretch, in
        place, for k position sets X (k, J, 3); the values are (k, 4) arrays (one column
        per leg, in `legs` order). Paw and root stay, the leg's bone length is kept (times
        its stretch). Out of reach, the ankle takes the nearest reachable angle; a leg too
        short to reach at all ends a hair short of straight towards it."""
        s = self.measure(X)
        a, b, c, d, bx, bz = s.a, s.b, s.c, s.d, s.bx, s.bz
        skip = ((s.phi == phi) & (s.l1 / (s.l1 + s.l2) == ratio) & (s.l3 / (s.l1 + s.l2 + s.l3) == lower)
                & (stretch == 1.0))
        l1, l2, l3, l12 = leg_lengths(s.l1, s.l2, s.l3, ratio, lower, stretch)

        def ankle_at(phi):
            cp = np.cos(phi)
            return d + np.stack([l3 * cp * bx, l3 * np.sin(phi), l3 * cp * bz], axis=-1)

        t = ankle_at(phi)
        reach = _norm(a - t)
        ldiff = np.abs(l1 - l2)
        out = (reach > l12 * (1.0 - _MARGIN)) | (reach < ldiff * (1.0 + _MARGIN))
        if out.any():
            lo, hi, g0, g1 = self.reach_interval(s, l12, l3, ldiff)
            pc = np.clip(phi, lo, hi)
            inside = (g0 < pc) & (pc < g1)
            pc = np.where(inside, np.where(pc - g0 <= g1 - pc, g0, g1), pc)
            phi = np.where(out, pc, phi)
            t = ankle_at(phi)
            reach = _norm(a - t)
            far = out & (reach > _REACH * l12)
            if far.any():
                f = _REACH * l12 / np.where(far, reach, 1.0)
                f = np.where(far, f, 1.0)
                t = a + f[..., None] * (t - a)
        # The pole: the upper joint pushed along the leg's rest bend direction.
        r = two_bone_batch(a, t, l1, l2, b + l12[..., None] * self.bend)
        _, U, A, _ = self.ix
        X[:, U] = np.where(skip[..., None], b, r.mid)
        X[:, A] = np.where(skip[..., None], c, r.end)

    def _direction_one(self, k: int, c, d) -> tuple[float, float, float]:
        """`measure`'s ankle direction and angle for leg ``k``, ankle ``c`` and paw ``d``."""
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
        """`reach_interval` for one leg, on floats."""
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
        """`reach` for leg ``k`` of one position set P (J, 3), on floats."""
        a, b, c, d = (P[i].tolist() for i in self.ix[:, k])
        bx, bz, _ = self._direction_one(k, c, d)
        _, _, l3, l12 = leg_lengths(math.dist(a, b), math.dist(b, c), math.dist(c, d), ratio, lower, stretch)
        return self._interval_one(a, d, bx, bz, l12, l3, 0.0)[:2]

    @classmethod
    def _clamp_one(cls, phi: float, a, d, bx: float, bz: float, l12: float, l3: float, ldiff: float) -> float:
        """The reachable ankle angle nearest to ``phi``, for one leg (as `solve` clamps)."""
        lo, hi, g0, g1 = cls._interval_one(a, d, bx, bz, l12, l3, ldiff)
        phi = min(max(phi, lo), hi)
        if g0 < phi < g1:
            phi = g0 if phi - g0 <= g1 - phi else g1
        return phi

    def solve_one(self, P: np.ndarray, values) -> None:
        """`solve` for one position set P (J, 3) in place, on floats; ``values`` gives each
        leg's (ankle angle, upper ratio, lower ratio, stretch).

        Kept beside `solve` because the fitters amplify last-bit differences (math's and
        numpy's rounding) into different fits; branch layers-one-path makes it a batch of one.
        """
        rows = P[self._rows1].tolist()
        idx, vals = [], []
        left = None  # the previous (left) leg's rows and solution, for its mirror image
        for k, leg in enumerate(self.legs):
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
