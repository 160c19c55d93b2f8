"""The animation frame of a skeleton placed anywhere: paws on y = 0, facing +Z.

A rigged GLB holds its skeleton in the file's frame: ``quadrig rig`` moves the root
by the mesh's placement (up and forward axes, offset). Gaits and keyframes are
built in quadrig's canonical frame, so `canonical_frame` measures that placement
from the joints themselves (ground plane through the four paws, forward from pelvis
to withers), `to_canonical` re-roots the skeleton there, and `clip_to_file` puts a
clip's root tracks back into the file frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..ik.leg import LEGS
from .clip import Clip, Track
from .terrain import Terrain

__all__ = ["CanonicalFrame", "canonical_frame", "clip_to_file", "terrain_to_canonical", "to_canonical"]


@dataclass(frozen=True)
class CanonicalFrame:
    """Placement of the canonical animation frame in the skeleton's frame.

    Attributes
    ----------
    R_file_canon : (3, 3) float64, columns = canonical +X (left), +Y (up), +Z (forward)
        in the skeleton's (file) frame.
    origin : (3,) float64, the canonical origin (the root projected onto the paws'
        ground plane) in the file frame.
    """

    R_file_canon: np.ndarray
    origin: np.ndarray

    @property
    def is_identity(self) -> bool:
        return bool(np.allclose(self.R_file_canon, np.eye(3), atol=1e-9) and np.allclose(self.origin, 0, atol=1e-9))


def _root(skeleton) -> int:
    roots = [j for j, p in enumerate(skeleton.parents) if p < 0]
    if len(roots) != 1:
        raise ValueError(f"skeleton: expected one root joint, got {len(roots)}")
    return roots[0]


def canonical_frame(skeleton) -> CanonicalFrame:
    """Measure the canonical frame of ``skeleton`` (needs the four paws, pelvis, withers)."""
    need = [n for leg in LEGS.values() for n in leg] + ["pelvis", "withers"]
    missing = [n for n in need if not skeleton.has(n)]
    if missing:
        shown = ", ".join(missing[:4]) + (", …" if len(missing) > 4 else "")
        raise ValueError(f"skeleton: missing joint(s) {shown} ({len(missing)} of the {len(need)} that animation "
                         "needs); rig the mesh with `quadrig rig` first to get quadrig's semantic joint names")
    P = skeleton.world_positions()
    paws = P[[skeleton.index(v[3]) for v in LEGS.values()]]
    roots = P[[skeleton.index(v[0]) for v in LEGS.values()]]
    c = paws.mean(axis=0)
    up = np.linalg.svd(paws - c)[2][2]  # normal of the best plane through the paws
    if up @ (roots.mean(axis=0) - c) < 0:
        up = -up
    fwd = P[skeleton.index("withers")] - P[skeleton.index("pelvis")]
    fwd = fwd - (fwd @ up) * up
    if np.linalg.norm(fwd) < 1e-12:
        raise ValueError("skeleton: pelvis and withers are in line with the vertical; cannot tell forward")
    fwd /= np.linalg.norm(fwd)
    R = np.stack([np.cross(up, fwd), up, fwd], axis=1)
    r = P[_root(skeleton)]
    return CanonicalFrame(R, r - ((r - c) @ up) * up)


def to_canonical(skeleton):
    """``(skeleton in the canonical frame, CanonicalFrame)``: only the root's local transform changes."""
    frame = canonical_frame(skeleton)
    if frame.is_identity:
        return skeleton, frame
    j = _root(skeleton)
    t = skeleton.translations.copy()
    q = skeleton.rotations.copy()
    Rc = frame.R_file_canon
    t[j] = Rc.T @ (t[j] - frame.origin)
    q[j] = (Rotation.from_matrix(Rc.T) * Rotation.from_quat(q[j])).as_quat()
    return skeleton.with_locals(translations=t, rotations=q), frame


def clip_to_file(clip: Clip, frame: CanonicalFrame, root: str) -> Clip:
    """``clip`` (made in the canonical frame) with its ``root`` tracks mapped back into the file frame."""
    if frame.is_identity:
        return clip
    Rc = frame.R_file_canon
    tracks = []
    for tr in clip.tracks:
        if tr.joint == root and tr.path == "translation":
            tr = Track(tr.joint, tr.path, tr.times, tr.values @ Rc.T + frame.origin, tr.interpolation)
        elif tr.joint == root and tr.path == "rotation":
            tr = Track(tr.joint, tr.path, tr.times, (Rotation.from_matrix(Rc) * Rotation.from_quat(tr.values)).as_quat(),
                       tr.interpolation)
        tracks.append(tr)
    return Clip(clip.name, clip.duration, tuple(tracks), Rc @ clip.ground_velocity, clip.loop)


def terrain_to_canonical(terrain: Terrain, frame: CanonicalFrame) -> Terrain:
    """``terrain`` (heights in the file frame) as heights in the canonical frame.

    Raises ``ValueError`` when the file's up axis is not +Y (a terrain height field
    needs the same vertical in both frames).
    """
    if frame.is_identity:
        return terrain
    Rc, o = frame.R_file_canon, frame.origin
    if abs(Rc[1, 1]) < 1.0 - 1e-6:
        raise ValueError("terrain: the rig's ground plane is not horizontal in its file (up is not +Y), "
                         "so a height-field terrain cannot be placed under it")

    def h(x, z):
        xf = o[0] + Rc[0, 0] * x + Rc[0, 2] * z
        zf = o[2] + Rc[2, 0] * x + Rc[2, 2] * z
        return terrain.height(xf, zf) - o[1]

    return Terrain(h, name=f"{terrain.name} (canonical)")
