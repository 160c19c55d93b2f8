"""glTF 2.0 binary (GLB) writing: one builder that every export goes through.

Frames: quadrig's frame is glTF's (+Y up, +Z forward, metres or mesh units), and
quaternions are already (x, y, z, w), so nothing is converted here.
"""

from __future__ import annotations

import struct

import numpy as np
import pygltflib

from ..files.atomic import atomic_write_bytes

__all__ = ["GlbBuilder", "STANDING_ROTATION", "write_rigged_glb", "write_skeleton_glb"]

#: Node ``extras`` key of a joint's local rotation standing (xyzw), when the bind pose
#: (the mesh's own pose) differs from it.
STANDING_ROTATION = "quadrig_standing_rotation"

_COMPONENT = {
    np.dtype(np.float32): pygltflib.FLOAT,
    np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
    np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
    np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE,
}
_TYPE = {1: pygltflib.SCALAR, 2: pygltflib.VEC2, 3: pygltflib.VEC3, 4: pygltflib.VEC4, 16: pygltflib.MAT4}


class GlbBuilder:
    """Accumulates buffers, accessors and nodes, then serialises one GLB.

    Every array goes into a single binary buffer, each in its own 4-byte aligned
    buffer view.
    """

    def __init__(self, generator: str = "quadrig") -> None:
        self.gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator=generator))
        self.gltf.scenes = [pygltflib.Scene(nodes=[])]
        self.gltf.scene = 0
        self._blob = bytearray()

    # -- raw data -----------------------------------------------------------------------
    def add_view(self, data: bytes, target: int | None = None, byte_stride: int | None = None) -> int:
        """Append bytes as a new buffer view; returns its index."""
        while len(self._blob) % 4:
            self._blob.append(0)
        offset = len(self._blob)
        self._blob.extend(data)
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=offset, byteLength=len(data), target=target, byteStride=byte_stride)
        )
        return len(self.gltf.bufferViews) - 1

    def add_accessor(self, array, target: int | None = None, normalized: bool = False, with_bounds: bool = False) -> int:
        """Add an array as an accessor.

        Parameters
        ----------
        array : (N,) or (N, k) array with k in {2, 3, 4, 16}; float32, uint32, uint16 or uint8.
        target : ARRAY_BUFFER / ELEMENT_ARRAY_BUFFER for vertex data, None otherwise.
        with_bounds : write min and max (required for POSITION and animation input).
        """
        a = np.ascontiguousarray(array)
        if a.dtype not in _COMPONENT:
            raise TypeError(f"accessor: unsupported dtype {a.dtype}")
        n = a.shape[0]
        k = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
        flat = a.reshape(n, k)
        view = self.add_view(a.tobytes(), target=target)
        acc = pygltflib.Accessor(
            bufferView=view, componentType=_COMPONENT[a.dtype], count=n, type=_TYPE[k], normalized=normalized or None,
        )
        if with_bounds:
            cast = float if a.dtype.kind == "f" else int
            acc.min = [cast(v) for v in flat.min(axis=0)]
            acc.max = [cast(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    # -- nodes --------------------------------------------------------------------------
    def add_node(self, node: pygltflib.Node, root: bool = False) -> int:
        self.gltf.nodes.append(node)
        i = len(self.gltf.nodes) - 1
        if root:
            self.gltf.scenes[0].nodes.append(i)
        return i

    def add_skeleton(self, skeleton, standing=None) -> list[int]:
        """Add the skeleton as a node hierarchy named after its joints, with local TRS.

        ``standing`` (optional Skeleton with the same bones): the animal standing, whose
        local rotations where they differ go into each node's ``extras`` as
        `STANDING_ROTATION` (xyzw), for `read_glb_skeleton` and the gaits.

        Returns the node index of every joint, in skeleton order.
        """
        if standing is not None:
            _check_same_bones(skeleton, standing)
        nodes = []
        for j, name in enumerate(skeleton.names):
            t = [float(v) for v in skeleton.translations[j]]
            q = [float(v) for v in skeleton.rotations[j]]
            node = pygltflib.Node(name=name, translation=t, rotation=None if q == [0.0, 0.0, 0.0, 1.0] else q)
            if standing is not None and not np.allclose(standing.rotations[j], skeleton.rotations[j], atol=1e-12, rtol=0):
                node.extras = {STANDING_ROTATION: [float(v) for v in standing.rotations[j]]}
            p = skeleton.parents[j]
            nodes.append(self.add_node(node, root=p < 0))
            if p >= 0:
                parent = self.gltf.nodes[nodes[p]]
                parent.children = (parent.children or []) + [nodes[j]]
        return nodes

    # -- skinned mesh -------------------------------------------------------------------
    def add_material(self, material) -> int | None:
        """Add a trimesh material (PBR or simple) as a glTF PBR material; returns its index.

        The base colour factor and base colour texture are kept (the texture as PNG),
        with metallic/roughness factors, alpha mode and double-sidedness when present.
        Returns None for no material. The same material object is added once.
        """
        if material is None:
            return None
        cache = self.__dict__.setdefault("_materials", {})
        if id(material) in cache:
            return cache[id(material)][0]
        pbr = material.to_pbr() if hasattr(material, "to_pbr") else material
        factor = getattr(pbr, "baseColorFactor", None)
        color = None
        if factor is not None:
            f = np.asarray(factor, dtype=np.float64).ravel()
            f = f / 255.0 if np.asarray(factor).dtype.kind in "ui" or f.max() > 1.0 else f
            color = [float(v) for v in np.clip(np.r_[f, 1.0, 1.0, 1.0, 1.0][:4], 0.0, 1.0)]
        image = getattr(pbr, "baseColorTexture", None)
        tex = None if image is None else pygltflib.TextureInfo(index=self._add_texture(image), texCoord=0)

        def _unit(v):
            return None if v is None else float(np.clip(float(v), 0.0, 1.0))

        mat = pygltflib.Material(
            name=getattr(material, "name", None) or None,
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                baseColorFactor=color, baseColorTexture=tex,
                metallicFactor=_unit(getattr(pbr, "metallicFactor", None)),
                roughnessFactor=_unit(getattr(pbr, "roughnessFactor", None)),
            ),
            alphaMode=getattr(pbr, "alphaMode", None) or None,
            alphaCutoff=(float(pbr.alphaCutoff) if getattr(pbr, "alphaMode", None) == "MASK"
                         and getattr(pbr, "alphaCutoff", None) is not None else None),
            doubleSided=bool(getattr(pbr, "doubleSided", False)) or None,
        )
        self.gltf.materials.append(mat)
        cache[id(material)] = (len(self.gltf.materials) - 1, material)  # keep it alive: ids stay unique
        return len(self.gltf.materials) - 1

    def _add_texture(self, image) -> int:
        """A PIL image as a PNG texture (repeat wrapping, linear filtering); returns its index."""
        import io

        buf = io.BytesIO()
        img = image if image.mode in ("RGB", "RGBA", "L", "LA") else image.convert("RGBA")
        img.save(buf, format="PNG")
        view = self.add_view(buf.getvalue())
        self.gltf.images.append(pygltflib.Image(bufferView=view, mimeType="image/png"))
        if not self.gltf.samplers:
            self.gltf.samplers.append(pygltflib.Sampler(magFilter=pygltflib.LINEAR, minFilter=pygltflib.LINEAR_MIPMAP_LINEAR,
                                                        wrapS=pygltflib.REPEAT, wrapT=pygltflib.REPEAT))
        self.gltf.textures.append(pygltflib.Texture(sampler=0, source=len(self.gltf.images) - 1))
        return len(self.gltf.textures) - 1

    def add_skinned_mesh(self, mesh, weights, joint_nodes, inverse_bind, name: str = "mesh") -> int:
        """Add a mesh skinned to joint nodes: one primitive per mesh part, a skin, a node.

        Parameters
        ----------
        mesh : `quadrig.geometry.Mesh`, bind-pose positions in the file frame (the
            frame of the joint nodes). Its UVs and its parts' materials are kept.
        weights : `quadrig.skin.SkinWeights` indexed by joint (``.to_joints``): column
            k is ``joint_nodes[k]``; at most 4 influences per vertex.
        joint_nodes : sequence of J node indices (from `add_skeleton`).
        inverse_bind : (J, 4, 4) float, inverse bind-pose world transform of each joint,
            for the mesh frame (``inv(skeleton.world_matrices())`` for a skeleton
            written by `add_skeleton`).
        name : str, the mesh and node name.

        Returns
        -------
        int, the index of the mesh node (a scene root with identity transform, as the
        glTF spec asks of skinned meshes).
        """
        joint_nodes = [int(j) for j in joint_nodes]
        J = len(joint_nodes)
        IB = np.asarray(inverse_bind, dtype=np.float64)
        if IB.shape != (J, 4, 4):
            raise ValueError(f"inverse_bind: expected shape ({J}, 4, 4) (one per joint node), got {IB.shape}")
        V = np.asarray(mesh.vertices, dtype=np.float64)
        idx = np.asarray(weights.indices)
        w = np.asarray(weights.weights, dtype=np.float64)
        if idx.shape != (len(V), 4) or w.shape != (len(V), 4):
            raise ValueError(f"weights: expected (V, 4) indices and weights for V = {len(V)} vertices, "
                             f"got {idx.shape} and {w.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= J):
            raise ValueError(f"weights: joint indices must be in [0, {J - 1}] (one per joint node), "
                             f"got [{idx.min()}, {idx.max()}]")
        normals = _vertex_normals(V, np.asarray(mesh.faces))
        joints_dtype = np.uint8 if J <= 256 else np.uint16
        primitives = []
        for part in mesh.parts:
            F = np.asarray(mesh.faces[part.face_start:part.face_stop], dtype=np.int64)
            if len(F) == 0:
                continue
            used, local = np.unique(F.ravel(), return_inverse=True)
            attrs = pygltflib.Attributes(
                POSITION=self.add_accessor(V[used].astype(np.float32), pygltflib.ARRAY_BUFFER, with_bounds=True),
                NORMAL=self.add_accessor(normals[used], pygltflib.ARRAY_BUFFER),
            )
            if mesh.uv is not None:
                uv = np.asarray(mesh.uv, dtype=np.float64)[used]
                # trimesh flips V on load (OpenGL convention); glTF's origin is top-left.
                attrs.TEXCOORD_0 = self.add_accessor(np.c_[uv[:, 0], 1.0 - uv[:, 1]].astype(np.float32),
                                                     pygltflib.ARRAY_BUFFER)
            ji, jw = _gltf_weights(idx[used], w[used])
            attrs.JOINTS_0 = self.add_accessor(ji.astype(joints_dtype), pygltflib.ARRAY_BUFFER)
            attrs.WEIGHTS_0 = self.add_accessor(jw, pygltflib.ARRAY_BUFFER)
            index_dtype = np.uint16 if len(used) < 65535 else np.uint32
            primitives.append(pygltflib.Primitive(
                attributes=attrs,
                indices=self.add_accessor(local.astype(index_dtype), pygltflib.ELEMENT_ARRAY_BUFFER),
                material=self.add_material(part.material), mode=pygltflib.TRIANGLES,
            ))
        if not primitives:
            raise ValueError("mesh: expected at least one part with faces, got none")
        self.gltf.meshes.append(pygltflib.Mesh(name=name, primitives=primitives))
        # glTF matrices are column-major.
        ibm = self.add_accessor(np.ascontiguousarray(IB.transpose(0, 2, 1)).reshape(J, 16).astype(np.float32))
        roots = [n for n in joint_nodes if not any(n in (self.gltf.nodes[m].children or []) for m in joint_nodes)]
        self.gltf.skins.append(pygltflib.Skin(name=f"{name}_skin", inverseBindMatrices=ibm, joints=joint_nodes,
                                              skeleton=roots[0] if len(roots) == 1 else None))
        node = pygltflib.Node(name=name, mesh=len(self.gltf.meshes) - 1, skin=len(self.gltf.skins) - 1)
        return self.add_node(node, root=True)

    # -- output -------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        while len(self._blob) % 4:
            self._blob.append(0)
        self.gltf.buffers = [pygltflib.Buffer(byteLength=len(self._blob))] if self._blob else []
        json_chunk = self.gltf.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")
        json_chunk += b" " * (-len(json_chunk) % 4)
        chunks = [struct.pack("<I4s", len(json_chunk), b"JSON"), json_chunk]
        if self._blob:
            # No BIN chunk at all for a bare node hierarchy (an empty one is a validator issue).
            chunks += [struct.pack("<I4s", len(self._blob), b"BIN\x00"), bytes(self._blob)]
        body = b"".join(chunks)
        return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body

    def write(self, path, inputs=()) -> None:
        """Serialise to ``path`` atomically."""
        atomic_write_bytes(path, self.to_bytes(), inputs=inputs)


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals as float32 (the input's own connectivity, so
    split vertices keep hard edges); +Y where a vertex has no area around it."""
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    acc = np.zeros_like(V)
    for k in range(3):
        np.add.at(acc, F[:, k], n)
    length = np.linalg.norm(acc, axis=1)
    out = np.tile([0.0, 1.0, 0.0], (len(V), 1))
    ok = length > 1e-30
    out[ok] = acc[ok] / length[ok, None]
    out = out.astype(np.float32)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _gltf_weights(indices: np.ndarray, weights: np.ndarray):
    """JOINTS_0 / WEIGHTS_0 arrays: float32 weights that sum to 1 in float32, unused
    slots with joint 0 and weight 0."""
    w = np.where(weights > 0, weights, 0.0).astype(np.float32)
    ji = np.where(w > 0, indices, 0)
    # Put the float32 rounding remainder on the largest weight so each row sums to 1.
    top = np.argmax(w, axis=1)
    rows = np.arange(len(w))
    w[rows, top] = 0.0
    w[rows, top] = np.float32(1.0) - w.sum(axis=1, dtype=np.float32)
    return ji, w


def _check_same_bones(skeleton, standing) -> None:
    """ValueError unless ``standing`` has ``skeleton``'s joints, parents and bone offsets
    (a pose changes local rotations only)."""
    if standing.names != skeleton.names or standing.parents != skeleton.parents:
        raise ValueError("standing: expected the skeleton's own joints and parents, got a different hierarchy")
    scale = float(np.abs(skeleton.translations).max()) or 1.0
    if not np.allclose(standing.translations, skeleton.translations, atol=1e-9 * scale, rtol=0):
        raise ValueError("standing: expected the skeleton's bone offsets (only local rotations may differ)")


def write_rigged_glb(path, mesh, skeleton, weights, inputs=(), name: str = "mesh", standing=None) -> None:
    """Write a mesh skinned to a skeleton as a GLB (atomically).

    Parameters
    ----------
    mesh : `quadrig.geometry.Mesh` in the skeleton's frame, bind pose.
    skeleton : `quadrig.skeleton.Skeleton`, written as joint nodes in its rest pose,
        which is the bind pose (the mesh's own pose: sitting, lying, ...).
    weights : `quadrig.skin.SkinWeights` indexed by the skeleton's joints.
    inputs : paths that must not be overwritten (the input mesh).
    standing : optional Skeleton, the same bones standing (`FitResult.standing`): kept
        in the nodes' extras (`STANDING_ROTATION`) so the gaits animate the animal
        standing, whatever pose the mesh was bound in.
    """
    b = GlbBuilder()
    nodes = b.add_skeleton(skeleton, standing)
    b.add_skinned_mesh(mesh, weights, nodes, np.linalg.inv(skeleton.world_matrices()), name=name)
    b.write(path, inputs=inputs)


def write_skeleton_glb(path, skeleton, inputs=()) -> None:
    """Write ``skeleton`` alone as a glTF node hierarchy (no mesh) to a GLB file."""
    b = GlbBuilder()
    b.add_skeleton(skeleton)
    b.write(path, inputs=inputs)
