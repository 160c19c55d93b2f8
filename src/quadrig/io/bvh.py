"""BVH (Biovision hierarchy) export of clips, and a small parser to read them back.

The hierarchy is the skeleton's: OFFSETs are the rest local translations (skeleton
units times ``scale``), the root has six channels (position, then rotation) and
every other joint three rotation channels, ``Zrotation Xrotation Yrotation`` (the
local rotation R = Rz · Rx · Ry, degrees). A leaf joint ends in an ``End Site`` of
zero length so that every skeleton joint stays a named BVH joint. The frame is
quadrig's (+Y up, +Z forward), which is also BVH's usual one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..anim.clip import Clip
from ..files.atomic import atomic_write_text

__all__ = ["BvhData", "bvh_text", "parse_bvh", "read_bvh", "write_bvh"]

_ROT = ("Zrotation", "Xrotation", "Yrotation")
_POS = ("Xposition", "Yposition", "Zposition")


def bvh_text(clip: Clip, skeleton, fps: float | None = None, scale: float = 1.0) -> str:
    """The BVH document of ``clip`` on ``skeleton``.

    Parameters
    ----------
    clip : Clip animating ``skeleton``'s joints.
    skeleton : Skeleton (names, parents, rest translations).
    fps : frame rate to resample at; default the clip's own key rate.
    scale : factor applied to offsets and root positions (for example 100 for
        metres → centimetres).
    """
    if not isinstance(clip, Clip):
        raise TypeError(f"clip: expected a Clip, got {type(clip).__name__}")
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale: expected a positive number, got {scale!r}")
    keys = clip.times()
    if fps is None:
        times = keys
        rate = 1.0 / float(np.diff(keys).mean()) if keys.size > 1 else 30.0
    else:
        if not (isinstance(fps, (int, float)) and fps > 0):
            raise ValueError(f"fps: expected a positive frame rate, got {fps!r}")
        rate = float(fps)
        times = np.arange(int(np.floor(clip.duration * rate + 1e-9)) + 1) / rate
    poses = clip.sample(skeleton, times)
    children = {j: [] for j in range(skeleton.num_joints)}
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(j)
    lines, order = ["HIERARCHY"], []

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        root = skeleton.parents[j] < 0
        lines.append(f"{ind}{'ROOT' if root else 'JOINT'} {skeleton.names[j]}")
        lines.append(f"{ind}{{")
        off = skeleton.translations[j] * scale
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        ch = (_POS + _ROT) if root else _ROT
        lines.append(f"{ind}  CHANNELS {len(ch)} {' '.join(ch)}")
        order.append(j)
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET 0.000000 0.000000 0.000000", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    for j, p in enumerate(skeleton.parents):
        if p < 0:
            emit(j, 0)
    T = times.size
    eul = Rotation.from_quat(poses.rotations.reshape(-1, 4)).as_euler("ZXY", degrees=True).reshape(T, -1, 3)
    cols = []
    for j in order:
        if skeleton.parents[j] < 0:
            cols.append(poses.translations[:, j] * scale)
        cols.append(eul[:, j])
    data = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / rate:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def write_bvh(path, clip: Clip, skeleton, fps: float | None = None, scale: float = 1.0, inputs=()) -> None:
    """Write ``clip`` as a BVH file atomically (see `bvh_text`)."""
    atomic_write_text(path, bvh_text(clip, skeleton, fps, scale), inputs=inputs)


@dataclass(frozen=True, eq=False)
class BvhData:
    """A parsed BVH file.

    Attributes
    ----------
    names : tuple of str, joint names in file order (End Sites excluded).
    parents : tuple of int, parent index per joint, -1 for roots.
    offsets : (J, 3) float64.
    channels : tuple of tuples of str, each joint's channel names.
    frame_time : float seconds.
    motion : (F, C) float64, one row per frame, C = total channel count.
    """

    names: tuple
    parents: tuple
    offsets: np.ndarray
    channels: tuple
    frame_time: float
    motion: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])


def parse_bvh(text: str) -> BvhData:
    """Parse a BVH document; raises ``ValueError`` saying what is wrong and where."""
    tokens = text.split()
    i = 0

    def take(expect=None):
        nonlocal i
        if i >= len(tokens):
            raise ValueError(f"BVH: unexpected end of file (expected {expect or 'more'})")
        tok = tokens[i]
        i += 1
        if expect is not None and tok != expect:
            raise ValueError(f"BVH: expected {expect!r} at token {i}, got {tok!r}")
        return tok

    take("HIERARCHY")
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    while tokens[i] != "MOTION":
        tok = take()
        if tok in ("ROOT", "JOINT"):
            names.append(take())
            parents.append(stack[-1] if stack else -1)
            take("{")
            take("OFFSET")
            offsets.append([float(take()) for _ in range(3)])
            take("CHANNELS")
            n = int(take())
            channels.append(tuple(take() for _ in range(n)))
            stack.append(len(names) - 1)
        elif tok == "End":
            take("Site")
            take("{")
            take("OFFSET")
            for _ in range(3):
                float(take())
            take("}")
        elif tok == "}":
            if not stack:
                raise ValueError(f"BVH: unbalanced '}}' at token {i}")
            stack.pop()
        else:
            raise ValueError(f"BVH: unexpected token {tok!r} at token {i} in HIERARCHY")
        if i >= len(tokens):
            raise ValueError("BVH: no MOTION section")
    take("MOTION")
    take("Frames:")
    frames = int(take())
    take("Frame")
    take("Time:")
    ft = float(take())
    C = sum(len(c) for c in channels)
    vals = tokens[i:]
    if len(vals) != frames * C:
        raise ValueError(f"BVH: expected {frames} frames × {C} channels = {frames * C} values, got {len(vals)}")
    motion = np.array(vals, dtype=np.float64).reshape(frames, C) if frames else np.zeros((0, C))
    return BvhData(tuple(names), tuple(parents), np.array(offsets), tuple(channels), ft, motion)


def read_bvh(path) -> BvhData:
    """Parse a BVH file."""
    with open(path, encoding="utf-8") as f:
        return parse_bvh(f.read())
