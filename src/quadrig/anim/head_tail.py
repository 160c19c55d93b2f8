"""Head and tail: a head bob phased to the fore footfalls with a steady gaze, and a tail on a spring.

Head: the trunk carries the head up and down; the neck counters that (the head's
height follows its own stride-long running mean) and adds the gait's bob, lowest
``head_lag`` of a stride after each fore touchdown (after the leading fore in the
gallop). The head joint then turns against the pitch the neck and trunk give it, so
the gaze stays level. An optional look-at (`pose.look_at_frames`) works on top.

Tail: each of its lateral and vertical angles is a damped spring (natural frequency
√(1.5 g / L) of a rod of the tail's length L, damping ratio 0.5) driven by the pelvis'
yaw and by an active wag, which adds to the passive swing just what the gait's
amplitude needs; every bone down the chain lags its parent by a little, so the tip
whips. Any tail length works: a short stiff tail follows the wag, a long one lags it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .gait_table import G
from .pose import forward_kinematics, joint_world, rest_local_matrices
from .schedule import GaitPlan
from .stride import Body
from .trunk import beat_wave, trunk_motion, turn_joint

__all__ = ["head_neck", "tail_turns"]

_GAZE = 0.8  # share of the head's pitch swing that the head joint turns back
# The neck's turn (radians) that puts the head at its height: damped Newton steps, and its limit.
_NECK_ITERATIONS = 5
_NECK_STEP = 0.25
_NECK_MAX = 1.2
_TAIL_DAMPING = 0.5
_TAIL_LAG = 0.04  # stride fraction each tail bone lags its parent


def _stride_mean(x: np.ndarray, w: int, loop: bool) -> np.ndarray:
    """Running mean of ``x`` (T,) over ``w`` samples (one stride), periodic for a loop."""
    w = max(1, min(w, x.size - 1 if loop else x.size))
    if loop:
        core = x[:-1]
        m = np.convolve(np.concatenate([core[-w:], core, core[:w]]), np.ones(w) / w, mode="same")[w:w + core.size]
        return np.concatenate([m, m[:1]])
    pad = np.pad(x, (w // 2, w - 1 - w // 2), mode="edge")
    return np.convolve(pad, np.ones(w) / w, mode="valid")


def _axis_rot(angle, axis) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, axis)).as_matrix()


def head_neck(body: Body, plan: GaitPlan, R_loc: np.ndarray, t_loc: np.ndarray, fps: float, loop: bool) -> None:
    """Turn neck and head of the posed body (R_loc, t_loc at the clip's frames) in place."""
    if not body.neck or body.head is None:
        return
    sk = body.sk
    times = plan.times
    f = float(np.interp(0.5 * times[-1], plan.tg, plan.frequency))
    w = int(round(fps / f))
    y0 = joint_world(sk, R_loc, t_loc, body.head)[1][:, 1]
    psi = plan.leg_phase(times)
    off = np.stack([np.interp(times, plan.tg, plan.offsets[:, i]) for i in range(4)], axis=1)
    rel = (off - off[:, :1]) % 1.0
    lead = np.where(rel[:, 1] >= rel[:, 3], psi[:, 1], psi[:, 3])
    lag = plan.at("head_lag", times)
    shape = beat_wave(psi[:, 1] - lag, lead - lag, plan.at("beats", times))
    target = _stride_mean(y0, w, loop) - 0.5 * plan.at("head_bob", times) * body.hip_h * shape
    n = len(body.neck)
    alpha = np.zeros(times.size)
    step = 0.05
    rest = R_loc[:, body.neck]  # the trial turns go on R_loc's neck and are undone from this copy
    a = sk.parents[body.neck[0]]
    above = (a,) + joint_world(sk, R_loc, t_loc, a)  # the neck's parent, which the trial turns leave be

    def head_y(angle):
        turn = _axis_rot(angle, [1, 0, 0])
        for j in body.neck:
            turn_joint(body, R_loc, j, turn)
        y = joint_world(sk, R_loc, t_loc, body.head, base=above)[1][:, 1]
        R_loc[:, body.neck] = rest
        return y

    for _ in range(_NECK_ITERATIONS):
        y_step = head_y(np.full(times.size, step / n) + alpha / n)
        y_now = head_y(alpha / n)
        gain = (y_step - y_now) / step
        ok = np.abs(gain) > 1e-9 * body.hip_h
        step_a = np.where(ok, (target - y_now) / np.where(ok, gain, 1.0), 0.0)
        alpha = np.clip(alpha + np.clip(step_a, -_NECK_STEP, _NECK_STEP), -_NECK_MAX, _NECK_MAX)
    for j in body.neck:
        turn_joint(body, R_loc, j, _axis_rot(alpha / n, [1, 0, 0]))
    if sk.has("nose"):
        aim = joint_world(sk, R_loc, t_loc, sk.index("nose"))[1] - joint_world(sk, R_loc, t_loc, body.head)[1]
        elev = np.arctan2(aim[:, 1], np.hypot(aim[:, 0], aim[:, 2]))
        turn_joint(body, R_loc, body.head, _axis_rot(_GAZE * (elev - _stride_mean(elev, w, loop)), [1, 0, 0]))


def _spring(x: np.ndarray, dt: float, omega: float) -> np.ndarray:
    """Response of the damped spring ω² / (s² + 2ζωs + ω²) to ``x`` sampled every ``dt`` s, at rest at x[0]."""
    from scipy.signal import bilinear, lfilter, lfilter_zi  # scipy.signal takes ~1 s to import: only for clips

    b, a = bilinear([omega**2], [1.0, 2 * _TAIL_DAMPING * omega, omega**2], fs=1.0 / dt)
    return lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])[0]


