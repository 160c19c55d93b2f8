"""Small synthetic shapes shared by several test modules."""

from __future__ import annotations

import numpy as np


def two_legged():
    """A trimesh biped: a horizontal capsule body on two upright capsule legs (no quadruped)."""
    import trimesh

    body = trimesh.creation.capsule(height=2.0, radius=0.4)
    body.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    body.apply_translation([0, 1.6, 0])
    legs = [trimesh.creation.capsule(height=1.0, radius=0.15) for _ in range(2)]
    for x, leg in zip((-0.3, 0.3), legs):
        leg.apply_translation([x, 0.65, 0])
    return trimesh.util.concatenate([body, *legs])
