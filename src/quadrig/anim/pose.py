"""Posing a `Skeleton`: batched forward kinematics and IK-solved legs as local rotations.

glTF clips animate joint rotations (and the root's translation), so IK results,
which are world joint positions, become local rotations that keep the rest bone
lengths. A leg joint's world rotation is the rest one carried by the frame that its
bone direction and its leg plane span (so the twist about the bone follows the leg
plane rather than drifting), which makes forward kinematics of the rest local
translations land every leg joint exactly on its IK position.

Shapes: T frames, J joints. ``R_*`` are (…, 3, 3) rotation matrices, ``P_*`` world
positions, ``t_*`` local translations; quaternions are xyzw (scipy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..ik.chain import look_at
from ..ik.leg import LegChain, leg_chains, solve_leg
from ..ik.result import IKResult
from ..skeleton.skeleton import quat_to_matrix

__all__ = [
    "Poses", "LegPoser", "aim_chain", "joint_world", "look_at_frames", "forward_kinematics", "local_from_world", "matrices_to_quats", "rest_local_matrices",
    "poses_world",
]


@dataclass(frozen=True)
class Poses:
    """A sequence of skeleton poses as local transforms.

    Attributes
    ----------
    translations : (T, J, 3) float64, local translations (the rest ones except the root).
    rotations : (T, J, 4) float64, local rotations, unit quaternions xyzw.
    """

    translations: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        t, q = np.asarray(self.translations), np.asarray(self.rotations)
        if t.ndim != 3 or t.shape[2] != 3 or q.shape != t.shape[:2] + (4,):
            raise ValueError(f"Poses: expected translations (T, J, 3) and rotations (T, J, 4), got {t.shape} and {q.shape}")

    @property
    def num_frames(self) -> int:
        return int(self.translations.shape[0])


def matrices_to_quats(R: np.ndarray, *, orthonormal: bool = False) -> np.ndarray:
    """(…, 3, 3) rotation matrices → (…, 4) unit quaternions xyzw.

    ``orthonormal`` : the matrices are rotations to rounding (products of rotations), so
    scipy's check and projection of each matrix onto the nearest rotation is skipped.
    """
    R = np.asarray(R, dtype=np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3), assume_valid=orthonormal).as_quat().reshape(R.shape[:-2] + (4,))


def rest_local_matrices(skeleton, num_frames: int) -> np.ndarray:
    """The rest local rotations broadcast to (T, J, 3, 3) (a writable copy)."""
    R = quat_to_matrix(skeleton.rotations)
    return np.broadcast_to(R, (num_frames,) + R.shape).copy()


def forward_kinematics(skeleton, R_local: np.ndarray, t_local: np.ndarray | None = None):
    """World transforms of a batch of poses.

    Parameters
    ----------
    skeleton : Skeleton, gives the parents (and the rest translations when
        ``t_local`` is None).
    R_local : (T, J, 3, 3) float64, local rotation matrices R_parent_joint.
    t_local : None, (J, 3) or (T, J, 3) local translations.

    Returns
    -------
    R_world : (T, J, 3, 3) float64, R_world_joint.
    P_world : (T, J, 3) float64, world joint positions.
    """
    R_local = np.asarray(R_local, dtype=np.float64)
    T, J = R_local.shape[:2]
    if R_local.shape != (T, skeleton.num_joints, 3, 3):
        raise ValueError(f"R_local: expected (T, {skeleton.num_joints}, 3, 3), got {R_local.shape}")
    t = skeleton.translations if t_local is None else np.asarray(t_local, dtype=np.float64)
    if t.ndim == 2:
        t = np.broadcast_to(t, (T, J, 3))
    if t.shape != (T, J, 3):
        raise ValueError(f"t_local: expected ({J}, 3) or ({T}, {J}, 3), got {t.shape}")
    # Joint-major storage keeps each joint's (T, 3, 3) block contiguous for the per-joint products;
    # the results are (T, J, ...) views of it.
    R_l = np.ascontiguousarray(R_local.transpose(1, 0, 2, 3))
    t_l = np.ascontiguousarray(t.transpose(1, 0, 2))
    R_world = np.empty_like(R_l)
    P_world = np.empty_like(t_l)
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            R_world[j] = R_l[j]
            P_world[j] = t_l[j]
        else:
            R_world[j] = R_world[p] @ R_l[j]
            P_world[j] = P_world[p] + np.einsum("tab,tb->ta", R_world[p], t_l[j])
    return R_world.transpose(1, 0, 2, 3), P_world.transpose(1, 0, 2)


def joint_world(skeleton, R_local: np.ndarray, t_local: np.ndarray, j: int, base=None):
    """World rotation (T, 3, 3) and position (T, 3) of joint ``j`` alone, from its chain of ancestors.

    The same as ``forward_kinematics(...)[k][:, j]`` for a fraction of the work when
    only a few joints are needed. ``R_local`` (T, J, 3, 3), ``t_local`` (T, J, 3).
    ``base`` : None, or (a, R_a, P_a), an ancestor ``a`` of ``j`` with its world transform
    as this function gives it: the chain starts there (the same result, less work).
    """
    stop = -1 if base is None else base[0]
    chain = []
    while j != stop:
        if j < 0:
            raise ValueError(f"base: expected an ancestor of joint {chain[0]}, got joint {stop}")
        chain.append(j)
        j = skeleton.parents[j]
    chain.reverse()
    if base is None:
        R, P = R_local[:, chain[0]], t_local[:, chain[0]]
        chain = chain[1:]
    else:
        R, P = base[1], base[2]
    for k in chain:
        P = P + np.einsum("tab,tb->ta", R, t_local[:, k])
        R = R @ R_local[:, k]
    return R, P


def local_from_world(skeleton, R_world: np.ndarray) -> np.ndarray:
    """Local rotations R_parent_joint = R_world_parentᵀ · R_world_joint, (T, J, 3, 3)."""
    par = np.array(skeleton.parents)
    R_world = np.asarray(R_world, dtype=np.float64)
    R_local = np.empty(R_world.shape)
    m = par >= 0
    R_local[:, ~m] = R_world[:, ~m]  # roots: their world rotation is their local one
    R_local[:, m] = np.swapaxes(R_world[:, par[m]], -1, -2) @ R_world[:, m]
    return R_local


def poses_world(skeleton, poses: Poses):
    """World transforms (R_world (T, J, 3, 3), P_world (T, J, 3)) of ``poses``."""
    return forward_kinematics(skeleton, quat_to_matrix(poses.rotations), poses.translations)


def aim_chain(skeleton, R_local: np.ndarray, R_parent: np.ndarray, chain, positions) -> None:
    """Turn a joint chain so that its bones point at new joint positions (one frame, in place).

    Each joint of the chain but the last gets the smallest extra turn (in world) that
    points its bone at the next new position, root first, so the twist about each
    bone stays what it was. With positions that keep the bone lengths (as `fabrik`
    gives them) forward kinematics then reproduces them.

    Parameters
    ----------
    skeleton : Skeleton (rest translations give the bones).
    R_local : (J, 3, 3) float64, local rotations of one frame; the chain's are overwritten.
    R_parent : (3, 3) float64, world rotation of the chain root's parent in that frame.
    chain : sequence of joint indices, each the parent of the next.
    positions : (len(chain), 3) float64, new world positions of the chain joints.
    """
    R_par = np.asarray(R_parent, dtype=np.float64)
    for m, j in enumerate(chain[:-1]):
        R_j = R_par @ R_local[j]
        cur = R_j @ skeleton.translations[chain[m + 1]]
        new = positions[m + 1] - positions[m]
        axis = np.cross(cur, new)
        s, c = np.linalg.norm(axis), float(cur @ new)
        if s > 1e-15:
            R_j = Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix() @ R_j
        R_local[j] = R_par.T @ R_j
        R_par = R_j


def look_at_frames(skeleton, R_local: np.ndarray, t_local: np.ndarray, goal: np.ndarray,
                   max_angle: float = 0.7) -> np.ndarray:
    """Turn neck and head towards world points, frame by frame (in place).

    Parameters
    ----------
    skeleton : Skeleton with ``neck_base``, ``neck_upper``, ``head`` and ``nose``.
    R_local : (T, J, 3, 3) local rotations; the three neck/head joints are overwritten.
    t_local : (T, J, 3) local translations.
    goal : (T, 3) world points to look at.
    max_angle : radians each of the three joints may turn from its pose.

    Returns
    -------
    (T,) bool, the head's aim (rest head → nose) met the target.
    """
    chain = [skeleton.index(nm) for nm in ("neck_base", "neck_upper", "head")]
    h, nose = chain[-1], skeleton.index("nose")
    aim = skeleton.world_rotation_matrices()[h].T @ (skeleton.world_positions()[nose] - skeleton.world_positions()[h])
    R_w, P_w = forward_kinematics(skeleton, R_local, t_local)
    base = skeleton.parents[chain[0]]
    ok = np.zeros(goal.shape[0], dtype=bool)
    for k in range(goal.shape[0]):
        res = look_at(P_w[k, chain], R_w[k, chain], aim, goal[k], max_angle=max_angle)
        Rn = Rotation.from_quat(res.rotations).as_matrix()
        for m, j in enumerate(chain):
            R_local[k, j] = (R_w[k, base] if m == 0 else Rn[m - 1]).T @ Rn[m]
        ok[k] = res.reached
    return ok


def _frames(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Orthonormal frames (…, 3, 3) with columns d, the part of n ⟂ d, and their cross product."""
    e1 = d / np.linalg.norm(d, axis=-1, keepdims=True)
    e2 = n - np.sum(n * e1, axis=-1, keepdims=True) * e1
    e2 /= np.linalg.norm(e2, axis=-1, keepdims=True)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def _normals(a: np.ndarray, b: np.ndarray, c: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit normals of the planes (a, b, c); ``fallback`` where the three are in line."""
    n = np.cross(b - a, c - b)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    scale = np.linalg.norm(b - a, axis=-1, keepdims=True) * np.linalg.norm(c - b, axis=-1, keepdims=True)
    bad = nn < 1e-9 * np.maximum(scale, 1e-30)
    return np.where(bad, fallback, n / np.where(bad, 1.0, nn))


def _perpendicular(n: np.ndarray, d: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit part of ``n`` (…, 3) perpendicular to ``d`` (…, 3); ``fallback`` where they are parallel."""
    dn = np.linalg.norm(d, axis=-1, keepdims=True)
    e = d / np.where(dn > 0.0, dn, 1.0)
    m = n - np.sum(n * e, axis=-1, keepdims=True) * e
    mn = np.linalg.norm(m, axis=-1, keepdims=True)
    bad = mn < 1e-6
    return np.where(bad, fallback, m / np.where(bad, 1.0, mn))


class LegPoser:
    """Solves the four legs of one skeleton by IK and writes their world transforms.

    Precomputes, once per skeleton, each leg's `LegChain` and the rest frames that
    turn leg-plane frames into joint rotations.

    Parameters
    ----------
    skeleton : Skeleton with the four legs of `quadrig.ik.LEGS`.
    """

    def __init__(self, skeleton) -> None:
        self.skeleton = skeleton
        self.chains: tuple[LegChain, ...] = leg_chains(skeleton)
        P0 = skeleton.world_positions()
        R0 = skeleton.world_rotation_matrices()
        self._R0 = R0
        self._legs = []
        for ch in self.chains:
            r, u, k, w = ch.joints
            # One plane normal per leg, that of root–upper–ankle: the two-bone solve keeps
            # it well defined, while the ankle–paw segment can pass through straight
            # (which would flip a normal taken there and twist the ankle by 180°).
            n_up = _normals(P0[r], P0[u], P0[k], np.array([1.0, 0.0, 0.0]))
            M_r = _frames(P0[u] - P0[r], n_up)
            M_u = _frames(P0[k] - P0[u], n_up)
            M_k = _frames(P0[w] - P0[k], n_up)
            # R_world = M · C, with C the rest rotation in its rest leg frame.
            C = np.stack([M_r.T @ R0[r], M_u.T @ R0[u], M_k.T @ R0[k]])
            par = skeleton.parents[r]
            extra = [int(j) for j in skeleton.descendants(w) if j != w]
            self._legs.append((ch, par, n_up, C, extra))

    def pose(self, R_world: np.ndarray, P_world: np.ndarray, paw_targets: np.ndarray, *,
             paw_rotation: np.ndarray | None = None, phi: np.ndarray | None = None) -> list[IKResult]:
        """Solve every leg for its paw target and update the legs' world transforms in place.

        Parameters
        ----------
        R_world, P_world : (T, J, 3, 3) and (T, J, 3), world transforms of a posed
            body (legs at rest relative to their roots are fine; only the leg roots'
            positions and parents' rotations are read). Leg joints are overwritten.
        paw_targets : (T, 4, 3) world paw targets, legs in the order LH, LF, RH, RF.
        paw_rotation : None or (T, 4, 3, 3), world rotation applied to each paw's rest
            world orientation (its heading and ground tilt); it also turns the side
            of the paw the ankle sits on. None: the leg root's parent's turn.
        phi : None or (T, 4) radians, wanted ankle angles; None keeps each leg's rest φ.

        Returns
        -------
        list of 4 `IKResult` (batched over T), legs in the order LH, LF, RH, RF.
        """
        T = R_world.shape[0]
        if paw_targets.shape != (T, 4, 3):
            raise ValueError(f"paw_targets: expected ({T}, 4, 3), got {paw_targets.shape}")
        results = []
        for i, (ch, par, n_up, C, extra) in enumerate(self._legs):
            r, u, k, w = ch.joints
            turn = R_world[:, par] @ self._R0[par].T  # the body's turn since rest
            H = turn if paw_rotation is None else paw_rotation[:, i]
            res = solve_leg(ch, P_world[:, r], paw_targets[:, i], heading=H,
                            phi=None if phi is None else phi[:, i], hinge=turn @ ch.hinge)
            pr, pu, pk, pw = (res.positions[:, m] for m in range(4))
            # The leg plane's normal is the hinge the solve bent by, made perpendicular to root → ankle:
            # the same as the joints' plane where the leg is bent, and still defined where it is straight.
            nu = _perpendicular(turn @ ch.hinge, pk - pr, turn @ n_up)
            R_world[:, r] = _frames(pu - pr, nu) @ C[0]
            R_world[:, u] = _frames(pk - pu, nu) @ C[1]
            R_world[:, k] = _frames(pw - pk, nu) @ C[2]
            R_world[:, w] = H @ self._R0[w]
            P_world[:, u], P_world[:, k], P_world[:, w] = pu, pk, pw
            for j in extra:  # toes etc.: rigid below the paw
                p = self.skeleton.parents[j]
                R_loc = self._R0[p].T @ self._R0[j]
                R_world[:, j] = R_world[:, p] @ R_loc
                P_world[:, j] = P_world[:, p] + np.einsum("tab,b->ta", R_world[:, p], self.skeleton.translations[j])
            results.append(res)
        return results
