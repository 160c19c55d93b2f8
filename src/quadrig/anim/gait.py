"""Procedural quadruped gaits with planted feet, baked to a `Clip`.

Every gait is a footfall pattern: the phase offset of each leg's touchdown as a
fraction of the stride after left-hind touchdown (legs in the order LH, LF, RH, RF)
and a duty factor (the fraction of the stride a foot is on the ground). Speed sets
the stride through the Froude number Fr = v² / (g · h_hip) with a dog's mocap fits
(issue 5):

- duty factor ≈ 0.43 − 0.087 · ln Fr, clamped into the gait's own range;
- stride frequency ≈ 1.73 Hz · Fr^0.15 (scaled by √(h_dog / h_hip) so that other sizes
  follow dynamic similarity; for the reference dog the factor is 1);
- stride length = v / f, so that planted feet and body speed agree. The fit
  stride / h_hip ≈ 3.8 · Fr^0.47 is reported beside it; where the stance
  (duty · stride) would take a paw beyond what the leg reaches, the stride is
  shortened and the frequency raised so the speed still holds.

Amble and canter are not in the issue's table; they follow Hildebrand's gait
studies. The amble is a lateral-sequence singlefoot run, a hind–fore lag of about
0.3 of the stride with a duty factor under one half (Hildebrand M., 1965,
"Symmetrical gaits of horses", Science 150:701–708; 1976, "Analysis of tetrapod
gaits", in Neural Control of Locomotion, Plenum). The canter (right lead) is a
three-beat asymmetric gait: trailing hind, then the diagonal pair nearly together,
then the leading fore (Hildebrand M., 1977, "Analysis of asymmetrical gaits",
J. Mammal. 58:131–156). The automatic gait choice ends in the rotary gallop, the
fast gait of dogs in the same study.

Feet: each stance foot is locked at a world foothold (the neutral paw position
under its leg at mid-stance, dropped onto the terrain); a swing foot travels from
one foothold to the next on a minimum-jerk curve lifted by a sine bump and kept
above the terrain. The body follows the feet: height and pitch from the feet's
ground heights, heave from the stance load of each girdle, roll from left/right
load, spine flex in the gallops and bound, neck stabilisation with a head bob, and a
tail that follows through with a lag down its chain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .. import limits
from ..ik.leg import LEGS
from ..skeleton.skeleton import quat_to_matrix
from .clip import Clip, bake_clip
from .path import Path
from .pose import (
    LegPoser, Poses, forward_kinematics, local_from_world, look_at_frames, matrices_to_quats, rest_local_matrices,
)
from .terrain import Terrain

__all__ = [
    "GAITS", "GaitSpec", "GaitParams", "GaitResult", "choose_gait", "duty_from_froude", "froude",
    "frequency_from_froude", "gait_params", "gait_speeds", "generate_gait", "hip_height", "resolve_gait", "stride_from_froude",
]

G = 9.81  # m/s²
H_DOG = 0.5  # m, hip height the frequency fit was made for (the reference dog's)
LEG_ORDER = tuple(LEGS)  # ("LH", "LF", "RH", "RF")


@dataclass(frozen=True)
class GaitSpec:
    """One footfall pattern and its body style.

    Attributes
    ----------
    name : str.
    offsets : (4,) touchdown phase of LH, LF, RH, RF, fraction of the stride after LH touchdown.
    duty_range : (lo, hi), the duty factors this gait uses.
    lift : swing lift height, fraction of leg length.
    heave : body heave amplitude, fraction of pelvis height.
    vaulting : bool, body highest at mid-stance (walking) rather than lowest (running).
    beats : 2 for symmetric gaits (heave twice per stride), 1 for asymmetric ones.
    spine_flex : radians, peak spine flexion (gallops, bound).
    head_bob : radians, head pitch amplitude.
    crouch : fraction of pelvis height the body lowers by.
    tail_sway : radians, lateral tail swing.
    froude_range : (lo, hi), the Froude numbers where animals typically use this gait
        (Alexander & Jayes 1983's dynamic-similarity ranges, rounded); benchmarks and
        tests sample speeds from it.
    """

    name: str
    offsets: tuple[float, float, float, float]
    duty_range: tuple[float, float]
    lift: float
    heave: float
    vaulting: bool
    beats: int
    spine_flex: float
    head_bob: float
    crouch: float
    tail_sway: float
    froude_range: tuple[float, float] = (0.1, 1.0)


GAITS: dict[str, GaitSpec] = {g.name: g for g in (
    GaitSpec("walk", (0.0, 0.25, 0.5, 0.75), (0.6, 0.75), 0.10, 0.012, True, 2, 0.0, 0.05, 0.0, 0.12, (0.05, 0.35)),
    GaitSpec("amble", (0.0, 0.3, 0.5, 0.8), (0.4, 0.5), 0.10, 0.012, False, 2, 0.0, 0.04, 0.02, 0.08, (0.3, 0.8)),
    GaitSpec("trot", (0.0, 0.5, 0.5, 0.0), (0.3, 0.5), 0.12, 0.02, False, 2, 0.0, 0.02, 0.03, 0.08, (0.4, 2.0)),
    GaitSpec("pace", (0.0, 0.0, 0.5, 0.5), (0.5, 0.5), 0.10, 0.02, False, 2, 0.0, 0.03, 0.03, 0.10, (0.4, 1.5)),
    GaitSpec("canter", (0.0, 0.3, 0.3, 0.6), (0.35, 0.5), 0.14, 0.03, False, 1, 0.06, 0.06, 0.05, 0.03, (1.0, 2.5)),
    GaitSpec("transverse_gallop", (0.0, 0.5, 0.1, 0.6), (0.2, 0.4), 0.15, 0.035, False, 1, 0.12, 0.05, 0.06, 0.03,
              (2.0, 6.0)),
    GaitSpec("rotary_gallop", (0.0, 0.6, 0.1, 0.5), (0.15, 0.3), 0.15, 0.035, False, 1, 0.15, 0.05, 0.06, 0.03,
              (2.5, 8.0)),
    GaitSpec("bound", (0.0, 0.5, 0.0, 0.5), (0.35, 0.45), 0.15, 0.04, False, 1, 0.18, 0.05, 0.06, 0.03, (1.5, 4.0)),
    GaitSpec("pronk", (0.0, 0.0, 0.0, 0.0), (0.4, 0.5), 0.12, 0.05, False, 1, 0.0, 0.02, 0.04, 0.02, (0.5, 1.5)),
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


def duty_from_froude(fr):
    """Dog mocap fit: duty factor ≈ 0.43 − 0.087 · ln Fr."""
    return 0.43 - 0.087 * np.log(np.maximum(fr, 1e-9))


def stride_from_froude(fr, hip_h: float):
    """Dog mocap fit: stride length ≈ 3.8 · Fr^0.47 · h_hip (units of ``hip_h``)."""
    return 3.8 * np.power(np.maximum(fr, 0.0), 0.47) * hip_h


def frequency_from_froude(fr, hip_h: float = H_DOG, units_per_metre: float = 1.0):
    """Dog mocap fit: stride frequency ≈ 1.73 Hz · Fr^0.15, scaled by √(h_dog / h_hip)."""
    return 1.73 * np.power(np.maximum(fr, 1e-9), 0.15) * np.sqrt(H_DOG * units_per_metre / hip_h)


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


@dataclass(frozen=True)
class GaitParams:
    """Stride parameters of one gait at one speed.

    Attributes
    ----------
    gait : str.
    speed : units / s.
    froude : Fr = v² / (g h_hip).
    duty : duty factor used.
    frequency : stride frequency used, Hz.
    stride : stride length used, units (speed / frequency).
    stride_fit : the mocap fit's stride length 3.8 · Fr^0.47 · h_hip, for reference.
    stance : stance length duty · stride, units.
    stance_limited : bool, the stance was shortened to what the legs reach.
    """

    gait: str
    speed: float
    froude: float
    duty: float
    frequency: float
    stride: float
    stride_fit: float
    stance: float
    stance_limited: bool


class _Body:
    """Measurements of one skeleton that every gait frame uses."""

    def __init__(self, skeleton, units_per_metre: float) -> None:
        sk = skeleton
        self.sk = sk
        self.poser = LegPoser(sk)
        self.P0 = sk.world_positions()
        roots = [j for j, p in enumerate(sk.parents) if p < 0]
        if len(roots) != 1:
            raise ValueError(f"skeleton: expected one root joint, got {len(roots)}")
        self.root = roots[0]
        self.pelvis = sk.index("pelvis")
        self.upm = float(units_per_metre)
        self.hip_h = hip_height(sk)
        if not self.hip_h > 0:
            raise ValueError(f"skeleton: hip height is {self.hip_h}, expected > 0 (standing on y = 0?)")
        self.pelvis_h = float(self.P0[self.pelvis, 1])
        paws = [self.poser.chains[i].joints[3] for i in range(4)]
        rootj = [c.joints[0] for c in self.poser.chains]
        P = self.P0
        # Neutral foothold, in the rest (body) frame relative to the root: the paw's own
        # stance width, under its leg root fore and aft, so that a stance sweeps the leg
        # symmetrically about the vertical.
        self.paw_offset = P[paws] - P[self.root]
        self.paw_offset[:, 2] = P[rootj, 2] - P[self.root, 2]
        self.paw_offset[:, 1] = 0.0
        self.girdle_dz = float(np.mean(P[[rootj[1], rootj[3]], 2]) - np.mean(P[[rootj[0], rootj[2]], 2]))
        self.width = float(np.mean(P[[rootj[0], rootj[1]], 0]) - np.mean(P[[rootj[2], rootj[3]], 0]))
        self.leg_len = np.array([c.length for c in self.poser.chains])
        self.root_h = np.array([P[c.joints[0], 1] for c in self.poser.chains])
        # A leg that stands (nearly) straight cannot step: the body stands lower by
        # what puts every leg at most _MAX_STAND_EXTENSION of its length (0 for most rigs).
        self.stand_drop = float(max(0.0, (self.root_h - _MAX_STAND_EXTENSION * self.leg_len).max()))
        self.spine = [sk.index(n) for n in ("spine_1", "spine_2", "spine_3") if sk.has(n)]
        self.neck = [sk.index(n) for n in ("neck_base", "neck_upper") if sk.has(n)]
        self.head = sk.index("head") if sk.has("head") else None
        self.tail = sk.chain("tail_base", "tail_tip")[:-1] if sk.has("tail_base") and sk.has("tail_tip") else []

    def stance_cap(self, gait: str, reach_margin: float = 0.8) -> float:
        """Longest stance (units) the legs reach in ``gait``.

        The paw sweeps ± half a stance about the point under its leg root, with the
        root lowered by the gait's crouch (and the stand drop) and the leg at most
        ``reach_margin`` of straight; spine flex swings the shoulders about the pelvis,
        so that much reach is kept spare.
        """
        spec = GAITS[gait]
        h = self.root_h - self.stand_drop - spec.crouch * self.pelvis_h
        half = (reach_margin - spec.spine_flex) * np.sqrt(np.maximum(self.leg_len**2 - h**2, 0.0))
        return 2.0 * float(half.min())

    def params(self, gait: str, speed, reach_margin: float = 0.8) -> GaitParams:
        spec = GAITS[gait]
        v = float(speed)
        fr = float(froude(v, self.hip_h, self.upm))
        duty = float(np.clip(duty_from_froude(fr), *spec.duty_range))
        f = float(frequency_from_froude(fr, self.hip_h, self.upm))
        stride = v / f
        stance = duty * stride
        cap = self.stance_cap(gait, reach_margin)
        limited = stance > cap
        if limited:
            stance = cap
            stride = stance / duty
            f = v / stride
        return GaitParams(gait, v, fr, duty, f, stride, float(stride_from_froude(fr, self.hip_h)), stance, bool(limited))


def gait_params(skeleton, gait: str, speed: float, units_per_metre: float = 1.0) -> GaitParams:
    """Stride parameters for ``gait`` at ``speed`` (units/s, > 0) on ``skeleton``."""
    _check_speed(speed)
    return _Body(skeleton, units_per_metre).params(resolve_gait(gait), speed)


def _check_speed(v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"speed: expected a finite speed > 0 (units per second), got {v!r}")


@dataclass(frozen=True, eq=False)
class GaitResult:
    """A generated gait clip and what it was asked to do.

    Attributes
    ----------
    clip : Clip (root translation and rotation, every animated joint's rotation).
    times : (T,) float64 frame times, seconds.
    paw_targets : (T, 4, 3) world paw targets (LH, LF, RH, RF), skeleton units.
    contact : (T, 4) bool, the foot is planted (in stance).
    duty : (T,) float64 requested duty factor.
    offsets : (T, 4) float64 requested phase offsets (fraction of stride after LH touchdown).
    frequency : (T,) float64 stride frequency, Hz.
    gait : (T,) array of str, the dominant gait at each frame.
    params : GaitParams at t = 0.
    ik_residual : (T, 4) float64, paw distance from its target after IK, units.
    touchdowns : tuple of 4 (K,) arrays, touchdown times per leg, seconds.
    liftoffs : tuple of 4 (K,) arrays, lift-off times matching ``touchdowns``.
    """

    clip: Clip
    times: np.ndarray
    paw_targets: np.ndarray
    contact: np.ndarray
    duty: np.ndarray
    offsets: np.ndarray
    frequency: np.ndarray
    gait: np.ndarray
    params: GaitParams
    ik_residual: np.ndarray
    touchdowns: tuple = field(default=())
    liftoffs: tuple = field(default=())


# Body drop that keeps planted paws in reach: passes of IK (each lowers the body by what
# the planted paws still miss), the tolerance as a fraction of the shortest leg, and the
# half-width of the smoothing window in seconds.
_REACH_PASSES = 6
_REACH_TOL = 1e-7
_REACH_SMOOTH_S = 0.05
# Legs straighter than this at rest make the body stand lower in every gait.
_MAX_STAND_EXTENSION = 0.97


def _envelope(x: np.ndarray, w: int) -> np.ndarray:
    """A smooth curve at or above ``x`` (T,): the running maximum over ±w samples,
    then its running mean over the same window (every mean at t averages maxima
    that each cover t, so it never drops below x[t])."""
    pad = np.pad(x, w, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * w + 1)
    m = np.pad(win.max(axis=1), w, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(m, 2 * w + 1).mean(axis=1)


def _speed_profile(speed, duration: float):
    """Callable t → v from a float or a sequence of (time, speed) keys."""
    if isinstance(speed, (int, float)) and not isinstance(speed, bool):
        _check_speed(speed)
        v = float(speed)
        return (lambda t: np.full(np.shape(t), v)), True
    try:
        keys = np.asarray(speed, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"speed: expected a number or (time, speed) pairs, got {speed!r}") from None
    if keys.ndim != 2 or keys.shape[1] != 2 or keys.shape[0] < 1:
        raise ValueError(f"speed: expected (time, speed) pairs, got shape {keys.shape}")
    if (np.diff(keys[:, 0]) <= 0).any() or not np.isfinite(keys).all() or (keys[:, 1] <= 0).any():
        raise ValueError("speed: key times must increase and speeds be finite and > 0")
    return (lambda t: np.interp(t, keys[:, 0], keys[:, 1])), keys.shape[0] == 1 or np.ptp(keys[:, 1]) == 0


def _circ_lerp(a: np.ndarray, b: np.ndarray, w) -> np.ndarray:
    d = (b - a + 0.5) % 1.0 - 0.5
    return a + np.asarray(w)[..., None] * d


def _yaw(psi: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(psi, [0.0, 1.0, 0.0])).as_matrix()


def _axis_rot(angle: np.ndarray, axis) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, axis)).as_matrix()


def _tilt(normals: np.ndarray) -> np.ndarray:
    """Minimal rotations (…, 3, 3) taking +Y to each unit normal."""
    shp = normals.shape[:-1]
    n = normals.reshape(-1, 3)
    axis = np.cross([0.0, 1.0, 0.0], n)
    s = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(s, n[:, 1])
    rv = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None] * ang[:, None], 0.0)
    return Rotation.from_rotvec(rv).as_matrix().reshape(shp + (3, 3))


def generate_gait(skeleton, gait: str = "auto", speed=1.0, duration: float = 2.0, *, fps: float = 60.0,
                  path: Path | None = None, terrain: Terrain | None = None, in_place: bool = False,
                  name: str | None = None, blend_strides: float = 1.5, units_per_metre: float = 1.0,
                  look_at=None) -> GaitResult:
    """Generate a gait clip with planted feet, solved by leg IK every frame.

    Parameters
    ----------
    skeleton : Skeleton (reference or fitted), standing on y = 0 facing +Z.
    gait : a name of `GAITS` (or "gallop"), or "auto" to choose by Froude number
        with transitions blended over ``blend_strides`` strides.
    speed : float units/s (> 0), or a sequence of (time s, speed) keys for a ramp.
    duration : seconds (> 0). An in-place cycle is rounded to whole strides.
    fps : frames per second of the baked clip.
    path : Path the body root follows (default: straight ahead from where it stands).
    terrain : Terrain (default: the floor y = 0).
    in_place : bake a treadmill cycle that loops seamlessly (constant speed, straight
        path, flat ground); the clip's ``ground_velocity`` says how the ground moves.
    name : clip name (default: the gait's).
    blend_strides : strides (≥ 1) over which a gait change is blended.
    units_per_metre : skeleton units per metre, for g in the Froude number.
    look_at : None, a (3,) world point or a (T, 3) point per frame for the head to
        look at while it moves (neck and head turned by the rotation-limited look-at,
        on top of the gait's head bob).

    Returns
    -------
    GaitResult.
    """
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected seconds > 0, got {duration!r}")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 1 <= fps <= 1000):
        raise ValueError(f"fps: expected frames per second in [1, 1000], got {fps!r}")
    if not (isinstance(blend_strides, (int, float)) and blend_strides >= 1):
        raise ValueError(f"blend_strides: expected >= 1 stride, got {blend_strides!r}")
    if not (isinstance(units_per_metre, (int, float)) and units_per_metre > 0):
        raise ValueError(f"units_per_metre: expected > 0, got {units_per_metre!r}")
    if path is not None and not isinstance(path, Path):
        raise TypeError(f"path: expected a quadrig Path, got {type(path).__name__}")
    if terrain is not None and not isinstance(terrain, Terrain):
        raise TypeError(f"terrain: expected a quadrig Terrain, got {type(terrain).__name__}")
    if look_at is not None:
        look = np.asarray(look_at, dtype=np.float64)
        if look.shape[-1:] != (3,) or look.ndim > 2 or not np.isfinite(look).all():
            raise ValueError(f"look_at: expected a finite (3,) point or (T, 3) points, got shape {look.shape}")
    auto = isinstance(gait, str) and gait.strip().lower() == "auto"
    fixed = None if auto else resolve_gait(gait)
    vfun, constant = _speed_profile(speed, float(duration))
    body = _Body(skeleton, units_per_metre)
    path = Path.straight(0.0) if path is None else path
    if in_place:
        if not constant or path.kind != "straight" or terrain is not None:
            raise ValueError("in_place: a seamless cycle needs a constant speed, a straight path and flat ground "
                             "(terrain=None)")
    terrain = Terrain.flat(0.0) if terrain is None else terrain

    # -- gait parameters along a fine time grid, including a pre-roll and a tail ------
    v0, v1 = float(vfun(0.0)), float(vfun(duration))
    g0 = fixed or choose_gait(float(froude(v0, body.hip_h, body.upm)))
    p0 = body.params(g0, v0)
    n_frames = limits.check("frames", round(duration * fps) + 1, f"clip: {duration:g} s at {fps:g} fps")
    if in_place:
        limits.check("frames", duration * p0.frequency * fps, f"in-place clip: {duration:g} s of strides at {fps:g} fps")
        strides = max(1, int(round(duration * p0.frequency)))
        n_frames = max(2, int(round(strides / p0.frequency * fps))) + 1
        duration = (n_frames - 1) / fps
        f_loop = strides / duration
    times = np.arange(n_frames) / fps
    f_end = body.params(fixed or choose_gait(float(froude(v1, body.hip_h, body.upm))), v1).frequency
    pre, post = 3.0 / p0.frequency, 3.0 / f_end
    dtg = min(1.0 / (4 * fps), 1.0 / 480)
    limits.check("samples", (duration + pre + post) / dtg,
                 f"gait time grid: {duration:g} s plus {pre + post:g} s of run-up at {1 / dtg:g} samples/s")
    tg = np.arange(-pre, duration + post + dtg, dtg)
    vg = vfun(np.clip(tg, 0.0, duration))
    names = list(GAITS)
    weights = np.zeros((tg.size, len(names)))  # blend weight of each gait
    cache: dict[tuple[str, float], GaitParams] = {}

    def par(g, v):
        key = (g, round(float(v), 9))
        if key not in cache:
            cache[key] = body.params(g, v)
        return cache[key]

    cur, prev, w = g0, g0, 1.0
    dom = []
    for i, (t, v) in enumerate(zip(tg, vg)):
        if auto and t > 0:
            want = choose_gait(float(froude(v, body.hip_h, body.upm)), cur)
            if want != cur and w >= 1.0:
                prev, cur, w = cur, want, 0.0
        if w < 1.0:
            f = (1 - w) * par(prev, v).frequency + w * par(cur, v).frequency
            w = min(1.0, w + f * dtg / blend_strides)
        weights[i, names.index(cur)] += w
        weights[i, names.index(prev)] += 1.0 - w
        dom.append(cur if w >= 0.5 else prev)
    used = [k for k, n in enumerate(names) if weights[:, k].any()]

    def mixed(getter):
        return sum(weights[:, k] * np.array([getter(names[k], v) for v in vg]) for k in used) if len(used) > 1 \
            else np.array([getter(names[used[0]], v) for v in vg])

    dist = np.concatenate([[0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(tg))])
    dist -= np.interp(0.0, tg, dist)
    if in_place:
        dist = v0 * tg
    ps = path.at(dist)
    freq = mixed(lambda g, v: par(g, v).frequency)
    duty = mixed(lambda g, v: par(g, v).duty)
    # Blended (or accelerating) strides keep within reach too: shorter, quicker strides,
    # with some reach spare while the stride changes. On a turn the outer paws travel
    # further than the root: |v_paw| ≤ v · (1 + |κ| · r_paw), κ the path curvature.
    cap = mixed(lambda g, v: body.stance_cap(g)) * (0.9 if len(used) > 1 or not constant else 1.0)
    kappa = np.abs(np.gradient(ps.heading, dist)) if np.ptp(dist) > 0 else np.zeros_like(dist)
    v_paw = vg * (1.0 + kappa * float(np.linalg.norm(body.paw_offset, axis=1).max()))
    freq = np.maximum(freq, duty * v_paw / cap)
    if in_place:
        freq[:] = f_loop
    off = np.zeros((tg.size, 4))
    base = np.array(GAITS[names[used[0]]].offsets)
    if len(used) == 1:
        off[:] = base
    else:  # pairwise circular blend from the previous to the current gait
        for i in range(tg.size):
            ks = [k for k in used if weights[i, k] > 0]
            o = np.array(GAITS[names[ks[0]]].offsets)
            if len(ks) > 1:
                o = _circ_lerp(o, np.array(GAITS[names[ks[1]]].offsets), weights[i, ks[1]])
            off[i] = o
        off = np.unwrap(off * 2 * np.pi, axis=0) / (2 * np.pi)
    style = {a: mixed(lambda g, v, a=a: float(getattr(GAITS[g], a))) for a in
             ("lift", "heave", "spine_flex", "head_bob", "crouch", "tail_sway", "beats")}
    style["vault"] = mixed(lambda g, v: 1.0 if GAITS[g].vaulting else -1.0)

    # -- phase, footfall schedule ----------------------------------------------------
    phase = np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * np.diff(tg))])
    phase -= np.interp(0.0, tg, phase)
    psi = phase[:, None] - off  # leg i touches down when psi_i crosses an integer
    limits.check("samples", float(np.max(psi[-1] - psi[0])),
                 f"gait: footfalls per leg at speed {max(v0, v1):g} over {duration:g} s")
    if (np.diff(psi, axis=0) <= 0).any():
        raise ValueError("gait: the phase schedule is not monotonic; raise blend_strides")
    tds, los = [], []
    for i in range(4):
        k = np.arange(math.ceil(psi[0, i]), math.floor(psi[-1, i]) + 1)
        td = np.interp(k, psi[:, i], tg)
        lo = np.interp(k + np.interp(td, tg, duty), psi[:, i], tg)
        tds.append(td)
        los.append(lo)

    # -- body path and footholds ---------------------------------------------------------
    root_xz0 = body.P0[body.root, [0, 2]]
    start = path.at([0.0])
    xz = ps.xz - start.xz[0] + root_xz0
    head_g = ps.heading

    def neutral(i, t):
        """Neutral paw positions (N, 3) of leg i at times t and the heading there."""
        x = np.interp(t, tg, xz[:, 0])
        z = np.interp(t, tg, xz[:, 1])
        h = np.interp(t, tg, head_g)
        o = body.paw_offset[i]
        px = x + np.cos(h) * o[0] + np.sin(h) * o[2]
        pz = z - np.sin(h) * o[0] + np.cos(h) * o[2]
        return np.stack([px, terrain.height(px, pz), pz], axis=1), h

    T = n_frames
    targets = np.zeros((T, 4, 3))
    paw_yaw = np.zeros((T, 4))
    contact = np.zeros((T, 4), dtype=bool)
    load = np.zeros((T, 4))
    ground = np.zeros((T, 4))
    for i in range(4):
        td, lo = tds[i], los[i]
        F, Fh = neutral(i, 0.5 * (td + lo))
        k = np.searchsorted(td, times, side="right") - 1
        if (k < 0).any() or (k + 1 >= td.size).any():
            raise RuntimeError("gait: footfall schedule does not cover the clip")  # pre/post roll too short
        stance = times < lo[k]
        contact[:, i] = stance
        u_st = np.clip((times - td[k]) / (lo[k] - td[k]), 0.0, 1.0)
        load[:, i] = np.where(stance, np.sin(np.pi * u_st), 0.0)
        u = np.clip((times - lo[k]) / (td[k + 1] - lo[k]), 0.0, 1.0)
        m = u**3 * (10 - 15 * u + 6 * u * u)
        A, B = F[k], F[k + 1]
        hz = A + (B - A) * m[:, None]
        base_y = np.maximum(A[:, 1] + (B[:, 1] - A[:, 1]) * m, terrain.height(hz[:, 0], hz[:, 2]))
        lift = np.interp(times, tg, style["lift"]) * body.leg_len[i]
        sw = hz.copy()
        sw[:, 1] = base_y + lift * np.sin(np.pi * u)
        targets[:, i] = np.where(stance[:, None], A, sw)
        paw_yaw[:, i] = np.where(stance, Fh[k], Fh[k] + (Fh[k + 1] - Fh[k]) * m)
        ground[:, i] = np.where(stance, A[:, 1], A[:, 1] + (B[:, 1] - A[:, 1]) * m)

    # -- body: height, pitch, roll, flex, neck, tail ------------------------------------
    st = {a: np.interp(times, tg, s) for a, s in style.items()}
    duty_f = np.interp(times, tg, duty)
    mean_load = duty_f * 2.0 / np.pi
    hind_load = 0.5 * (load[:, 0] + load[:, 2]) - mean_load
    front_load = 0.5 * (load[:, 1] + load[:, 3]) - mean_load
    amp = st["heave"] * body.pelvis_h * st["vault"]
    heave_h = amp * hind_load
    heave_f = amp * front_load
    g_hind = 0.5 * (ground[:, 0] + ground[:, 2])
    g_front = 0.5 * (ground[:, 1] + ground[:, 3])
    g_left = 0.5 * (ground[:, 0] + ground[:, 1])
    g_right = 0.5 * (ground[:, 2] + ground[:, 3])
    phase_f = np.interp(times, tg, phase)
    psi_lh = np.interp(times, tg, psi[:, 0])
    flex = st["spine_flex"] * np.cos(2 * np.pi * psi_lh)
    pitch = -np.arctan2((g_front + heave_f) - (g_hind + heave_h), body.girdle_dz) - 0.5 * flex
    roll = np.arctan2(g_left - g_right, max(body.width, 1e-9)) + 0.03 * (
        (load[:, 0] + load[:, 1]) - (load[:, 2] + load[:, 3])) * 0.5
    root_y = body.P0[body.root, 1] + g_hind + heave_h - st["crouch"] * body.pelvis_h - body.stand_drop
    heading = np.interp(times, tg, head_g)

    R_loc = rest_local_matrices(skeleton, T)
    R_loc[:, body.root] = _yaw(heading) @ R_loc[:, body.root]
    pr = Rotation.from_rotvec(np.stack([pitch, np.zeros(T), roll], axis=1)).as_matrix()
    if body.pelvis == body.root:  # no separate root joint: pitch and roll inside the yaw
        R_loc[:, body.root] = _yaw(heading) @ pr @ quat_to_matrix(skeleton.rotations[body.root])
    else:
        R_loc[:, body.pelvis] = pr @ R_loc[:, body.pelvis]
    for j in body.spine:
        R_loc[:, j] = _axis_rot(flex / len(body.spine), [1, 0, 0]) @ R_loc[:, j]
    body_pitch = pitch + flex
    if body.neck:
        bob = st["head_bob"] * front_load / np.maximum(mean_load, 1e-3) * 0.5
        steady = -0.6 * body_pitch / len(body.neck)
        for j in body.neck:
            R_loc[:, j] = _axis_rot(steady + bob / len(body.neck), [1, 0, 0]) @ R_loc[:, j]
    if body.tail:
        n = len(body.tail)
        yaw_rate = np.gradient(heading, times) if T > 1 else np.zeros(T)
        for kk, j in enumerate(body.tail):
            lag = 0.12 * (kk + 1)
            tp = -0.08 * np.sin(2 * np.pi * (st["beats"] * phase_f - lag))
            ty = st["tail_sway"] * np.sin(2 * np.pi * (phase_f - lag)) / n - 0.1 * yaw_rate * (kk + 1) / n
            R_loc[:, j] = Rotation.from_rotvec(np.stack([tp / n, ty, np.zeros(T)], axis=1)).as_matrix() @ R_loc[:, j]
    t_loc = np.broadcast_to(skeleton.translations, (T,) + skeleton.translations.shape).copy()
    t_loc[:, body.root, 0] = np.interp(times, tg, xz[:, 0])
    t_loc[:, body.root, 2] = np.interp(times, tg, xz[:, 1])
    t_loc[:, body.root, 1] = root_y
    ground_velocity = np.zeros(3)
    if in_place:  # treadmill: the ground moves back under a body that stays put
        fwd = np.array([math.sin(heading[0]), 0.0, math.cos(heading[0])])
        shift = (t_loc[:, body.root] - t_loc[:1, body.root]) * [1.0, 0.0, 1.0]
        t_loc[:, body.root] -= shift
        targets -= shift[:, None, :]
        ground_velocity = -v0 * fwd

    if look_at is not None:
        goal = np.broadcast_to(look, (T, 3)) if look.ndim == 1 else look
        if goal.shape != (T, 3):
            raise ValueError(f"look_at: expected (3,) or ({T}, 3) points (one per frame), got shape {look.shape}")
        if in_place:
            goal = goal - shift
        look_at_frames(skeleton, R_loc, t_loc, goal)
    R_w, P_w = forward_kinematics(skeleton, R_loc, t_loc)
    rot = _yaw(paw_yaw.ravel()).reshape(T, 4, 3, 3)
    if not terrain.is_flat:
        rot = _tilt(terrain.normal(targets[..., 0], targets[..., 2])) @ rot
    # Planted paws must stay on their footholds. Where heave, pitch or a leg that stands
    # (nearly) straight at rest puts a planted paw out of reach, the body comes down by
    # just enough, smoothly. Every joint moves with the root, so a drop shifts the world
    # positions as they are (the legs, which the IK overwrites, included).
    drop = np.zeros(T)
    tol = _REACH_TOL * body.leg_len.min()
    for k in range(_REACH_PASSES):
        ik = body.poser.pose(R_w, P_w, targets, paw_rotation=rot)
        resid = np.stack([r.residual for r in ik], axis=1)
        short = np.where(contact, resid, 0.0).max(axis=1)
        if short.max() <= tol or k == _REACH_PASSES - 1:
            break
        more = _envelope(np.where(short > 0.0, short + tol, 0.0), max(1, int(round(_REACH_SMOOTH_S * fps))))
        drop += more
        P_w[..., 1] -= more[:, None]
    t_loc[:, body.root, 1] -= drop
    R_l = local_from_world(skeleton, R_w)
    poses = Poses(t_loc, matrices_to_quats(R_l))
    clip = bake_clip(name or (fixed or "auto"), skeleton, poses, fps, translated=[skeleton.names[body.root]],
                     ground_velocity=ground_velocity, loop=in_place)
    return GaitResult(
        clip, times, targets, contact, duty_f, np.stack([np.interp(times, tg, off[:, i]) % 1.0 for i in range(4)], 1),
        np.interp(times, tg, freq), np.array([dom[int(np.clip(np.searchsorted(tg, t), 0, tg.size - 1))] for t in times]),
        p0, resid, tuple(tds), tuple(los))

