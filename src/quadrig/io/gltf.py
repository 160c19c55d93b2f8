"""glTF 2.0 binary (GLB) writing: one builder that every export goes through.

Frames: quadrig's frame is glTF's (+Y up, +Z forward, metres or mesh units), and
quaternions are already (x, y, z, w), so nothing is converted here.
"""

from __future__ import annotations

import struct

import numpy as np
import pygltflib

from .atomic import atomic_write_bytes

__all__ = ["GlbBuilder", "write_skeleton_glb"]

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

    def add_skeleton(self, skeleton) -> list[int]:
        """Add the skeleton as a node hierarchy named after its joints, with local TRS.

        Returns the node index of every joint, in skeleton order.
        """
        nodes = []
        for j, name in enumerate(skeleton.names):
            t = [float(v) for v in skeleton.translations[j]]
            q = [float(v) for v in skeleton.rotations[j]]
            node = pygltflib.Node(name=name, translation=t, rotation=None if q == [0.0, 0.0, 0.0, 1.0] else q)
            p = skeleton.parents[j]
            nodes.append(self.add_node(node, root=p < 0))
            if p >= 0:
                parent = self.gltf.nodes[nodes[p]]
                parent.children = (parent.children or []) + [nodes[j]]
        return nodes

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


def write_skeleton_glb(path, skeleton, inputs=()) -> None:
    """Write ``skeleton`` alone as a glTF node hierarchy (no mesh) to a GLB file."""
    b = GlbBuilder()
    b.add_skeleton(skeleton)
    b.write(path, inputs=inputs)
