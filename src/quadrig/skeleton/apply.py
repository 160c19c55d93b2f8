"""`apply_params`: control parameters → fitted skeleton, a pure function of the rest pose.

`ParamModel` precomputes, once per rest skeleton, everything that does not depend on
the parameter values; `apply_params` is the one-shot wrapper. Every call starts again
from the rest pose, so edits never accumulate (this is the fix for the paper's
Figure 4 foot drift).

Most edits are linear in the parameters: the joint displacement field is
``ΔP = M @ c`` with ``M`` precomputed and ``c`` the parameter deltas. The ankle edits
re-solve each leg with two-bone IK, and the two rotation edits (neck bend, tail
curl) go through forward kinematics of the subtrees they rotate.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .two_bone import two_bone_batch, two_bone_mid
from .params import ANGLE_PARAMS, LENGTH_PARAMS, PARAM_NAMES, ControlParams, param_bounds
from .skeleton import Skeleton

__all__ = ["ParamModel", "apply_params", "param_model", "rest_params", "REQUIRED_JOINTS"]

#: Position of each parameter in a parameter vector (`PARAM_NAMES` order).
_IX = {n: i for i, n in enumerate(PARAM_NAMES)}
_NP = len(PARAM_NAMES)
_ROTATION_IX = np.array([_IX[n] for n in ("neck_bend", "tail_curl", "tail_pitch", "neck_pitch")])

_LEGS = (  # (root, upper, ankle, paw, ankle-angle, upper-bone ratio, lower-leg ratio and stretch parameters)
    ("shoulder_l", "elbow_l", "wrist_l", "front_paw_l", "front_ankle_angle", "humerus_ratio", "metacarpus_ratio",
     "front_leg_stretch"),
    ("shoulder_r", "elbow_r", "wrist_r", "front_paw_r", "front_ankle_angle", "humerus_ratio", "metacarpus_ratio",
     "front_leg_stretch"),
    ("hip_l", "knee_l", "hock_l", "hind_paw_l", "ankle_angle", "femur_ratio", "metatarsus_ratio", "hind_leg_stretch"),
    ("hip_r", "knee_r", "hock_r", "hind_paw_r", "ankle_angle", "femur_ratio", "metatarsus_ratio", "hind_leg_stretch"),
)


class _Leg(NamedTuple):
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
        """The parameters the leg IK reads, in `_solve_legs_batch`'s order: ankle angle,
        upper-bone ratio, lower-leg ratio, stretch."""
        return self.angle, self.upper_ratio, self.lower_ratio, self.stretch


class _DerivativePlan(NamedTuple):
    """What `ParamModel.derivatives` does for a tuple of names (indices into it)."""

    lin: np.ndarray  # the names with a linear edit
    D: np.ndarray  # (len(lin), J, 3) their displacement fields, per unit of the parameter
    ik_lin: np.ndarray  # those of them whose edit moves a leg joint
    D_ik: np.ndarray  # their displacement fields
    ik_par: np.ndarray  # the names the leg IK reads
    ik_fields: list  # for each, its row of `_leg_values` (ankle angle, ratios, stretch)
    ik_legs: list  # for each, a (4,) mask of the legs it is read by
    ik_variants: np.ndarray  # ik_lin then ik_par: the IK batch's variants after the first
    ik_rows: np.ndarray  # the joints the leg IK writes
    moved: np.ndarray  # lin ∪ ik_variants: the fields that go through the rotation edits
    angle_ix: list  # the names that only turn rotation edits


#: A leg too short to reach its ankle's place stops at this fraction of its upper
#: bones' length (a bend of about 1e-6 rad, so the leg keeps a bend plane).
_REACH = 1.0 - 1e-12
_NECK_BEND_JOINTS = ("withers", "neck_base", "neck_upper")
#: Joints `apply_params` needs by name.
REQUIRED_JOINTS: tuple[str, ...] = (
    "pelvis", "withers", "neck_base", "neck_upper", "head", "nose", "tail_base", "tail_tip",
) + tuple(n for leg in _LEGS for n in leg[:4])

# Order of the linear parameter deltas c in ΔP = M @ c (see `_linear_positions`), and those
# that scale offsets about an anchor joint rather than shift joints.
_SCALED_ABOUT = ("neck_length", "head_length", "tail_length", "neck_base_offset")
_LINEAR = ("body_length", "withers_rise", "pelvis_height", "front_stance_width", "hind_stance_width",
           "neck_length", "head_length", "tail_length", "hip_drop", "hip_forward", "hind_splay",
           "shoulder_drop", "shoulder_forward", "front_splay", "tail_drop", "tail_back", "neck_base_offset",
           "front_reach", "hind_reach")


def _upper_ratio(P: np.ndarray, root: int, mid: int, end: int) -> float:
    """Upper bone's share root → mid of the two-bone length root → mid → end."""
    a, b, c = P[root].tolist(), P[mid].tolist(), P[end].tolist()
    d1 = math.dist(a, b)
    return d1 / (d1 + math.dist(b, c))


def _lower_ratio(P: np.ndarray, root: int, mid: int, ankle: int, paw: int) -> float:
    """Lower leg's share ankle → paw of the leg's bone length root → mid → ankle → paw."""
    a, b, c, d = (P[i].tolist() for i in (root, mid, ankle, paw))
    l3 = math.dist(c, d)
    return l3 / (math.dist(a, b) + math.dist(b, c) + l3)


def _leg_lengths(l1, l2, l3, ratio, lower, stretch):
    """A leg's bone lengths once its parameters are set, from its current ones l1, l2,
    l3 (root → upper → ankle → paw): the total times ``stretch``, the lower bone
    ``lower`` of it, the upper bone ``ratio`` of the rest. Returns (l1, l2, l3, l1 + l2);
    floats or arrays alike (`_solve_legs`, `_solve_legs_batch`, `ankle_reach`)."""
    total = stretch * (l1 + l2 + l3)
    l3 = lower * total
    l12 = total - l3
    return ratio * l12, (1.0 - ratio) * l12, l3, l12


def _vector(params: ControlParams) -> np.ndarray:
    """(len(PARAM_NAMES),) float64: ``params`` in `PARAM_NAMES` order."""
    return np.fromiter(vars(params).values(), dtype=np.float64, count=_NP)


def _chain_length(P: np.ndarray, chain: list[int]) -> float:
    return float(np.linalg.norm(np.diff(P[chain], axis=0), axis=1).sum())


