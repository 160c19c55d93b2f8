"""Inverse kinematics solvers."""

from .two_bone import TwoBoneResult, solve_two_bone

__all__ = ["TwoBoneResult", "solve_two_bone"]
