"""Reading an artist's rig from a skinned glTF: joints, bind pose, weights and clips.

Frame. Everything is returned in the *file frame* of `quadrig.io.mesh.load_mesh`:
the scene with node transforms applied, bind pose. With ``M_mesh`` the world
transform of the skinned mesh node and ``IBM_j`` the file's inverse bind matrices,

    T_bind[j]      = M_mesh @ inv(IBM_j)        (bind-pose world transform of joint j)
    inverse_bind[j] = IBM_j @ inv(M_mesh) = inv(T_bind[j])

so that ``deform_lbs(mesh.vertices, W, T_world_joint, inverse_bind)`` reproduces what a
glTF viewer shows for joint world transforms ``T_world_joint`` (the glTF spec ignores
the mesh node's own transform for skinned meshes, and so do we).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..skin.weights import MAX_INFLUENCES, SkinWeights

__all__ = ["ArtistRig", "RigClip", "check_glb", "read_rig", "skeleton_from_rig"]

_NP_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


@dataclass(frozen=True, eq=False)
class RigClip:
    """One animation clip sampled to joint world transforms.

    Attributes
    ----------
    name : str
    times : (K,) float64, seconds, from 0 to the clip's end at the sampling rate.
    T_world_joint : (K, J, 4, 4) float64, world transform of every skin joint at each
        time, file frame.
    """

    name: str
    times: np.ndarray
    T_world_joint: np.ndarray


@dataclass(frozen=True, eq=False)
class ArtistRig:
    """The skin of a glTF file, in the file frame.

    Attributes
    ----------
    names : tuple of str, the J skin joints (node names), in skin order.
    parents : (J,) int64, parent skin joint (nearest skin ancestor), -1 for none.
    T_bind : (J, 4, 4) float64, bind-pose world transform of each joint.
    inverse_bind : (J, 4, 4) float64, ``inv(T_bind)``: inverse bind matrices for
        file-frame vertices.
    T_rest : (J, 4, 4) float64, world transforms of the node default pose (differs from
        the bind pose in some files).

    weights : SkinWeights over the J joints for the given mesh's vertices, or None
        when no mesh was given.
    unmatched_vertices : int, mesh vertices with no skinned glTF vertex at their
        position (they took the nearest one's weights).
    clips : tuple of RigClip.
    """

    names: tuple
    parents: np.ndarray
    T_bind: np.ndarray
    inverse_bind: np.ndarray
    T_rest: np.ndarray
    weights: SkinWeights | None
    unmatched_vertices: int
    clips: tuple

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def bind_positions(self) -> np.ndarray:
        """(J, 3) float64 bind-pose joint positions, file frame."""
        return self.T_bind[:, :3, 3].copy()

    def bone_axes(self) -> np.ndarray:
        """(J, 3) float64 unit vectors: each joint's local +Y axis in the bind pose, file
        frame. Rigs made in Blender keep the bone direction there."""
        Y = self.T_bind[:, :3, 1]
        return Y / np.linalg.norm(Y, axis=1, keepdims=True)

    def keeps_bones_on_y(self) -> bool:
        """True when the rig stores bone directions on the joints' local +Y axes (rigs
        made in Blender): at least 80 % of the joints with one child have it there."""
        P, A = self.bind_positions(), self.bone_axes()
        hits = []
        for j in range(self.num_joints):
            kids = np.flatnonzero(self.parents == j)
            if len(kids) == 1:
                d = P[kids[0]] - P[j]
                n = np.linalg.norm(d)
                if n > 0:
                    hits.append(d @ A[j] / n > 0.99)
        return bool(hits) and float(np.mean(hits)) >= 0.8

    def bones(self, joints=None):
        """Bone segments for skinning this rig; ``joints`` defaults to the deforming
        ones (needs ``weights``).

        When the rig keeps its bones on the joints' +Y axes (`keeps_bones_on_y`) they
        run along those axes, as Blender's glTF importer builds them by default;
        otherwise they run from each joint to its children (see
        `quadrig.skin.joint_bones`).
        """
        from ..skin.weights import joint_bones

        chosen = self.deforming() if joints is None else joints
        axes = self.bone_axes() if self.keeps_bones_on_y() else None
        return joint_bones(self.bind_positions(), self.parents, chosen, axes=axes)

    def deforming(self) -> np.ndarray:
        """(J,) bool: joints that carry skin weight on the mesh (needs ``weights``)."""
        if self.weights is None:
            raise ValueError("rig.weights: read the rig with a mesh to know which joints deform")
        out = np.zeros(self.num_joints, dtype=bool)
        out[np.unique(self.weights.indices[self.weights.weights > 0])] = True
        return out


# -- low-level glTF access -----------------------------------------------------------------
def check_glb(path) -> None:
    """Refuse a GLB whose container is malformed, as the Khronos glTF-Validator does.

    Checks the 12-byte header (magic ``glTF``, version 2, a total length equal to the
    file's size) and the chunk table (8-byte chunk headers, lengths that are multiples
    of 4 and inside the file, a JSON chunk first, at most one BIN chunk after it).
    Raises ValueError naming the file and the problem (the validator's issue code).
    """
    import struct

    path = Path(path)
    with open(path, "rb") as f:
        data = f.read(12)
        size = path.stat().st_size

        def bad(code, text):
            return ValueError(f"GLB file {str(path)!r}: cannot read it as GLB: {text} ({code})")

        if len(data) < 12:
            raise bad("GLB_LENGTH_TOO_SMALL", f"{size} bytes, shorter than the 12-byte GLB header")
        magic, version, length = struct.unpack("<4sII", data)
        if magic != b"glTF":
            raise bad("GLB_INVALID_MAGIC", f"starts with {magic!r}, not b'glTF'")
        if version != 2:
            raise bad("GLB_INVALID_VERSION", f"GLB version {version}, expected 2")
        if length != size:
            raise bad("GLB_LENGTH_MISMATCH", f"header says {length} bytes but the file has {size} "
                                             f"({'truncated' if length > size else 'trailing bytes'})")
        pos, kinds = 12, []
        while pos < size:
            head = f.read(8)
            if len(head) < 8:
                raise bad("GLB_UNEXPECTED_END_OF_CHUNK_HEADER", f"chunk header at byte {pos} is cut short")
            n, kind = struct.unpack("<I4s", head)
            if n % 4:
                raise bad("GLB_CHUNK_LENGTH_UNALIGNED", f"chunk at byte {pos} has length {n}, not a multiple of 4")
            if pos + 8 + n > size:
                raise bad("GLB_CHUNK_TOO_BIG", f"chunk at byte {pos} runs {pos + 8 + n - size} bytes past the end")
            kinds.append(kind)
            f.seek(n, 1)
            pos += 8 + n
        if not kinds or kinds[0] != b"JSON":
            raise bad("GLB_UNEXPECTED_FIRST_CHUNK", f"first chunk is {kinds[0] if kinds else 'missing'}, "
                                                    "expected JSON")
        if kinds.count(b"BIN\x00") > 1 or kinds.count(b"JSON") > 1:
            raise bad("GLB_DUPLICATE_CHUNK", "more than one JSON or BIN chunk")


class _Doc:
    def __init__(self, path: Path) -> None:
        import pygltflib

        if Path(path).suffix.lower() == ".glb":
            check_glb(path)
        try:
            self.g = pygltflib.GLTF2().load(str(path))
        except Exception as e:  # pygltflib raises many types on corrupt files
            raise ValueError(f"glTF file {str(path)!r}: cannot read it ({type(e).__name__}: {e})") from None
        if self.g is None:
            raise ValueError(f"glTF file {str(path)!r}: cannot read it")
        self.path = path
        self._buffers: dict[int, bytes] = {}

    def buffer(self, i: int) -> bytes:
        if i not in self._buffers:
            b = self.g.buffers[i]
            if b.uri is None:
                data = self.g.binary_blob()
            elif b.uri.startswith("data:"):
                data = base64.b64decode(b.uri.split(",", 1)[1])
            else:
                data = (self.path.parent / b.uri).read_bytes()
            self._buffers[i] = bytes(data or b"")
        return self._buffers[i]

    def accessor(self, i: int) -> np.ndarray:
        """Accessor as a float64 (N, k) array (normalized integers mapped to [0, 1])."""
        a = self.g.accessors[i]
        dt = np.dtype(_NP_COMPONENT[a.componentType])
        k = _WIDTH[a.type]
        out = np.zeros((a.count, k), dtype=dt)
        if a.bufferView is not None:
            bv = self.g.bufferViews[a.bufferView]
            data = self.buffer(bv.buffer)
            start = (bv.byteOffset or 0) + (a.byteOffset or 0)
            stride = bv.byteStride or dt.itemsize * k
            if a.count:
                raw = np.frombuffer(data, dtype=np.uint8, count=stride * (a.count - 1) + dt.itemsize * k, offset=start)
                rows = np.lib.stride_tricks.as_strided(raw, shape=(a.count, dt.itemsize * k), strides=(stride, 1))
                out = np.ascontiguousarray(rows).view(dt).reshape(a.count, k)
        if a.sparse is not None:
            s = a.sparse
            ib = self.g.bufferViews[s.indices.bufferView]
            idx = np.frombuffer(self.buffer(ib.buffer), dtype=_NP_COMPONENT[s.indices.componentType], count=s.count,
                                offset=(ib.byteOffset or 0) + (s.indices.byteOffset or 0))
            vb = self.g.bufferViews[s.values.bufferView]
            val = np.frombuffer(self.buffer(vb.buffer), dtype=dt, count=s.count * k,
                                offset=(vb.byteOffset or 0) + (s.values.byteOffset or 0)).reshape(s.count, k)
            out = out.copy()
            out[idx] = val
        f = out.astype(np.float64)
        if a.normalized and dt.kind in "iu":
            f = f / np.iinfo(dt).max
            if dt.kind == "i":
                f = np.maximum(f, -1.0)
        return f


def _trs_matrix(t, q, s) -> np.ndarray:
    """(..., 4, 4) from translations (..., 3), xyzw quaternions (..., 4), scales (..., 3)."""
    t, q, s = np.asarray(t, float), np.asarray(q, float), np.asarray(s, float)
    shape = t.shape[:-1]
    M = np.zeros(shape + (4, 4))
    R = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(shape + (3, 3))
    M[..., :3, :3] = R * s[..., None, :]
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


def _node_local(node):
    """Default local (translation, rotation xyzw, scale) of a node (matrix decomposed)."""
    if node.matrix is not None and list(node.matrix) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
        M = np.array(node.matrix, dtype=float).reshape(4, 4).T
        s = np.linalg.norm(M[:3, :3], axis=0)
        R = M[:3, :3] / np.where(s > 0, s, 1.0)
        if np.linalg.det(R) < 0:
            s[0], R[:, 0] = -s[0], -R[:, 0]
        return M[:3, 3].copy(), Rotation.from_matrix(R).as_quat(), s
    t = np.array(node.translation if node.translation is not None else [0, 0, 0], float)
    q = np.array(node.rotation if node.rotation is not None else [0, 0, 0, 1], float)
    s = np.array(node.scale if node.scale is not None else [1, 1, 1], float)
    return t, q, s


def _topology(g):
    """Parent of every node (-1 for roots) and a parents-first node order."""
    n = len(g.nodes)
    parent = -np.ones(n, dtype=np.int64)
    for i, node in enumerate(g.nodes):
        for c in node.children or []:
            parent[c] = i
    order, seen = [], np.zeros(n, dtype=bool)
    stack = [i for i in range(n) if parent[i] < 0][::-1]
    while stack:
        i = stack.pop()
        if seen[i]:
            continue
        seen[i] = True
        order.append(i)
        stack.extend((g.nodes[i].children or [])[::-1])
    return parent, order


def _world(parent, order, local: np.ndarray) -> np.ndarray:
    """World matrices (..., N, 4, 4) from local ones, parents first."""
    out = np.empty_like(local)
    for i in order:
        p = parent[i]
        out[..., i, :, :] = local[..., i, :, :] if p < 0 else out[..., p, :, :] @ local[..., i, :, :]
    return out


def _sample_channel(times_in, values, interp: str, path: str, t: np.ndarray) -> np.ndarray:
    """Channel values at times ``t`` (glTF LINEAR / STEP / CUBICSPLINE)."""
    k = values.shape[1]
    if interp == "CUBICSPLINE":
        trip = values.reshape(len(times_in), 3, k)
        a, v, b = trip[:, 0], trip[:, 1], trip[:, 2]
    else:
        v = values
    if len(times_in) == 1:
        return np.repeat(v[:1], len(t), axis=0)
    i = np.clip(np.searchsorted(times_in, t, side="right") - 1, 0, len(times_in) - 2)
    t0, t1 = times_in[i], times_in[i + 1]
    dt = np.where(t1 > t0, t1 - t0, 1.0)
    u = np.clip((t - t0) / dt, 0.0, 1.0)
    if interp == "STEP":
        out = np.where((u >= 1.0)[:, None], v[i + 1], v[i])
    elif interp == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        h = [2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) , -2 * u3 + 3 * u2, (u3 - u2)]
        out = (h[0][:, None] * v[i] + (h[1] * dt)[:, None] * b[i] + h[2][:, None] * v[i + 1]
               + (h[3] * dt)[:, None] * a[i + 1])
    elif path == "rotation":
        r0, r1 = Rotation.from_quat(v[i]), Rotation.from_quat(v[i + 1])
        out = (r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * u[:, None])).as_quat()
    else:
        out = v[i] * (1 - u)[:, None] + v[i + 1] * u[:, None]
    if path == "rotation":
        out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out


# -- public reader -------------------------------------------------------------------------
def read_rig(path, mesh=None, fps: float = 30.0, clips: bool = True) -> ArtistRig:
    """Read the skin (first skin used by a mesh node) of a glTF/GLB file.

    Parameters
    ----------
    path : str or Path, a .glb or .gltf file with a skin.
    mesh : optional `quadrig.geometry.Mesh` loaded from the same file; the artist's
        weights are then mapped onto its vertices by position.
    fps : float, sampling rate of the clips (frames per second, > 0).
    clips : bool, sample the animation clips (False skips them).

    Returns
    -------
    ArtistRig in the file frame (see the module docstring).

    Raises
    ------
    FileNotFoundError for a missing file; ValueError when the file has no skinned mesh.
    """
    if not isinstance(path, (str, Path)):
        raise TypeError(f"path: expected a file path, got {type(path).__name__}")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"glTF file {str(p)!r} does not exist")
    if p.suffix.lower() not in (".glb", ".gltf"):
        raise ValueError(f"glTF file {str(p)!r}: expected a skinned .glb or .gltf file, got {p.suffix or 'no suffix'!r} "
                         "(an artist skeleton can only be read from glTF)")
    if not (isinstance(fps, (int, float)) and fps > 0):
        raise ValueError(f"fps: expected a positive number of frames per second, got {fps!r}")
    doc = _Doc(p)
    g = doc.g
    skinned = [i for i, n in enumerate(g.nodes) if n.mesh is not None and n.skin is not None]
    if not skinned:
        raise ValueError(f"glTF file {str(p)!r} has no skinned mesh (no node with both a mesh and a skin)")
    skin_i = g.nodes[skinned[0]].skin
    skin = g.skins[skin_i]
    joints = list(skin.joints)
    J = len(joints)
    parent, order = _topology(g)
    local = np.stack([_trs_matrix(*_node_local(n)) for n in g.nodes])
    world = _world(parent, order, local)
    mesh_nodes = [i for i in skinned if g.nodes[i].skin == skin_i]
    M_mesh = world[mesh_nodes[0]]
    if skin.inverseBindMatrices is not None:
        IBM = doc.accessor(skin.inverseBindMatrices).reshape(J, 4, 4).transpose(0, 2, 1)
    else:
        IBM = np.broadcast_to(np.eye(4), (J, 4, 4)).copy()
    inverse_bind = IBM @ np.linalg.inv(M_mesh)
    T_bind = np.linalg.inv(inverse_bind)
    jpos = {n: k for k, n in enumerate(joints)}
    jpar = -np.ones(J, dtype=np.int64)
    for k, n in enumerate(joints):
        a = parent[n]
        while a >= 0 and a not in jpos:
            a = parent[a]
        jpar[k] = jpos[a] if a >= 0 else -1
    names = tuple(g.nodes[n].name or f"joint{k}" for k, n in enumerate(joints))

    weights, unmatched = None, 0
    if mesh is not None:
        weights, unmatched = _mesh_weights(doc, mesh_nodes, world, J, np.asarray(mesh.vertices, dtype=np.float64))

    out_clips = []
    if clips:
        base = np.stack([np.concatenate([t, q, s]) for t, q, s in (_node_local(n) for n in g.nodes)])  # (N, 10)
        for a_i, anim in enumerate(g.animations or []):
            chans = []
            end = 0.0
            for ch in anim.channels:
                if ch.target.node is None or ch.target.path not in ("translation", "rotation", "scale"):
                    continue
                smp = anim.samplers[ch.sampler]
                tin = doc.accessor(smp.input).ravel()
                end = max(end, float(tin.max(initial=0.0)))
                chans.append((ch.target.node, ch.target.path, tin, doc.accessor(smp.output), smp.interpolation or "LINEAR"))
            if not chans:
                continue
            times = np.arange(0.0, end, 1.0 / fps) if end > 0 else np.zeros(1)
            if times[-1] < end - 1e-9:
                times = np.append(times, end)  # the clip's last key is always a frame
            trs = np.repeat(base[None], len(times), axis=0)  # (K, N, 10)
            sl = {"translation": slice(0, 3), "rotation": slice(3, 7), "scale": slice(7, 10)}
            for node, pth, tin, vals, interp in chans:
                trs[:, node, sl[pth]] = _sample_channel(tin, vals, interp, pth, times)
            loc = _trs_matrix(trs[..., 0:3], trs[..., 3:7], trs[..., 7:10])
            W = _world(parent, order, loc)
            out_clips.append(RigClip(anim.name or f"clip{a_i}", times, W[:, joints]))
    return ArtistRig(names, jpar, T_bind, inverse_bind, world[joints], weights, unmatched, tuple(out_clips))


def _mesh_weights(doc: _Doc, mesh_nodes, world, J: int, targets: np.ndarray):
    """The file's JOINTS_0/WEIGHTS_0 mapped onto ``targets`` (file-frame positions)."""
    g = doc.g
    P, I, W = [], [], []
    for n in mesh_nodes:
        M = world[n]
        for prim in g.meshes[g.nodes[n].mesh].primitives:
            at = prim.attributes
            if at.POSITION is None or at.JOINTS_0 is None or at.WEIGHTS_0 is None:
                continue
            v = doc.accessor(at.POSITION)
            P.append(v @ M[:3, :3].T + M[:3, 3])
            I.append(doc.accessor(at.JOINTS_0).astype(np.int64))
            W.append(doc.accessor(at.WEIGHTS_0))
    if not P:
        raise ValueError(f"glTF file {str(doc.path)!r}: the skinned mesh has no JOINTS_0/WEIGHTS_0 attributes")
    P, I, W = np.concatenate(P), np.concatenate(I), np.concatenate(W)
    span = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) or 1.0
    d, nearest = cKDTree(P).query(targets)
    unmatched = int((d > 1e-5 * span).sum())
    I, W = I[nearest], np.clip(W[nearest], 0.0, None)
    W = np.where((I >= 0) & (I < J), W, 0.0)
    order = np.argsort(-W, axis=1, kind="stable")[:, :MAX_INFLUENCES]
    I, W = np.take_along_axis(I, order, axis=1), np.take_along_axis(W, order, axis=1)
    s = W.sum(axis=1)
    if (s <= 0).any():
        raise ValueError(f"glTF file {str(doc.path)!r}: {int((s <= 0).sum())} skinned vertices have no weight")
    W = W / s[:, None]
    I = np.where(W > 0, I, I[:, :1])
    return SkinWeights(I, W, J), unmatched


