"""The predefined quadruped (dog) skeleton that every fit starts from.

The joint positions live in ``data/reference_dog.json`` (metres, +Y up, +Z forward).
Proportions: a medium dog of Labrador build, about 0.57 m at the withers, with limb
segment ratios after Fischer & Blickhan (2006), "The tri-segmented limbs of therian
mammals: kinematics, dynamics, and self-stabilization", J. Anat. 208(3), and the
bone balance summarised by W. Sammett, "Balance: bones, angles and joints" (The
Canine Chronicle). The file's ``proportions_source`` field gives the numbers.
"""

from __future__ import annotations

import functools
import json
from importlib import resources

from .skeleton import Skeleton

__all__ = ["reference_skeleton", "SEMANTIC_JOINTS", "load_skeleton_json", "mirror_name"]

#: The semantic joint names of DESIGN.md that every quadrig skeleton carries.
SEMANTIC_JOINTS: tuple[str, ...] = (
    "pelvis", "withers", "neck_base", "head", "nose", "tail_base", "tail_tip",
    "shoulder_l", "elbow_l", "wrist_l", "front_paw_l",
    "shoulder_r", "elbow_r", "wrist_r", "front_paw_r",
    "hip_l", "knee_l", "hock_l", "hind_paw_l",
    "hip_r", "knee_r", "hock_r", "hind_paw_r",
)


def mirror_name(name: str) -> str:
    """The other side's joint name (``elbow_l`` → ``elbow_r``, DESIGN.md's ``_l``/``_r``
    suffixes); a midline joint's name itself."""
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    return name


def load_skeleton_json(doc: dict) -> Skeleton:
    """Build a `Skeleton` from ``{"joints": [{"name", "parent", "position"}, ...]}``.

    Positions are world positions of a rest pose with identity local rotations.
    """
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints:
        raise ValueError("skeleton JSON: expected a non-empty 'joints' list")
    names = [j["name"] for j in joints]
    where = {n: i for i, n in enumerate(names)}
    parents = []
    for j in joints:
        p = j.get("parent")
        if p is not None and p not in where:
            raise ValueError(f"skeleton JSON: joint {j['name']!r} names unknown parent {p!r}")
        parents.append(-1 if p is None else where[p])
    return Skeleton.from_world_positions(names, parents, [j["position"] for j in joints])


@functools.lru_cache(maxsize=1)
def reference_skeleton() -> Skeleton:
    """The reference standing dog, in metres. Frozen, so the cached copy is shared."""
    text = resources.files("quadrig.skeleton").joinpath("data/reference_dog.json").read_text()
    return load_skeleton_json(json.loads(text))
