"""quadrig: rig, skin and animate four-legged animals on a CPU.

Pipeline: mesh → orient → fit → skin → animate → export. Frame: +Y up, +Z forward,
+X the animal's left, floor y = 0; quaternions (x, y, z, w).
"""

from .anim import Clip, Track, generate_gait, motion_metrics
from .fit.auto import fit_auto
from .fit.errors import JointErrors, joint_errors
from .fit.landmarks import FitResult, fit_landmarks
from .geometry import Mesh
from .io.mesh import load_mesh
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
    rest_params,
)
from .skeleton.params_io import load_params, save_params
from .skin import BoneHeatSolver, SkinWeights, deform_dqs, deform_lbs, skin_weights

__version__ = "0.1.0"

__all__ = [
    "PARAM_NAMES", "SEMANTIC_JOINTS", "ControlParams", "FitResult", "JointErrors", "Mesh", "ParamModel", "Skeleton",
    "fit_auto", "fit_landmarks", "load_mesh",
    "Clip", "Track", "generate_gait", "motion_metrics",
    "BoneHeatSolver", "SkinWeights", "deform_dqs", "deform_lbs", "skin_weights",
    "apply_params", "joint_errors", "load_params", "param_bounds", "param_model", "reference_skeleton",
    "rest_params", "save_params",
]
