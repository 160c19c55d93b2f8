"""`IKResult`: what every quadrig IK solver returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["IKResult"]


@dataclass(frozen=True)
class IKResult:
    """Solved chain, for one pose or a batch of N poses.

    An unreachable target is not an error: the chain reaches as far as it can,
    ``reached`` is False and ``residual`` says how far the end stayed from the target.

    Attributes
    ----------
    positions : (n, 3) or (N, n, 3) float64
        Solved world (model-space) joint positions of the chain, root first,
        skeleton units.
    reached : bool or (N,) bool array
        Whether the chain end met its target within the solver's tolerance.
    residual : float or (N,) float64
        Distance from the chain end to the target (skeleton units), or for an aim
        (look-at) solve the remaining angle in radians.
    iterations : int
        Iterations used by iterative solvers (0 for analytic ones).
    ankle_angle : None or float or (N,) float64
        Leg solves only: the achieved angle (radians) between the floor and the
        ankle → paw segment (the φ parameter's relation).
    rotations : None or (n, 4) or (N, n, 4) float64
        Solvers that work on rotations (look-at) give the chain's new local
        rotations, xyzw.
    """

    positions: np.ndarray
    reached: np.ndarray | bool
    residual: np.ndarray | float
    iterations: int = 0
    ankle_angle: np.ndarray | float | None = None
    rotations: np.ndarray | None = None

    @property
    def all_reached(self) -> bool:
        """True when every pose of the batch reached its target."""
        return bool(np.all(self.reached))