def skeleton_from_rig(rig) -> tuple:
    """A `Skeleton` (parents first) with the bind pose of an `ArtistRig`.

    Scale in the bind transforms is dropped (joint positions and orientations are
    kept). Returns the `quadrig.Skeleton` and ``order``: skeleton joint k is rig joint ``order[k]``.
    """
    from ..skeleton import Skeleton

    J = rig.num_joints
    depth = np.zeros(J, dtype=np.int64)
    for j in range(J):
        a = rig.parents[j]
        while a >= 0:
            depth[j] += 1
            a = rig.parents[a]
    order = np.argsort(depth, kind="stable")
    where = np.empty(J, dtype=np.int64)
    where[order] = np.arange(J)
    U, _, Vt = np.linalg.svd(rig.T_bind[:, :3, :3])
    R = U @ Vt
    R[np.linalg.det(R) < 0] *= -1  # mirrored bind matrices: keep a proper rotation
    P = rig.T_bind[:, :3, 3]
    parents, t, q = [], np.zeros((J, 3)), np.zeros((J, 4))
    for k, j in enumerate(order):
        p = rig.parents[j]
        if p < 0:
            parents.append(-1)
            t[k], Rl = P[j], R[j]
        else:
            parents.append(int(where[p]))
            t[k], Rl = R[p].T @ (P[j] - P[p]), R[p].T @ R[j]
        q[k] = Rotation.from_matrix(Rl).as_quat()
    return Skeleton(tuple(rig.names[j] for j in order), tuple(parents), t, q), order
