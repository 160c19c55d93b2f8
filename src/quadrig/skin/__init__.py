"""Skinning: automatic bone-heat weights and LBS / dual-quaternion deformation."""

from .deform import deform_dqs, deform_lbs, skinning_matrices
from .solver import BoneHeatSolver, skin_weights
from .weights import MAX_INFLUENCES, Bones, SkinWeights, joint_bones

__all__ = [
    "MAX_INFLUENCES", "BoneHeatSolver", "Bones", "SkinWeights", "deform_dqs", "deform_lbs", "joint_bones",
    "skin_weights", "skinning_matrices",
]
