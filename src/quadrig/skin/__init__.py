"""Skinning: automatic bone-heat weights and LBS / dual-quaternion deformation."""

from .deform import deform_dqs, deform_lbs, skinning_matrices
from .weights import MAX_INFLUENCES, BoneHeatSolver, Bones, SkinWeights, joint_bones, skin_weights

__all__ = [
    "MAX_INFLUENCES", "BoneHeatSolver", "Bones", "SkinWeights", "deform_dqs", "deform_lbs", "joint_bones",
    "skin_weights", "skinning_matrices",
]
