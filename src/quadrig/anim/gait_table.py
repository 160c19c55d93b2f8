"""The gait table: footfall patterns, body style, and the Froude relations of a real dog.

Every gait is a footfall pattern: the phase offset of each leg's touchdown as a
fraction of the stride after left-hind touchdown (legs in the order LH, LF, RH, RF)
and duty factors (the fraction of the stride a foot is on the ground) for the hind and
the fore pair. Speed enters through the Froude number Fr = v² / (g · h), h the hip
height, as in dynamic similarity (Alexander & Jayes 1983).

The walk, trot and rotary gallop follow the motion capture of a real dog summarised
in issue 13 (medians at Fr 0.22, 1.0 and 2.4): stride length / h ≈ 2.78 · Fr^0.30
across all its bouts (times a per-gait factor), duty factors falling with speed as
0.087 · ln Fr, the fore pair on the ground longer than the hind, and the body, head,
swing and tail amplitudes. The rotary and transverse gallops have one gathered flight
after the fore pair. Amble and canter are not in that table; they follow Hildebrand's
studies: the amble is a lateral-sequence singlefoot run, hind–fore lag about 0.3 and a
duty factor under one half (Hildebrand M., 1965, Science 150:701–708; 1976, "Analysis
of tetrapod gaits", Neural Control of Locomotion, Plenum); the canter (right lead) is a
three-beat gait: trailing hind, the diagonal pair nearly together, then the leading
fore (Hildebrand M., 1977, J. Mammal. 58:131–156). Their body amplitudes are
those of the nearest measured gait.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..ik.leg import LEGS

__all__ = [
    "G", "GAITS", "GaitSpec", "LEG_ORDER", "amplitude_scale", "choose_gait", "duty_from_froude", "froude",
    "frequency_from_froude", "gait_speeds", "hip_height", "resolve_gait", "stride_from_froude",
]

G = 9.81  # m/s²
LEG_ORDER = tuple(LEGS)  # ("LH", "LF", "RH", "RF")
_DUTY_SLOPE = 0.087  # duty factor change per unit ln Fr (dog mocap fit)


@dataclass(frozen=True)
class GaitSpec:
    """One footfall pattern and its body style, at the gait's reference Froude number.

    Amplitudes are peak-to-peak; lengths are fractions of the hip height h, angles
    radians. `amplitude_scale` scales them with speed around ``froude_ref``.

    Attributes
    ----------
    name : str.
    offsets : (4,) touchdown phase of LH, LF, RH, RF, fraction of the stride after LH touchdown.
    froude_ref : Fr at which the reference values below hold.
    duty_hind : hind duty factor at ``froude_ref``; it falls by 0.087 · ln(Fr / froude_ref).
    duty_fore_extra : fore duty minus hind duty.
    duty_range : (lo, hi), the duty factors this gait may use.
    stride_factor : stride length / (2.78 · Fr^0.30 · h) in this gait.
    beats : vertical cycles of the trunk per stride (2 symmetric gaits, 1 asymmetric ones).
    vaulting : bool, the pelvis is highest at mid-stance (walking) rather than lowest.
    crouch : fraction of the pelvis height the body lowers by.
    clearance : (fore, hind) highest paw height in swing / h.
    swing_peak : time of the highest paw, fraction of the swing.
    heave : pelvis vertical / h.
    sway : (pelvis, chest) lateral sway / h.
    pelvis_turn : (pitch, roll, yaw) of the pelvis, radians.
    spine_flex : sagittal spine flexion, radians.
    flex_lag : stride fraction from the fore touchdown to the most extended spine.
    head_bob : head vertical / h.
    head_lag : stride fraction from a fore touchdown to the head's low point.
    tail : (lateral, vertical) tail swing, radians.
    froude_range : (lo, hi), the Froude numbers where animals typically use this gait
        (Alexander & Jayes 1983's dynamic-similarity ranges, rounded); benchmarks and
        tests sample speeds from it.
    """

    name: str
    offsets: tuple[float, float, float, float]
    froude_ref: float
    duty_hind: float
    duty_fore_extra: float
    duty_range: tuple[float, float]
    stride_factor: float
    beats: int
    vaulting: bool
    crouch: float
    clearance: tuple[float, float]
    swing_peak: float
    heave: float
    sway: tuple[float, float]
    pelvis_turn: tuple[float, float, float]
    spine_flex: float
    flex_lag: float
    head_bob: float
    head_lag: float
    tail: tuple[float, float]
    froude_range: tuple[float, float] = (0.1, 1.0)


def _deg(*a):
    return tuple(math.radians(x) for x in a)


_ROTARY_GALLOP = GaitSpec("rotary_gallop", (0.0, 0.5, 0.13, 0.36), 2.4, 0.23, 0.06, (0.15, 0.3), 1.0, 1, False,
                          0.06, (0.53, 0.50), 0.51, 0.27, (0.068, 0.077), _deg(40, 12, 13), math.radians(43),
                          0.1, 0.34, 0.11, _deg(68, 57), (2.5, 8.0))

# Walk, trot and rotary gallop: the real dog's medians (issue 13); the others borrow from them.
GAITS: dict[str, GaitSpec] = {g.name: g for g in (
    GaitSpec("walk", (0.0, 0.25, 0.5, 0.75), 0.22, 0.52, 0.06, (0.45, 0.75), 1.0, 2, True, 0.0,
             (0.18, 0.15), 0.54, 0.040, (0.057, 0.096), _deg(12, 9, 26), math.radians(15), 0.0,
             0.077, 0.17, _deg(79, 39), (0.05, 0.35)),
    GaitSpec("amble", (0.0, 0.3, 0.5, 0.8), 0.5, 0.42, 0.06, (0.35, 0.5), 0.97, 2, False, 0.02,
             (0.22, 0.17), 0.52, 0.07, (0.06, 0.085), _deg(9, 14, 25), math.radians(12), 0.0,
             0.08, 0.19, _deg(76, 25), (0.3, 0.8)),
    GaitSpec("trot", (0.0, 0.5, 0.5, 0.0), 1.0, 0.30, 0.08, (0.22, 0.5), 0.93, 2, False, 0.03,
             (0.28, 0.20), 0.50, 0.119, (0.074, 0.076), _deg(6, 20, 24), math.radians(10), 0.125,
             0.081, 0.21, _deg(74, 13), (0.4, 2.0)),
    GaitSpec("pace", (0.0, 0.0, 0.5, 0.5), 1.0, 0.34, 0.04, (0.25, 0.5), 0.95, 2, False, 0.03,
             (0.24, 0.20), 0.50, 0.10, (0.10, 0.10), _deg(5, 16, 18), math.radians(8), 0.0,
             0.08, 0.21, _deg(70, 13), (0.4, 1.5)),
    GaitSpec("canter", (0.0, 0.3, 0.3, 0.6), 1.6, 0.30, 0.06, (0.25, 0.5), 0.97, 1, False, 0.05,
             (0.40, 0.35), 0.51, 0.20, (0.07, 0.077), _deg(25, 14, 16), math.radians(28), 0.1,
             0.20, 0.15, _deg(70, 35), (1.0, 2.5)),
    # The transverse gallop moves its trunk, head and tail as the rotary one; only the footfalls differ.
    dataclasses.replace(_ROTARY_GALLOP, name="transverse_gallop", offsets=(0.0, 0.36, 0.13, 0.5),
                        duty_range=(0.15, 0.4), froude_range=(2.0, 6.0)),
    _ROTARY_GALLOP,
    GaitSpec("bound", (0.0, 0.5, 0.0, 0.5), 2.0, 0.30, 0.04, (0.25, 0.45), 0.95, 1, False, 0.06,
             (0.45, 0.42), 0.51, 0.25, (0.02, 0.02), _deg(40, 3, 3), math.radians(45), 0.1,
             0.30, 0.11, _deg(30, 50), (1.5, 4.0)),
    GaitSpec("pronk", (0.0, 0.0, 0.0, 0.0), 1.0, 0.40, 0.0, (0.35, 0.5), 0.8, 1, False, 0.04,
             (0.30, 0.30), 0.50, 0.15, (0.01, 0.01), _deg(4, 2, 2), math.radians(5), 0.0,
             0.12, 0.15, _deg(15, 30), (0.5, 1.5)),
)}
_ALIASES = {"gallop": "rotary_gallop"}

# Automatic choice (issue 5): walk → trot near Fr 0.35–0.5, trot → gallop near Fr 2–3,
# with hysteresis so that a speed hovering at a threshold does not flicker.
_AUTO = (("walk", 0.0), ("trot", 0.5), ("rotary_gallop", 2.5))
_AUTO_DOWN = {"trot": 0.35, "rotary_gallop": 2.0}


def resolve_gait(name: str) -> str:
    """Canonical gait name (accepts ``-`` for ``_`` and ``gallop`` for the rotary gallop)."""
    if not isinstance(name, str):
        raise TypeError(f"gait: expected a gait name, got {type(name).__name__}")
    key = name.strip().lower().replace("-", "_").replace(" ", "_")
    key = _ALIASES.get(key, key)
    if key not in GAITS:
        raise ValueError(f"gait: expected one of {list(GAITS)} (or 'gallop', 'auto'), got {name!r}")
    return key


def froude(speed, hip_h: float, units_per_metre: float = 1.0):
    """Froude number v² / (g · h_hip); speed in units/s, hip height in units."""
    return np.asarray(speed, dtype=np.float64) ** 2 / (G * units_per_metre * hip_h)


def stride_from_froude(fr, hip_h: float, gait: str | None = None):
    """Stride length (units of ``hip_h``): the dog's 2.78 · Fr^0.30 · h, times the gait's factor."""
    k = 1.0 if gait is None else GAITS[resolve_gait(gait)].stride_factor
    return k * 2.78 * np.power(np.maximum(fr, 0.0), 0.30) * hip_h


def frequency_from_froude(fr, hip_h: float, gait: str | None = None, units_per_metre: float = 1.0):
    """Stride frequency (Hz) = speed / stride length, with the stride of `stride_from_froude`."""
    fr = np.maximum(fr, 1e-9)
    v = np.sqrt(fr * G * units_per_metre * hip_h)
    return v / stride_from_froude(fr, hip_h, gait)


def duty_from_froude(fr, gait: str):
    """(hind, fore) duty factors of ``gait`` at Froude number ``fr``, inside its duty range."""
    spec = GAITS[resolve_gait(gait)]
    hind = spec.duty_hind - _DUTY_SLOPE * np.log(np.maximum(fr, 1e-9) / spec.froude_ref)
    lo, hi = spec.duty_range
    return np.clip(hind, lo, hi), np.clip(hind + spec.duty_fore_extra, lo, hi)


def amplitude_scale(fr, gait: str):
    """Factor on the gait's body amplitudes at ``fr``: √(Fr / Fr_ref), kept within [0.6, 1.5]."""
    spec = GAITS[resolve_gait(gait)]
    return np.clip(np.sqrt(np.maximum(fr, 1e-9) / spec.froude_ref), 0.6, 1.5)


def choose_gait(fr: float, current: str | None = None) -> str:
    """The automatic gait for Froude number ``fr`` (with hysteresis when ``current`` is given)."""
    pick = "walk"
    for name, up in _AUTO:
        if fr >= up:
            pick = name
    if current in _AUTO_DOWN or current == "walk":
        order = [n for n, _ in _AUTO]
        i_cur, i_pick = order.index(current), order.index(pick)
        if i_pick < i_cur and fr >= _AUTO_DOWN.get(current, 0.0):
            return current  # not yet below the down threshold
    return pick


def gait_speeds(skeleton, gait: str, n: int = 3, units_per_metre: float = 1.0) -> np.ndarray:
    """``n`` speeds (units/s) spread geometrically over the gait's typical Froude range."""
    spec = GAITS[resolve_gait(gait)]
    fr = np.geomspace(*spec.froude_range, n)
    return np.sqrt(fr * G * units_per_metre * hip_height(skeleton))


def hip_height(skeleton) -> float:
    """Mean rest height of the hip joints (leg roots of the hind legs) above the floor."""
    return float(np.mean([skeleton.position(LEGS[k][0])[1] for k in ("LH", "RH")]))
