"""Analytic two-bone IK with a pole vector, at the level of joint positions.

The batched solver lives in the skeleton layer (`quadrig.skeleton.two_bone`), which the
parameter model's ankle edits use too; this module adds the checked single-chain call.
"""

from __future__ import annotations

import math

import numpy as np

from ..skeleton.two_bone import TwoBoneResult, two_bone_batch

__all__ = ["TwoBoneResult", "solve_two_bone", "two_bone_batch"]


def solve_two_bone(root, target, len_upper: float, len_lower: float, pole) -> TwoBoneResult:
    """Place the middle joint of a two-bone chain so that its end meets ``target``.

    Parameters
    ----------
    root : (3,) array, the fixed chain root (hip / shoulder), model space.
    target : (3,) array, where the chain end should go, model space.
    len_upper, len_lower : float, bone lengths root → mid and mid → end (> 0).
    pole : (3,) array, a point the middle joint bends towards (for example its
        current position), model space.

    Returns
    -------
    TwoBoneResult of one chain: mid and end (3,), reached a bool, residual a float. An
    unreachable target (too far or too near) is not an error: the chain reaches as far
    as it can along the root → target line and ``reached`` is False.
    """
    l1, l2 = float(len_upper), float(len_lower)
    if not (l1 > 0 and l2 > 0 and math.isfinite(l1) and math.isfinite(l2)):
        raise ValueError(f"len_upper, len_lower: expected finite lengths > 0, got {l1} and {l2}")
    vecs = [np.asarray(v, dtype=np.float64) for v in (root, target, pole)]
    for v, label in zip(vecs, ("root", "target", "pole")):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ValueError(f"{label}: expected a finite (3,) vector, got {v!r}")
    return two_bone_batch(*vecs[:2], l1, l2, vecs[2])
