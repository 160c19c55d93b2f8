"""Footholds and swing trajectories: planted paws, then a lift that folds and reaches.

Each stance paw is locked at a world foothold (under its leg root at mid-stance,
dropped onto the terrain). A swing paw travels from one foothold to the next:

- forward on a minimum-jerk curve (slow to leave, slow to land);
- up by the gait's clearance (a fraction of the hip height; the fore paw higher than
  the hind), on an arch that peaks at the gait's swing-peak fraction rather than at
  mid-swing, kept above the terrain;
- the distal joint folds (carpus or hock tuck: the ankle angle φ rises) in the first
  part of the swing and unfolds again before touchdown, so the limb reaches forward
  to land.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .schedule import GaitPlan
from .stride import Body
from .terrain import Terrain

__all__ = ["PawPlan", "paw_plan"]

# Ankle angle added at the peak of the fold (radians): the carpus tucks far, the hock a little.
_FOLD = {"F": 0.9, "H": 0.35}
_FOLD_END = 0.8  # fraction of the swing by which the fold has opened again
EARLY_SWING = 0.15


@dataclass(frozen=True, eq=False)
class PawPlan:
    """Paw targets at the clip's frames (T frames, legs LH, LF, RH, RF).

    Attributes
    ----------
    targets : (T, 4, 3) world paw targets, units.
    yaw : (T, 4) paw heading, radians.
    contact : (T, 4) bool, planted.
    ground : (T, 4) ground height under the paw path, units.
    phi : (T, 4) wanted ankle angles, radians.
    hold : (T, 4) bool, the paw must reach its target: planted, or just lifting off
        (the first ``EARLY_SWING`` of a swing, when it is still near the ground).
    """

    targets: np.ndarray
    yaw: np.ndarray
    contact: np.ndarray
    ground: np.ndarray
    phi: np.ndarray
    hold: np.ndarray


def _arch(u: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """0 → 1 → 0 over u in [0, 1], highest at u = ``peak``."""
    a = np.log(0.5) / np.log(np.clip(peak, 0.2, 0.8))
    return np.sin(np.pi * np.power(np.clip(u, 0.0, 1.0), a))


def paw_plan(body: Body, plan: GaitPlan, terrain: Terrain, stance_centre) -> PawPlan:
    """Paw targets for every frame of ``plan``.

    ``stance_centre(i, t)`` gives, for leg ``i`` and mid-stance times ``t`` (K,), the
    foothold positions (K, 3) (only x and z are used) and the headings (K,) there.
    """
    times = plan.times
    T = times.size
    targets = np.zeros((T, 4, 3))
    yaw = np.zeros((T, 4))
    contact = np.zeros((T, 4), dtype=bool)
    ground = np.zeros((T, 4))
    phi = np.zeros((T, 4))
    hold = np.zeros((T, 4), dtype=bool)
    h = body.hip_h
    for i, chain in enumerate(body.poser.chains):
        td, lo = plan.touchdowns[i], plan.liftoffs[i]
        F, Fh = stance_centre(i, 0.5 * (td + lo))
        F = F.copy()
        F[:, 1] = terrain.height(F[:, 0], F[:, 2])
        k = np.searchsorted(td, times, side="right") - 1
        if (k < 0).any() or (k + 1 >= td.size).any():
            raise RuntimeError("gait: footfall schedule does not cover the clip")  # pre/post roll too short
        stance = times < lo[k]
        contact[:, i] = stance
        u = np.clip((times - lo[k]) / (td[k + 1] - lo[k]), 0.0, 1.0)
        hold[:, i] = stance | (u < EARLY_SWING)
        m = u**3 * (10 - 15 * u + 6 * u * u)
        A, B = F[k], F[k + 1]
        hz = A + (B - A) * m[:, None]
        base_y = np.maximum(A[:, 1] + (B[:, 1] - A[:, 1]) * m, terrain.height(hz[:, 0], hz[:, 2]))
        fore = chain.key.endswith("F")
        clear = plan.at("clear_f" if fore else "clear_h", times) * h * plan.variation["clearance"][i]
        peak = plan.at("swing_peak", times) + plan.variation["peak"][i]
        sw = hz.copy()
        sw[:, 1] = base_y + clear * _arch(u, peak)
        targets[:, i] = np.where(stance[:, None], A, sw)
        yaw[:, i] = np.where(stance, Fh[k], Fh[k] + (Fh[k + 1] - Fh[k]) * m)
        ground[:, i] = np.where(stance, A[:, 1], A[:, 1] + (B[:, 1] - A[:, 1]) * m)
        lo_phi, hi_phi = chain.phi_range
        fold = np.sin(np.pi * np.clip(u / _FOLD_END, 0.0, 1.0)) ** 2
        want = chain.phi_rest + _FOLD["F" if fore else "H"] * fold
        phi[:, i] = np.where(stance, chain.phi_rest, np.clip(want, lo_phi, hi_phi - 1e-3))
    return PawPlan(targets, yaw, contact, ground, phi, hold)
