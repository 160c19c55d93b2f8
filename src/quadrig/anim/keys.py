"""Keyframed IK targets (the paper's §3.3): a JSON spec, interpolated, solved per frame, baked.

The paper animated each fitted skeleton by keying IK targets in Blender. Here the
keys live in a JSON document::

    {
      "format_version": 1,
      "name": "stretch",                  # clip name (optional)
      "fps": 30,                          # frame rate of the baked clip (optional, 30)
      "duration": 2.0,                    # seconds (optional: the last key time)
      "interpolation": "smooth",          # "smooth" (monotone cubic) or "linear"
      "body": [{"time": 0, "offset": [0, 0, 0], "rotation": [0, 0, 0]}, ...],
      "paws": {"LF": [{"time": 0, "position": [x, y, z]}, ...], "hind_paw_r": [...]},
      "look_at": [{"time": 0, "position": [x, y, z]}, ...],
      "tail": [{"time": 0, "position": [x, y, z]}, ...]
    }

Units are the skeleton's; the frame is quadrig's (+Y up, +Z forward); ``quadrig
animate`` reads the positions in the rig file's frame (`keys_to_canonical`). ``body``
keys move the root by ``offset`` (from its rest translation) and turn the body
about the pelvis by ``rotation`` = [pitch about +X, yaw about +Y, roll about +Z] in
degrees (applied as R = R_y · R_x · R_z). Paws are keyed by leg (``LH``, ``LF``,
``RH``, ``RF``) or by paw joint name, at world positions; a paw without keys stays
where it stands in the rest pose. ``look_at`` turns the neck and head towards a
world point (a rotation-limited look-at); ``tail`` pulls the tail tip towards a
world point (FABRIK with bend limits between tail bones). Every list is optional, keys hold their value before the first and
after the last time, and each frame is solved by the leg IK and the look-at.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import limits
from ..ik.chain import fabrik
from ..ik.leg import LEGS
from ..files.json_file import read_json
from .clip import Clip, bake_clip
from .pose import (
    LegPoser, Poses, aim_chain, forward_kinematics, local_from_world, look_at_frames, matrices_to_quats,
    rest_local_matrices,
)

__all__ = ["KeySpec", "KeysResult", "bake_keys", "keys_from_json", "load_keys", "keys_to_canonical"]

FORMAT_VERSION = 1
_TOP = ("format_version", "name", "fps", "duration", "interpolation", "body", "paws", "look_at", "tail")
_TAIL_BEND = 0.6  # radians between consecutive tail bones
_NECK_TURN = 0.7  # radians each neck joint may turn from its pose for a look-at
_TAIL_TOL = 1e-3  # tail tip reach tolerance, fraction of the tail length (FABRIK converges slowly when curled)
_PAW_ALIASES = {v[3]: k for k, v in LEGS.items()}


@dataclass(frozen=True, eq=False)
class KeySpec:
    """A validated keyframe spec (see the module docstring). Times are seconds.

    Attributes
    ----------
    name : str.
    fps : float.
    duration : float.
    interpolation : "smooth" or "linear".
    body : None or (times (K,), offsets (K, 3), rotations (K, 3) degrees).
    paws : dict leg key ("LH", …) → (times (K,), positions (K, 3)).
    look_at : None or (times (K,), positions (K, 3)).
    tail : None or (times (K,), positions (K, 3)), targets of the tail tip.
    """

    name: str
    fps: float
    duration: float
    interpolation: str
    body: tuple | None
    paws: dict
    look_at: tuple | None
    tail: tuple | None = None


def _num(v, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"{where}: expected a number > 0, got {v!r}")
    return float(v)


def _vec3(v, where: str) -> list[float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{where}: expected a list of 3 numbers, got {v!r}")
    return [_num(x, f"{where}[{i}]") for i, x in enumerate(v)]


def _track(keys, where: str, fields: dict) -> tuple:
    """(times, *arrays) of a key list; ``fields`` maps field → (required, default)."""
    if not isinstance(keys, list) or not keys:
        raise ValueError(f"{where}: expected a non-empty list of keys, got {keys!r}")
    times, cols = [], {f: [] for f in fields}
    for k, key in enumerate(keys):
        w = f"{where}[{k}]"
        if not isinstance(key, dict):
            raise ValueError(f"{w}: expected an object with 'time' and {list(fields)}, got {key!r}")
        unknown = set(key) - {"time"} - set(fields)
        if unknown:
            raise ValueError(f"{w}: unknown field(s) {sorted(unknown)}; expected 'time' and {list(fields)}")
        if "time" not in key:
            raise ValueError(f"{w}: missing 'time' (seconds)")
        t = _num(key["time"], f"{w}.time")
        if t < 0:
            raise ValueError(f"{w}.time: expected seconds >= 0, got {t}")
        if times and t <= times[-1]:
            raise ValueError(f"{w}.time: key times must increase, got {t} after {times[-1]}")
        times.append(t)
        for f, (required, default) in fields.items():
            if f not in key:
                if required:
                    raise ValueError(f"{w}: missing '{f}' (a list of 3 numbers)")
                cols[f].append(default)
            else:
                cols[f].append(_vec3(key[f], f"{w}.{f}"))
    return (np.array(times),) + tuple(np.array(cols[f], dtype=np.float64) for f in fields)


def keys_from_json(doc, name: str = "keys") -> KeySpec:
    """Validate a parsed spec; raises ``ValueError`` naming the offending field."""
    if not isinstance(doc, dict):
        raise ValueError(f"keys: expected a JSON object at the top level, got {type(doc).__name__}")
    unknown = set(doc) - set(_TOP)
    if unknown:
        raise ValueError(f"keys: unknown field(s) {sorted(unknown)}; known: {list(_TOP)}")
    if doc.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
        raise ValueError(f"keys.format_version: expected {FORMAT_VERSION}, got {doc.get('format_version')!r}")
    nm = doc.get("name", name)
    if not isinstance(nm, str) or not nm:
        raise ValueError(f"keys.name: expected a non-empty string, got {nm!r}")
    fps = _num(doc.get("fps", 30), "keys.fps", positive=True)
    if fps > 1000:
        raise ValueError(f"keys.fps: expected at most 1000 frames per second, got {fps}")
    interp = doc.get("interpolation", "smooth")
    if interp not in ("smooth", "linear"):
        raise ValueError(f"keys.interpolation: expected 'smooth' or 'linear', got {interp!r}")
    body = None
    if "body" in doc:
        body = _track(doc["body"], "keys.body", {"offset": (False, [0.0, 0.0, 0.0]),
                                                  "rotation": (False, [0.0, 0.0, 0.0])})
    paws = {}
    pdoc = doc.get("paws", {})
    if not isinstance(pdoc, dict):
        raise ValueError(f"keys.paws: expected an object of leg → key list, got {type(pdoc).__name__}")
    for leg, keys in pdoc.items():
        key = _PAW_ALIASES.get(leg, leg)
        if key not in LEGS:
            raise ValueError(f"keys.paws: unknown leg {leg!r}; expected one of {list(LEGS)} or {list(_PAW_ALIASES)}")
        if key in paws:
            raise ValueError(f"keys.paws: leg {key} is keyed twice (as {leg!r} and its other name)")
        paws[key] = _track(keys, f"keys.paws.{leg}", {"position": (True, None)})
    look = _track(doc["look_at"], "keys.look_at", {"position": (True, None)}) if "look_at" in doc else None
    tail = _track(doc["tail"], "keys.tail", {"position": (True, None)}) if "tail" in doc else None
    last = max([0.0] + [tr[0][-1] for tr in [body, look, tail, *paws.values()] if tr is not None])
    duration = _num(doc["duration"], "keys.duration", positive=True) if "duration" in doc else last
    if duration <= 0:
        raise ValueError("keys: no key after time 0 and no 'duration'; give 'duration' in seconds")
    return KeySpec(nm, fps, duration, interp, body, paws, look, tail)


def load_keys(path) -> KeySpec:
    """Read and validate a keyframe spec file (the clip name defaults to the file stem)."""
    path = Path(path)
    doc = read_json(path, "keys file")
    try:
        return keys_from_json(doc, name=path.stem)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def keys_to_canonical(spec: KeySpec, frame) -> KeySpec:
    """``spec`` with positions written in a rig's file frame moved into its canonical frame.

    Points (paws, look-at, tail) map as p ↦ Rᵀ(p − origin), body offsets as v ↦ Rᵀv;
    body rotations are the body's own and stay. ``frame`` is a `CanonicalFrame`.
    """
    if frame.is_identity:
        return spec
    R, o = frame.R_file_canon, frame.origin

    def pts(tr):
        return None if tr is None else (tr[0], (tr[1] - o) @ R)

    body = None if spec.body is None else (spec.body[0], spec.body[1] @ R, spec.body[2])
    return dataclasses.replace(spec, body=body, paws={k: pts(v) for k, v in spec.paws.items()},
                               look_at=pts(spec.look_at), tail=pts(spec.tail))


def _interp(times: np.ndarray, values: np.ndarray, t: np.ndarray, smooth: bool) -> np.ndarray:
    """Values (K, 3) keyed at ``times`` sampled at ``t`` (held outside the keys)."""
    if times.size == 1:
        return np.broadcast_to(values[0], (t.size, 3)).copy()
    tc = np.clip(t, times[0], times[-1])
    if smooth:
        from scipy.interpolate import PchipInterpolator  # scipy.interpolate is slow to import: only for smooth keys

        return PchipInterpolator(times, values, axis=0)(tc)
    return np.stack([np.interp(tc, times, values[:, k]) for k in range(3)], axis=1)


@dataclass(frozen=True, eq=False)
class KeysResult:
    """A baked keyframe spec.

    Attributes
    ----------
    clip : Clip.
    times : (T,) seconds.
    paw_targets : (T, 4, 3) world paw targets (LH, LF, RH, RF).
    reached : bool, every IK target (paws, look-at, tail tip) of every frame was met within
        its solver's tolerance.
    residual : float, the worst paw or tail-tip distance from its target (units).
    paw_reached : (T, 4) bool, the leg IK reached its target.
    paw_residual : (T, 4) float64, paw distance from its target (units).
    look_reached : None or (T,) bool, the look-at reached its target.
    tail_reached : None or (T,) bool, the tail tip reached its target.
    """

    clip: Clip
    times: np.ndarray
    paw_targets: np.ndarray
    reached: bool
    residual: float
    paw_reached: np.ndarray
    paw_residual: np.ndarray
    look_reached: np.ndarray | None
    tail_reached: np.ndarray | None = None


def bake_keys(skeleton, spec: KeySpec, fps: float | None = None) -> KeysResult:
    """Interpolate ``spec``, solve the legs (and the look-at) every frame, bake a clip.

    Parameters
    ----------
    skeleton : Skeleton (reference or fitted), standing on y = 0 facing +Z.
    spec : KeySpec from `keys_from_json` / `load_keys`.
    fps : frame rate overriding the spec's.
    """
    if not isinstance(spec, KeySpec):
        raise TypeError(f"spec: expected a KeySpec, got {type(spec).__name__}")
    rate = spec.fps if fps is None else _num(fps, "fps", positive=True)
    n = limits.check("frames", math.floor(spec.duration * rate + 1e-9) + 1,
                     f"keys: {spec.duration:g} s at {rate:g} fps")
    t = np.arange(n) / rate
    smooth = spec.interpolation == "smooth"
    poser = LegPoser(skeleton)
    P0 = skeleton.world_positions()
    roots = [j for j, p in enumerate(skeleton.parents) if p < 0]
    if len(roots) != 1:
        raise ValueError(f"skeleton: expected one root joint, got {len(roots)}")
    root, pelvis = roots[0], skeleton.index("pelvis")
    R_loc = rest_local_matrices(skeleton, n)
    t_loc = np.broadcast_to(skeleton.translations, (n,) + skeleton.translations.shape).copy()
    yaw = np.zeros(n)
    if spec.body is not None:
        bt, off, rot = spec.body
        t_loc[:, root] += _interp(bt, off, t, smooth)
        ang = np.radians(_interp(bt, rot, t, smooth))
        yaw = ang[:, 1]
        R_b = Rotation.from_euler("YXZ", ang[:, [1, 0, 2]]).as_matrix()
        R_loc[:, pelvis] = R_b @ R_loc[:, pelvis]
    look_ok = None
    if spec.look_at is not None:
        goal = _interp(spec.look_at[0], spec.look_at[1], t, smooth)
        look_ok = look_at_frames(skeleton, R_loc, t_loc, goal, max_angle=_NECK_TURN)
    tail_ok = None
    if spec.tail is not None:
        chain = skeleton.chain("tail_base", "tail_tip")
        R_w, P_w = forward_kinematics(skeleton, R_loc, t_loc)
        goal = _interp(spec.tail[0], spec.tail[1], t, smooth)
        base = skeleton.parents[chain[0]]
        tail_ok = np.zeros(n, dtype=bool)
        tail_resid = np.zeros(n)
        for k in range(n):
            pts = P_w[k, chain]
            res = fabrik(pts, goal[k], max_bend=_TAIL_BEND, base_direction=pts[0] - P_w[k, base],
                         tol=_TAIL_TOL * float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()))
            aim_chain(skeleton, R_loc[k], R_w[k, base], chain, res.positions)
            tail_ok[k] = res.reached
            tail_resid[k] = res.residual
    R_w, P_w = forward_kinematics(skeleton, R_loc, t_loc)
    targets = np.empty((n, 4, 3))
    for i, key in enumerate(LEGS):
        rest = P0[poser.chains[i].joints[3]]
        targets[:, i] = _interp(*spec.paws[key], t, smooth) if key in spec.paws else rest
    paw_rot = np.broadcast_to(Rotation.from_rotvec(np.outer(yaw, [0.0, 1.0, 0.0])).as_matrix()[:, None],
                              (n, 4, 3, 3))
    ik = poser.pose(R_w, P_w, targets, paw_rotation=paw_rot)
    poses = Poses(t_loc, matrices_to_quats(local_from_world(skeleton, R_w)))
    clip = bake_clip(spec.name, skeleton, poses, rate, translated=[skeleton.names[root]])
    ok, resid = np.stack([r.reached for r in ik], axis=1), np.stack([r.residual for r in ik], axis=1)
    reached = bool(ok.all()) and all(x is None or bool(x.all()) for x in (look_ok, tail_ok))
    worst = max(float(resid.max(initial=0.0)), float(tail_resid.max(initial=0.0)) if tail_ok is not None else 0.0)
    return KeysResult(clip, t, targets, reached, worst, ok, resid, look_ok, tail_ok)