def _gain(omega: float, w: np.ndarray) -> np.ndarray:
    """Complex gain of the spring at angular frequencies ``w``."""
    return omega**2 / (omega**2 - w**2 + 2j * _TAIL_DAMPING * omega * w)


def _chord_gains(body: Body) -> tuple[float, float]:
    """Change of the tail chord's (lateral, vertical) angle per radian of bend at every tail bone."""
    sk = body.sk
    base, tip = sk.index("tail_base"), sk.index("tail_tip")
    out = []
    for axis, comp in (([0.0, 1.0, 0.0], 0), ([1.0, 0.0, 0.0], 1)):
        R = rest_local_matrices(sk, 2)
        for j in body.tail:
            turn_joint(body, R, j, _axis_rot(np.array([0.0, 1e-3]), axis))
        P = forward_kinematics(sk, R)[1]
        c = P[:, tip] - P[:, base]
        ang = np.arctan2(c[:, 0], -c[:, 2]) if comp == 0 else np.arctan2(c[:, 1], np.hypot(c[:, 0], c[:, 2]))
        out.append(float((ang[1] - ang[0]) / 1e-3))
    return out[0], out[1]


def tail_turns(body: Body, plan: GaitPlan, heading_rate: np.ndarray, loop: bool = False) -> np.ndarray | None:
    """(T, n_tail, 3) turns (rotation vectors in the body's axes) of the tail bones at the clip's frames.

    ``heading_rate`` : (N,) path yaw rate on the plan's grid, radians / s (the tail swings out of a turn).
    ``loop`` : the clip is a seamless cycle: the spring runs to its periodic steady state.
    """
    if not body.tail:
        return None
    sk = body.sk
    P0 = body.P0
    L = float(np.linalg.norm(np.diff(P0[body.tail + [sk.index("tail_tip")]], axis=0), axis=1).sum())
    if not L > 0:
        return None
    times = plan.times
    ts = times[:-1] if loop else plan.tg
    dt = float(ts[1] - ts[0])
    omega = float(np.sqrt(1.5 * G * body.upm / L))
    tm = trunk_motion(plan, body, ts)
    f_s = np.interp(ts, plan.tg, plan.frequency)
    w_s = 2 * np.pi * f_s
    H1 = _gain(omega, w_s)
    # Lateral: pelvis yaw −(Y/2) cos 2πψ_LH; the wag adds in phase with the passive swing.
    yaw_amp = 0.5 * plan.at("yaw", ts)
    c = (H1 - 1.0) * (-yaw_amp)
    alpha = np.maximum(0.0, (0.5 * plan.at("tail_lat", ts) - np.abs(c)) / np.abs(H1))
    ang = 2 * np.pi * tm.psi[:, 0] + np.angle(c) - np.angle(H1)
    lat_in = tm.yaw + alpha * np.cos(ang) - 0.1 * np.interp(ts, plan.tg, heading_rate)
    # Vertical: the wag at the trunk's beats, scaled so the spring passes the gait's amplitude.
    x = tm.phase - 0.5 * (tm.off[:, 0] + tm.off[:, 2])
    H2 = _gain(omega, 2 * w_s)
    v_amp = 0.5 * plan.at("tail_vert", ts)
    b = np.clip(tm.beats, 1.0, 2.0)  # each harmonic divided by the spring's gain at its frequency
    vert_in = v_amp * ((b - 1.0) * np.cos(4 * np.pi * x) / np.abs(H2) + (2.0 - b) * np.cos(2 * np.pi * x) / np.abs(H1))
    if loop:  # repeat the cycle until the spring has forgotten how it started, keep the last
        reps = int(np.clip(np.ceil(12.0 / (_TAIL_DAMPING * omega * ts.size * dt)), 2, 50))
        lat = _spring(np.tile(lat_in, reps), dt, omega)[-ts.size:] - tm.yaw
        vert = _spring(np.tile(vert_in, reps), dt, omega)[-ts.size:]
    else:
        lat = _spring(lat_in, dt, omega) - tm.yaw
        vert = _spring(vert_in, dt, omega)
    g_l, g_v = _chord_gains(body)
    f = np.interp(times, plan.tg, plan.frequency)
    period = ts.size * dt if loop else None
    out = np.zeros((times.size, len(body.tail), 3))
    for k in range(len(body.tail)):
        tk = times - k * _TAIL_LAG / f
        out[:, k, 1] = np.interp(tk, ts, lat, period=period) / (g_l if abs(g_l) > 1e-6 else 1.0)
        out[:, k, 0] = np.interp(tk, ts, vert, period=period) / (g_v if abs(g_v) > 1e-6 else 1.0)
    return out
