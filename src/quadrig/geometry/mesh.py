"""The triangle mesh every stage works on, in the file's own frame (see `quadrig.io.mesh`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .parse_axis import parse_axis
from .weld import WeldedMesh, weld
from .winding_number import WindingNumberTree, winding_number

__all__ = ["Mesh", "MeshPart", "mesh_from_arrays"]


@dataclass(frozen=True)
class MeshPart:
    """One input primitive (glTF primitive, OBJ group, …) as a face range of `Mesh`.

    Attributes
    ----------
    name : str, the scene node (or geometry) name.
    face_start, face_stop : int, the part's faces are ``Mesh.faces[face_start:face_stop]``.
    material : trimesh material (``trimesh.visual.material.Material``) or None; kept
        so that exporters can carry textures and colours over.
    """

    name: str
    face_start: int
    face_stop: int
    material: object = None


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in the file's own frame.

    The mesh is *not* welded, so UV seams and per-primitive materials survive for
    export; geometry work uses `Mesh.welded`, a copy merged by position.

    Attributes
    ----------
    vertices : (V, 3) float64, mesh units, file frame; bind pose for skinned glTF. Not welded.
    faces : (F, 3) int64, indices into ``vertices``.
    uv : (V, 2) float64 texture coordinates, or None when the file has none.
    parts : tuple of `MeshPart`, one per input primitive, covering ``faces`` in order.
    path : str, the file it came from ("" for meshes built from arrays).
    up, forward : str or None, axis overrides (``"+y"``, ``"-x"``, …) for orientation
        detection, as given to `quadrig.io.mesh.load_mesh`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    parts: tuple
    path: str = ""
    up: str | None = None
    forward: str | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_arrays(self.vertices, self.faces, self.path or "mesh")
        for a in (self.vertices, self.faces) + ((self.uv,) if self.uv is not None else ()):
            a.flags.writeable = False
        parse_axis(self.up, "up")
        parse_axis(self.forward, "forward")

    @property
    def num_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max corner, file frame."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def welded(self) -> WeldedMesh:
        """The copy merged by position (`quadrig.geometry.weld`, default tolerance); cached."""
        w = self._cache.get("welded")
        if w is None:
            w = weld(self.vertices, self.faces)
            self._cache["welded"] = w
        return w

    def winding_number(self, points, exact: bool = False) -> np.ndarray:
        """(N,) generalized winding number of the welded surface at ``points`` (N, 3), file frame.

        About 1 inside and 0 outside; robust to holes, cracks and several parts, so it
        works where ray parity needs a watertight mesh (`quadrig.geometry.winding_number`;
        the hierarchy is built on the first call and kept).
        """
        if exact:
            w = self.welded()
            return winding_number(w.vertices, w.faces, points, exact=True)
        tree = self._cache.get("winding")
        if tree is None:
            w = self.welded()
            tree = self._cache["winding"] = WindingNumberTree(w.vertices, w.faces)
        return tree(points)

    def contains(self, points) -> np.ndarray:
        """(N,) bool: is each point inside the surface (winding number above 0.5)?"""
        return self.winding_number(points) > 0.5

    def trimesh(self):
        """The welded copy as a ``trimesh.Trimesh`` (cached; do not modify it)."""
        t = self._cache.get("trimesh")
        if t is None:
            import trimesh

            w = self.welded()
            t = trimesh.Trimesh(w.vertices, w.faces, process=False, validate=False)
            self._cache["trimesh"] = t
        return t


def check_arrays(vertices: np.ndarray, faces: np.ndarray, label: str) -> None:
    """Raise ValueError, naming ``label``, unless (V, 3) finite ``vertices`` and (F, 3)
    in-range ``faces`` make a non-empty mesh."""
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"{label}: expected (V, 3) vertices, got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{label}: expected (F, 3) triangle faces, got shape {faces.shape}")
    if len(vertices) == 0 or len(faces) == 0:
        raise ValueError(f"{label}: the mesh is empty ({len(vertices)} vertices, {len(faces)} faces)")
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise ValueError(f"{label}: {bad} vertex position(s) are NaN or Inf")
    lo, hi = int(faces.min()), int(faces.max())
    if lo < 0 or hi >= len(vertices):
        raise ValueError(
            f"{label}: face indices must be in [0, {len(vertices) - 1}], got values in [{lo}, {hi}]")


def mesh_from_arrays(vertices, faces, uv=None, path: str = "", up=None, forward=None) -> Mesh:
    """A `Mesh` from arrays (one part, no material), checked like a loaded file.

    Parameters
    ----------
    vertices : (V, 3) array-like, file frame. faces : (F, 3) integer array-like.
    uv : (V, 2) array-like or None.
    path : str, recorded as `Mesh.path`. up, forward : axis overrides, see `Mesh`.
    """
    v = np.array(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise TypeError(f"faces: expected integer indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    t = None if uv is None else np.array(uv, dtype=np.float64)
    if t is not None and t.shape != (len(v), 2):
        raise ValueError(f"uv: expected shape ({len(v)}, 2), got {t.shape}")
    return Mesh(v, f, t, (MeshPart("mesh", 0, len(f), None),), path, up, forward)
