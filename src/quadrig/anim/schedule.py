"""The gait plan: which gait runs when, its stride phase and every leg's footfalls.

Everything is laid out on a fine time grid that starts a few strides before the clip
and ends a few after it, so that the first and last strides are whole. Gait changes
(automatic, by Froude number with hysteresis) blend every parameter over
``blend_strides`` strides: the footfall offsets circularly, the rest linearly, while
the stride phase runs on continuously, so a change of speed or gait never pops.

Left and right are not mirror-perfect: a seeded variation (touchdown offsets within
±0.005 of a stride, duty factors within ±0.008, swing clearance within ±6 %, swing peak
within ±0.02 of the swing) makes each clip its own and reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import limits
from .gait_table import GAITS, amplitude_scale, choose_gait, froude
from .stride import Body, GaitParams, check_speed

__all__ = ["GaitPlan", "STYLE_KEYS", "plan_gait", "speed_profile"]

#: Per-gait style values blended along the plan (see `GaitSpec`); amplitudes scale with speed.
STYLE_KEYS = ("crouch", "beats", "vault", "clear_f", "clear_h", "swing_peak", "heave", "sway_p", "sway_c", "pitch",
              "roll", "yaw", "flex", "flex_lag", "head_bob", "head_lag", "tail_lat", "tail_vert")


def _style(name: str, fr: float) -> dict[str, float]:
    s = GAITS[name]
    a = float(amplitude_scale(fr, name))
    pitch, roll, yaw = s.pelvis_turn
    return {"crouch": s.crouch, "beats": float(s.beats), "vault": 1.0 if s.vaulting else -1.0,
            "clear_f": s.clearance[0] * a ** 0.5, "clear_h": s.clearance[1] * a ** 0.5, "swing_peak": s.swing_peak,
            "heave": s.heave * a, "sway_p": s.sway[0] * a, "sway_c": s.sway[1] * a, "pitch": pitch * a,
            "roll": roll * a, "yaw": yaw * a, "flex": s.spine_flex * a, "flex_lag": s.flex_lag,
            "head_bob": s.head_bob * a, "head_lag": s.head_lag, "tail_lat": s.tail[0], "tail_vert": s.tail[1]}


@dataclass(frozen=True, eq=False)
class GaitPlan:
    """A gait laid out on a fine time grid ``tg`` (N,) seconds.

    Attributes
    ----------
    tg : (N,) grid times, seconds, from before 0 to after the clip's end.
    times : (T,) frame times of the clip, seconds.
    duration : float, clip seconds (an in-place cycle is rounded to whole strides).
    speed : (N,) units/s the body moves at (slowed where a leg cannot reach).
    dist : (N,) distance along the path, units (0 at t = 0).
    frequency : (N,) stride frequency, Hz.
    duty : (N, 4) duty factor of each leg (LH, LF, RH, RF).
    offsets : (N, 4) touchdown phase offsets, fraction of the stride after LH touchdown.
    phase : (N,) stride phase (0 at t = 0, +1 per stride).
    psi : (N, 4) leg phases phase − offset; leg i touches down where psi crosses an integer.
    style : dict name → (N,) blended `STYLE_KEYS` values.
    touchdowns, liftoffs : tuple of 4 (K,) arrays, seconds.
    dominant : (N,) array of str, the dominant gait.
    params : GaitParams at t = 0.
    slowed : bool, some speed was lowered because a leg could not reach its stance.
    variation : dict of (4,) per-leg factors (``clearance``, ``peak``) of the seeded variation.
    """

    tg: np.ndarray
    times: np.ndarray
    duration: float
    speed: np.ndarray
    dist: np.ndarray
    frequency: np.ndarray
    duty: np.ndarray
    offsets: np.ndarray
    phase: np.ndarray
    psi: np.ndarray
    style: dict
    touchdowns: tuple
    liftoffs: tuple
    dominant: np.ndarray
    params: GaitParams
    slowed: bool
    variation: dict

    def at(self, key: str, t) -> np.ndarray:
        """Style value ``key`` at times ``t``."""
        return np.interp(t, self.tg, self.style[key])

    def leg_phase(self, t) -> np.ndarray:
        """(len(t), 4) leg phases psi at times ``t``."""
        return np.stack([np.interp(t, self.tg, self.psi[:, i]) for i in range(4)], axis=1)

    def duty_at(self, t) -> np.ndarray:
        """(len(t), 4) duty factors at times ``t``."""
        return np.stack([np.interp(t, self.tg, self.duty[:, i]) for i in range(4)], axis=1)


def speed_profile(speed, duration: float):
    """(callable t → v, constant?) from a float or a sequence of (time, speed) keys."""
    if isinstance(speed, (int, float)) and not isinstance(speed, bool):
        check_speed(speed)
        v = float(speed)
        return (lambda t: np.full(np.shape(t), v)), True
    try:
        keys = np.asarray(speed, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"speed: expected a number or (time, speed) pairs, got {speed!r}") from None
    if keys.ndim != 2 or keys.shape[1] != 2 or keys.shape[0] < 1:
        raise ValueError(f"speed: expected (time, speed) pairs, got shape {keys.shape}")
    if (np.diff(keys[:, 0]) <= 0).any() or not np.isfinite(keys).all() or (keys[:, 1] <= 0).any():
        raise ValueError("speed: key times must increase and speeds be finite and > 0")
    return (lambda t: np.interp(t, keys[:, 0], keys[:, 1])), keys.shape[0] == 1 or np.ptp(keys[:, 1]) == 0


def _circ_lerp(a: np.ndarray, b: np.ndarray, w) -> np.ndarray:
    d = (b - a + 0.5) % 1.0 - 0.5
    return a + np.asarray(w)[..., None] * d


def plan_gait(body: Body, fixed: str | None, vfun, constant: bool, duration: float, fps: float, in_place: bool,
              blend_strides: float, seed: int) -> GaitPlan:
    """Lay out the gait (``fixed`` name, or None for the automatic choice) for ``vfun`` (t → units/s)."""
    rng = np.random.default_rng(seed)
    d_off = np.concatenate([[0.0], rng.uniform(-0.005, 0.005, 3)])
    d_duty = rng.uniform(-0.008, 0.008, 4)
    variation = {"clearance": 1.0 + rng.uniform(-0.06, 0.06, 4), "peak": rng.uniform(-0.02, 0.02, 4)}

    def fr_of(v):
        return float(froude(v, body.hip_h, body.upm))

    v0, v1 = float(vfun(0.0)), float(vfun(duration))
    g0 = fixed or choose_gait(fr_of(v0))
    p0 = body.params(g0, v0)
    n_frames = limits.check("frames", round(duration * fps) + 1, f"clip: {duration:g} s at {fps:g} fps")
    if in_place:
        limits.check("frames", duration * p0.frequency * fps,
                     f"in-place clip: {duration:g} s of strides at {fps:g} fps")
        strides = max(1, int(round(duration * p0.frequency)))
        n_frames = max(2, int(round(strides / p0.frequency * fps))) + 1
        duration = (n_frames - 1) / fps
        f_loop = strides / duration
    times = np.arange(n_frames) / fps
    f_end = body.params(fixed or choose_gait(fr_of(v1)), v1).frequency
    pre, post = 3.0 / p0.frequency, 3.0 / f_end
    dtg = min(1.0 / (4 * fps), 1.0 / 480)
    limits.check("samples", (duration + pre + post) / dtg,
                 f"gait time grid: {duration:g} s plus {pre + post:g} s of run-up at {1 / dtg:g} samples/s")
    tg = np.arange(-pre, duration + post + dtg, dtg)
    vreq = vfun(np.clip(tg, 0.0, duration))
    names = list(GAITS)
    weights = np.zeros((tg.size, len(names)))
    cache: dict[tuple[str, float], GaitParams] = {}

    def par(g, v):
        key = (g, round(float(v), 9))
        if key not in cache:
            cache[key] = body.params(g, v)
        return cache[key]

    cur, prev, w = g0, g0, 1.0
    dom = []
    if fixed is not None:  # one gait throughout
        weights[:, names.index(fixed)] = 1.0
        dom = [fixed] * tg.size
    for i, (t, v) in enumerate(zip(tg, vreq) if fixed is None else ()):
        if fixed is None and t > 0:
            want = choose_gait(fr_of(v), cur)
            if want != cur and w >= 1.0:
                prev, cur, w = cur, want, 0.0
        if w < 1.0:
            f = (1 - w) * par(prev, v).frequency + w * par(cur, v).frequency
            w = min(1.0, w + f * dtg / blend_strides)
        weights[i, names.index(cur)] += w
        weights[i, names.index(prev)] += 1.0 - w
        dom.append(cur if w >= 0.5 else prev)
    used = [k for k, n in enumerate(names) if weights[:, k].any()]

    v_u, v_inv = np.unique(vreq, return_inverse=True)

    def mixed(getter):
        """(N, m) blend over the gaits in use of ``getter(gait, v)`` (m values), evaluated once per speed."""
        return sum(weights[:, k, None] * np.array([np.atleast_1d(getter(names[k], v)) for v in v_u])[v_inv]
                   for k in used)

    vg = mixed(lambda g, v: par(g, v).speed)[:, 0]
    slowed = any(par(names[k], v).slowed for k in used for v in v_u)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(tg))])
    dist -= np.interp(0.0, tg, dist)
    if in_place:
        dist = p0.speed * tg
    freq = mixed(lambda g, v: par(g, v).frequency)[:, 0]
    if in_place:
        freq[:] = f_loop
    dh = mixed(lambda g, v: [par(g, v).duty, par(g, v).duty_fore])
    duty = dh[:, [0, 1, 0, 1]] + d_duty
    sty = mixed(lambda g, v: [_style(g, fr_of(par(g, v).speed))[k] for k in STYLE_KEYS])
    style = {k: sty[:, m] for m, k in enumerate(STYLE_KEYS)}
    off = np.zeros((tg.size, 4))
    if len(used) == 1:
        off[:] = np.array(GAITS[names[used[0]]].offsets)
    else:  # pairwise circular blend from the previous to the current gait
        for i in range(tg.size):
            ks = [k for k in used if weights[i, k] > 0]
            o = np.array(GAITS[names[ks[0]]].offsets)
            if len(ks) > 1:
                o = _circ_lerp(o, np.array(GAITS[names[ks[1]]].offsets), weights[i, ks[1]])
            off[i] = o
        off = np.unwrap(off * 2 * np.pi, axis=0) / (2 * np.pi)
    off = off + d_off

    phase = np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * np.diff(tg))])
    phase -= np.interp(0.0, tg, phase)
    psi = phase[:, None] - off
    limits.check("samples", float(np.max(psi[-1] - psi[0])),
                 f"gait: footfalls per leg at speed {max(v0, v1):g} over {duration:g} s")
    if (np.diff(psi, axis=0) <= 0).any():
        raise ValueError("gait: the phase schedule is not monotonic; raise blend_strides")
    tds, los = [], []
    for i in range(4):
        k = np.arange(math.ceil(psi[0, i]), math.floor(psi[-1, i]) + 1)
        td = np.interp(k, psi[:, i], tg)
        lo = np.interp(k + np.interp(td, tg, duty[:, i]), psi[:, i], tg)
        tds.append(td)
        los.append(lo)
    return GaitPlan(tg, times, float(duration), vg, dist, freq, duty, off, phase, psi, style, tuple(tds), tuple(los),
                    np.array(dom), p0, bool(slowed), variation)
