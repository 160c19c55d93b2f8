"""Dimensionless statistics of a gait clip, measured as a viewer sees it (issue 13).

Everything is computed from the world joint positions of the baked clip (sampled at
its key times and posed by forward kinematics), never from the generator's own
parameters, so that a generator that does not do what it claims shows it here.
Lengths are divided by the rest hip height h and times by the stride period;
angles are peak-to-peak degrees. Per-stride values (one stride = one left-hind
touchdown to the next) are summarised by their median over the clip's strides.

Frames, from joint positions only (the semantic joints of DESIGN.md):

- pelvis: forward = spine_1 − pelvis, lateral = hip_l − hip_r (both rigid with the
  pelvis joint); pitch is the forward axis' elevation, yaw its heading relative to
  the direction of travel, roll the lateral axis' elevation;
- chest: the withers joint; spine flexion is the sagittal angle between the pelvis
  forward axis and the last spine bone (withers' parent → withers);
- head: the head joint; clearance: the paw joints' height above the floor;
- tail: tail_tip − tail_base in the pelvis frame, lateral = its azimuth, vertical = its
  elevation.

Lateral sway is measured across the direction of travel (the clip must run along a
straight line: the benchmark's clips do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ik.leg import leg_chains
from .clip import Clip
from .metrics import contact_events
from .pose import poses_world

__all__ = ["MotionStats", "motion_stats", "STAT_NAMES"]

#: The statistics of issue 13's table, in its order (keys of `MotionStats.values`).
STAT_NAMES: tuple[str, ...] = (
    "frequency", "stride", "duty_hind", "duty_fore", "pelvis_vertical", "pelvis_sway", "chest_sway",
    "pelvis_pitch", "pelvis_roll", "pelvis_yaw", "spine_flexion", "head_bob", "head_low_after_fore",
    "clearance_fore", "clearance_hind", "swing_peak", "tail_lateral", "tail_vertical",
)


@dataclass(frozen=True)
class MotionStats:
    """Dimensionless statistics of one clip.

    Attributes
    ----------
    values : dict name → float, the names of `STAT_NAMES`:
        frequency (stride frequency · √(h/g)), stride (stride length / h), duty_hind,
        duty_fore, pelvis_vertical / pelvis_sway / chest_sway (p-p / h), pelvis_pitch /
        pelvis_roll / pelvis_yaw / spine_flexion (p-p degrees), head_bob (p-p / h),
        head_low_after_fore (stride fraction from the latest fore touchdown to each head
        low point), clearance_fore / clearance_hind (highest paw in swing / h),
        swing_peak (time of that height, fraction of the swing), tail_lateral /
        tail_vertical (p-p degrees).
    pelvis_vertical_cycles : float, the dominant harmonic of the pelvis height per stride
        (2 for walk and trot, 1 for gallop and bound).
    strides : int, whole strides measured.
    hip_height : float, rest hip height h (units).
    """

    values: dict
    pelvis_vertical_cycles: float
    strides: int
    hip_height: float


def _ptp_per_stride(x: np.ndarray, bounds) -> float:
    return float(np.median([np.ptp(x[a:b + 1]) for a, b in bounds]))


def _cycles(x: np.ndarray, strides: int) -> float:
    """Dominant harmonic of ``x`` (samples over ``strides`` whole strides), cycles per stride."""
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size)))
    return float(np.argmax(spec[1:]) + 1) / strides


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def motion_stats(clip: Clip, skeleton, units_per_metre: float = 1.0, g: float = 9.81) -> MotionStats:
    """Measure the issue 13 statistics of ``clip`` played on ``skeleton`` (flat floor y = 0).

    Parameters
    ----------
    clip : Clip with root motion along a straight line, keyed at a constant frame rate,
        at least two whole strides long.
    skeleton : Skeleton with quadrig's semantic joints, standing on y = 0 at rest.
    units_per_metre : skeleton units per metre (for g in √(h/g)).
    g : gravity, m/s².

    Returns
    -------
    MotionStats.
    """
    if not isinstance(clip, Clip):
        raise TypeError(f"clip: expected a Clip, got {type(clip).__name__}")
    times = clip.times()
    _, P = poses_world(skeleton, clip.sample(skeleton, times))
    ix = skeleton.index
    chains = leg_chains(skeleton)
    P0 = skeleton.world_positions()
    h = float(np.mean([P0[c.joints[0], 1] for c in chains if c.key.endswith("H")]))
    paws = P[:, [c.joints[3] for c in chains]]
    eps = 1e-3 * 0.025 * np.array([c.length for c in chains])
    tds, los = [], []
    for i in range(4):
        _, td, lo = contact_events(paws[:, i, 1] - 0.0, times, float(eps[i]))
        tds.append(td)
        los.append(lo)
    ref = tds[0]
    if ref.size < 3:
        raise ValueError(f"clip: expected at least two whole strides (3 left-hind touchdowns), got {ref.size}")
    period = float(np.diff(ref).mean())
    freq = 1.0 / period
    fi = np.searchsorted(times, ref)
    bounds = list(zip(fi[:-1], np.minimum(fi[1:], times.size - 1)))
    sel = slice(fi[0], fi[-1] + 1)

    # Stride length: spacing of successive footholds of each leg.
    steps = []
    for i in range(4):
        k = np.clip(np.searchsorted(times, tds[i]) + 1, 0, times.size - 1)
        fh = paws[k, i][:, [0, 2]]
        steps.extend(np.linalg.norm(np.diff(fh, axis=0), axis=1).tolist())
    stride = float(np.median(steps))

    duty = []
    for i in range(4):
        vals = []
        for a, b in zip(tds[i][:-1], tds[i][1:]):
            lo = los[i][(los[i] > a) & (los[i] < b)]
            if lo.size == 1:
                vals.append((lo[0] - a) / (b - a))
        duty.append(np.mean(vals) if vals else np.nan)

    travel = _unit((P[-1, ix("pelvis")] - P[0, ix("pelvis")]) * [1.0, 0.0, 1.0])
    side = np.cross([0.0, 1.0, 0.0], travel)  # the animal's left

    def lateral(j):
        x = P[:, j] @ side
        return x - np.polyval(np.polyfit(times, x, 1), times)

    pel = P[:, ix("pelvis")]
    fwd = _unit(P[:, ix("spine_1")] - pel)
    lat = _unit(P[:, ix("hip_l")] - P[:, ix("hip_r")])
    pitch = np.degrees(np.arcsin(np.clip(fwd[:, 1], -1, 1)))
    roll = np.degrees(np.arcsin(np.clip(lat[:, 1], -1, 1)))
    yaw = np.degrees(np.arctan2(fwd @ side, fwd @ travel))
    w = ix("withers")
    chest = _unit(P[:, w] - P[:, skeleton.parents[w]])

    def sagittal(v):
        return np.arctan2(v[:, 1], v @ travel)

    flex = np.degrees(np.unwrap(sagittal(chest) - sagittal(fwd)))
    head_y = P[:, ix("head")][:, 1]

    # Head low points: the minimum of each half (walk, trot: the pelvis heaves twice a stride) or
    # whole (gallop) stride, timed from the latest fore touchdown before it.
    fore_td = np.sort(np.concatenate([tds[1], tds[3]]))
    n_str = len(bounds)
    cyc = _cycles(pel[sel, 1], n_str)
    beats = 2 if cyc > 1.5 else 1  # the head bobs with the trunk's beats
    lows = []
    for a, b in bounds:
        for m in range(beats):
            lo_i = a + (b - a) * m // beats
            hi_i = a + (b - a) * (m + 1) // beats
            if hi_i - lo_i < 3:
                continue
            k = lo_i + int(np.argmin(head_y[lo_i:hi_i + 1]))
            prior = fore_td[fore_td <= times[k]]
            if prior.size:
                lows.append(((times[k] - prior[-1]) * freq) % (1.0 / beats))
    head_low = float(np.median(lows)) if lows else float("nan")

    clear = {"H": [], "F": []}
    peak = []
    for i, c in enumerate(chains):
        for lo in los[i]:
            nxt = tds[i][tds[i] > lo]
            if nxt.size == 0:
                continue
            a, b = np.searchsorted(times, lo), np.searchsorted(times, nxt[0])
            if b - a < 3:
                continue
            k = a + int(np.argmax(paws[a:b, i, 1]))
            clear[c.key[1]].append(paws[k, i, 1] / h)
            peak.append((times[k] - lo) / (nxt[0] - lo))

    tail = P[:, ix("tail_tip")] - P[:, ix("tail_base")]
    up = _unit(np.cross(fwd, lat))
    lat_o = _unit(np.cross(up, fwd))
    t_l = np.degrees(np.arctan2(np.einsum("ti,ti->t", tail, lat_o), -np.einsum("ti,ti->t", tail, fwd)))
    t_v = np.degrees(np.arcsin(np.clip(np.einsum("ti,ti->t", _unit(tail), up), -1, 1)))

    vals = {
        "frequency": freq * np.sqrt(h / (g * units_per_metre)),
        "stride": stride / h,
        "duty_hind": float(np.nanmean([duty[0], duty[2]])),
        "duty_fore": float(np.nanmean([duty[1], duty[3]])),
        "pelvis_vertical": _ptp_per_stride(pel[:, 1], bounds) / h,
        "pelvis_sway": _ptp_per_stride(lateral(ix("pelvis")), bounds) / h,
        "chest_sway": _ptp_per_stride(lateral(w), bounds) / h,
        "pelvis_pitch": _ptp_per_stride(pitch, bounds),
        "pelvis_roll": _ptp_per_stride(roll, bounds),
        "pelvis_yaw": _ptp_per_stride(yaw, bounds),
        "spine_flexion": _ptp_per_stride(flex, bounds),
        "head_bob": _ptp_per_stride(head_y, bounds) / h,
        "head_low_after_fore": head_low,
        "clearance_fore": float(np.median(clear["F"])) if clear["F"] else float("nan"),
        "clearance_hind": float(np.median(clear["H"])) if clear["H"] else float("nan"),
        "swing_peak": float(np.median(peak)) if peak else float("nan"),
        "tail_lateral": _ptp_per_stride(t_l, bounds),
        "tail_vertical": _ptp_per_stride(t_v, bounds),
    }
    return MotionStats({k: float(vals[k]) for k in STAT_NAMES}, cyc, n_str, h)
