"""`ControlParams`: the control-parameter vector that reshapes the reference skeleton.

Units. Lengths are in the *output* skeleton's units, that is after `scale` has been
applied (metres times ``scale``; for a fitted mesh, mesh units). Angles are radians.
Each field defaults to the rest skeleton's own value (`rest_params`).

Semantics (DESIGN.md, paper eqs. 1–11), applied in this order by `apply_params`:

``scale``
    uniform scale of the whole rest skeleton about the world origin (on the floor).
``body_length``
    forward (z) distance from ``pelvis`` to ``withers``; the front body moves, the
    spine between is stretched.
``withers_rise``
    height of ``withers`` above ``pelvis`` (a sloped back); the front body moves up,
    front leg joints are interpolated so the front paws stay on the floor.
``pelvis_height`` (h, eqs. 1–3)
    height of ``pelvis`` above the floor. The upper body moves by Δh; a leg joint at
    fraction t of its leg root's height moves by t·Δh, so paws stay on the floor.
``front_stance_width``, ``hind_stance_width``
    lateral (x) distance between the left and right front (hind) paws; whole leg
    chains move sideways, nothing else.
``neck_length``
    summed bone length along ``neck_base`` → … → ``head``; the head moves rigidly.
``head_length``
    distance ``head`` → ``nose``; everything under the head scales about it.
``tail_length``
    summed bone length along ``tail_base`` → … → ``tail_tip``.
``ankle_angle`` (φ, eqs. 8–11), ``front_ankle_angle``
    angle between the floor and the hind metatarsus (hock → hind paw), resp. the
    front metacarpus (wrist → front paw). The paw and the leg root stay fixed,
    bone lengths are kept and the knee (elbow) is re-solved by two-bone IK. Where
    the leg cannot reach, it straightens and the ankle takes the nearest reachable
    angle (`ParamModel.ankle_reach` tells the reachable range).
``neck_bend`` (θ, eqs. 4–7)
    q = (sin θ/2, 0, 0, cos θ/2) composed into the local rotations of ``withers``,
    ``neck_base`` (lower neck) and ``neck_upper``; the head pitches by 3θ. Positive θ
    bends the neck down. Legs do not move.
``tail_curl``
    total bend of the tail about the lateral axis, spread evenly over the tail
    joints before the tip; positive curls the tail up.
``tail_pitch``
    extra rotation of the whole tail at ``tail_base`` (tail carriage); positive lifts it.
``neck_pitch``
    extra rotation of the whole neck and head at ``withers`` (neck carriage, upright
    in horses and llamas); positive lifts them. Legs and tail do not move.

Placement of the leg roots and the tail, which differ most between species and rigs:

``hip_drop``, ``shoulder_drop``
    how far the hips sit below ``pelvis`` (the shoulders below ``withers``); the leg
    joints are interpolated, paws stay.
``hip_forward``, ``shoulder_forward``
    forward (z) offset of the hips from ``pelvis`` (shoulders from ``withers``); the
    whole leg chains move.
``hind_splay``, ``front_splay``
    how much wider apart the hips (shoulders) are than the hind (front) paws; the
    leg roots move sideways, the joints below are interpolated and the paws stay.
``femur_ratio``, ``humerus_ratio``
    upper bone's share of the leg root → ankle length (hip → knee over hip → knee →
    hock; shoulder → elbow over shoulder → elbow → wrist); the knee (elbow) is
    re-solved, the ankle angle and the sum of the two lengths are kept.
``front_reach``, ``hind_reach``
    forward (z) offset of the front (hind) paws from their leg roots (leg slant); the
    paws move, leg joints are interpolated, the roots stay.
``metacarpus_ratio``, ``metatarsus_ratio``
    the lower leg's share (wrist → front paw, hock → hind paw) of the whole leg's bone
    length root → upper → ankle → paw; the paw stays, the ankle moves along the ankle
    angle and the knee (elbow) is re-solved, the leg's total length is kept.
``front_leg_stretch``, ``hind_leg_stretch``
    a factor on the front (hind) legs' bone length root → upper → ankle → paw, over
    what the other parameters give it (1 at rest: the rest skeleton's legs are too
    short for a horse or a deer, too long for a pug); paw and root stay, the bone
    shares and the ankle angle are kept and the knee (elbow) is re-solved, bending the
    way the rest leg bends. A leg too short to reach its paw straightens its upper
    bones (to within about 1e-6 rad, so it keeps a bend plane for the animation IK)
    and leaves the ankle where they end (the lower bone then spans the rest).
``tail_drop``, ``tail_back``
    how far ``tail_base`` sits below and behind ``pelvis``; the whole tail moves.
``neck_base_offset``
    distance ``withers`` → ``neck_base``; the neck and head move along it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

__all__ = ["ControlParams", "PARAM_NAMES", "LENGTH_PARAMS", "ANGLE_PARAMS", "RATIO_PARAMS", "PARAMS_PAPER",
           "param_bounds"]

#: Parameters that are lengths (output units, so they scale with ``scale``).
LENGTH_PARAMS: tuple[str, ...] = (
    "pelvis_height", "body_length", "withers_rise", "front_stance_width", "hind_stance_width",
    "neck_length", "head_length", "tail_length",
    "hip_drop", "hip_forward", "hind_splay", "shoulder_drop", "shoulder_forward", "front_splay",
    "tail_drop", "tail_back", "neck_base_offset", "front_reach", "hind_reach",
)
#: Angles, in radians.
ANGLE_PARAMS: tuple[str, ...] = ("neck_bend", "ankle_angle", "front_ankle_angle", "tail_curl", "tail_pitch",
                                 "neck_pitch")
#: Dimensionless fractions and factors (the same at any scale).
RATIO_PARAMS: tuple[str, ...] = ("femur_ratio", "humerus_ratio", "metacarpus_ratio", "metatarsus_ratio",
                                 "front_leg_stretch", "hind_leg_stretch")
#: The paper's three parameters.
PARAMS_PAPER: tuple[str, ...] = ("pelvis_height", "neck_bend", "ankle_angle")

# Anatomical ranges. Lengths: a factor range times the scaled rest value (withers_rise:
# times the scaled rest pelvis height). They span dachshund to giraffe-necked llama,
# bob-tailed pug to long-tailed cat; angles span plantigrade (0) to past unguligrade.
_LENGTH_FACTORS: dict[str, tuple[float, float]] = {
    "pelvis_height": (0.62, 2.0),
    "body_length": (0.4, 2.6),
    "front_stance_width": (0.2, 3.5),
    "hind_stance_width": (0.2, 3.5),
    "neck_length": (0.2, 3.5),
    "head_length": (0.3, 2.5),
    "tail_length": (0.02, 3.5),
    "neck_base_offset": (0.1, 5.0),
}
# Offsets measured in scaled rest pelvis heights h0. With pelvis_height ≥ 0.62 h0, every
# combination keeps the withers (≥ 0.42 h0), shoulders (≥ 0.04 h0), hips (≥ 0.07 h0) and
# tail base (≥ 0.22 h0) above the floor.
_PELVIS_FACTORS: dict[str, tuple[float, float]] = {
    "withers_rise": (-0.2, 0.6),
    "hip_drop": (-0.15, 0.55),
    "shoulder_drop": (-0.05, 0.38),
    "hip_forward": (-0.3, 0.3),
    "shoulder_forward": (-0.3, 0.4),
    "tail_drop": (-0.3, 0.4),
    "tail_back": (-0.2, 0.4),
    "hind_splay": (-0.3, 0.3),
    "front_splay": (-0.3, 0.3),
    "front_reach": (-0.6, 0.6),
    "hind_reach": (-0.6, 0.6),
}
_FIXED_RANGES: dict[str, tuple[float, float]] = {
    "neck_bend": (-0.7, 0.7),
    "ankle_angle": (0.0, 1.75),
    "front_ankle_angle": (0.0, 1.75),
    "tail_curl": (-math.pi, math.pi),
    "tail_pitch": (-math.pi / 2, math.pi / 2),
    "neck_pitch": (-0.8, 0.8),
    "femur_ratio": (0.3, 0.7),
    "humerus_ratio": (0.3, 0.7),
    "metacarpus_ratio": (0.08, 0.45),
    "metatarsus_ratio": (0.08, 0.45),
    "front_leg_stretch": (0.8, 1.4),
    "hind_leg_stretch": (0.8, 1.4),
}
_SCALE_RANGE = (1e-12, 1e12)  # mesh units per metre: any unit from picometres to terametres


@dataclass(frozen=True)
class ControlParams:
    """Control parameters of the quadruped skeleton (see the module docstring).

    All fields are floats. Lengths are in output units (after ``scale``), angles in
    radians. `rest_params(skeleton, scale)` gives the values that reproduce a skeleton.
    """

    scale: float
    pelvis_height: float
    neck_bend: float
    ankle_angle: float
    body_length: float
    withers_rise: float
    front_stance_width: float
    hind_stance_width: float
    neck_length: float
    head_length: float
    tail_length: float
    tail_curl: float
    front_ankle_angle: float
    hip_drop: float
    hip_forward: float
    hind_splay: float
    shoulder_drop: float
    shoulder_forward: float
    front_splay: float
    femur_ratio: float
    humerus_ratio: float
    tail_drop: float
    tail_back: float
    tail_pitch: float
    neck_base_offset: float
    front_reach: float
    hind_reach: float
    metacarpus_ratio: float
    metatarsus_ratio: float
    neck_pitch: float
    front_leg_stretch: float
    hind_leg_stretch: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"ControlParams.{f.name}: expected a number, got {type(v).__name__} {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise ValueError(f"ControlParams.{f.name}: expected a finite number, got {v}")
            object.__setattr__(self, f.name, v)

    def replace(self, **changes: float) -> "ControlParams":
        """A copy with some fields changed; an unknown name raises ``TypeError``."""
        unknown = set(changes) - set(PARAM_NAMES)
        if unknown:
            raise TypeError(f"ControlParams: unknown parameter(s) {sorted(unknown)}; known: {list(PARAM_NAMES)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        return {n: getattr(self, n) for n in PARAM_NAMES}

    @classmethod
    def from_dict(cls, values: dict, base: "ControlParams | None" = None) -> "ControlParams":
        """From ``{name: value}``. Missing names come from ``base`` (all required without one)."""
        if not isinstance(values, dict):
            raise TypeError(f"params: expected a mapping of name to number, got {type(values).__name__}")
        unknown = set(values) - set(PARAM_NAMES)
        if unknown:
            raise ValueError(f"params: unknown parameter(s) {sorted(unknown)}; known: {list(PARAM_NAMES)}")
        if base is None:
            missing = [n for n in PARAM_NAMES if n not in values]
            if missing:
                raise ValueError(f"params: missing parameter(s) {missing}")
            return cls(**values)
        return base.replace(**values)

    def to_vector(self, names=None) -> list[float]:
        """The values of ``names`` (default `PARAM_NAMES`), in that order."""
        return [getattr(self, n) for n in (names or PARAM_NAMES)]

    @classmethod
    def from_vector(cls, values) -> "ControlParams":
        """From a sequence of ``len(PARAM_NAMES)`` numbers in `PARAM_NAMES` order (checked
        as the constructor checks them)."""
        values = list(values.tolist() if hasattr(values, "tolist") else values)
        if len(values) != len(PARAM_NAMES):
            raise ValueError(f"values: expected {len(PARAM_NAMES)} numbers in PARAM_NAMES order, got {len(values)}")
        return cls(**dict(zip(PARAM_NAMES, values)))


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(ControlParams))


def param_bounds(rest: ControlParams, scale: float) -> dict[str, tuple[float, float]]:
    """Valid range of every parameter, for a skeleton whose rest values are ``rest``.

    Parameters
    ----------
    rest : ControlParams at scale 1 (``rest_params(skeleton)``).
    scale : float, the scale the length ranges refer to.

    Returns
    -------
    dict name → (lo, hi), lengths in output units, angles in radians.
    """
    out: dict[str, tuple[float, float]] = {"scale": _SCALE_RANGE}
    for name, (lo, hi) in _LENGTH_FACTORS.items():
        v = abs(getattr(rest, name)) * scale
        out[name] = (lo * v, hi * v)
    h = rest.pelvis_height * scale
    for name, (lo, hi) in _PELVIS_FACTORS.items():
        out[name] = (lo * h, hi * h)
    out.update(_FIXED_RANGES)
    return {n: out[n] for n in PARAM_NAMES}
