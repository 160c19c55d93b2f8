"""A living trunk: pelvis and chest heave, sway, roll, yaw and pitch, and spine flexion.

All of it follows the footfalls (`GaitPlan` leg phases), so it is periodic in the
stride and blends with the gait:

- pelvis height: ``beats`` cycles per stride (2 in walk and trot, 1 in gallop and
  bound), lowest at the hind pair's mid-stance when running, highest when walking
  (vaulting);
- pelvis lateral sway over the supporting hind leg, roll down on that side, yaw so
  that the hip of a leg at touchdown is forward (the pelvis' share of the stride);
- pelvis pitch, nose up at hind touchdown (the hips forward);
- spine flexion, most extended at fore touchdown (the shoulders forward, then back
  over the planted fore paws: the spine's share of the stride);
- chest lateral sway over the supporting fore leg, by bending the spine sideways so
  that the withers follow it.

Angles are radians about the body's axes (+X left, +Y up, +Z forward): a positive
turn about +X puts the nose down. Shapes: n sample times, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .pose import joint_world, rest_local_matrices
from .schedule import GaitPlan
from .stride import Body

__all__ = ["TrunkMotion", "beat_wave", "trunk_motion", "trunk_locals", "turn_joint", "yaw_matrices"]


def beat_wave(x2: np.ndarray, x1: np.ndarray, beats: np.ndarray) -> np.ndarray:
    """cos 4πx2 for 2 beats a stride, cos 2πx1 for 1, blended linearly for beats in between.

    ``x2`` and ``x1`` are stride phases (fractions of a stride): a pair that alternates
    (2 beats) is timed by one leg, a pair that lands together (1 beat) by its mean.
    """
    b = np.clip(beats, 1.0, 2.0)
    return (b - 1.0) * np.cos(4 * np.pi * x2) + (2.0 - b) * np.cos(2 * np.pi * x1)


@dataclass(frozen=True)
class TrunkMotion:
    """The trunk's gait motion at n times (every array (n,) float64 unless noted).

    Attributes
    ----------
    sway : pelvis lateral offset, units (+X left).
    heave : pelvis vertical offset, units.
    pitch, roll, yaw : pelvis turns, radians.
    flex : total sagittal spine flexion, radians (positive: the chest nose down).
    chest_sway : wanted withers lateral offset, units.
    crouch : how far the body stands lower, units.
    phase : stride phase; beats : trunk beats per stride (1 to 2).
    psi : (n, 4) leg phases; duty : (n, 4) duty factors; off : (n, 4) touchdown offsets.
    """

    sway: np.ndarray
    heave: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    yaw: np.ndarray
    flex: np.ndarray
    chest_sway: np.ndarray
    crouch: np.ndarray
    phase: np.ndarray
    beats: np.ndarray
    psi: np.ndarray
    duty: np.ndarray
    off: np.ndarray


def trunk_motion(plan: GaitPlan, body: Body, t: np.ndarray) -> TrunkMotion:
    """The trunk's gait motion at times ``t`` (n,) seconds (no ground following)."""
    psi = plan.leg_phase(t)
    d = plan.duty_at(t)
    phase = np.interp(t, plan.tg, plan.phase)
    off = np.stack([np.interp(t, plan.tg, plan.offsets[:, i]) for i in range(4)], axis=1)
    s = {k: plan.at(k, t) for k in plan.style}
    b = s["beats"]
    h = body.hip_h
    dh = 0.5 * (d[:, 0] + d[:, 2])
    # Hind and fore pair phases: from each leg when the pair alternates (2 beats), from
    # the pair's mean when it lands together (1 beat).
    hind_1 = phase - 0.5 * (off[:, 0] + off[:, 2])
    fore_1 = phase - 0.5 * (off[:, 1] + off[:, 3]) - s["flex_lag"]

    heave = s["vault"] * 0.5 * s["heave"] * h * beat_wave(psi[:, 0] - 0.5 * dh, hind_1 - 0.5 * dh, b)
    pitch = -0.5 * s["pitch"] * beat_wave(psi[:, 0], hind_1, b)
    flex = -0.5 * s["flex"] * beat_wave(psi[:, 1] - s["flex_lag"], fore_1, b)
    mid_lh = np.cos(2 * np.pi * (psi[:, 0] - 0.5 * d[:, 0]))
    sway = 0.5 * s["sway_p"] * h * mid_lh
    roll = -0.5 * s["roll"] * mid_lh
    yaw = -0.5 * s["yaw"] * np.cos(2 * np.pi * psi[:, 0])
    chest = 0.5 * s["sway_c"] * h * np.cos(2 * np.pi * (psi[:, 1] - 0.5 * d[:, 1]))
    return TrunkMotion(sway=sway, heave=heave, pitch=pitch, roll=roll, yaw=yaw, flex=flex, chest_sway=chest,
                       crouch=s["crouch"] * body.pelvis_h, phase=phase, beats=b, psi=psi, duty=d, off=off)