class ParamModel:
    """Precomputed control-parameter model of one rest skeleton.

    Parameters
    ----------
    skeleton : Skeleton with every name in `REQUIRED_JOINTS`, standing on y = 0
        with +Z forward (the reference skeleton or one with its topology).
    """

    def __init__(self, skeleton: Skeleton) -> None:
        missing = [n for n in REQUIRED_JOINTS if not skeleton.has(n)]
        if missing:
            raise ValueError(f"skeleton: missing joint(s) {missing} that the control parameters need")
        self.skeleton = skeleton
        sk = skeleton
        J = sk.num_joints
        ix = sk.index
        P0 = sk.world_positions().copy()
        self._P0 = P0
        self._Rw0 = sk.world_rotation_matrices()
        self._par = np.array(sk.parents)
        self._has_par = self._par >= 0
        self._t0 = sk.translations
        self._q0 = sk.rotations

        # Joint groups, from topology.
        legs = []
        in_leg = np.zeros(J, dtype=bool)
        for root, upper, ankle, paw, pname, rname, lname, sname in _LEGS:
            sub = sk.descendants(ix(root))
            in_leg[sub] = True
            legs.append(_Leg(ix(root), ix(upper), ix(ankle), ix(paw), pname, sub, rname, lname, sname))
        self._legs = legs
        self._in_leg = in_leg  # the joints of the four legs
        # Each leg's rest horizontal direction paw → ankle: ankle angles are measured from it.
        self._ankle_back = []
        for leg in legs:
            v = P0[leg.ankle] - P0[leg.paw]
            n = math.hypot(v[0], v[2])
            self._ankle_back.append((float(v[0] / n), float(v[2] / n)) if n > 1e-12 else (0.0, -1.0))
        # Each leg's rest bend direction: from the root → ankle line to the mid joint (unit,
        # world). It steadies the two-bone pole, so a nearly straight leg keeps bending the
        # way its rest pose does instead of flipping sideways.
        self._bend_rest = []
        for leg in legs:
            u = P0[leg.ankle] - P0[leg.root]
            u /= np.linalg.norm(u)
            w = P0[leg.upper] - P0[leg.root]
            w = w - (w @ u) * u
            self._bend_rest.append(tuple(float(x) for x in w / np.linalg.norm(w)))
        # Whether leg k is the mirror image (x → −x) of leg k − 1 in its rest data (the
        # right legs of a symmetric skeleton): `_solve_legs` then mirrors the solution.
        self._mirrored = [k % 2 == 1 and legs[k].params == legs[k - 1].params
                          and self._ankle_back[k] == (-self._ankle_back[k - 1][0], self._ankle_back[k - 1][1])
                          and self._bend_rest[k] == (-self._bend_rest[k - 1][0],) + self._bend_rest[k - 1][1:]
                          for k in range(len(legs))]
        # The same per-leg data as arrays, for `_solve_legs_batch`.
        self._leg_ix = np.array([leg[:4] for leg in legs]).T  # (4 joints, 4 legs): root, upper, ankle, paw
        self._leg_rows = self._leg_ix.T.ravel().tolist()  # leg by leg, for `_solve_legs`
        self._ankle_back_arr = np.array(self._ankle_back)
        self._bend_rest_arr = np.array(self._bend_rest)
        spine = sk.chain("pelvis", "withers")[1:-1]
        front = np.zeros(J, dtype=bool)
        front[sk.descendants(ix("withers"))] = True
        for leg in legs[:2]:
            front[leg.sub] = True

        p_, w_ = ix("pelvis"), ix("withers")
        z_p, z_w = P0[p_, 2], P0[w_, 2]

        # Interpolation weight along the spine for everything hanging off a spine joint.
        f_spine = np.zeros(J)
        for s in spine:
            sub = sk.descendants(s)
            f_spine[sub[~front[sub] & ~in_leg[sub]]] = (P0[s, 2] - z_p) / (z_w - z_p)
        # Height fraction t of each leg joint relative to its leg root (eqs. 1–3).
        t_leg = np.zeros(J)
        for root, _, _, _, _, sub, *_ in legs:
            t_leg[sub] = P0[sub, 1] / P0[root, 1]
            t_leg[root] = 1.0

        M = np.zeros((J, 3, len(_LINEAR)))
        # body_length: front body moves forward, spine stretched.
        M[:, 2, 0] = np.where(front, 1.0, f_spine)
        # withers_rise: front body up; front legs interpolated; spine interpolated.
        up_front = np.where(front & ~in_leg, 1.0, f_spine)
        for leg in legs[:2]:
            up_front[leg.sub] = t_leg[leg.sub]
        M[:, 1, 1] = up_front
        # pelvis_height: whole upper body up, legs interpolated, roots (ground) stay.
        upper = np.ones(J)
        upper[~self._has_par] = 0.0
        upper[in_leg] = t_leg[in_leg]
        M[:, 1, 2] = upper
        # stance widths: whole leg chains sideways, half each side.
        for k, pair in ((3, legs[:2]), (4, legs[2:])):
            for leg, sign in zip(pair, (0.5, -0.5)):
                M[leg.sub, 0, k] = sign
        # neck, head, tail lengths: offsets scaled about the chain start, as (k - 1) · offset.
        neck = sk.chain("neck_base", "head")
        head_sub = sk.descendants(ix("head"))
        nb = neck[0]
        for j in neck[1:]:
            M[j, :, 5] = P0[j] - P0[nb]
        M[head_sub, :, 5] = P0[ix("head")] - P0[nb]
        M[head_sub, :, 6] = P0[head_sub] - P0[ix("head")]
        tail_sub = sk.descendants(ix("tail_base"))
        M[tail_sub, :, 7] = P0[tail_sub] - P0[ix("tail_base")]
        # Leg roots: drop (down, interpolated), forward (whole chain), splay (interpolated).
        for k_drop, k_fwd, k_width, pair in ((8, 9, 10, legs[2:]), (11, 12, 13, legs[:2])):
            for leg, sign in zip(pair, (0.5, -0.5)):
                sub = leg.sub
                M[sub, 1, k_drop] = -t_leg[sub]
                M[sub, 2, k_fwd] = 1.0
                M[sub, 0, k_width] = sign * t_leg[sub]
        # Tail base placement: the whole tail moves down / back.
        M[tail_sub, 1, 14] = -1.0
        M[tail_sub, 2, 15] = -1.0
        # withers → neck_base distance: the neck and head move along that offset.
        nb_sub = sk.descendants(nb)
        M[nb_sub, :, 16] = P0[nb] - P0[w_]
        # Leg slant: the paws move forward, leg joints interpolated, the roots stay.
        for k, pair in ((17, legs[:2]), (18, legs[2:])):
            for leg in pair:
                M[leg.sub, 2, k] = 1.0 - t_leg[leg.sub]
        self._M = M.reshape(J * 3, len(_LINEAR))

        # Rest measurements at scale 1.
        self._neck_chain = neck
        self._tail_chain = sk.chain("tail_base", "tail_tip")
        r = {
            "scale": 1.0,
            "pelvis_height": float(P0[p_, 1]),
            "neck_bend": 0.0,
            "ankle_angle": self._rest_ankle_angle(P0, 2),  # hip_l's leg
            "body_length": float(z_w - z_p),
            "withers_rise": float(P0[w_, 1] - P0[p_, 1]),
            "front_stance_width": float(P0[ix("front_paw_l"), 0] - P0[ix("front_paw_r"), 0]),
            "hind_stance_width": float(P0[ix("hind_paw_l"), 0] - P0[ix("hind_paw_r"), 0]),
            "neck_length": _chain_length(P0, neck),
            "head_length": float(np.linalg.norm(P0[ix("nose")] - P0[ix("head")])),
            "tail_length": _chain_length(P0, self._tail_chain),
            "tail_curl": 0.0,
            "front_ankle_angle": self._rest_ankle_angle(P0, 0),  # shoulder_l's leg
            "hip_drop": float(P0[p_, 1] - P0[ix("hip_l"), 1]),
            "hip_forward": float(P0[ix("hip_l"), 2] - z_p),
            "hind_splay": float((P0[ix("hip_l"), 0] - P0[ix("hip_r"), 0])
                                - (P0[ix("hind_paw_l"), 0] - P0[ix("hind_paw_r"), 0])),
            "shoulder_drop": float(P0[w_, 1] - P0[ix("shoulder_l"), 1]),
            "shoulder_forward": float(P0[ix("shoulder_l"), 2] - z_w),
            "front_splay": float((P0[ix("shoulder_l"), 0] - P0[ix("shoulder_r"), 0])
                                 - (P0[ix("front_paw_l"), 0] - P0[ix("front_paw_r"), 0])),
            "femur_ratio": _upper_ratio(P0, ix("hip_l"), ix("knee_l"), ix("hock_l")),
            "humerus_ratio": _upper_ratio(P0, ix("shoulder_l"), ix("elbow_l"), ix("wrist_l")),
            "tail_drop": float(P0[p_, 1] - P0[ix("tail_base"), 1]),
            "tail_back": float(z_p - P0[ix("tail_base"), 2]),
            "tail_pitch": 0.0,
            "neck_pitch": 0.0,
            "front_leg_stretch": 1.0,
            "hind_leg_stretch": 1.0,
            "neck_base_offset": float(np.linalg.norm(P0[nb] - P0[w_])),
            "front_reach": float(P0[ix("front_paw_l"), 2] - P0[ix("shoulder_l"), 2]),
            "hind_reach": float(P0[ix("hind_paw_l"), 2] - P0[ix("hip_l"), 2]),
            "metacarpus_ratio": _lower_ratio(P0, *(ix(n) for n in ("shoulder_l", "elbow_l", "wrist_l", "front_paw_l"))),
            "metatarsus_ratio": _lower_ratio(P0, *(ix(n) for n in ("hip_l", "knee_l", "hock_l", "hind_paw_l"))),
        }
        for name in ("pelvis_height", "body_length", "neck_length", "head_length", "tail_length", "neck_base_offset"):
            if not r[name] > 0:
                raise ValueError(f"skeleton: rest {name} is {r[name]}, expected > 0 (is it standing on y = 0, facing +Z?)")
        self._rest1 = ControlParams(**r)
        self._lin_idx = np.array([PARAM_NAMES.index(n) for n in _LINEAR])
        self._lin_rest = np.array([r[n] for n in _LINEAR])
        self._lin_about = np.array([n in _SCALED_ABOUT for n in _LINEAR])
        self._lin_div = np.where(self._lin_about, self._lin_rest, 1.0)  # the others' rest may be 0
        self._lin_pos = {n: k for k, n in enumerate(_LINEAR)}
        self._leg_value_ix = [[_IX[n] for n in names] for names in zip(*(leg.params for leg in legs))]
        self._ik_params = frozenset(n for leg in legs for n in leg.params)
        b1 = param_bounds(self._rest1, 1.0)
        self._lo1 = np.array([b1[n][0] for n in PARAM_NAMES])
        self._hi1 = np.array([b1[n][1] for n in PARAM_NAMES])
        self._is_length = np.array([n in LENGTH_PARAMS for n in PARAM_NAMES])
        self._last_bounds = (None, None, None)

        # Rotation edits.
        self._bend_idx = np.array([ix(n) for n in _NECK_BEND_JOINTS])
        self._curl_idx = np.array(self._tail_chain[:-1])
        # Static structure of the rotation edits: each edit joint's nearest edited strict
        # ancestor, and for every joint the edit whose composite moves it.
        edit_idx = np.concatenate([self._bend_idx, self._curl_idx]).astype(np.int64)
        self._edit_idx = edit_idx
        n = len(edit_idx)
        self._edit_angles_template = np.zeros(n)
        where = {int(j): k for k, j in enumerate(edit_idx)}

        def nearest_edit(j: int) -> int:
            while j >= 0:
                if j in where:
                    return where[j]
                j = sk.parents[j]
            return n

        edit_parent = [nearest_edit(sk.parents[int(j)]) for j in edit_idx]
        level = [0] * n
        for k in range(n):  # parents come first, so their level is known
            level[k] = 0 if edit_parent[k] == n else level[edit_parent[k]] + 1
        self._edit_levels = [(np.array([k for k in range(n) if level[k] == L]),
                              np.array([edit_parent[k] for k in range(n) if level[k] == L]))
                             for L in range(max(level, default=-1) + 1)]
        pos_group = np.array([nearest_edit(sk.parents[i]) if sk.parents[i] >= 0 else n for i in range(J)])
        rot_group = np.array([nearest_edit(i) for i in range(J)])
        self._pos_joints = np.flatnonzero(pos_group < n)
        self._pos_group = pos_group[self._pos_joints]
        self._rot_joints = np.flatnonzero(rot_group < n)
        self._rot_group = rot_group[self._rot_joints]
        # Rodrigues terms of each edit joint's rest local x axis, in world.
        self._I3 = np.eye(3)
        k = self._Rw0[edit_idx][:, :, 0]
        Kx = np.zeros((n, 3, 3))
        Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        self._Kx = Kx - Kx.transpose(0, 2, 1)
        self._KKx = np.einsum("ka,kb->kab", k, k)
        # Planar fast path when every edit axis is the same world axis u: basis e1, e2 of
        # the plane ⊥ u with e2 = u × e1, chain membership C[k, j] (edit j on k's chain,
        # k itself included; row n all zero) and each edit's parent slot.
        self._planar = None
        if n and np.allclose(k, k[0], atol=1e-12):
            u = k[0] / np.linalg.norm(k[0])
            e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            C = np.zeros((n + 1, n))
            for j in range(n):
                q = j
                while q != n:
                    C[j, q] = 1.0
                    q = edit_parent[q]
            self._planar = (e1, e2, C, np.array(edit_parent))
            self._planar_e = e1 + 1j * e2

    # -- parameters ---------------------------------------------------------------------
    def rest_params(self, scale: float = 1.0) -> ControlParams:
        """Parameters that reproduce the rest skeleton scaled by ``scale``."""
        if scale == 1.0:
            return self._rest1
        r = self._rest1
        return r.replace(**{n: getattr(r, n) * scale for n in LENGTH_PARAMS}, scale=float(scale))

    def bounds(self, scale: float) -> dict[str, tuple[float, float]]:
        """Valid range of each parameter at ``scale`` (see `param_bounds`): lengths scale
        with ``scale``, angles and ratios do not."""
        lo, hi = self._bounds_arrays(scale)
        return {n: (float(a), float(b)) for n, a, b in zip(PARAM_NAMES, lo, hi)}

    def _bounds_arrays(self, scale: float) -> tuple[np.ndarray, np.ndarray]:
        last = self._last_bounds
        if last[0] == scale:  # a slider drag or a fit at fixed scale asks again and again
            return last[1], last[2]
        k = np.where(self._is_length, scale, 1.0)
        lo, hi = self._lo1 * k, self._hi1 * k
        self._last_bounds = (scale, lo, hi)
        return lo, hi

    def validate(self, params: ControlParams) -> None:
        """Raise ``ValueError`` naming the first parameter outside its range."""
        if not isinstance(params, ControlParams):
            raise TypeError(f"params: expected ControlParams, got {type(params).__name__}")
        s = params.scale
        lo, hi = self._lo1[0], self._hi1[0]
        if not lo <= s <= hi:
            raise ValueError(f"scale={s!r} is out of range [{lo:g}, {hi:g}]")
        v = np.fromiter(vars(params).values(), dtype=np.float64, count=len(PARAM_NAMES))
        lo, hi = self._bounds_arrays(s)
        bad = np.flatnonzero((v < lo) | (v > hi))
        if len(bad):
            i = int(bad[0])
            name = PARAM_NAMES[i]
            unit = "rad" if name in ANGLE_PARAMS else "units" if name in LENGTH_PARAMS else "(fraction)"
            raise ValueError(f"{name}={getattr(params, name)!r} is out of range [{lo[i]:.6g}, {hi[i]:.6g}] {unit} (at scale {s:g})")

    def ankle_reach(self, params: ControlParams, leg: str) -> tuple[float, float]:
        """Range (lo, hi) of ankle angles (radians) the leg rooted at ``leg`` (e.g. ``"hip_l"``) can
        reach with these params. When the two upper bones differ a lot in length, a window
        of angles where the ankle would come too close to the root is also out of reach."""
        self.validate(params)
        P = self._linear_positions(_vector(params))
        for k, leg_k in enumerate(self._legs):
            if self.skeleton.names[leg_k.root] == leg:
                a, b, c, d = (P[i].tolist() for i in leg_k[:4])
                bx, bz, _ = self._ankle_direction(k, c, d)
                _, _, l3, l12 = _leg_lengths(math.dist(a, b), math.dist(b, c), math.dist(c, d),
                                             *(getattr(params, n) for n in leg_k.params[1:]))
                return self._reach_interval(a, d, bx, bz, l12, l3)[:2]
        raise ValueError(f"leg: expected one of {[self.skeleton.names[l.root] for l in self._legs]}, got {leg!r}")

    # -- evaluation ---------------------------------------------------------------------
    def _linear_positions(self, v: np.ndarray) -> np.ndarray:
        # Offsets move by (value − scaled rest value); lengths scaled about an anchor move
        # their offsets by (k − 1)·s with k = value / (s · rest), that is value / rest − s.
        s = float(v[0])
        v = v[self._lin_idx]
        c = np.where(self._lin_about, v / self._lin_div - s, v - s * self._lin_rest)
        P0 = self._P0 if s == 1.0 else self._P0 * s
        if not c.any():
            return P0.copy()
        return P0 + (self._M @ c).reshape(-1, 3)

    def _rest_ankle_angle(self, P: np.ndarray, k: int) -> float:
        """Ankle angle of leg ``k`` in positions ``P``, measured as `_solve_legs` does."""
        leg = self._legs[k]
        return self._ankle_direction(k, P[leg.ankle].tolist(), P[leg.paw].tolist())[2]

    def _ankle_direction(self, k: int, c, d) -> tuple[float, float, float]:
        """Horizontal unit direction (x, z) from paw ``d`` towards ankle ``c`` of leg ``k``,
        oriented like the rest pose's, and the ankle angle measured from it (past π/2
        once the ankle is over or ahead of the paw)."""
        vx, vy, vz = c[0] - d[0], c[1] - d[1], c[2] - d[2]
        horiz = math.hypot(vx, vz)
        bx0, bz0 = self._ankle_back[k]
        if horiz <= 1e-12:
            return bx0, bz0, math.copysign(math.pi / 2, vy)
        bx, bz = vx / horiz, vz / horiz
        if bx * bx0 + bz * bz0 < 0.0:
            bx, bz, horiz = -bx, -bz, -horiz
        return bx, bz, math.atan2(vy, horiz)

    @staticmethod
    def _reach_interval(a, d, bx: float, bz: float, l12: float, l3: float, ldiff: float = 0.0):
        """Ankle angles (radians) at which root ``a`` reaches the ankle: the ankle sits on
        the circle of radius ``l3`` about paw ``d`` in the vertical plane of (bx, 0, bz),
        and the two upper bones reach from ``ldiff`` (their length difference) to ``l12``.

        Returns ``(lo, hi, gap_lo, gap_hi)``: the reachable angles are [lo, hi] minus the
        open window (gap_lo, gap_hi), where the ankle would come too close to the root
        (an empty window when gap_lo == gap_hi).
        """
        vx, vy, vz = a[0] - d[0], a[1] - d[1], a[2] - d[2]
        # |root - ankle(φ)|² = A - 2·l3·R·cos(φ - α), with the ankle on a circle about the paw.
        vb, vu = vx * bx + vz * bz, vy
        R = math.hypot(vb, vu)
        alpha = math.atan2(vu, vb)
        A = vx * vx + vy * vy + vz * vz + l3 * l3
        if not R > 0:
            return (-math.pi, math.pi, alpha, alpha)
        reach, near = l12 * (1.0 - 1e-12), ldiff * (1.0 + 1e-12)
        cmin = (A - reach * reach) / (2.0 * l3 * R)
        cmax = (A - near * near) / (2.0 * l3 * R)
        if cmin >= 1.0:
            return (alpha, alpha, alpha, alpha)
        beta = math.pi if cmin <= -1.0 else math.acos(cmin)
        gap = 0.0 if cmax >= 1.0 else math.pi if cmax <= -1.0 else math.acos(cmax)
        return (alpha - beta, alpha + beta, alpha - gap, alpha + gap)

    @classmethod
    def _clamp_ankle(cls, phi: float, a, d, bx, bz, l12, l3, ldiff) -> float:
        """The reachable ankle angle nearest to ``phi`` (see `_reach_interval`)."""
        lo, hi, g0, g1 = cls._reach_interval(a, d, bx, bz, l12, l3, ldiff)
        phi = min(max(phi, lo), hi)
        if g0 < phi < g1:
            phi = g0 if phi - g0 <= g1 - phi else g1
        return phi

    def _solve_legs(self, P: np.ndarray, v: np.ndarray) -> None:
        """Set each leg's ankle angle, upper-bone ratio, lower-leg share and stretch in
        place (eqs. 8–11): paw and root fixed, the leg's bone length kept (times its
        stretch). The two-bone pole is the mid joint pushed along the leg's rest bend
        direction, so a nearly straight leg bends the way its rest pose does."""
        rows = P[self._leg_rows].tolist()
        idx, vals = [], []
        left = None  # the previous (left) leg's rows and solution, for its mirror image
        values = v.tolist()
        for k, (_, upper, ankle, _, pname, _, rname, lname, sname) in enumerate(self._legs):
            leg_rows = rows[4 * k: 4 * k + 4]
            if self._mirrored[k] and left is not None and leg_rows == [[-q[0], q[1], q[2]] for q in left[0]]:
                # The right leg mirrors the left one (same parameters, mirrored joints and
                # rest data): its solution is the mirror image, to the last bit.
                if left[1] is not None:
                    idx += (upper, ankle)
                    vals += [(-q[0], q[1], q[2]) for q in left[1]]
                left = None
                continue
            left = (leg_rows, None)
            phi, ratio, lower, stretch = (values[_IX[n]] for n in (pname, rname, lname, sname))
            a, b, c, d = leg_rows
            l1, l2, l3 = math.dist(a, b), math.dist(b, c), math.dist(c, d)
            bx, bz, phi_now = self._ankle_direction(k, c, d)
            if stretch == 1.0 and phi_now == phi and l1 / (l1 + l2) == ratio and l3 / (l1 + l2 + l3) == lower:
                continue
            # Split the leg's total length: lower leg, then the upper bone's share of the rest.
            l1, l2, l3, l12 = _leg_lengths(l1, l2, l3, ratio, lower, stretch)
            tx, ty, tz = d[0] + l3 * math.cos(phi) * bx, d[1] + l3 * math.sin(phi), d[2] + l3 * math.cos(phi) * bz
            reach = math.dist(a, (tx, ty, tz))
            if reach > l12 * (1.0 - 1e-12) or reach < abs(l1 - l2) * (1.0 + 1e-12):
                # Out of reach: the leg straightens (or folds) at the nearest reachable angle.
                phi = self._clamp_ankle(phi, a, d, bx, bz, l12, l3, abs(l1 - l2))
                tx, ty, tz = d[0] + l3 * math.cos(phi) * bx, d[1] + l3 * math.sin(phi), d[2] + l3 * math.cos(phi) * bz
                reach = math.dist(a, (tx, ty, tz))
                if reach > _REACH * l12:
                    # Too short to reach at all (a stretch below 1): the upper bones end a
                    # hair short of straight towards it, so the leg keeps a bend plane.
                    f = _REACH * l12 / reach
                    tx, ty, tz = a[0] + f * (tx - a[0]), a[1] + f * (ty - a[1]), a[2] + f * (tz - a[2])
            ex, ey, ez = self._bend_rest[k]
            pole = (b[0] + l12 * ex, b[1] + l12 * ey, b[2] + l12 * ez)
            mid, end, _ = two_bone_mid(a, (tx, ty, tz), l1, l2, pole)
            idx += (upper, ankle)
            vals += (mid, end)
            left = (leg_rows, (mid, end))
        if idx:
            P[idx] = vals

    def _rotation_angles(self, v: np.ndarray) -> np.ndarray | None:
        """Angle (radians) about the local x axis of each rotation-edit joint, or None if all 0."""
        neck_bend, tail_curl, tail_pitch, neck_pitch = v[_ROTATION_IX].tolist()
        if neck_bend == 0.0 and tail_curl == 0.0 and tail_pitch == 0.0 and neck_pitch == 0.0:
            return None
        ang = self._edit_angles_template.copy()
        nb = len(self._bend_idx)
        ang[:nb] = neck_bend
        # A positive turn about +X bends a forward-pointing neck down: the pitch lifts
        # the whole neck at the withers (the first bend joint) by turning it the other way.
        ang[0] -= neck_pitch
        # A positive rotation about +X lifts a tail that points backwards (-Z); the
        # pitch turns the whole tail at its base, the curl is spread along it.
        if len(self._curl_idx):
            ang[nb:] = tail_curl / len(self._curl_idx)
            ang[nb] += tail_pitch
        return ang

    def _locals(self, P: np.ndarray, s: float) -> np.ndarray:
        """Local translations whose FK (with rest rotations) reproduces world positions P."""
        d = P - (self._P0 if s == 1.0 else self._P0 * s)
        t = self._t0 * s if s != 1.0 else self._t0.copy()
        par, m = self._par, self._has_par
        rel = d[m] - d[par[m]]
        t[m] += np.einsum("jki,jk->ji", self._Rw0[par[m]], rel)
        t[~m] = P[~m]
        return t

    def _rotate_subtrees(self, P: np.ndarray, angles: np.ndarray, Rw: np.ndarray | None) -> None:
        """Apply the rotation edits to world positions (and world rotations) in place.

        Each edit joint k rotates its subtree about itself, about its rest-frame local x
        axis: G_k(x) = W_k (x - P_k) + P_k. A joint's new position is the composition of
        the edits of its edited strict ancestors, outermost first, applied to its
        unrotated position; this equals forward kinematics with the edits composed
        into the local rotations (paper eqs. 4–7), at a fraction of the cost.
        """
        if Rw is None and self._planar is not None:
            return self._rotate_subtrees_planar(P, angles)
        c, s = np.cos(angles), np.sin(angles)
        W = c[:, None, None] * self._I3 + s[:, None, None] * self._Kx + (1.0 - c)[:, None, None] * self._KKx
        piv = P[self._edit_idx]
        off = piv - np.einsum("kab,kb->ka", W, piv)
        n = len(angles)
        A = np.empty((n + 1, 3, 3))
        t = np.empty((n + 1, 3))
        A[n], t[n] = self._I3, 0.0  # slot n: no edited ancestor
        # Compose level by level (all edits with the same number of edited ancestors at once).
        for k, q in self._edit_levels:
            Aq = A[q]
            A[k] = Aq @ W[k]
            t[k] = np.einsum("kab,kb->ka", Aq, off[k]) + t[q]
        g = self._pos_group
        P[self._pos_joints] = np.einsum("jab,jb->ja", A[g], P[self._pos_joints]) + t[g]
        if Rw is not None:
            Rw[self._rot_joints] = A[self._rot_group] @ Rw[self._rot_joints]

    def _rotate_subtrees_planar(self, P: np.ndarray, angles: np.ndarray) -> None:
        """`_rotate_subtrees` for positions when every edit turns about one world axis u
        (the reference dog: all about +X). Turns about one axis add up, so the edits of a
        chain compose in closed form: with ψ_k the summed angle down to edit k,

            x ↦ R(ψ_k) x + Σ_j (R(ψ_parent(j)) − R(ψ_j)) p_j      (j along k's chain),

        all in the plane ⊥ u, in a handful of array operations.
        """
        e1, e2, C, parent = self._planar
        # In the plane, as complex numbers q = q·e1 + i q·e2: a turn by ψ is e^{iψ} q.
        z = np.exp(1j * (C @ angles))  # slot n (C's zero row): no edited ancestor
        e = self._planar_e
        t = C @ ((z[parent] - z[:-1]) * (P[self._edit_idx] @ e))
        g, J = self._pos_group, self._pos_joints
        Q = P[J]
        q = Q @ e
        dq = (z[g] - 1.0) * q + t[g]
        P[J] = Q + dq.real[:, None] * e1 + dq.imag[:, None] * e2  # np.outer's arithmetic, without its overhead

    def _evaluate(self, v: np.ndarray, with_rotations: bool):
        """Joint positions (and local translations, edit angles, world rotations when
        ``with_rotations``) for the parameter vector ``v`` (unchecked)."""
        P = self._linear_positions(v)
        self._solve_legs(P, v)
        angles = self._rotation_angles(v)
        t = self._locals(P, float(v[0])) if with_rotations else None
        Rw = None
        if angles is not None:
            Rw = self._Rw0.copy() if with_rotations else None
            self._rotate_subtrees(P, angles, Rw)
        return P, t, angles, Rw

    def apply(self, params: ControlParams) -> Skeleton:
        """The fitted skeleton for ``params`` (validated), same topology as the rest."""
        self.validate(params)
        P, t, angles, Rw = self._evaluate(_vector(params), with_rotations=True)
        q = self._q0
        if angles is not None:
            q = q.copy()
            idx = self._edit_idx
            half = angles * 0.5
            sx, cw = np.sin(half), np.cos(half)
            x, y, z, w = q[idx].T
            # q_rest ⊗ (sin a/2, 0, 0, cos a/2): a rotation about the joint's local x axis.
            q[idx] = np.stack([w * sx + x * cw, y * cw + z * sx, z * cw - y * sx, w * cw - x * sx], axis=1)
        out = self.skeleton.with_locals(translations=t, rotations=q)
        # Seed the FK cache with the world transforms computed here (the same values
        # up to rounding, and exact for joints no edit touched, such as planted paws).
        P.flags.writeable = False
        if Rw is None:
            Rw = self._Rw0
        else:
            Rw.flags.writeable = False
        out.__dict__["_fk"] = (Rw, P)
        return out

    def world_positions(self, params: ControlParams) -> np.ndarray:
        """World joint positions (J, 3) for ``params`` (validated); the same as
        ``apply(params).world_positions()``."""
        self.validate(params)
        return self._evaluate(_vector(params), with_rotations=False)[0]

    def positions_from_vector(self, v) -> np.ndarray:
        """World joint positions (J, 3) for the parameter vector ``v``.

        The vector entry point, for optimisers that work in the parameters' box: ``v`` is
        a (len(PARAM_NAMES),) float64 array in `PARAM_NAMES` order, every value finite and
        in range, which the caller guarantees (nothing is checked here).
        """
        return self._evaluate(np.asarray(v, dtype=np.float64), with_rotations=False)[0]

    def derivatives(self, params, names, steps) -> tuple[np.ndarray, np.ndarray]:
        """World joint positions of ``params`` and their derivatives with respect to the
        parameters ``names``, for a fitter's Jacobian (no range check: the caller keeps
        ``params`` and ``params + steps`` in range).

        Each stage is differentiated on its own, all variants at once: the linear edits
        exactly (their displacement field), the rotation edits exactly too (they are
        linear in the positions they turn, so a displacement field goes through them),
        and only the leg IK (for the parameters that move or shape a leg, one batched
        solve, `_solve_legs_batch`) and the rotation angles by forward differences of
        their own stage.

        Parameters
        ----------
        params : ControlParams, or a parameter vector as `positions_from_vector` takes.
        names : sequence of k parameter names (not ``"scale"``: it changes every length).
        steps : (k,) forward-difference steps, in each parameter's units (radians,
            output units, fractions); negative steps difference backwards.

        Returns
        -------
        P : (J, 3) float64, world positions (output units, skeleton frame).
        dP : (k, J, 3) float64, ∂P/∂parameter for each name (per radian, per output
            unit, per unit fraction).
        """
        if "scale" in names:
            raise ValueError("names: 'scale' changes every length; difference whole evaluations for it")
        v = _vector(params) if isinstance(params, ControlParams) else np.asarray(params, dtype=np.float64)
        plan = self._derivative_plan(tuple(names))
        lin, ik_lin, ik_par, rows, ik_rows = plan.lin, plan.ik_lin, plan.ik_par, plan.ik_variants, plan.ik_rows
        P_lin = self._linear_positions(v)
        P_ik = P_lin.copy()
        self._solve_legs(P_ik, v)
        angles = self._rotation_angles(v)
        P = P_ik.copy()
        if angles is not None:
            self._rotate_subtrees(P, angles, None)
        J = len(P)
        dP = np.zeros((len(names), J, 3))
        steps = np.asarray(steps, dtype=np.float64)
        if len(lin):
            dP[lin] = plan.D
        # The leg IK, as one batch: variant 0 is params itself (so rounding cancels),
        # then the linear edits that move a leg, then the parameters the IK reads.
        if len(rows):
            n_lin = len(ik_lin)
            X = np.broadcast_to(P_lin, (1 + n_lin + len(ik_par), J, 3)).copy()
            X[1:1 + n_lin] += steps[ik_lin, None, None] * plan.D_ik
            vals = self._leg_values(v, len(X))
            for r, (i, field, legs) in enumerate(zip(ik_par, plan.ik_fields, plan.ik_legs), start=1 + n_lin):
                vals[field][r, legs] += steps[i]
            self._solve_legs_batch(X, *vals)
            dP[rows[:, None], ik_rows[None, :]] = (X[1:, ik_rows] - X[0, ik_rows]) / steps[rows, None, None]
        # Then through the rotation edits, which are linear in what they turn.
        moved = plan.moved
        if angles is not None and len(moved):
            dP[moved] = self._rotate_fields(dP[moved], angles)
        for i in plan.angle_ix:  # the rotation edits' angles
            X = P_ik.copy()
            w = v.copy()
            w[_IX[names[i]]] += float(steps[i])
            a = self._rotation_angles(w)
            if a is not None:
                self._rotate_subtrees(X, a, None)
            dP[i] = (X - P) / steps[i]
        return P, dP

    def _derivative_plan(self, names: tuple) -> "_DerivativePlan":
        """What `derivatives` does for each of ``names``, worked out once per tuple of
        names (see `_DerivativePlan`)."""
        cache = self.__dict__.setdefault("_derivative_plans", {})
        plan = cache.get(names)
        if plan is None:
            no_legs, ik_rows = self._stage_classes()
            lin = np.array([i for i, n in enumerate(names) if n in self._lin_pos], dtype=int)
            cols = [self._lin_pos[names[i]] for i in lin]
            D = (self._M[:, cols] / self._lin_div[cols]).T.reshape(len(lin), self.skeleton.num_joints, 3)
            ik_lin = np.array([i for i in lin if names[i] not in no_legs], dtype=int)
            ik_par = [i for i, n in enumerate(names) if n in self._ik_params]
            fields, legs = [], []
            for i in ik_par:
                for f in range(4):
                    mask = np.array([leg.params[f] == names[i] for leg in self._legs])
                    if mask.any():
                        fields.append(f)
                        legs.append(mask)
                        break
            angle_ix = [i for i, n in enumerate(names) if n not in self._lin_pos and n not in self._ik_params]
            ik_par = np.array(ik_par, dtype=int)
            variants = np.concatenate([ik_lin, ik_par]).astype(int)
            plan = _DerivativePlan(lin, D, ik_lin, D[np.searchsorted(lin, ik_lin)], ik_par, fields, legs, variants,
                                   ik_rows, np.union1d(lin, variants).astype(int), angle_ix)
            cache[names] = plan
        return plan

    def _leg_values(self, v: np.ndarray, k: int) -> list:
        """The (k, 4) values, per leg, of the parameters the leg IK reads, in the order
        of `_solve_legs_batch`: ankle angle, upper-bone ratio, lower ratio, stretch."""
        return [np.tile(v[row], (k, 1)) for row in self._leg_value_ix]

    def _rotate_fields(self, D: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """The rotation edits applied to k displacement fields D (k, J, 3) at once: they
        are linear in the positions they turn (pivots included), so this is their
        derivative. Returns a new array."""
        if self._planar is None:
            out = D.copy()
            for X in out:
                self._rotate_subtrees(X, angles, None)
            return out
        e1, e2, C, parent = self._planar
        psi = C @ angles  # slot n (C's zero row): 0
        psi_par, psi_k = psi[parent], psi[:-1]
        piv = D[:, self._edit_idx]
        py, pz = piv @ e1, piv @ e2
        cp, sp, ck, sk = np.cos(psi_par), np.sin(psi_par), np.cos(psi_k), np.sin(psi_k)
        ty = ((cp - ck) * py - (sp - sk) * pz) @ C.T
        tz = ((sp - sk) * py + (cp - ck) * pz) @ C.T
        g, Jj = self._pos_group, self._pos_joints
        Q = D[:, Jj]
        qy, qz = Q @ e1, Q @ e2
        c, s = np.cos(psi[g]), np.sin(psi[g])
        dy = c * qy - s * qz + ty[:, g] - qy
        dz = s * qy + c * qz + tz[:, g] - qz
        out = D.copy()
        out[:, Jj] = Q + dy[..., None] * e1 + dz[..., None] * e2
        return out

    def _solve_legs_batch(self, X: np.ndarray, phi, ratio, lower, stretch) -> None:
        """`_solve_legs` for k position sets X (k, J, 3) at once, in place; the leg
        parameters are (k, 4) arrays (ankle angle, upper-bone ratio, lower ratio and
        stretch of each leg, in `_legs` order). The same arithmetic, vectorised."""
        R, U, A, D = self._leg_ix
        a, b, c, d = X[:, R], X[:, U], X[:, A], X[:, D]
        l1 = np.linalg.norm(a - b, axis=-1)
        l2 = np.linalg.norm(b - c, axis=-1)
        l3 = np.linalg.norm(c - d, axis=-1)
        v = c - d
        horiz = np.hypot(v[..., 0], v[..., 2])
        bx0, bz0 = self._ankle_back_arr[:, 0], self._ankle_back_arr[:, 1]
        flat = horiz <= 1e-12
        hs = np.where(flat, 1.0, horiz)
        bx, bz = np.where(flat, bx0, v[..., 0] / hs), np.where(flat, bz0, v[..., 2] / hs)
        flip = ~flat & (bx * bx0 + bz * bz0 < 0.0)
        bx, bz, horiz = np.where(flip, -bx, bx), np.where(flip, -bz, bz), np.where(flip, -horiz, horiz)
        phi_now = np.where(flat, np.copysign(math.pi / 2, v[..., 1]), np.arctan2(v[..., 1], horiz))
        skip = (phi_now == phi) & (l1 / (l1 + l2) == ratio) & (l3 / (l1 + l2 + l3) == lower) & (stretch == 1.0)
        l1, l2, l3, l12 = _leg_lengths(l1, l2, l3, ratio, lower, stretch)

        def ankle_at(phi):
            cp = np.cos(phi)
            return d + np.stack([l3 * cp * bx, l3 * np.sin(phi), l3 * cp * bz], axis=-1)

        t = ankle_at(phi)
        reach = np.linalg.norm(a - t, axis=-1)
        ldiff = np.abs(l1 - l2)
        out = (reach > l12 * (1.0 - 1e-12)) | (reach < ldiff * (1.0 + 1e-12))
        if out.any():
            # `_reach_interval` and `_clamp_ankle`, vectorised.
            w = a - d
            vb, vu = w[..., 0] * bx + w[..., 2] * bz, w[..., 1]
            Rr = np.hypot(vb, vu)
            alpha = np.arctan2(vu, vb)
            Aa = (w * w).sum(axis=-1) + l3 * l3
            den = np.where(Rr > 0, 2.0 * l3 * Rr, 1.0)
            cmin = (Aa - (l12 * (1.0 - 1e-12)) ** 2) / den
            cmax = (Aa - (ldiff * (1.0 + 1e-12)) ** 2) / den
            beta = np.arccos(np.clip(cmin, -1.0, 1.0))
            gap = np.arccos(np.clip(cmax, -1.0, 1.0))
            beta = np.where(cmin >= 1.0, 0.0, beta)
            gap = np.where(cmin >= 1.0, 0.0, gap)
            lo = np.where(Rr > 0, alpha - beta, -math.pi)
            hi = np.where(Rr > 0, alpha + beta, math.pi)
            g0, g1 = alpha - np.where(Rr > 0, gap, 0.0), alpha + np.where(Rr > 0, gap, 0.0)
            pc = np.clip(phi, lo, hi)
            inside = (g0 < pc) & (pc < g1)
            pc = np.where(inside, np.where(pc - g0 <= g1 - pc, g0, g1), pc)
            phi = np.where(out, pc, phi)
            t = ankle_at(phi)
            reach = np.linalg.norm(a - t, axis=-1)
            far = out & (reach > _REACH * l12)
            if far.any():  # as in `_solve_legs`: a hair short of straight
                f = np.where(far, _REACH * l12 / np.where(far, reach, 1.0), 1.0)
                t = a + f[..., None] * (t - a)
        # Two-bone IK towards t with the rest-bend pole (as `_solve_legs`).
        mid, end, _ = two_bone_batch(a, t, l1, l2, b + l12[..., None] * self._bend_rest_arr)
        X[:, U] = np.where(skip[..., None], b, mid)
        X[:, A] = np.where(skip[..., None], c, end)

    def _stage_classes(self):
        """Which parameters can skip the leg IK (`derivatives`), found once per model.

        Returns (no_legs, ik_rows): the names whose linear edit moves no leg joint, that
        turn no rotation edit and that the leg IK does not read (its output is then
        unchanged), leaving out those whose edit moves no joint outside the legs either
        while the rotation edits never move a leg joint (such an edit gives the IK
        nothing to skip); and the joints the leg IK writes.
        """
        c = self.__dict__.get("_stage_classes_cache")
        if c is not None:
            return c
        leg = self._in_leg
        ik = self._leg_ix[1:3].T.ravel()  # each leg's upper and ankle joints, as `_solve_legs` writes them
        b1 = self.bounds(1.0)
        # A probe point with every angle off zero, so the rotation edits are active.
        probe = self.rest_params(1.0).replace(
            **{n: lo + 0.6 * (hi - lo) for n, (lo, hi) in b1.items() if n in ANGLE_PARAMS})
        v0 = _vector(probe)
        L0 = self._linear_positions(v0)
        P = L0.copy()
        self._solve_legs(P, v0)
        R = P.copy()
        a0 = self._rotation_angles(v0)
        if a0 is not None:
            self._rotate_subtrees(R, a0, None)
        legs_rotate = not np.array_equal(R[leg], P[leg])
        no_legs = set()
        for n, (lo, hi) in b1.items():
            if n == "scale" or n in self._ik_params:
                continue
            v = getattr(probe, n)
            p = _vector(probe.replace(**{n: v + 0.05 * (hi - lo) * (1 if v < hi else -1)}))
            a = self._rotation_angles(p)
            if (a is None) != (a0 is None) or (a is not None and not np.array_equal(a, a0)):
                continue  # turns a rotation edit
            moved = (self._linear_positions(p) != L0).any(axis=1)
            if not moved[leg].any() and (legs_rotate or moved[~leg].any()):
                no_legs.add(n)
        c = (frozenset(no_legs), ik)
        self.__dict__["_stage_classes_cache"] = c
        return c


def param_model(skeleton: Skeleton) -> ParamModel:
    """The `ParamModel` of ``skeleton``, built once and cached on the (frozen) skeleton."""
    m = skeleton.__dict__.get("_param_model")
    if m is None:
        m = ParamModel(skeleton)
        skeleton.__dict__["_param_model"] = m
    return m


def rest_params(skeleton: Skeleton, scale: float = 1.0) -> ControlParams:
    """The parameters measured on ``skeleton`` scaled by ``scale``: they reproduce it exactly
    (``apply_params(skeleton, rest_params(skeleton, s))`` is ``skeleton`` scaled by s)."""
    if not isinstance(skeleton, Skeleton):
        raise TypeError(f"skeleton: expected Skeleton, got {type(skeleton).__name__}")
    return param_model(skeleton).rest_params(scale)


def apply_params(skeleton: Skeleton, params: ControlParams) -> Skeleton:
    """Fitted skeleton: ``skeleton`` (the rest pose) reshaped by ``params``.

    A pure function: it always starts from the rest pose, so the same params give
    the same skeleton bit for bit whatever was applied before.

    Parameters
    ----------
    skeleton : Skeleton, the rest skeleton (for example `reference_skeleton()`).
    params : ControlParams, validated against the skeleton's ranges.

    Returns
    -------
    Skeleton with the same names and parents.

    Raises
    ------
    ValueError naming a parameter outside its range, or a missing joint.
    """
    if not isinstance(skeleton, Skeleton):
        raise TypeError(f"skeleton: expected Skeleton, got {type(skeleton).__name__}")
    return param_model(skeleton).apply(params)
