"""Animation: posing, clips, procedural gaits, keyframed IK targets, retargeting, metrics."""

from .clip import Clip, Track, bake_clip
from .frame import CanonicalFrame, canonical_frame, clip_to_file, to_canonical
from .gait import GAITS, GaitParams, GaitResult, GaitSpec, choose_gait, gait_params, gait_speeds, generate_gait
from .keys import KeySpec, KeysResult, bake_keys, keys_from_json, load_keys
from .metrics import MotionMetrics, footfall_diagram, motion_metrics
from .path import Path, parse_path
from .retarget import RetargetResult, retarget
from .pose import LegPoser, Poses, forward_kinematics, local_from_world, poses_world
from .terrain import Terrain, load_terrain

__all__ = [
    "GAITS", "CanonicalFrame", "Clip", "GaitParams", "GaitResult", "GaitSpec", "KeySpec", "KeysResult", "LegPoser",
    "MotionMetrics", "Path", "Poses", "RetargetResult", "Terrain", "Track", "bake_clip", "bake_keys", "canonical_frame", "choose_gait",
    "clip_to_file", "footfall_diagram", "forward_kinematics", "gait_params", "gait_speeds", "generate_gait",
    "keys_from_json", "load_keys", "load_terrain", "local_from_world", "motion_metrics", "parse_path", "poses_world",
    "retarget", "to_canonical",
]
