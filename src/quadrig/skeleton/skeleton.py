"""`Skeleton`: frozen joint hierarchy with local rest transforms, and forward kinematics.

Frame and conventions (see ``docs/conventions.md``): +Y up, +Z forward, +X is the
animal's left, floor at y = 0. Quaternions are (x, y, z, w), scalar last.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["BoneSegments", "Skeleton", "quat_to_matrix"]


@dataclass(frozen=True)
class BoneSegments:
    """Skinning bones of a skeleton, one per joint that has children (`Skeleton.bone_segments`).

    Attributes
    ----------
    joint_index : (B,) int64, the joint each bone belongs to.
    heads : (B, 3) float64, world bone start points (the joints).
    tails : (B, 3) float64, world bone end points (the mean of each joint's children).
    """

    joint_index: np.ndarray
    heads: np.ndarray
    tails: np.ndarray

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BoneSegments):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in ("joint_index", "heads", "tails"))

    __hash__ = None  # type: ignore[assignment]


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices from unit quaternions.

    Parameters
    ----------
    q_xyzw : (..., 4) float64 array, scalar last.

    Returns
    -------
    R : (..., 3, 3) float64 array.
    """
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)).as_matrix().reshape(
        np.shape(q_xyzw)[:-1] + (3, 3)
    )


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy in its rest pose.

    Attributes
    ----------
    names : tuple of str, length J
        Unique joint names.
    parents : tuple of int, length J
        Index of each joint's parent, -1 for a root. A parent always comes before
        its child.
    translations : (J, 3) float64 array
        Local rest translation of each joint, in its parent's frame (world frame for
        roots). Units are those of the skeleton (metres for the reference).
    rotations : (J, 4) float64 array
        Local rest rotation of each joint relative to its parent, unit quaternion
        (x, y, z, w).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    translations: np.ndarray
    rotations: np.ndarray
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        parents = tuple(int(p) for p in self.parents)
        if not all(isinstance(n, str) and n for n in names):
            raise TypeError("Skeleton.names: expected non-empty strings")
        J = len(names)
        if J == 0:
            raise ValueError("Skeleton: expected at least one joint, got 0")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in seen:
                raise ValueError(f"Skeleton.names: duplicate joint name {n!r} at indices {seen[n]} and {i}")
            seen[n] = i
        if len(parents) != J:
            raise ValueError(f"Skeleton.parents: expected {J} entries (one per joint), got {len(parents)}")
        for i, p in enumerate(parents):
            if p == i:
                raise ValueError(f"Skeleton.parents: joint {names[i]!r} is its own parent (cycle)")
            if p < -1 or p >= J:
                raise ValueError(f"Skeleton.parents: joint {names[i]!r} has parent index {p}, expected -1 or 0..{J - 1}")
            if p > i:
                raise ValueError(
                    f"Skeleton.parents: joint {names[i]!r} (index {i}) has parent {names[p]!r} (index {p}) "
                    "after it; parents must come before children (or the hierarchy has a cycle)"
                )
        t = np.array(self.translations, dtype=np.float64)
        q = np.array(self.rotations, dtype=np.float64)
        if t.shape != (J, 3):
            raise ValueError(f"Skeleton.translations: expected shape ({J}, 3), got {t.shape}")
        if q.shape != (J, 4):
            raise ValueError(f"Skeleton.rotations: expected shape ({J}, 4), got {q.shape}")
        for arr, label in ((t, "translations"), (q, "rotations")):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                raise ValueError(f"Skeleton.{label}: non-finite value at joint {names[int(np.argmax(bad))]!r}")
        norms = np.linalg.norm(q, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            i = int(np.argmax(np.abs(norms - 1.0)))
            raise ValueError(f"Skeleton.rotations: quaternion of joint {names[i]!r} has norm {norms[i]:.6g}, expected 1")
        t.flags.writeable = False
        q.flags.writeable = False
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "translations", t)
        object.__setattr__(self, "rotations", q)
        object.__setattr__(self, "_index", seen)

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_world_positions(cls, names, parents, positions) -> "Skeleton":
        """Build a skeleton with identity local rotations from world joint positions.

        Parameters
        ----------
        names : sequence of str, length J
        parents : sequence of int, length J (-1 for roots)
        positions : (J, 3) array, world positions.
        """
        P = np.asarray(positions, dtype=np.float64)
        parents = tuple(int(p) for p in parents)
        if P.shape != (len(parents), 3):
            raise ValueError(f"positions: expected shape ({len(parents)}, 3), got {P.shape}")
        t = P.copy()
        for i, p in enumerate(parents):
            if p >= 0:
                t[i] = P[i] - P[p]
        q = np.zeros((len(parents), 4))
        q[:, 3] = 1.0
        out = cls(tuple(names), parents, t, q)
        # Keep the given world positions exactly (FK would add rounding, e.g. paws at
        # y = 1e-17 instead of 0); they equal FK of the locals up to that rounding.
        P = P.copy()
        P.flags.writeable = False
        R = np.broadcast_to(np.eye(3), (len(parents), 3, 3)).copy()
        R.flags.writeable = False
        out.__dict__["_fk"] = (R, P)
        return out

    def with_locals(self, translations=None, rotations=None) -> "Skeleton":
        """A copy with new local translations and/or rotations (same topology)."""
        return Skeleton(
            self.names,
            self.parents,
            self.translations if translations is None else translations,
            self.rotations if rotations is None else rotations,
        )

    # -- lookup -------------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name``; raises ``KeyError`` naming the missing joint."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"skeleton has no joint named {name!r}") from None

    def has(self, name: str) -> bool:
        return name in self._index

    def children(self, j: int) -> list[int]:
        return [i for i, p in enumerate(self.parents) if p == j]

    def descendants(self, j: int, include_self: bool = True) -> np.ndarray:
        """Indices of joint ``j``'s subtree, in skeleton order."""
        inside = np.zeros(self.num_joints, dtype=bool)
        inside[j] = True
        for i in range(j + 1, self.num_joints):
            p = self.parents[i]
            if p >= 0 and inside[p]:
                inside[i] = True
        if not include_self:
            inside[j] = False
        return np.flatnonzero(inside)

    def chain(self, start: str, end: str) -> list[int]:
        """Joint indices from ``start`` down to its descendant ``end``, both included."""
        s, e = self.index(start), self.index(end)
        out = [e]
        while out[-1] != s:
            p = self.parents[out[-1]]
            if p < 0:
                raise ValueError(f"joint {end!r} is not a descendant of {start!r}")
            out.append(p)
        return out[::-1]

    # -- forward kinematics -------------------------------------------------------------
    @functools.cached_property
    def _fk(self) -> tuple[np.ndarray, np.ndarray]:
        R_local = quat_to_matrix(self.rotations)
        R_world = np.empty_like(R_local)
        P_world = np.empty((self.num_joints, 3))
        for i, p in enumerate(self.parents):
            if p < 0:
                R_world[i] = R_local[i]
                P_world[i] = self.translations[i]
            else:
                R_world[i] = R_world[p] @ R_local[i]
                P_world[i] = P_world[p] + R_world[p] @ self.translations[i]
        R_world.flags.writeable = False
        P_world.flags.writeable = False
        return R_world, P_world

    def world_positions(self) -> np.ndarray:
        """World joint positions, (J, 3) float64, skeleton units."""
        return self._fk[1]

    def world_rotation_matrices(self) -> np.ndarray:
        """World joint orientations R_world_joint, (J, 3, 3) float64."""
        return self._fk[0]

    def world_matrices(self) -> np.ndarray:
        """World transforms T_world_joint, (J, 4, 4) float64."""
        R, P = self._fk
        T = np.zeros((self.num_joints, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = P
        T[:, 3, 3] = 1.0
        return T

    def position(self, name: str) -> np.ndarray:
        """World position of one joint, (3,) float64."""
        return self.world_positions()[self.index(name)]

    def joint_dict(self) -> dict[str, list[float]]:
        """``{name: [x, y, z]}`` of world positions, for JSON output."""
        return {n: [float(v) for v in p] for n, p in zip(self.names, self.world_positions())}

    def bone_lengths(self) -> np.ndarray:
        """Length of the bone from each joint's parent to the joint, (J,); 0 for roots."""
        P = self.world_positions()
        par = np.array(self.parents)
        out = np.zeros(self.num_joints)
        m = par >= 0
        out[m] = np.linalg.norm(P[m] - P[par[m]], axis=1)
        return out

    def bone_segments(self) -> BoneSegments:
        """Skinning bones: one per joint that has children, from the joint to the mean of
        its children's positions (left out when that is the joint itself).

        Returns
        -------
        BoneSegments with joint_index (B,), heads and tails (B, 3), world frame.
        """
        P = self.world_positions()
        idx, heads, tails = [], [], []
        for j in range(self.num_joints):
            ch = self.children(j)
            if not ch:
                continue
            tail = P[ch].mean(axis=0)
            if np.linalg.norm(tail - P[j]) < 1e-12:
                continue
            idx.append(j)
            heads.append(P[j])
            tails.append(tail)
        return BoneSegments(np.array(idx, dtype=np.int64), np.array(heads).reshape(-1, 3), np.array(tails).reshape(-1, 3))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (
            self.names == other.names
            and self.parents == other.parents
            and np.array_equal(self.translations, other.translations)
            and np.array_equal(self.rotations, other.rotations)
        )

    __hash__ = None  # type: ignore[assignment]
