"""`apply_params`: control parameters → fitted skeleton, a pure function of the rest pose.

`ParamModel` precomputes, once per rest skeleton, everything that does not depend on
the parameter values; `apply_params` is the one-shot wrapper. Every call starts again
from the rest pose, so edits never accumulate (this is the fix for the paper's
Figure 4 foot drift).

An evaluation runs three stages in order. Most edits are linear in the parameters:
the joint displacement field is ``ΔP = M @ c`` with ``M`` precomputed and ``c`` the
parameter deltas (`_linear_field`). The leg edits re-solve each leg with two-bone IK
(`leg_edits`), and the rotation edits (neck bend, tail curl and the pitches) turn the
subtrees they rotate (`rotation_edits`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .leg_edits import LEG_PARAMS, LegEdits
from .params import ANGLE_PARAMS, LENGTH_PARAMS, PARAM_NAMES, ControlParams, param_bounds
from .rotation_edits import RotationEdits
from .skeleton import Skeleton

__all__ = ["ParamModel", "apply_params", "param_model", "rest_params", "REQUIRED_JOINTS"]

#: Position of each parameter in a parameter vector (`PARAM_NAMES` order).
_IX = {n: i for i, n in enumerate(PARAM_NAMES)}
_NP = len(PARAM_NAMES)
_ROTATION_IX = np.array([_IX[n] for n in ("neck_bend", "tail_curl", "tail_pitch", "neck_pitch")])
_NECK_BEND_JOINTS = ("withers", "neck_base", "neck_upper")
#: Joints `apply_params` needs by name.
REQUIRED_JOINTS: tuple[str, ...] = (
    "pelvis", "withers", "neck_base", "neck_upper", "head", "nose", "tail_base", "tail_tip",
) + tuple(n for leg in LEG_PARAMS for n in leg[:4])

# Order of the linear parameter deltas c in ΔP = M @ c (see `_linear_field`), and those
# that scale offsets about an anchor joint rather than shift joints.
_SCALED_ABOUT = ("neck_length", "head_length", "tail_length", "neck_base_offset")
_LINEAR = ("body_length", "withers_rise", "pelvis_height", "front_stance_width", "hind_stance_width",
           "neck_length", "head_length", "tail_length", "hip_drop", "hip_forward", "hind_splay",
           "shoulder_drop", "shoulder_forward", "front_splay", "tail_drop", "tail_back", "neck_base_offset",
           "front_reach", "hind_reach")


class _DerivativePlan(NamedTuple):
    """What `ParamModel.derivatives` does for a tuple of names (indices into it)."""

    lin: np.ndarray  # the names with a linear edit
    D: np.ndarray  # (len(lin), J, 3) their displacement fields, per unit of the parameter
    ik_lin: np.ndarray  # those of them whose edit moves a leg joint
    D_ik: np.ndarray  # their displacement fields
    ik_par: np.ndarray  # the names the leg IK reads
    ik_fields: list  # for each, the value it is (0 ankle angle, 1 upper ratio, 2 lower ratio, 3 stretch)
    ik_legs: list  # for each, a (4,) mask of the legs it is read by
    ik_affected: np.ndarray  # (len(ik_variants), 4): the legs each IK variant changes
    ik_variants: np.ndarray  # ik_lin then ik_par: the IK batch's variants after the first
    ik_rows: np.ndarray  # the joints the leg IK writes
    moved: np.ndarray  # lin ∪ ik_variants: the fields that go through the rotation edits
    angle_ix: list  # the names that only turn rotation edits


def _vector(params: ControlParams) -> np.ndarray:
    """(len(PARAM_NAMES),) float64: ``params`` in `PARAM_NAMES` order."""
    return np.fromiter(vars(params).values(), dtype=np.float64, count=_NP)


def _chain_length(P: np.ndarray, chain: list[int]) -> float:
    return float(np.linalg.norm(np.diff(P[chain], axis=0), axis=1).sum())


def _linear_field(sk: Skeleton, P0: np.ndarray, legs: list, in_leg: np.ndarray) -> np.ndarray:
    """(J·3, len(_LINEAR)) displacement field M of the linear edits: ΔP = M @ c, with c
    the parameter deltas in `_LINEAR` order (per unit of each parameter, lengths scaled
    about an anchor per unit of (k − 1))."""
    J = sk.num_joints
    ix = sk.index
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
    upper[np.asarray(sk.parents) < 0] = 0.0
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
    return M.reshape(J * 3, len(_LINEAR))


def _rest_values(sk: Skeleton, P0: np.ndarray, leg_edits: LegEdits) -> dict[str, float]:
    """The parameters measured on the rest positions P0 (scale 1); the legs are measured
    as the leg edit measures them, so the rest values leave every leg as it is."""
    ix = sk.index
    p_, w_ = ix("pelvis"), ix("withers")
    z_p, z_w = P0[p_, 2], P0[w_, 2]
    neck = sk.chain("neck_base", "head")
    nb = neck[0]
    tail = sk.chain("tail_base", "tail_tip")
    front, hind = (leg_edits.shape_one(P0, k) for k in (0, 2))  # shoulder_l's and hip_l's legs
    r = {
        "scale": 1.0,
        "pelvis_height": float(P0[p_, 1]),
        "neck_bend": 0.0,
        "ankle_angle": hind[0],
        "body_length": float(z_w - z_p),
        "withers_rise": float(P0[w_, 1] - P0[p_, 1]),
        "front_stance_width": float(P0[ix("front_paw_l"), 0] - P0[ix("front_paw_r"), 0]),
        "hind_stance_width": float(P0[ix("hind_paw_l"), 0] - P0[ix("hind_paw_r"), 0]),
        "neck_length": _chain_length(P0, neck),
        "head_length": float(np.linalg.norm(P0[ix("nose")] - P0[ix("head")])),
        "tail_length": _chain_length(P0, tail),
        "tail_curl": 0.0,
        "front_ankle_angle": front[0],
        "hip_drop": float(P0[p_, 1] - P0[ix("hip_l"), 1]),
        "hip_forward": float(P0[ix("hip_l"), 2] - z_p),
        "hind_splay": float((P0[ix("hip_l"), 0] - P0[ix("hip_r"), 0])
                            - (P0[ix("hind_paw_l"), 0] - P0[ix("hind_paw_r"), 0])),
        "shoulder_drop": float(P0[w_, 1] - P0[ix("shoulder_l"), 1]),
        "shoulder_forward": float(P0[ix("shoulder_l"), 2] - z_w),
        "front_splay": float((P0[ix("shoulder_l"), 0] - P0[ix("shoulder_r"), 0])
                             - (P0[ix("front_paw_l"), 0] - P0[ix("front_paw_r"), 0])),
        "femur_ratio": hind[1] / (hind[1] + hind[2]),
        "humerus_ratio": front[1] / (front[1] + front[2]),
        "tail_drop": float(P0[p_, 1] - P0[ix("tail_base"), 1]),
        "tail_back": float(z_p - P0[ix("tail_base"), 2]),
        "tail_pitch": 0.0,
        "neck_pitch": 0.0,
        "front_leg_stretch": 1.0,
        "hind_leg_stretch": 1.0,
        "neck_base_offset": float(np.linalg.norm(P0[nb] - P0[w_])),
        "front_reach": float(P0[ix("front_paw_l"), 2] - P0[ix("shoulder_l"), 2]),
        "hind_reach": float(P0[ix("hind_paw_l"), 2] - P0[ix("hip_l"), 2]),
        "metacarpus_ratio": front[3] / (front[1] + front[2] + front[3]),
        "metatarsus_ratio": hind[3] / (hind[1] + hind[2] + hind[3]),
    }
    for name in ("pelvis_height", "body_length", "neck_length", "head_length", "tail_length", "neck_base_offset"):
        if not r[name] > 0:
            raise ValueError(f"skeleton: rest {name} is {r[name]}, expected > 0 (is it standing on y = 0, facing +Z?)")
    return r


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
        P0 = sk.world_positions().copy()
        self._P0 = P0
        self._Rw0 = sk.world_rotation_matrices()
        self._par = np.array(sk.parents)
        self._has_par = self._par >= 0
        self._t0 = sk.translations
        self._q0 = sk.rotations
        self._leg_edits = legs = LegEdits(sk, P0)
        self._M = _linear_field(sk, P0, legs.legs, legs.in_leg)
        r = _rest_values(sk, P0, legs)
        self._rest1 = ControlParams(**r)
        self._lin_idx = np.array([_IX[n] for n in _LINEAR])
        self._lin_rest = np.array([r[n] for n in _LINEAR])
        self._lin_about = np.array([n in _SCALED_ABOUT for n in _LINEAR])
        self._lin_div = np.where(self._lin_about, self._lin_rest, 1.0)  # the others' rest may be 0
        self._lin_pos = {n: k for k, n in enumerate(_LINEAR)}
        self._leg_value_ix = np.array([[_IX[n] for n in row] for row in legs.value_names])
        b1 = param_bounds(self._rest1, 1.0)
        self._lo1 = np.array([b1[n][0] for n in PARAM_NAMES])
        self._hi1 = np.array([b1[n][1] for n in PARAM_NAMES])
        self._is_length = np.array([n in LENGTH_PARAMS for n in PARAM_NAMES])
        self._last_bounds = (None, None, None)
        self._rotations = RotationEdits(sk, self._Rw0, [sk.index(n) for n in _NECK_BEND_JOINTS],
                                        sk.chain("tail_base", "tail_tip")[:-1])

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
        roots = [self.skeleton.names[leg_k.root] for leg_k in self._leg_edits.legs]
        if leg not in roots:
            raise ValueError(f"leg: expected one of {roots}, got {leg!r}")
        v = _vector(params)
        k = roots.index(leg)
        _, ratio, lower, stretch = v[self._leg_value_ix[:, k]].tolist()
        return self._leg_edits.reach_one(self._linear_positions(v), k, ratio, lower, stretch)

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

    def _solve_legs(self, P: np.ndarray, v: np.ndarray) -> None:
        """The leg edits on positions P (J, 3) in place."""
        self._leg_edits.solve_one(P, v[self._leg_value_ix].T.tolist())

    def _rotation_angles(self, v: np.ndarray) -> np.ndarray | None:
        """Angle (radians) of each rotation edit, or None if all are 0."""
        return self._rotations.angles(*v[_ROTATION_IX].tolist())

    def _locals(self, P: np.ndarray, s: float) -> np.ndarray:
        """Local translations whose FK (with rest rotations) reproduces world positions P."""
        d = P - (self._P0 if s == 1.0 else self._P0 * s)
        t = self._t0 * s if s != 1.0 else self._t0.copy()
        par, m = self._par, self._has_par
        rel = d[m] - d[par[m]]
        t[m] += np.einsum("jki,jk->ji", self._Rw0[par[m]], rel)
        t[~m] = P[~m]
        return t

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
            self._rotations.rotate(P, angles, Rw)
        return P, t, angles, Rw

    def apply(self, params: ControlParams) -> Skeleton:
        """The fitted skeleton for ``params`` (validated), same topology as the rest."""
        self.validate(params)
        P, t, angles, Rw = self._evaluate(_vector(params), with_rotations=True)
        q = self._q0 if angles is None else self._rotations.turn_rotations(self._q0, angles)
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
        solve per variant, `LegEdits.solve_one`) and the rotation angles by forward differences of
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
            self._rotations.rotate(P, angles, None)
        J = len(P)
        dP = np.zeros((len(names), J, 3))
        steps = np.asarray(steps, dtype=np.float64)
        if len(lin):
            dP[lin] = plan.D
        # The leg IK on the variants: the linear edits that move a leg, then the
        # parameters the IK reads; differenced against params itself (P_ik, the same
        # solve, so rounding cancels).
        if len(rows):
            n_lin = len(ik_lin)
            X = np.broadcast_to(P_lin, (n_lin + len(ik_par), J, 3)).copy()
            X[:n_lin] += steps[ik_lin, None, None] * plan.D_ik
            vals = v[self._leg_value_ix]  # (4 fields, 4 legs)
            base = vals.T.tolist()
            for r, X_r in enumerate(X):
                if r < n_lin:
                    self._leg_edits.solve_one(X_r, base, plan.ik_affected[r])
                else:
                    i, field, legs = ik_par[r - n_lin], plan.ik_fields[r - n_lin], plan.ik_legs[r - n_lin]
                    w = vals.copy()
                    w[field, legs] += steps[i]
                    self._leg_edits.solve_one(X_r, w.T.tolist(), legs)
            # A leg a variant leaves as it is solves as params' own: its joints are P_ik's.
            r_un, leg_un = np.nonzero(~plan.ik_affected)
            written = self._leg_edits.ix[1:3].T  # (4 legs, 2): the joints the leg IK writes
            X[r_un[:, None], written[leg_un]] = P_ik[written[leg_un]]
            dP[rows[:, None], ik_rows[None, :]] = (X[:, ik_rows] - P_ik[ik_rows]) / steps[rows, None, None]
        # Then through the rotation edits, which are linear in what they turn.
        moved = plan.moved
        if angles is not None and len(moved):
            dP[moved] = self._rotations.rotate_fields(dP[moved], angles)
        for i in plan.angle_ix:  # the rotation edits' angles
            X = P_ik.copy()
            w = v.copy()
            w[_IX[names[i]]] += float(steps[i])
            a = self._rotation_angles(w)
            if a is not None:
                self._rotations.rotate(X, a, None)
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
            ik_par = [i for i, n in enumerate(names) if n in self._leg_edits.params]
            fields, legs = [], []
            for i in ik_par:
                for f in range(4):
                    mask = np.array([leg.params[f] == names[i] for leg in self._leg_edits.legs])
                    if mask.any():
                        fields.append(f)
                        legs.append(mask)
                        break
            angle_ix = [i for i, n in enumerate(names) if n not in self._lin_pos and n not in self._leg_edits.params]
            ik_par = np.array(ik_par, dtype=int)
            variants = np.concatenate([ik_lin, ik_par]).astype(int)
            D_ik = D[np.searchsorted(lin, ik_lin)]
            # A linear edit changes the legs whose root, upper joint, ankle or paw it moves.
            ix = self._leg_edits.ix  # (4 joints, 4 legs)
            affected = np.concatenate([(D_ik[:, ix] != 0).any(axis=(1, 3)).reshape(len(ik_lin), 4),
                                       np.array(legs, dtype=bool).reshape(len(ik_par), 4)])
            plan = _DerivativePlan(lin, D, ik_lin, D_ik, ik_par, fields, legs, affected, variants,
                                   ik_rows, np.union1d(lin, variants).astype(int), angle_ix)
            cache[names] = plan
        return plan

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
        leg = self._leg_edits.in_leg
        ik = self._leg_edits.written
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
            self._rotations.rotate(R, a0, None)
        legs_rotate = not np.array_equal(R[leg], P[leg])
        no_legs = set()
        for n, (lo, hi) in b1.items():
            if n == "scale" or n in self._leg_edits.params:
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
