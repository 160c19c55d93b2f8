"""`Clip` and `Track`: baked animation as flat keyframe arrays, one track per glTF channel.

The layout is three.js's ``AnimationClip(name, duration, tracks)`` /
``KeyframeTrack(name, times, values, interpolation)``: each `Track` maps one-to-one
onto a glTF animation channel (target node + path) and its sampler (input times,
output values, interpolation). Rotation values are unit quaternions xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .pose import Poses

__all__ = ["Clip", "Track", "bake_clip", "INTERPOLATIONS", "PATHS"]

#: Track paths and the width of their values.
PATHS: dict[str, int] = {"translation": 3, "rotation": 4}
INTERPOLATIONS: tuple[str, ...] = ("LINEAR", "STEP")


@dataclass(frozen=True, eq=False)
class Track:
    """Keyframes of one joint property.

    Attributes
    ----------
    joint : str, joint (glTF node) name.
    path : "translation" (local, skeleton units) or "rotation" (local, xyzw).
    times : (K,) float64 seconds, strictly increasing, ≥ 0.
    values : (K, 3) or (K, 4) float64.
    interpolation : "LINEAR" (lerp; slerp for rotations) or "STEP".
    """

    joint: str
    path: str
    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"

    def __post_init__(self) -> None:
        if not isinstance(self.joint, str) or not self.joint:
            raise TypeError(f"Track.joint: expected a joint name, got {self.joint!r}")
        if self.path not in PATHS:
            raise ValueError(f"Track.path: expected one of {list(PATHS)}, got {self.path!r}")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"Track.interpolation: expected one of {list(INTERPOLATIONS)}, got {self.interpolation!r}")
        t = np.array(self.times, dtype=np.float64)
        v = np.array(self.values, dtype=np.float64)
        k = PATHS[self.path]
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"Track {self.joint}.{self.path}: times must be a non-empty 1-D array, got shape {t.shape}")
        if v.shape != (t.size, k):
            raise ValueError(f"Track {self.joint}.{self.path}: values must have shape ({t.size}, {k}), got {v.shape}")
        if not (np.isfinite(t).all() and np.isfinite(v).all()):
            raise ValueError(f"Track {self.joint}.{self.path}: non-finite times or values")
        if t[0] < 0 or (np.diff(t) <= 0).any():
            raise ValueError(f"Track {self.joint}.{self.path}: times must be >= 0 and strictly increasing")
        if self.path == "rotation":
            n = np.linalg.norm(v, axis=1)
            if np.abs(n - 1.0).max() > 1e-6:
                raise ValueError(f"Track {self.joint}.rotation: quaternions must be unit length (worst {n.max():.6g})")
        t.flags.writeable = False
        v.flags.writeable = False
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)

    def sample(self, times) -> np.ndarray:
        """Values at ``times`` (seconds; clamped to the key range), (N, 3) or (N, 4)."""
        t = np.clip(np.asarray(times, dtype=np.float64), self.times[0], self.times[-1])
        K = self.times.size
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, K - 1)
        if self.interpolation == "STEP" or K == 1:
            return self.values[i].copy()
        i = np.minimum(i, K - 2)
        u = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        a, b = self.values[i], self.values[i + 1]
        if self.path == "translation":
            return a + u[:, None] * (b - a)
        # slerp on the short arc, as glTF players do
        dot = np.einsum("ij,ij->i", a, b)
        b = np.where(dot[:, None] < 0, -b, b)
        rel = Rotation.from_quat(a).inv() * Rotation.from_quat(b)
        return (Rotation.from_quat(a) * Rotation.from_rotvec(rel.as_rotvec() * u[:, None])).as_quat()


@dataclass(frozen=True, eq=False)
class Clip:
    """A named animation clip.

    Attributes
    ----------
    name : str.
    duration : float seconds (the last key time; a looping clip's last key repeats its first).
    tracks : tuple of Track.
    ground_velocity : (3,) float64, world units per second. Zero for root motion; for
        an in-place (treadmill) cycle, the velocity of the ground under the animal,
        so metrics can tell planted feet from sliding ones.
    loop : bool, whether the clip is a seamless cycle (last pose = first pose).
    """

    name: str
    duration: float
    tracks: tuple[Track, ...]
    ground_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    loop: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"Clip.name: expected a non-empty string, got {self.name!r}")
        tracks = tuple(self.tracks)
        if not tracks or not all(isinstance(t, Track) for t in tracks):
            raise TypeError("Clip.tracks: expected a non-empty sequence of Track")
        seen = set()
        for tr in tracks:
            if (tr.joint, tr.path) in seen:
                raise ValueError(f"Clip {self.name!r}: two tracks animate {tr.joint}.{tr.path}")
            seen.add((tr.joint, tr.path))
        d = float(self.duration)
        if not np.isfinite(d) or d < 0:
            raise ValueError(f"Clip.duration: expected a finite number >= 0 seconds, got {self.duration!r}")
        g = np.array(self.ground_velocity, dtype=np.float64)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ValueError(f"Clip.ground_velocity: expected a finite (3,) vector, got {self.ground_velocity!r}")
        g.flags.writeable = False
        object.__setattr__(self, "tracks", tracks)
        object.__setattr__(self, "duration", d)
        object.__setattr__(self, "ground_velocity", g)

    @property
    def joints(self) -> list[str]:
        return sorted({t.joint for t in self.tracks})

    def times(self) -> np.ndarray:
        """Union of all key times (seconds), sorted."""
        return np.unique(np.concatenate([t.times for t in self.tracks]))

    def sample(self, skeleton, times=None) -> Poses:
        """Local poses of ``skeleton`` at ``times`` (default: every key time).

        Joints without a track keep their rest local transform. Raises ``ValueError``
        when a track names a joint that the skeleton lacks.
        """
        t = self.times() if times is None else np.atleast_1d(np.asarray(times, dtype=np.float64))
        T, J = t.size, skeleton.num_joints
        trans = np.broadcast_to(skeleton.translations, (T, J, 3)).copy()
        rots = np.broadcast_to(skeleton.rotations, (T, J, 4)).copy()
        for tr in self.tracks:
            if not skeleton.has(tr.joint):
                raise ValueError(f"clip {self.name!r}: track joint {tr.joint!r} is not in the skeleton")
            j = skeleton.index(tr.joint)
            (trans if tr.path == "translation" else rots)[:, j] = tr.sample(t)
        return Poses(trans, rots)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along axis 0 so consecutive keys lie on the same hemisphere."""
    q = q.copy()
    dots = np.einsum("t...i,t...i->t...", q[1:], q[:-1])
    flip = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flip[..., None]
    return q


def bake_clip(name: str, skeleton, poses: Poses, fps: float, *, translated=None, ground_velocity=None,
              loop: bool = False, every_joint: bool = True, tol: float = 1e-9) -> Clip:
    """Bake a pose sequence sampled at ``fps`` into a Clip.

    Parameters
    ----------
    name : str, the clip name.
    skeleton : Skeleton the poses belong to.
    poses : Poses, T frames at times ``k / fps``.
    fps : float, frames per second (> 0).
    translated : None or iterable of joint names whose translation is animated.
        Default: the skeleton roots, plus any joint whose translation leaves its rest
        value by more than ``tol``.
    ground_velocity : None or (3,), see `Clip.ground_velocity`.
    loop : bool, mark the clip as a seamless cycle.
    every_joint : bool, give every joint a rotation track, moved or not. Players that
        keep a channel's last value when the next clip does not key it (Blender's
        actions) then show each clip exactly; False keys only the joints that move.
    tol : float, skeleton units / quaternion distance below which a joint counts as
        unanimated (with ``every_joint=False`` it gets no track, unless it is a root).

    Returns
    -------
    Clip with rotation tracks and translation tracks for ``translated``, every track
    keyed at every frame, LINEAR.
    """
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive number of frames per second, got {fps!r}")
    T = poses.num_frames
    J = skeleton.num_joints
    if poses.translations.shape[1] != J:
        raise ValueError(f"poses: expected {J} joints (the skeleton's), got {poses.translations.shape[1]}")
    if T < 1:
        raise ValueError("poses: expected at least one frame, got 0")
    times = np.arange(T) / float(fps)
    q = _continuous(poses.rotations)
    roots = [j for j, p in enumerate(skeleton.parents) if p < 0]
    if translated is None:
        moved = np.abs(poses.translations - skeleton.translations).max(axis=(0, 2)) > tol
        tj = sorted(set(roots) | set(np.flatnonzero(moved).tolist()))
    else:
        tj = [skeleton.index(n) for n in translated]
    rest_q = skeleton.rotations
    turned = (1.0 - np.abs(np.einsum("tji,ji->tj", q, rest_q))).max(axis=0) > tol
    if every_joint:
        turned[:] = True
    tracks = []
    for j in range(J):
        if j in tj:
            tracks.append(Track(skeleton.names[j], "translation", times, poses.translations[:, j]))
        if turned[j] or j in roots:
            tracks.append(Track(skeleton.names[j], "rotation", times, q[:, j]))
    return Clip(name, float(times[-1]), tuple(tracks),
                np.zeros(3) if ground_velocity is None else ground_velocity, loop)
