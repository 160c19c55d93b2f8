"""Procedural quadruped gaits with planted feet and a living body, baked to a `Clip`.

The stages, each in its own module:

- `gait_table`: footfall patterns, duty factors and body style per gait, and the
  Froude relations of a real dog (stride length from speed within each gait);
- `stride`: stride parameters at a speed and what the legs reach (`Body`);
- `schedule`: the gait laid out in time, blended across changes of speed or gait;
- `trunk`: pelvis and chest heave, sway, roll, yaw, pitch and spine flexion;
- `swing`: footholds and the folding, asymmetric swing of each paw;
- `head_tail`: head bob with a steady gaze, and the tail's damped spring.

Here they are put together: the body follows its gait motion and the ground under
the feet, legs are solved by IK every frame to planted or swinging paw targets, and
where a planted paw is still out of reach the body comes down by just enough,
smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from .clip import Clip, bake_clip
from .gait_table import (
    G, GAITS, LEG_ORDER, GaitSpec, choose_gait, duty_from_froude, frequency_from_froude, froude, gait_speeds,
    hip_height, resolve_gait, stride_from_froude,
)
from .head_tail import head_neck, tail_turns
from .path import Path
from .pose import Poses, forward_kinematics, joint_world, local_from_world, look_at_frames, matrices_to_quats
from .schedule import plan_gait, speed_profile
from .stride import Body, GaitParams, gait_params
from .swing import paw_plan
from .terrain import Terrain
from .trunk import trunk_locals, trunk_motion, turn_joint, yaw_matrices

__all__ = [
    "G", "GAITS", "LEG_ORDER", "GaitSpec", "GaitParams", "GaitResult", "choose_gait", "duty_from_froude", "froude",
    "frequency_from_froude", "gait_params", "gait_speeds", "generate_gait", "hip_height", "resolve_gait",
    "stride_from_froude",
]


@dataclass(frozen=True, eq=False)
class GaitResult:
    """A generated gait clip and what it was asked to do.

    Attributes
    ----------
    clip : Clip (root translation and rotation, every animated joint's rotation).
    times : (T,) float64 frame times, seconds.
    paw_targets : (T, 4, 3) world paw targets (LH, LF, RH, RF), skeleton units.
    contact : (T, 4) bool, the foot is planted (in stance).
    duty : (T, 4) float64 requested duty factor of each leg.
    offsets : (T, 4) float64 requested phase offsets (fraction of stride after LH touchdown).
    frequency : (T,) float64 stride frequency, Hz.
    gait : (T,) array of str, the dominant gait at each frame.
    params : GaitParams at t = 0.
    reached : bool, every paw met its target (as the gait finally aims it) within the leg
        solver's tolerance in every frame.
    residual : float, the worst paw distance from its target, units.
    paw_residual : (T, 4) float64, paw distance from its target after IK, units.
    touchdowns : tuple of 4 (K,) arrays, touchdown times per leg, seconds.
    liftoffs : tuple of 4 (K,) arrays, lift-off times matching ``touchdowns``.
    speed : (T,) float64 speed the body moves at, units/s.
    slowed : bool, a leg could not reach the stride of the requested speed, so the clip
        runs slower (`GaitParams.slowed`); the stride is never shortened.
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
    reached: bool
    residual: float
    paw_residual: np.ndarray
    touchdowns: tuple = field(default=())
    liftoffs: tuple = field(default=())
    speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    slowed: bool = False


# Body drop that keeps planted paws in reach: passes of IK (each lowers the body by what
# the planted paws still miss), the tolerance as a fraction of the shortest leg, and the
# half-width of the smoothing window in seconds.
_REACH_PASSES = 12
_REACH_TOL = 1e-7
_REACH_SMOOTH_S = 0.05
_REACH_SMOOTH_STRIDE = 0.08  # the window is at least this fraction of a stride
# Most the spine bows (radians, nose down) to keep fore paws in reach.
_BOW_MAX = 0.3
# A planted leg stops this fraction of its length short of straight (a straight leg has no
# bending plane, so its knee could flip).
_STRAIGHT_MARGIN = 0.003
# A swing paw stays about this fraction of its leg's length below the leg root (higher, the leg
# folds flat, where the elbow or knee turns half a circle within a frame or two), capped softly
# from this fraction below that, and never lower than the last fraction over the ground.
_FOLD_MIN = 0.4
_FOLD_SOFT = 0.05
_FOLD_KEEP = 0.1


def _envelope(x: np.ndarray, w: int, loop: bool = False) -> np.ndarray:
    """A smooth curve at or above ``x`` (T,): the running maximum over ±2w samples,
    then twice its running mean over ±w (every value at t averages maxima that each
    cover t, so it never drops below x[t]). A loop (last sample = first) wraps around."""
    core = x[:-1] if loop else x
    w = max(0, min(w, (core.size - 1) // 4))
    if w == 0:
        return x.copy()

    def run(a, k, fn):
        pad = np.concatenate([a[-k:], a, a[:k]]) if loop else np.pad(a, k, mode="edge")
        return fn(np.lib.stride_tricks.sliding_window_view(pad, 2 * k + 1), axis=1)

    out = run(run(run(core, 2 * w, np.max), w, np.mean), w, np.mean)
    return np.concatenate([out, out[:1]]) if loop else out


def _reach(body: Body, R_loc: np.ndarray, t_loc: np.ndarray, targets, rot, phi, contact, hold, floor, heading,
           fps: float, freq: float, loop: bool):
    """Solve the legs, lowering the body where a planted paw is out of reach (t_loc's root and R_loc's spine, in place).

    The hind legs' shortfall brings the whole body down; what the fore legs still miss
    bows the spine (nose down, up to ``_BOW_MAX`` radians), which lowers the shoulders
    and leaves the pelvis where it is; beyond that the body comes down. Both are smooth
    envelopes over the shortfall, solved from the legs' geometry (the bow by Newton steps
    on the shoulders' motion). Swinging paws are kept below their leg roots and within the
    reach of their wanted ankle angle (``floor`` (T, 4): the ground under each paw). Returns
    (R_world (T, J, 3, 3) with the legs solved, IK residual (T, 4), reached (T, 4)).
    """
    sk = body.sk
    T = t_loc.shape[0]
    tol = _REACH_TOL * body.leg_len.min()
    w = max(1, int(round(max(_REACH_SMOOTH_S, _REACH_SMOOTH_STRIDE / freq) * fps)))
    t0 = t_loc.copy()
    spine0 = R_loc[:, body.spine]  # the unbowed spine (a copy)
    Rt = None
    drop, bow = np.zeros(T), np.zeros(T)
    ns = max(len(body.spine), 1)
    fore = [1, 3]

    R_w, P_w = forward_kinematics(sk, R_loc, t_loc)
    # The bow turns about the horizontal lateral axis (the heading's +X), not the rolled
    # pelvis' own, so that it does not swing the withers sideways.
    side = np.stack([np.cos(heading), np.zeros(T), -np.sin(heading)], axis=1)
    axes = {j: np.einsum("tba,tb->ta", R_w[:, sk.parents[j]], side) for j in body.spine}

    def bowed(angle, out):
        # Only the spine is bowed: ``out`` is R_loc, or a trial copy of it, elsewhere.
        for m, j in enumerate(body.spine):
            out[:, j] = Rotation.from_rotvec(axes[j] * (angle / ns)[:, None]).as_matrix() @ spine0[:, m]
        return out

    # Where the ankle sits from each paw at its wanted angle φ (T, 4, 3), and the reach of the
    # two upper bones: a swing paw reaching forward aims no farther than the leg reaches keeping
    # that φ, so φ does not snap to the reach limit before touchdown.
    fwd = np.stack([np.sin(heading), np.zeros(T), np.cos(heading)], axis=1)
    off = np.zeros(targets.shape)
    for i, ch in enumerate(body.poser.chains):
        b = rot[:, i] @ ch.back
        b[:, 1] = 0.0
        b /= np.maximum(np.linalg.norm(b, axis=1), 1e-12)[:, None]
        off[:, i] = ch.lengths[2] * (np.cos(phi[:, i])[:, None] * b + np.sin(phi[:, i])[:, None] * [0.0, 1.0, 0.0])
    two = np.array([(ch.lengths[0] + ch.lengths[1]) for ch in body.poser.chains]) * (1.0 - 2.0 * _STRAIGHT_MARGIN)
    l3sq = np.sum(off * off, axis=-1)

    def reach_at_phi(e):
        # Largest s with |s·e + off| <= two: the paw's distance along unit e at which the ankle is at full reach.
        ec = np.sum(e * off, axis=-1)
        return -ec + np.sqrt(np.maximum(ec * ec - l3sq + two**2, 0.0))

    for k in range(_REACH_PASSES):
        # A paw high in its swing aims where its leg reaches bent (a straight leg has no bending
        # plane, so its knee could flip): the target is what the paw does.
        dv = targets - P_w[:, body.leg_roots]
        dist = np.linalg.norm(dv, axis=-1)
        top = (1.0 - 2.0 * _STRAIGHT_MARGIN) * body.leg_len
        top = np.where(np.einsum("tli,ti->tl", dv, fwd) > 0.0, np.minimum(top, reach_at_phi(dv / dist[..., None])), top)
        far = ~hold & (dist > top)
        if far.any():
            targets[far] -= dv[far] * (1.0 - (top / dist)[far])[:, None]
        # A swinging paw stays that far below its leg root, so the leg never folds flat (a smooth,
        # rising cap: the arch keeps its peak time), but keeps some height over the ground.
        y = targets[..., 1]
        y_max = np.maximum(P_w[:, body.leg_roots, 1] - _FOLD_MIN * body.leg_len, floor + _FOLD_KEEP * body.leg_len)
        knee = y_max - _FOLD_SOFT * body.leg_len
        soft = knee + _FOLD_SOFT * body.leg_len * np.tanh((y - knee) / (_FOLD_SOFT * body.leg_len))
        targets[..., 1] = np.where(hold | (y <= knee), y, soft)
        ik = body.poser.pose(R_w, P_w, targets, paw_rotation=rot, phi=phi)
        resid = np.stack([r.residual for r in ik], axis=1)
        # The drop that puts each planted paw at the distance its leg still reaches, bent a little.
        r = P_w[:, body.leg_roots]
        d = r - targets
        dist = np.linalg.norm(d, axis=-1)
        horiz2 = d[..., 0] ** 2 + d[..., 2] ** 2
        can = np.minimum(np.where(resid > 0.0, dist - resid, body.leg_len), body.leg_len) \
            - _STRAIGHT_MARGIN * body.leg_len
        over = dist - can
        fits = horiz2 < can**2  # lowering the body helps only a paw within reach horizontally
        need = np.where(fits, d[..., 1] - np.sqrt(np.where(fits, can**2 - horiz2, 0.0)), 0.0)
        miss = np.where(contact & (over > 0.0), np.maximum(need, over), 0.0)
        # A paw just lifting off is held in reach too where lowering helps a little (else it leaves early).
        lift = hold & ~contact & (resid > 0.0) & fits
        miss = np.where(lift, np.minimum(need, 2.0 * resid), miss)
        short_h = miss[:, [0, 2]].max(axis=1)
        short_f = miss[:, fore].max(axis=1)
        planted = np.where(contact, miss, 0.0).max()
        if planted <= 1e-3 * tol or k == _REACH_PASSES - 1:
            break
        more_h = _envelope(np.where(short_h > 0.0, short_h + tol, 0.0), w, loop)
        d_bow = np.zeros(T)
        rest_f = np.maximum(short_f - more_h, 0.0)
        if body.spine and (rest_f > 0.0).any():
            # Newton step on the bow: the shoulders' motion per radian, from a small trial bow.
            step = 1e-3
            Rt = bowed(bow + step, R_loc.copy() if Rt is None else Rt)
            for m, i in enumerate(fore):
                S = r[:, i] - more_h[:, None] * [0.0, 1.0, 0.0]
                J = (joint_world(sk, Rt, t_loc, body.leg_roots[i])[1] - r[:, i]) / step
                e = S - targets[:, i]
                a2, b2 = np.einsum("ti,ti->t", J, J), 2.0 * np.einsum("ti,ti->t", J, e)
                c2 = np.einsum("ti,ti->t", e, e) - (can[:, i] - tol) ** 2
                disc = b2**2 - 4 * a2 * c2
                root_ = np.where(disc >= 0, (-b2 - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(2 * a2, 1e-30), np.inf)
                want = np.where((miss[:, i] > 0.0) & (c2 > 0.0), np.where(root_ > 0, root_, np.inf), 0.0)
                d_bow = np.maximum(d_bow, want)
            room = _BOW_MAX - bow
            # Where the spine is bowed all it may (or bowing cannot help) the body comes down instead.
            stuck = (room <= 1e-9) | (np.isinf(d_bow) & (rest_f > 0.0))
            more_h = np.maximum(more_h, _envelope(np.where(stuck, rest_f + tol, 0.0), w, loop))
            d_bow = np.minimum(_envelope(np.where(stuck, 0.0, np.minimum(d_bow, room)), w, loop), room)
        drop += more_h
        t_loc[:] = t0
        t_loc[:, body.root, 1] -= drop
        if not d_bow.any():  # the body only comes down: every joint moves with the root
            P_w[..., 1] -= more_h[:, None]
            continue
        bow += d_bow
        bowed(bow, R_loc)
        R_w, P_w = forward_kinematics(sk, R_loc, t_loc)
    return R_w, resid, np.stack([r.reached for r in ik], axis=1)


def _tilt(normals: np.ndarray) -> np.ndarray:
    """Minimal rotations (…, 3, 3) taking +Y to each unit normal."""
    shp = normals.shape[:-1]
    n = normals.reshape(-1, 3)
    axis = np.cross([0.0, 1.0, 0.0], n)
    s = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(s, n[:, 1])
    rv = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None] * ang[:, None], 0.0)
    return Rotation.from_rotvec(rv).as_matrix().reshape(shp + (3, 3))


def _check_inputs(duration, fps, blend_strides, units_per_metre, path, terrain, look_at, seed):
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
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed: expected an integer, got {type(seed).__name__}")
    if look_at is not None:
        look = np.asarray(look_at, dtype=np.float64)
        if look.shape[-1:] != (3,) or look.ndim > 2 or not np.isfinite(look).all():
            raise ValueError(f"look_at: expected a finite (3,) point or (T, 3) points, got shape {look.shape}")
        return look
    return None


def generate_gait(skeleton, gait: str = "auto", speed=1.0, duration: float = 2.0, *, fps: float = 60.0,
                  path: Path | None = None, terrain: Terrain | None = None, in_place: bool = False,
                  name: str | None = None, blend_strides: float = 1.5, units_per_metre: float = 1.0,
                  look_at=None, seed: int = 0) -> GaitResult:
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
    blend_strides : strides (≥ 1) over which a change of gait or speed is blended.
    units_per_metre : skeleton units per metre, for g in the Froude number.
    look_at : None, a (3,) world point or a (T, 3) point per frame for the head to
        look at while it moves (neck and head turned by the rotation-limited look-at,
        on top of the gait's head bob).
    seed : int, the seed of the small left/right variation (the same seed, the same clip).

    Returns
    -------
    GaitResult.
    """
    look = _check_inputs(duration, fps, blend_strides, units_per_metre, path, terrain, look_at, seed)
    auto = isinstance(gait, str) and gait.strip().lower() == "auto"
    fixed = None if auto else resolve_gait(gait)
    vfun, constant = speed_profile(speed, float(duration))
    body = Body(skeleton, units_per_metre)
    path = Path.straight(0.0) if path is None else path
    if in_place:
        if not constant or path.kind != "straight" or terrain is not None:
            raise ValueError("in_place: a seamless cycle needs a constant speed, a straight path and flat ground "
                             "(terrain=None)")
    terrain = Terrain.flat(0.0) if terrain is None else terrain
    plan = plan_gait(body, fixed, vfun, constant, float(duration), float(fps), in_place, blend_strides, int(seed))
    tg, times = plan.tg, plan.times
    T = times.size

    # -- the path on the grid, footholds under the leg roots at mid-stance --------------
    ps = path.at(plan.dist)
    xz_g = ps.xz - path.at([0.0]).xz[0] + body.P0[body.root, [0, 2]]
    head_g = ps.heading

    def path_at(t):
        xz = np.stack([np.interp(t, tg, xz_g[:, 0]), np.interp(t, tg, xz_g[:, 1])], axis=1)
        return xz, np.interp(t, tg, head_g)

    def stance_centre(i, t):
        xz, hd = path_at(t)
        R, tl, _ = trunk_locals(skeleton, body, plan, t, xz, hd)
        P = joint_world(skeleton, R, tl, body.leg_roots[i])[1]
        fwd = np.stack([np.sin(hd), np.cos(hd)], axis=1)
        left = np.stack([np.cos(hd), -np.sin(hd)], axis=1)
        along = np.einsum("ki,ki->k", P[:, [0, 2]] - xz, fwd)
        foot = xz + fwd * along[:, None] + left * body.paw_side[i]
        return np.stack([foot[:, 0], np.zeros(t.size), foot[:, 1]], axis=1), hd

    paws = paw_plan(body, plan, terrain, stance_centre)
    targets, contact, ground = paws.targets, paws.contact, paws.ground

    # -- the body: gait motion plus the ground under the feet ------------------------------
    xz, heading = path_at(times)
    tm = trunk_motion(plan, body, times)
    g_hind = 0.5 * (ground[:, 0] + ground[:, 2])
    g_front = 0.5 * (ground[:, 1] + ground[:, 3])
    tm = replace(tm, pitch=tm.pitch - np.arctan2(g_front - g_hind, body.girdle_dz),
                 roll=tm.roll + np.arctan2(0.5 * (ground[:, 0] + ground[:, 1] - ground[:, 2] - ground[:, 3]),
                                           max(body.width, 1e-9)))
    R_loc, t_loc, tm = trunk_locals(skeleton, body, plan, times, xz, heading, root_y=g_hind, tm=tm)
    rate = np.gradient(head_g, tg) if tg.size > 1 else np.zeros_like(tg)
    turns = tail_turns(body, plan, rate, in_place)
    if turns is not None:
        for k, j in enumerate(body.tail):
            turn_joint(body, R_loc, j, Rotation.from_rotvec(turns[:, k]).as_matrix())
    ground_velocity = np.zeros(3)
    if in_place:  # treadmill: the ground moves back under a body that stays put
        fwd = np.array([math.sin(heading[0]), 0.0, math.cos(heading[0])])
        shift = (t_loc[:, body.root] - t_loc[:1, body.root]) * [1.0, 0.0, 1.0]
        shift = np.outer(shift @ fwd, fwd)  # only the travel: the sway stays
        t_loc[:, body.root] -= shift
        targets -= shift[:, None, :]
        ground_velocity = -plan.params.speed * fwd
    rot = yaw_matrices(paws.yaw.ravel()).reshape(T, 4, 3, 3)
    if not terrain.is_flat:
        rot = _tilt(terrain.normal(targets[..., 0], targets[..., 2])) @ rot
    floor = np.maximum(ground, terrain.height(targets[..., 0], targets[..., 2]))
    R_w, resid, ok = _reach(body, R_loc, t_loc, targets, rot, paws.phi, contact, paws.hold, floor, heading, float(fps),
                        float(plan.frequency.max()), in_place)
    R_l = local_from_world(skeleton, R_w)
    head_neck(body, plan, R_l, t_loc, float(fps), in_place)
    if look is not None:
        goal = np.broadcast_to(look, (T, 3)) if look.ndim == 1 else look
        if goal.shape != (T, 3):
            raise ValueError(f"look_at: expected (3,) or ({T}, 3) points (one per frame), got shape {look.shape}")
        if in_place:
            goal = goal - shift
        look_at_frames(skeleton, R_l, t_loc, goal)
    poses = Poses(t_loc, matrices_to_quats(R_l, orthonormal=True))  # FK/IK frames and turns: rotations to rounding
    clip = bake_clip(name or (fixed or "auto"), skeleton, poses, fps, translated=[skeleton.names[body.root]],
                     ground_velocity=ground_velocity, loop=in_place)
    dom = plan.dominant[np.clip(np.searchsorted(tg, times), 0, tg.size - 1)]
    return GaitResult(
        clip, times, targets, contact, plan.duty_at(times),
        np.stack([np.interp(times, tg, plan.offsets[:, i]) % 1.0 for i in range(4)], 1),
        np.interp(times, tg, plan.frequency), dom, plan.params, bool(ok.all()), float(resid.max(initial=0.0)), resid,
        plan.touchdowns, plan.liftoffs,
        np.interp(times, tg, plan.speed), plan.slowed)
