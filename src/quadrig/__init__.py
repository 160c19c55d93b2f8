"""quadrig: rig, skin and animate four-legged animals on a CPU.

Pipeline: mesh → orient → fit → skin → animate → export. Frame: +Y up, +Z forward,
+X the animal's left, floor y = 0; quaternions (x, y, z, w).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .anim import Clip, Track, generate_gait, motion_metrics
    from .fit.auto import fit_auto
    from .fit.errors import JointErrors, joint_errors
    from .fit.landmarks import FitResult, fit_landmarks
    from .geometry import Mesh
    from .ik import (IKResult, LegChain, TwoBoneResult, fabrik, leg_chain, leg_chains, look_at, solve_leg,
                     solve_two_bone, two_bone_batch)
    from .io.bvh import write_bvh
    from .io.gltf import write_rigged_glb, write_skeleton_glb
    from .io.gltf_anim import add_clips_to_glb, read_glb_skeleton
    from .io.mesh import load_mesh
    from .skeleton import (PARAM_NAMES, SEMANTIC_JOINTS, BoneSegments, ControlParams, ParamModel, Skeleton,
                           apply_params, param_bounds, param_model, reference_skeleton, rest_params)
    from .skeleton.params_io import load_params, save_params
    from .skin import BoneHeatSolver, SkinWeights, deform_dqs, deform_lbs, skin_weights

__version__ = "0.1.0"

# Public name -> the submodule defining it; imported on first use so that a command loads only the stages it runs.
_SOURCES: dict[str, str] = {
    **dict.fromkeys(("Clip", "Track", "generate_gait", "motion_metrics"), ".anim"),
    "fit_auto": ".fit.auto",
    **dict.fromkeys(("JointErrors", "joint_errors"), ".fit.errors"),
    **dict.fromkeys(("FitResult", "fit_landmarks"), ".fit.landmarks"),
    "Mesh": ".geometry",
    **dict.fromkeys(("IKResult", "LegChain", "TwoBoneResult", "fabrik", "leg_chain", "leg_chains", "look_at",
                     "solve_leg", "solve_two_bone", "two_bone_batch"), ".ik"),
    "write_bvh": ".io.bvh",
    **dict.fromkeys(("write_rigged_glb", "write_skeleton_glb"), ".io.gltf"),
    **dict.fromkeys(("add_clips_to_glb", "read_glb_skeleton"), ".io.gltf_anim"),
    "load_mesh": ".io.mesh",
    **dict.fromkeys(("PARAM_NAMES", "SEMANTIC_JOINTS", "BoneSegments", "ControlParams", "ParamModel", "Skeleton",
                     "apply_params", "param_bounds", "param_model", "reference_skeleton", "rest_params"), ".skeleton"),
    **dict.fromkeys(("load_params", "save_params"), ".skeleton.params_io"),
    **dict.fromkeys(("BoneHeatSolver", "SkinWeights", "deform_dqs", "deform_lbs", "skin_weights"), ".skin"),
}

__all__ = [
    "PARAM_NAMES", "SEMANTIC_JOINTS", "BoneSegments", "ControlParams", "FitResult", "JointErrors", "Mesh", "ParamModel", "Skeleton",
    "fit_auto", "fit_landmarks", "load_mesh",
    "Clip", "Track", "generate_gait", "motion_metrics",
    "BoneHeatSolver", "SkinWeights", "deform_dqs", "deform_lbs", "skin_weights",
    "apply_params", "joint_errors", "load_params", "param_bounds", "param_model", "reference_skeleton",
    "rest_params", "save_params",
    "IKResult", "LegChain", "TwoBoneResult", "fabrik", "leg_chain", "leg_chains", "look_at", "solve_leg",
    "solve_two_bone", "two_bone_batch",
    "add_clips_to_glb", "read_glb_skeleton", "write_bvh", "write_rigged_glb", "write_skeleton_glb",
]


#: The subpackages and modules, reachable as attributes (``quadrig.anim``) without importing them first.
_SUBMODULES = frozenset(("anim", "batch", "cli", "files", "fit", "geometry", "ik", "io", "limits", "pipeline",
                         "skeleton", "skin", "viewer"))


def __getattr__(name: str):
    """The public name ``name``, imported from its submodule on first use (PEP 562)."""
    if name in _SUBMODULES:
        module = importlib.import_module(f".{name}", __name__)
        globals()[name] = module
        return module
    try:
        source = _SOURCES[name]
    except KeyError:
        raise AttributeError(f"module 'quadrig' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(source, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
