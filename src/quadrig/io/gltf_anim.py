"""Clips as glTF animations, and the skeleton of a GLB read back from its joint nodes.

Each `Track` becomes one glTF channel (target node + path) with its own sampler:
input = key times (float32 seconds, with min/max), output = translations (VEC3) or
rotations (VEC4, xyzw), interpolation LINEAR or STEP. Tracks of a clip that share
their key times share one input accessor. Frames need no conversion: quadrig's frame
and quaternion order are glTF's.

`add_clips` writes into a `GlbBuilder` (a new file); `add_clips_to_glb` appends
animations to an existing GLB (for ``quadrig animate RIGGED.glb``), keeping every
byte of it and writing the result atomically.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from ..anim.clip import Clip
from ..skeleton.skeleton import Skeleton
from ..files.atomic import atomic_write_bytes
from .gltf import STANDING_ROTATION

__all__ = ["GlbSkeleton", "add_clips", "add_clips_to_glb", "read_glb_skeleton"]

_TYPES = {1: pygltflib.SCALAR, 3: pygltflib.VEC3, 4: pygltflib.VEC4}


class _DocWriter:
    """The part of `GlbBuilder`'s interface `add_clips` needs, over a loaded GLB."""

    def __init__(self, gltf: pygltflib.GLTF2) -> None:
        self.gltf = gltf
        self.blob = bytearray(gltf.binary_blob() or b"")

    def add_accessor(self, array, target=None, normalized=False, with_bounds=False) -> int:
        a = np.ascontiguousarray(array, dtype=np.float32)
        while len(self.blob) % 4:
            self.blob.append(0)
        self.gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=a.nbytes))
        self.blob.extend(a.tobytes())
        k = 1 if a.ndim == 1 else a.shape[1]
        acc = pygltflib.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=pygltflib.FLOAT,
                                 count=a.shape[0], type=_TYPES[k])
        if with_bounds:
            flat = a.reshape(a.shape[0], k)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def add_clips(builder, clips, joint_nodes) -> list[int]:
    """Add clips as glTF animations.

    Parameters
    ----------
    builder : `quadrig.io.gltf.GlbBuilder` (or anything with its ``gltf`` and
        ``add_accessor``).
    clips : iterable of `Clip`; their names must be unique among the file's animations.
    joint_nodes : mapping joint name → node index (for example
        ``dict(zip(skeleton.names, builder.add_skeleton(skeleton)))``).

    Returns
    -------
    Indices of the new animations.
    """
    clips = list(clips)
    if not all(isinstance(c, Clip) for c in clips):
        raise TypeError("clips: expected Clip objects")
    if not hasattr(joint_nodes, "items"):
        raise TypeError(f"joint_nodes: expected a mapping of joint name to node index, got {type(joint_nodes).__name__}")
    gltf = builder.gltf
    taken = {a.name for a in gltf.animations}
    out = []
    for clip in clips:
        if clip.name in taken:
            raise ValueError(f"clips: an animation named {clip.name!r} is already in the file")
        taken.add(clip.name)
        missing = sorted({t.joint for t in clip.tracks} - set(joint_nodes))
        if missing:
            raise ValueError(f"clip {clip.name!r}: joint(s) {missing} have no node in the file")
        inputs: dict[bytes, int] = {}
        anim = pygltflib.Animation(name=clip.name, samplers=[], channels=[])
        for tr in clip.tracks:
            t32 = tr.times.astype(np.float32)
            if t32.size > 1 and (np.diff(t32) <= 0).any():
                raise ValueError(f"clip {clip.name!r}: key times of {tr.joint} collapse in float32; use fewer fps")
            key = t32.tobytes()
            if key not in inputs:
                inputs[key] = builder.add_accessor(t32, with_bounds=True)
            vals = tr.values.astype(np.float32)
            if tr.path == "rotation":
                vals /= np.linalg.norm(vals, axis=1, keepdims=True)
            anim.samplers.append(pygltflib.AnimationSampler(input=inputs[key], output=builder.add_accessor(vals),
                                                            interpolation=tr.interpolation))
            anim.channels.append(pygltflib.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=pygltflib.AnimationChannelTarget(node=int(joint_nodes[tr.joint]), path=tr.path)))
        gltf.animations.append(anim)
        out.append(len(gltf.animations) - 1)
    return out


@dataclass(frozen=True, eq=False)
class GlbSkeleton:
    """The joint hierarchy of a GLB.

    Attributes
    ----------
    skeleton : Skeleton of the joint nodes' local rest TRS (in the frame of the
        joint root's parent node, or the scene's for a top-level root).
    nodes : dict joint name → node index.
    standing : Skeleton or None, the same bones standing, when the file keeps it
        (quadrig's rigs of posed meshes: node extras `STANDING_ROTATION`); the rest
        pose the gaits start from.
    """

    skeleton: Skeleton
    nodes: dict
    standing: Skeleton | None = None

    @property
    def animation_rest(self) -> Skeleton:
        """The skeleton clips are made for: ``standing`` when the file has it, else ``skeleton``."""
        return self.standing if self.standing is not None else self.skeleton


