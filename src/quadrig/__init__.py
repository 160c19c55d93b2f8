"""quadrig: rig, skin and animate four-legged animals on a CPU.

Pipeline: mesh → orient → fit → skin → animate → export. Frame: +Y up, +Z forward,
+X the animal's left, floor y = 0; quaternions (x, y, z, w).
"""

from .fit.errors import JointErrors, joint_errors
from .skeleton import (
    PARAM_NAMES,
    SEMANTIC_JOINTS,
    ControlParams,
    ParamModel,
    Skeleton,
    apply_params,
    param_bounds,
    param_model,
    reference_skeleton,
)
from .skeleton.params_io import load_params, save_params

__version__ = "0.1.0"

__all__ = [
    "PARAM_NAMES", "SEMANTIC_JOINTS", "ControlParams", "JointErrors", "ParamModel", "Skeleton",
    "apply_params", "joint_errors", "load_params", "param_bounds", "param_model", "reference_skeleton",
    "save_params",
]