def _axis_rot(angle: np.ndarray, axis) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, axis)).as_matrix()


def yaw_matrices(psi: np.ndarray) -> np.ndarray:
    """(n, 3, 3) turns by ``psi`` (n,) radians about +Y."""
    return _axis_rot(psi, [0.0, 1.0, 0.0])


def turn_joint(body: Body, R_loc: np.ndarray, j: int, R_body: np.ndarray) -> None:
    """Turn joint ``j`` by ``R_body`` (n, 3, 3), given in the body's rest axes, in place.

    The turn is conjugated into the parent's rest frame, so that rest rotations of the
    chain (fitted skeletons have them) do not tilt the axes.
    """
    p = body.sk.parents[j]
    R0p = body.R0w[p] if p >= 0 else np.eye(3)
    R_loc[:, j] = (R0p.T @ R_body @ R0p) @ R_loc[:, j]


def trunk_locals(skeleton, body: Body, plan: GaitPlan, t: np.ndarray, xz: np.ndarray, heading: np.ndarray,
                 root_y: np.ndarray | None = None, tm: TrunkMotion | None = None):
    """Local rotations and translations of the body at times ``t`` (legs at rest).

    Parameters
    ----------
    xz : (n, 2) root path positions; heading : (n,) path yaw, radians.
    root_y : (n,) extra root height (ground following), units; default 0.
    tm : TrunkMotion at ``t`` (default: computed).

    Returns
    -------
    R_loc (n, J, 3, 3), t_loc (n, J, 3), TrunkMotion.
    """
    tm = trunk_motion(plan, body, t) if tm is None else tm
    n = t.size
    R_loc = rest_local_matrices(skeleton, n)
    r = body.root
    Y = yaw_matrices(heading)
    R_pel = (_axis_rot(tm.yaw, [0, 1, 0]) @ _axis_rot(tm.pitch, [1, 0, 0]) @ _axis_rot(tm.roll, [0, 0, 1]))
    R0_root = body.R0w[r]
    if body.pelvis == r:  # no separate root joint: the trunk turns inside the heading
        R_loc[:, r] = Y @ R_pel @ R0_root
    else:
        R_loc[:, r] = Y @ R_loc[:, r]
        turn_joint(body, R_loc, body.pelvis, R_pel)
    t_loc = np.broadcast_to(skeleton.translations, (n,) + skeleton.translations.shape).copy()
    left = np.stack([np.cos(heading), -np.sin(heading)], axis=1)  # +X turned by the heading, (x, z)
    t_loc[:, r, 0] = xz[:, 0] + tm.sway * left[:, 0]
    t_loc[:, r, 2] = xz[:, 1] + tm.sway * left[:, 1]
    t_loc[:, r, 1] = body.P0[r, 1] + tm.heave - tm.crouch - body.stand_drop + (0.0 if root_y is None else root_y)
    ns = max(len(body.spine), 1)
    for j in body.spine:
        turn_joint(body, R_loc, j, _axis_rot(tm.flex / ns, [1, 0, 0]))
    if body.withers is not None and body.spine:
        # Bend the spine sideways so the withers follow the chest sway (linear in the bend).
        def withers_side(R):
            P = joint_world(skeleton, R, t_loc, body.withers)[1]
            return (P[:, 0] - xz[:, 0]) * left[:, 0] + (P[:, 2] - xz[:, 1]) * left[:, 1]

        x0 = withers_side(R_loc)
        trial = R_loc.copy()
        step = 0.05
        for j in body.spine:
            turn_joint(body, trial, j, _axis_rot(np.full(n, step / ns), [0, 1, 0]))
        gain = (withers_side(trial) - x0) / step
        bend = np.where(np.abs(gain) > 1e-9, (tm.chest_sway - x0) / np.where(np.abs(gain) > 1e-9, gain, 1.0), 0.0)
        bend = np.clip(bend, -0.6, 0.6)
        for j in body.spine:
            turn_joint(body, R_loc, j, _axis_rot(bend / ns, [0, 1, 0]))
    return R_loc, t_loc, tm