def _load_glb(path) -> pygltflib.GLTF2:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"GLB file {str(path)!r}: no such file")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic != b"glTF":
        raise ValueError(f"GLB file {str(path)!r}: not a binary glTF (.glb) file")
    from .gltf_read import check_glb

    check_glb(path)
    try:
        return pygltflib.GLTF2.load_binary(str(path))
    except Exception as e:  # pygltflib raises assorted types on corrupt files
        raise ValueError(f"GLB file {str(path)!r}: cannot parse ({e})") from None


def _node_trs(node, name: str):
    if node.matrix is not None:
        M = np.array(node.matrix, dtype=np.float64).reshape(4, 4).T  # glTF matrices are column-major
        t = M[:3, 3]
        R = M[:3, :3]
        s = np.linalg.norm(R, axis=0)
    else:
        t = np.array(node.translation if node.translation is not None else [0.0, 0.0, 0.0], dtype=np.float64)
        R = Rotation.from_quat(node.rotation if node.rotation is not None else [0.0, 0.0, 0.0, 1.0]).as_matrix()
        s = np.array(node.scale if node.scale is not None else [1.0, 1.0, 1.0], dtype=np.float64)
    if np.abs(s - 1.0).max() > 1e-4:
        raise ValueError(f"joint node {name!r} has scale {s.round(6).tolist()}; quadrig animates unscaled joints only")
    q = Rotation.from_matrix(R / s).as_quat()
    return t, q / np.linalg.norm(q)


def read_glb_skeleton(path) -> GlbSkeleton:
    """Read the joint hierarchy of a GLB: the skin's joints, or every node when there is no skin.

    Raises ``ValueError`` for a file that is not a GLB, has no joints, duplicate or
    missing joint names, or scaled joints.
    """
    gltf = _load_glb(path)
    nodes = gltf.nodes
    if not nodes:
        raise ValueError(f"GLB file {str(path)!r}: has no nodes")
    if gltf.skins:
        joints = sorted({j for s in gltf.skins for j in s.joints})
    else:
        joints = [i for i, n in enumerate(nodes) if n.mesh is None and n.camera is None]
    jset = set(joints)
    parent = {}
    for i, n in enumerate(nodes):
        for c in n.children or []:
            if c in jset and i in jset:
                parent[c] = i
    children = {j: [] for j in joints}
    for c, p in parent.items():
        children[p].append(c)
    # Parents before children, otherwise in node order (keeps our own files' order).
    heap = [j for j in joints if j not in parent]
    heapq.heapify(heap)
    order = []
    while heap:
        j = heapq.heappop(heap)
        order.append(j)
        for c in children[j]:
            heapq.heappush(heap, c)
    names, parents, ts, qs, stand = [], [], [], [], []
    pos = {j: k for k, j in enumerate(order)}
    for j in order:
        name = nodes[j].name
        if not name:
            raise ValueError(f"GLB file {str(path)!r}: joint node {j} has no name")
        names.append(name)
        parents.append(pos[parent[j]] if j in parent else -1)
        t, q = _node_trs(nodes[j], name)
        ts.append(t)
        qs.append(q)
        stand.append(_standing_rotation(nodes[j], name, q))
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"GLB file {str(path)!r}: duplicate joint node names {dup}")
    sk = Skeleton(tuple(names), tuple(parents), np.array(ts), np.array(qs))
    standing = sk.with_locals(rotations=np.array(stand)) if not np.array_equal(stand, qs) else None
    return GlbSkeleton(sk, {n: j for n, j in zip(names, order)}, standing)


def _standing_rotation(node, name: str, q: np.ndarray) -> np.ndarray:
    """The node's standing local rotation (extras `STANDING_ROTATION`), else its own ``q``."""
    extras = node.extras if isinstance(node.extras, dict) else {}
    if STANDING_ROTATION not in extras:
        return q
    s = np.asarray(extras[STANDING_ROTATION], dtype=np.float64)
    if s.shape != (4,) or not np.isfinite(s).all() or abs(np.linalg.norm(s) - 1.0) > 1e-4:
        raise ValueError(f"joint node {name!r}: extras {STANDING_ROTATION!r} is not a unit xyzw quaternion: "
                         f"{extras[STANDING_ROTATION]!r:.80}")
    return s / np.linalg.norm(s)


def add_clips_to_glb(src, clips, dst) -> None:
    """Append clips as animations to the GLB ``src`` and write the result to ``dst`` atomically.

    Tracks are bound to nodes by joint name. ``src`` is never modified (``dst`` may
    not be ``src``).
    """
    gltf = _load_glb(src)
    names = {}
    for i, n in enumerate(gltf.nodes):
        if n.name and n.name not in names:
            names[n.name] = i
    doc = _DocWriter(gltf)
    add_clips(doc, clips, names)
    while len(doc.blob) % 4:
        doc.blob.append(0)
    if not gltf.buffers:
        gltf.buffers = [pygltflib.Buffer(byteLength=0)]
    gltf.buffers[0].byteLength = len(doc.blob)
    gltf.set_binary_blob(bytes(doc.blob))
    atomic_write_bytes(dst, b"".join(gltf.save_to_bytes()), inputs=[src])
