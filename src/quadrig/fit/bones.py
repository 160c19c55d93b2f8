"""The skeleton's chains and the local turns that pose them, shared by the pose stage
(`quadrig.fit.pose`), the trunk's (`quadrig.fit.trunk`) and the final inside check
(`quadrig.fit.inside`): each turn changes one joint's local rotation, so bones keep their
lengths. Frames: world positions in whatever frame the skeleton is placed in.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..skeleton import Skeleton

__all__ = ["LEG_CHAINS", "NECK_CHAIN", "turn_subtree", "shortest_arc", "project_onto"]

#: Leg chains from the limb root down to the paw (joint names), by `find_limbs` leg key.
LEG_CHAINS = {f"{end}_{s}": tuple(f"{j}_{s}" for j in joints)
              for end, joints in (("front", ("shoulder", "elbow", "wrist", "front_paw")),
                                  ("hind", ("hip", "knee", "hock", "hind_paw")))
              for s in "lr"}
#: The neck–head chain from the neck base to the nose.
NECK_CHAIN = ("neck_base", "neck_upper", "head", "nose")
def turn_subtree(skeleton: Skeleton, joint: int, R_world: np.ndarray) -> Skeleton:
    """``skeleton`` with the subtree of ``joint`` turned by the world rotation ``R_world``
    (3, 3) about the joint's own position: only that joint's local rotation changes."""
    W = skeleton.world_rotation_matrices()
    p = skeleton.parents[joint]
    Wp = W[p] if p >= 0 else np.eye(3)
    q = skeleton.rotations.copy()
    local = Rotation.from_matrix(Wp.T @ R_world @ Wp) * Rotation.from_quat(q[joint])
    q[joint] = local.as_quat()
    return skeleton.with_locals(rotations=q)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking direction a onto direction b about their common normal."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite: half a turn about any axis normal to a.
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        s = float(np.linalg.norm(axis))
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def project_onto(curve: np.ndarray, p: np.ndarray, start: float = 0.0) -> tuple[float, float]:
    """(arc length, distance) of the point of ``curve`` (K, 3) nearest to p, at or beyond ``start``."""
    seg = np.diff(curve, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(lens)])
    t = np.clip(np.einsum("kj,kj->k", p - curve[:-1], seg) / np.maximum(lens * lens, 1e-300), 0.0, 1.0)
    s = arc[:-1] + t * lens
    t = np.where(s < start, np.clip((start - arc[:-1]) / np.maximum(lens, 1e-300), 0.0, 1.0), t)
    s = arc[:-1] + t * lens
    d = np.linalg.norm(curve[:-1] + t[:, None] * seg - p, axis=1)
    d = np.where(s + 1e-12 >= start, d, np.inf)
    k = int(np.argmin(d))
    return float(s[k]), float(d[k])
