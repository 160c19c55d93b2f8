"""The viewer's colours and shapes."""

from __future__ import annotations

import numpy as np

MESH_COLOR = (190, 120, 60)
BONE_COLOR = (20, 50, 210)
JOINT_COLOR = (255, 170, 0)
SEMANTIC_COLOR = (230, 40, 60)
HANDLE_COLOR = (40, 200, 90)
SEE_THROUGH_OPACITY = 0.4


def sphere(subdivisions: int = 1):
    """A unit icosphere: (V, 3) float32 vertices and (F, 3) uint32 faces."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(s.vertices, dtype=np.float32), np.asarray(s.faces, dtype=np.uint32)
