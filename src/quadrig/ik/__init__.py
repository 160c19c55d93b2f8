"""Inverse kinematics: two-bone, three-segment quadruped leg, FABRIK chains and look-at."""

from .chain import fabrik, look_at
from .leg import LEGS, LegChain, leg_chain, leg_chains, solve_leg
from .result import IKResult
from .two_bone import TwoBoneResult, solve_two_bone, two_bone_batch

__all__ = [
    "IKResult", "LEGS", "LegChain", "TwoBoneResult", "fabrik", "leg_chain", "leg_chains", "look_at",
    "solve_leg", "solve_two_bone", "two_bone_batch",
]
