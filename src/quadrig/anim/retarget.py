"""Retargeting: a clip made for one fitted skeleton, played on another of the same topology.

Every quadrig skeleton shares one joint hierarchy, so a clip carries over joint by
joint (the paper's future work). Body joints keep their animated turn relative to
their rest rotation (so a target's own neck bend or tail curl stays), the root's
motion is scaled by the ratio of leg lengths, and the feet are replanted: the
source's paw paths, scaled by the same ratio (heights above the terrain too), are
the target's IK paw targets, so planted feet stay planted on the new animal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..ik.leg import leg_chains
from .clip import Clip, bake_clip
from .metrics import contact_events
from .pose import LegPoser, Poses, forward_kinematics, local_from_world, matrices_to_quats, poses_world
from .terrain import Terrain

__all__ = ["RetargetResult", "retarget"]


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """A retargeted clip.

    Attributes
    ----------
    clip : Clip for the target skeleton.
    scale : float, target / source mean leg length.
    paw_targets : (T, 4, 3) the target's paw targets (LH, LF, RH, RF).
    reached : bool, every leg IK target of every frame was met within the solver's tolerance.
    residual : float, the worst paw distance from its target (units of the target skeleton).
    paw_reached : (T, 4) bool, per frame and leg.
    paw_residual : (T, 4) float64, per frame and leg (units).
    """

    clip: Clip
    scale: float
    paw_targets: np.ndarray
    reached: bool
    residual: float
    paw_reached: np.ndarray
    paw_residual: np.ndarray


def retarget(clip: Clip, source, target, terrain: Terrain | None = None, name: str | None = None) -> RetargetResult:
    """Play ``clip`` (made for ``source``) on ``target``, scaled by leg length, feet replanted by IK.

    Parameters
    ----------
    clip : Clip keyed at a constant rate, animating ``source``.
    source, target : Skeleton with the same joint names and parents, standing on
        y = 0 facing +Z (quadrig's canonical frame).
    terrain : Terrain the clip walks on (default: the floor y = 0); paw heights above
        it are scaled with the animal.
    name : name of the new clip (default: the source clip's).
    """
    if not isinstance(clip, Clip):
        raise TypeError(f"clip: expected a Clip, got {type(clip).__name__}")
    if source.names != target.names or source.parents != target.parents:
        raise ValueError("target: expected the source's topology (same joint names and parents)")
    if terrain is not None and not isinstance(terrain, Terrain):
        raise TypeError(f"terrain: expected a Terrain, got {type(terrain).__name__}")
    terrain = Terrain.flat(0.0) if terrain is None else terrain
    times = clip.times()
    T = times.size
    k = float(np.mean([c.length for c in leg_chains(target)]) / np.mean([c.length for c in leg_chains(source)]))
    src = clip.sample(source, times)
    R_ws, P_ws = poses_world(source, src)
    # Body: the source's turn relative to its rest, composed onto the target's rest (parent frame).
    q_rest_s = Rotation.from_quat(np.broadcast_to(source.rotations, (T,) + source.rotations.shape).reshape(-1, 4))
    q_rest_t = Rotation.from_quat(np.broadcast_to(target.rotations, (T,) + target.rotations.shape).reshape(-1, 4))
    delta = Rotation.from_quat(src.rotations.reshape(-1, 4)) * q_rest_s.inv()
    R_loc = (delta * q_rest_t).as_matrix().reshape(T, target.num_joints, 3, 3)
    t_loc = np.broadcast_to(target.translations, src.translations.shape).copy()
    roots = [j for j, p in enumerate(source.parents) if p < 0]
    for j in roots:
        t_loc[:, j] = target.translations[j] + k * (src.translations[:, j] - source.translations[j])
    # Feet: the source's paw paths scaled with the animal, each moved by the difference
    # between the target's own rest paw and the scaled source's (proportions differ leg
    # by leg), turned with the body's heading but held fixed while the paw is planted.
    poser = LegPoser(target)
    chains_s = leg_chains(source)
    paws_s = [c.joints[3] for c in chains_s]
    Ps = P_ws[:, paws_s]
    g = clip.ground_velocity
    tt = times[:, None]
    ground_s = terrain.height(Ps[..., 0] - g[0] * tt, Ps[..., 2] - g[2] * tt)
    fwd = R_ws[:, roots[0]] @ (source.world_rotation_matrices()[roots[0]].T @ [0.0, 0.0, 1.0])
    yaw = np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))
    offs = target.world_positions()[paws_s] - k * source.world_positions()[paws_s]
    offs[:, 1] = 0.0
    goal = k * Ps
    for i, ch in enumerate(chains_s):
        c, td, lo = contact_events(Ps[:, i, 1] - ground_s[:, i], times, 1e-3 * 0.025 * ch.length)
        psi = _held_yaw(yaw, times, c, td, lo)
        cs, sn = np.cos(psi), np.sin(psi)
        goal[:, i, 0] += cs * offs[i, 0] + sn * offs[i, 2]
        goal[:, i, 2] += -sn * offs[i, 0] + cs * offs[i, 2]
    ground_t = terrain.height(goal[..., 0] - k * g[0] * tt, goal[..., 2] - k * g[2] * tt)
    goal[..., 1] = ground_t + k * (Ps[..., 1] - ground_s)
    # The body rides on the ground under its feet, which does not scale with the animal.
    for j in roots:
        t_loc[:, j, 1] += ground_t.mean(axis=1) - k * ground_s.mean(axis=1)
    R_w, P_w = forward_kinematics(target, R_loc, t_loc)
    R0s = source.world_rotation_matrices()
    turn = R_ws[:, paws_s] @ np.swapaxes(R0s[paws_s], -1, -2)  # each paw's turn from its rest orientation
    # Ankle angles: the source's, as a change from its rest angle applied to the target's
    # (a gait folds the carpus and hock in swing; a planted paw keeps the target's own φ).
    phi = np.stack([_ankle_angle(P_ws, turn[:, i], ch) - ch.phi_rest + ct.phi_rest
                    for i, (ch, ct) in enumerate(zip(chains_s, poser.chains))], axis=1)
    ik = poser.pose(R_w, P_w, goal, paw_rotation=turn, phi=phi)
    poses = Poses(t_loc, matrices_to_quats(local_from_world(target, R_w)))
    rate = 1.0 / float(np.diff(times).mean()) if T > 1 else 30.0
    out = bake_clip(name or clip.name, target, poses, rate, translated=[target.names[j] for j in roots],
                    ground_velocity=k * g, loop=clip.loop)
    ok, resid = np.stack([r.reached for r in ik], axis=1), np.stack([r.residual for r in ik], axis=1)
    return RetargetResult(out, k, goal, bool(ok.all()), float(resid.max(initial=0.0)), ok, resid)


def _ankle_angle(P_w: np.ndarray, turn: np.ndarray, chain) -> np.ndarray:
    """(T,) the angle φ of `LegChain.phi_rest` in posed frames: the ankle's elevation seen
    from the paw, towards the paw's turned ``back`` direction (radians, in [0, π])."""
    d = P_w[:, chain.joints[2]] - P_w[:, chain.joints[3]]
    back = turn @ chain.back
    along = np.einsum("ti,ti->t", d, back)
    return np.arctan2(d[:, 1], along)


def _held_yaw(yaw: np.ndarray, times: np.ndarray, contact: np.ndarray, touchdowns: np.ndarray,
              liftoffs: np.ndarray) -> np.ndarray:
    """Heading per frame that holds still while the paw is planted.

    During a stance the heading at its touchdown; during a swing a linear blend in time
    from the last stance's heading (at lift-off) to the next touchdown's, so the
    heading is continuous at both ends of every swing.
    """
    at_td = np.interp(touchdowns, times, yaw)
    out = yaw.copy()
    for f in range(times.size):
        t = times[f]
        i = np.searchsorted(touchdowns, t, side="right") - 1  # last touchdown at or before t
        if contact[f]:
            if i >= 0:
                out[f] = at_td[i]
            continue
        if 0 <= i < touchdowns.size - 1:
            lo = liftoffs[liftoffs > touchdowns[i]]
            if lo.size and lo[0] <= t:
                u = (t - lo[0]) / (touchdowns[i + 1] - lo[0])
                out[f] = at_td[i] + u * (at_td[i + 1] - at_td[i])
    return out
