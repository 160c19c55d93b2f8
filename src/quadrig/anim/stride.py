"""Strides from speed: stride length, frequency and duty factors, and what the legs reach.

Speed sets the stride through the dog's Froude relations within each gait
(`gait_table`): stride / h = k_gait · 2.78 · Fr^0.30, frequency = speed / stride,
duty factors falling with speed. The legs must then sweep a stance of duty · stride.
`Body.reach` is the longest half stance a leg reaches: its own extension (nearly
straight, from its root lowered by the gait's crouch and as far again as the body may
come down for reach) plus what the trunk adds (pelvis and chest yaw swing the hips and
shoulders fore and aft, spine flexion swings the shoulders). When a stance is longer
than that, the stride is kept and the speed lowered until it fits: `GaitParams.slowed`
says so, and ``quadrig animate`` reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait_table import GAITS, duty_from_froude, froude, hip_height, stride_from_froude
from .pose import LegPoser

__all__ = ["Body", "GaitParams", "gait_params"]

# Legs straighter than this at rest make the body stand lower in every gait.
MAX_STAND_EXTENSION = 0.97
# How straight a leg may get at the ends of a stance, and how far (fraction of its root
# height) the body may come down so that a planted paw stays in reach.
_REACH_EXTENSION = 0.98
_REACH_DROP = 0.15


@dataclass(frozen=True)
class GaitParams:
    """Stride parameters of one gait at one speed.

    Attributes
    ----------
    gait : str.
    speed : units / s, the speed the clip runs at (``requested_speed`` unless slowed).
    requested_speed : units / s.
    froude : Fr = v² / (g h_hip) at ``speed``.
    duty : hind duty factor.
    duty_fore : fore duty factor.
    frequency : stride frequency, Hz (speed / stride).
    stride : stride length, units.
    stride_fit : the dog's stride 2.78 · Fr^0.30 · h at the requested speed (all gaits), units.
    stance : (hind, fore) stance lengths duty · stride, units.
    reach : (hind, fore) longest stance the legs reach, units (2 × `Body.reach`).
    slowed : bool, the requested speed needed a stance beyond reach and was lowered.
    """

    gait: str
    speed: float
    requested_speed: float
    froude: float
    duty: float
    duty_fore: float
    frequency: float
    stride: float
    stride_fit: float
    stance: tuple[float, float]
    reach: tuple[float, float]
    slowed: bool


class Body:
    """Measurements of one skeleton that every gait frame uses."""

    def __init__(self, skeleton, units_per_metre: float) -> None:
        sk = skeleton
        self.sk = sk
        self.poser = LegPoser(sk)
        self.P0 = sk.world_positions()
        self.R0w = sk.world_rotation_matrices()
        roots = [j for j, p in enumerate(sk.parents) if p < 0]
        if len(roots) != 1:
            raise ValueError(f"skeleton: expected one root joint, got {len(roots)}")
        self.root = roots[0]
        self.pelvis = sk.index("pelvis")
        self.upm = float(units_per_metre)
        self.hip_h = hip_height(sk)
        if not self.hip_h > 0:
            raise ValueError(f"skeleton: hip height is {self.hip_h}, expected > 0 (standing on y = 0?)")
        self.pelvis_h = float(self.P0[self.pelvis, 1])
        chains = self.poser.chains
        self.paws = [c.joints[3] for c in chains]
        self.leg_roots = [c.joints[0] for c in chains]
        P = self.P0
        self.girdle_dz = float(np.mean(P[[self.leg_roots[1], self.leg_roots[3]], 2])
                               - np.mean(P[[self.leg_roots[0], self.leg_roots[2]], 2]))
        self.width = float(np.mean(P[[self.leg_roots[0], self.leg_roots[1]], 0])
                           - np.mean(P[[self.leg_roots[2], self.leg_roots[3]], 0]))
        self.leg_len = np.array([c.length for c in chains])
        self.root_h = np.array([P[j, 1] for j in self.leg_roots])
        self.paw_side = P[self.paws, 0] - P[self.root, 0]  # lateral paw offsets (rest, body frame)
        # A leg that stands (nearly) straight cannot step: the body stands lower by
        # what puts every leg at most MAX_STAND_EXTENSION of its length (0 for most rigs).
        self.stand_drop = float(max(0.0, (self.root_h - MAX_STAND_EXTENSION * self.leg_len).max()))
        self.spine = [sk.index(n) for n in ("spine_1", "spine_2", "spine_3") if sk.has(n)]
        self.neck = [sk.index(n) for n in ("neck_base", "neck_upper") if sk.has(n)]
        self.head = sk.index("head") if sk.has("head") else None
        self.withers = sk.index("withers") if sk.has("withers") else None
        self.tail = sk.chain("tail_base", "tail_tip")[:-1] if sk.has("tail_base") and sk.has("tail_tip") else []
        spine_y = P[self.spine, 1].mean() if self.spine else self.pelvis_h
        self.shoulder_drop = float(max(0.0, spine_y - np.mean(self.root_h[[1, 3]])))

    def reach(self, gait: str) -> np.ndarray:
        """(4,) longest half stance (units) each leg reaches in ``gait`` (see the module docstring)."""
        spec = GAITS[gait]
        y = (self.root_h - self.stand_drop - spec.crouch * self.pelvis_h) * (1.0 - _REACH_DROP)
        own = np.sqrt(np.maximum((_REACH_EXTENSION * self.leg_len) ** 2 - y**2, 0.0))
        _, _, yaw = spec.pelvis_turn
        trunk = np.abs(self.paw_side) * math.sin(0.5 * yaw)
        trunk[[1, 3]] += 0.5 * spec.spine_flex * self.shoulder_drop
        return own + trunk

    def params(self, gait: str, speed) -> GaitParams:
        v_req = float(speed)
        reach = self.reach(gait)
        cap = 2.0 * np.array([min(reach[0], reach[2]), min(reach[1], reach[3])])

        def at(v):
            fr = float(froude(v, self.hip_h, self.upm))
            dh, df = (float(d) for d in duty_from_froude(fr, gait))
            stride = float(stride_from_froude(fr, self.hip_h, gait))
            return fr, dh, df, stride, np.array([dh * stride, df * stride])

        fr, dh, df, stride, stance = at(v_req)
        v = v_req
        slowed = bool((stance > cap).any())
        if slowed:  # keep the stride the legs reach: the largest speed whose stances fit
            lo, hi = 0.0, v_req
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if (at(mid)[4] <= cap).all() else (lo, mid)
            v = max(lo, 1e-6 * v_req)
            fr, dh, df, stride, stance = at(v)
        fit = float(stride_from_froude(froude(v_req, self.hip_h, self.upm), self.hip_h))
        return GaitParams(gait, v, v_req, fr, dh, df, v / stride, stride, fit, (float(stance[0]), float(stance[1])),
                          (float(cap[0]), float(cap[1])), slowed)


def gait_params(skeleton, gait: str, speed: float, units_per_metre: float = 1.0) -> GaitParams:
    """Stride parameters for ``gait`` at ``speed`` (units/s, > 0) on ``skeleton``."""
    from .gait_table import resolve_gait

    check_speed(speed)
    return Body(skeleton, units_per_metre).params(resolve_gait(gait), speed)


def check_speed(v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"speed: expected a finite speed > 0 (units per second), got {v!r}")
