"""Motion quality of a clip: foot skating, ground penetration, footfalls, IK residual, jerk.

Everything is measured on the clip as a player would show it: the clip is sampled
at its key times, posed by forward kinematics, and the paws (the semantic
``*_paw_*`` joints, at ground contact) are compared with the terrain.

Foot skating follows the usual weighting (e.g. Zhang et al. 2018, mode-adaptive
networks): the horizontal paw displacement of each frame times
clip(2 − 2^(h/H), 0, 1), with h the paw's height above the ground and H = 2.5 % of
the leg length, so a paw on the ground counts fully and one lifted by H not at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ik.leg import LEGS, leg_chains
from ..files.atomic import atomic_path
from .clip import Clip
from .gait_table import hip_height
from .pose import poses_world
from .terrain import Terrain

__all__ = ["MotionMetrics", "REACHED_TOL", "motion_metrics", "footfall_diagram", "contact_events"]

#: A paw played back from a baked clip counts as on its target within this fraction of the
#: shortest leg (the keys' rotations round the IK's exact hits).
REACHED_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class MotionMetrics:
    """Measured quality of one clip. Legs are in the order LH, LF, RH, RF.

    Attributes
    ----------
    frames : int, poses measured.
    fps : float, frame rate (from the key spacing).
    hip_height : float, rest hip height of the skeleton (units).
    leg_length : (4,) float64, rest leg lengths (units).
    foot_skating : float, mean weighted horizontal paw displacement per frame (units),
        over every frame step and leg; a step's weight uses the paw's mean height over
        its two frames, and in-place clips measure against the moving ground.
    foot_skating_per_leg : (4,) float64.
    foot_skating_hip : float, ``foot_skating / hip_height``.
    penetration : float, deepest paw below the terrain (units, ≥ 0).
    penetration_leg : float, ``penetration`` over the shortest leg length.
    duty : (4,) float64, achieved duty factor per leg (NaN with no full stride).
    phase_offset : (4,) float64, achieved touchdown phase after LH touchdown, in [0, 1).
    stride_frequency : float, Hz, from the LH touchdowns (NaN if fewer than two).
    reached : bool or None, every paw met its target within ``REACHED_TOL`` × the shortest
        leg (the clip played back from its keys), when targets are given.
    residual : float or None, worst paw distance from its target (units), when targets are given.
    jerk : float, RMS third time derivative of the world joint positions (units / s³).
    contact : (T, 4) bool, paw within contact tolerance of the ground.
    touchdowns, liftoffs : tuple of 4 (K,) arrays, sub-frame event times (s).
    """

    frames: int
    fps: float
    hip_height: float
    leg_length: np.ndarray
    foot_skating: float
    foot_skating_per_leg: np.ndarray
    foot_skating_hip: float
    penetration: float
    penetration_leg: float
    duty: np.ndarray
    phase_offset: np.ndarray
    stride_frequency: float
    reached: bool | None
    residual: float | None
    jerk: float
    contact: np.ndarray
    touchdowns: tuple
    liftoffs: tuple

    def to_dict(self) -> dict:
        """JSON-ready summary (legs keyed LH, LF, RH, RF)."""
        legs = list(LEGS)

        def per_leg(a):
            return {k: (None if not np.isfinite(v) else round(float(v), 6)) for k, v in zip(legs, a)}

        return {
            "frames": self.frames, "fps": round(self.fps, 6), "hip_height": self.hip_height,
            "foot_skating": self.foot_skating, "foot_skating_per_hip_height": self.foot_skating_hip,
            "foot_skating_per_leg": per_leg(self.foot_skating_per_leg),
            "penetration": self.penetration, "penetration_per_leg_length": self.penetration_leg,
            "duty_factor": per_leg(self.duty), "phase_offset": per_leg(self.phase_offset),
            "stride_frequency_hz": None if not np.isfinite(self.stride_frequency) else self.stride_frequency,
            "reached": self.reached, "residual": self.residual, "jerk": self.jerk,
        }


def contact_events(height: np.ndarray, times: np.ndarray, eps: float):
    """Sub-frame touchdown and lift-off times of one paw.

    A planted paw sits exactly on the ground, so the event time is found from the
    swing side: the swing height is extrapolated linearly (from its two frames next
    to the event) to where it meets ``eps``.

    Parameters
    ----------
    height : (T,) float64, paw height above the ground (units).
    times : (T,) float64 seconds.
    eps : float, height at or below which the paw is in contact.

    Returns
    -------
    contact : (T,) bool; touchdowns, liftoffs : (K,) float64 seconds.
    """
    c = height <= eps
    T = c.size
    downs, ups = [], []
    for k in np.flatnonzero(c[1:] != c[:-1]):
        t0, t1 = times[k], times[k + 1]
        if c[k + 1]:  # touchdown between k (swing) and k + 1
            s, a, b = k, k - 1, k
            back = True
        else:  # lift-off between k (stance) and k + 1
            s, a, b = k + 1, k + 2, k + 1
            back = False
        if 0 <= a < T and not c[a] and height[a] != height[b]:
            slope = (height[a] - height[b]) / abs(times[a] - times[b])  # height per second away from contact
            dt = (height[s] - eps) / slope if slope > 0 else 0.0
            t = times[s] + dt if back else times[s] - dt
        else:
            h0, h1 = height[k], height[k + 1]
            t = t0 + (t1 - t0) * (h0 - eps) / (h0 - h1)
        (downs if back else ups).append(float(np.clip(t, t0, t1)))
    return c, np.array(downs), np.array(ups)


def _circular_mean(x: np.ndarray) -> float:
    if x.size == 0:
        return float("nan")
    a = 2 * np.pi * x
    return float((np.arctan2(np.sin(a).mean(), np.cos(a).mean()) / (2 * np.pi)) % 1.0)


def motion_metrics(clip: Clip, skeleton, terrain: Terrain | None = None, *, paw_targets=None) -> MotionMetrics:
    """Measure ``clip`` played on ``skeleton``.

    Parameters
    ----------
    clip : Clip keyed at a constant frame rate (as `bake_clip` makes them).
    skeleton : Skeleton the clip animates (same joint names).
    terrain : Terrain the clip walks on (default: the floor y = 0).
    paw_targets : None or (T, 4, 3) IK paw targets at the key times, for the IK residual.

    Returns
    -------
    MotionMetrics.
    """
    if not isinstance(clip, Clip):
        raise TypeError(f"clip: expected a Clip, got {type(clip).__name__}")
    if terrain is not None and not isinstance(terrain, Terrain):
        raise TypeError(f"terrain: expected a Terrain, got {type(terrain).__name__}")
    terrain = Terrain.flat(0.0) if terrain is None else terrain
    times = clip.times()
    T = times.size
    if T < 4:
        raise ValueError(f"clip: expected at least 4 keyed frames to measure, got {T}")
    dt = np.diff(times)
    fps = float(1.0 / dt.mean())
    _, P = poses_world(skeleton, clip.sample(skeleton, times))
    chains = leg_chains(skeleton)
    paws = P[:, [c.joints[3] for c in chains]]  # (T, 4, 3)
    leg_len = np.array([c.length for c in chains])
    H = 0.025 * leg_len
    g = clip.ground_velocity
    ground = terrain.height(paws[..., 0] - g[0] * times[:, None], paws[..., 2] - g[2] * times[:, None])
    h = paws[..., 1] - ground

    step = np.diff(paws, axis=0) - g * dt[:, None, None]
    horiz = np.hypot(step[..., 0], step[..., 2])
    hm = 0.5 * (h[1:] + h[:-1])
    w = np.clip(2.0 - np.power(2.0, hm / H), 0.0, 1.0)
    skate_leg = (horiz * w).mean(axis=0)
    hip = hip_height(skeleton)
    depth = float(max(0.0, -h.min()))

    eps = 1e-3 * H
    contact = np.zeros((T, 4), dtype=bool)
    tds, los = [], []
    for i in range(4):
        c, td, lo = contact_events(h[:, i], times, float(eps[i]))
        contact[:, i] = c
        tds.append(td)
        los.append(lo)
    duty = np.full(4, np.nan)
    for i in range(4):
        td, lo = tds[i], los[i]
        vals = []
        for a, b in zip(td[:-1], td[1:]):
            lo_in = lo[(lo > a) & (lo < b)]
            if lo_in.size == 1:
                vals.append((lo_in[0] - a) / (b - a))
        if vals:
            duty[i] = float(np.mean(vals))
    ref = tds[0]
    freq = float(1.0 / np.diff(ref).mean()) if ref.size >= 2 else float("nan")
    phase = np.full(4, np.nan)
    if ref.size >= 2:
        for i in range(4):
            offs = []
            for t in tds[i]:
                j = np.searchsorted(ref, t + 1e-9, side="right") - 1
                if 0 <= j < ref.size - 1:
                    offs.append((t - ref[j]) / (ref[j + 1] - ref[j]))
            phase[i] = _circular_mean(np.array(offs) % 1.0)
    resid = None
    if paw_targets is not None:
        tg = np.asarray(paw_targets, dtype=np.float64)
        if tg.shape != paws.shape:
            raise ValueError(f"paw_targets: expected shape {paws.shape}, got {tg.shape}")
        resid = float(np.linalg.norm(paws - tg, axis=-1).max())
    jerk = float("nan")
    if T >= 4:
        d3 = np.diff(P, n=3, axis=0) * fps**3
        jerk = float(np.sqrt((d3**2).sum(axis=-1).mean()))
    return MotionMetrics(T, fps, hip, leg_len, float(skate_leg.mean()), skate_leg, float(skate_leg.mean() / hip),
                         depth, depth / float(leg_len.min()), duty, phase, freq,
                         None if resid is None else bool(resid <= REACHED_TOL * float(leg_len.min())), resid, jerk, contact,
                         tuple(tds), tuple(los))


def footfall_diagram(metrics: MotionMetrics, path, title: str = "", width: int = 900) -> None:
    """Draw a Hildebrand footfall diagram (one bar per leg, black while in contact) as a PNG.

    Parameters
    ----------
    metrics : MotionMetrics of the clip (its ``contact`` and frame rate).
    path : output .png path (written atomically).
    title : text above the diagram.
    width : image width in pixels.
    """
    from PIL import Image, ImageDraw

    if not isinstance(metrics, MotionMetrics):
        raise TypeError(f"metrics: expected MotionMetrics, got {type(metrics).__name__}")
    if not (isinstance(width, int) and width >= 200):
        raise ValueError(f"width: expected an integer >= 200 pixels, got {width!r}")
    C = metrics.contact
    T = C.shape[0]
    left, top, row, gap = 60, 40 if title else 16, 26, 10
    height = top + 4 * (row + gap) + 30
    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    if title:
        d.text((left, 12), title, fill="black")
    x0, x1 = left, width - 20
    duration = (T - 1) / metrics.fps
    for r, key in enumerate(LEGS):
        y = top + r * (row + gap)
        d.text((10, y + row // 2 - 6), key, fill="black")
        d.rectangle([x0, y, x1, y + row], outline=(180, 180, 180))
        c = C[:, r]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], c.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            xa = x0 + (x1 - x0) * a / max(T - 1, 1)
            xb = x0 + (x1 - x0) * (b - 1) / max(T - 1, 1)
            d.rectangle([xa, y + 2, max(xb, xa + 1), y + row - 2], fill="black")
    ybase = top + 4 * (row + gap)
    for k in range(int(duration) + 1):
        x = x0 + (x1 - x0) * k / max(duration, 1e-9)
        d.line([x, ybase, x, ybase + 5], fill="black")
        d.text((x - 3, ybase + 8), f"{k}s", fill="black")
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
