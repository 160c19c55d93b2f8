"""Skeleton model: the frozen `Skeleton`, the reference dog and the control parameters."""

from .apply import REQUIRED_JOINTS, ParamModel, apply_params, param_model, rest_params
from .params import (ANGLE_PARAMS, LENGTH_PARAMS, PARAM_NAMES, PARAMS_PAPER, RATIO_PARAMS, ControlParams,
                     param_bounds)
from .reference import SEMANTIC_JOINTS, load_skeleton_json, mirror_name, reference_skeleton
from .skeleton import BoneSegments, Skeleton

__all__ = [
    "ANGLE_PARAMS", "LENGTH_PARAMS", "PARAM_NAMES", "PARAMS_PAPER", "RATIO_PARAMS", "REQUIRED_JOINTS",
    "SEMANTIC_JOINTS",
    "BoneSegments", "ControlParams", "ParamModel", "Skeleton", "apply_params", "load_skeleton_json", "param_bounds",
    "mirror_name", "param_model", "reference_skeleton", "rest_params",
]
