"""Mesh loading: GLB, glTF, OBJ, PLY, STL and OFF through trimesh, checked and flattened.

Frame. Every position is in the *file's own frame*: the scene as trimesh loads it,
with each node's world transform applied to its geometry. For a skinned glTF mesh
that is also its bind pose: the bind pose of joint j is ``M_mesh @ inv(IBM_j)``
(the convention of ``../shared/models``), so in the bind pose every skinning matrix
``J_j @ IBM_j`` equals ``M_mesh`` and the skinned vertices are ``M_mesh @ v``, what
the scene transform gives. The default node pose of the joints (which differs from
the bind pose in some Quaternius files) is never applied to the vertices.

The loaded mesh is *not* welded, so UV seams and per-primitive materials survive
for export. Geometry work uses `Mesh.welded`, a copy merged by position.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Mesh", "MeshPart", "WeldedMesh", "load_mesh", "mesh_from_arrays", "parse_axis", "winding_number",
           "MESH_SUFFIXES"]

#: File suffixes `load_mesh` reads.
MESH_SUFFIXES: tuple[str, ...] = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")

_AXIS_RE = re.compile(r"^([+-]?)([xyz])$")


def parse_axis(axis, label: str = "axis") -> np.ndarray | None:
    """A signed axis name (``"x"``, ``"+y"``, ``"-Z"``) as a unit (3,) vector, or None for None.

    Raises
    ------
    ValueError naming ``label`` when the text is not one of ±x, ±y, ±z.
    """
    if axis is None:
        return None
    if not isinstance(axis, str):
        raise TypeError(f"{label}: expected an axis name like '+y' or '-x', got {type(axis).__name__} {axis!r}")
    m = _AXIS_RE.match(axis.strip().lower())
    if m is None:
        raise ValueError(f"{label}: expected one of +x, -x, +y, -y, +z, -z, got {axis!r}")
    v = np.zeros(3)
    v["xyz".index(m.group(2))] = -1.0 if m.group(1) == "-" else 1.0
    return v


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
class WeldedMesh:
    """A copy of a `Mesh` merged by position, for geometry work.

    Attributes
    ----------
    vertices : (W, 3) float64, unique positions, file frame.
    faces : (F', 3) int64, into ``vertices``; faces that collapse when welding are dropped.
    index : (V,) int64, the welded vertex of each original vertex.
    face_index : (F',) int64, the original face of each welded face.
    """

    vertices: np.ndarray
    faces: np.ndarray
    index: np.ndarray
    face_index: np.ndarray


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in the file's own frame (see the module docstring).

    Attributes
    ----------
    vertices : (V, 3) float64, mesh units, file frame; bind pose for skinned glTF. Not welded.
    faces : (F, 3) int64, indices into ``vertices``.
    uv : (V, 2) float64 texture coordinates, or None when the file has none.
    parts : tuple of `MeshPart`, one per input primitive, covering ``faces`` in order.
    path : str, the file it came from ("" for meshes built from arrays).
    up, forward : str or None, axis overrides (``"+y"``, ``"-x"``, …) for orientation
        detection, as given to `load_mesh`.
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
        _check_arrays(self.vertices, self.faces, self.path or "mesh")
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
        """The copy merged by position (tolerance 1e-9 of the bounding-box diagonal); cached."""
        w = self._cache.get("welded")
        if w is None:
            w = _weld(self.vertices, self.faces)
            self._cache["welded"] = w
        return w

    def winding_number(self, points) -> np.ndarray:
        """Generalized winding number of the welded surface at ``points`` (N, 3), file frame.

        About 1 inside and 0 outside; robust to holes, cracks and several parts, so it
        works where ``trimesh.contains`` needs a watertight mesh (Jacobson et al. 2013).
        """
        return winding_number(self.welded().vertices, self.welded().faces, points)

    def contains(self, points) -> np.ndarray:
        """(N,) bool: is each point inside the surface?

        Watertight meshes use ray parity (trimesh, embree when available); others the
        generalized winding number (> 0.5), which tolerates holes and several parts.
        """
        t = self.trimesh()
        Q = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if t.is_watertight:
            return np.asarray(t.contains(Q), dtype=bool)
        w = self.welded()
        if len(Q) * len(w.faces) <= _EXACT_WINDING_WORK:
            return winding_number(w.vertices, w.faces, Q) > 0.5
        tree = self._cache.get("winding_clusters")
        if tree is None:
            tree = _WindingClusters(w.vertices, w.faces)
            self._cache["winding_clusters"] = tree
        return tree.winding_number(Q) > 0.5

    def trimesh(self):
        """The welded copy as a ``trimesh.Trimesh`` (cached; do not modify it)."""
        t = self._cache.get("trimesh")
        if t is None:
            import trimesh

            w = self.welded()
            t = trimesh.Trimesh(w.vertices, w.faces, process=False, validate=False)
            self._cache["trimesh"] = t
        return t


def winding_number(vertices: np.ndarray, faces: np.ndarray, points) -> np.ndarray:
    """Generalized winding number (N,) of the triangles at each query point.

    Parameters
    ----------
    vertices : (V, 3) float64. faces : (F, 3) int64. points : (N, 3) or (3,) array-like.

    Each triangle contributes its signed solid angle (Van Oosterom & Strackee 1983)
    over 4π; the sum is 1 inside a closed, outward-oriented surface and 0 outside.
    """
    Q = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    T = vertices[faces]  # (F, 3, 3)
    out = np.empty(len(Q))
    step = max(1, 2_000_000 // max(len(T), 1))
    for s in range(0, len(Q), step):
        q = Q[s:s + step, None, None, :]
        half = _half_solid_angles(*(T[None, :, k, :] - q[:, :, 0, :] for k in range(3)))
        out[s:s + step] = half.sum(axis=1) / (2.0 * np.pi)
    return out


def _half_solid_angles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Half the signed solid angle of triangles (a, b, c), corners relative to the query
    point along the last axis (Van Oosterom & Strackee 1983)."""
    la, lb, lc = (np.sqrt((x * x).sum(axis=-1)) for x in (a, b, c))
    det = (a * np.cross(b, c)).sum(axis=-1)
    den = la * lb * lc + (a * b).sum(axis=-1) * lc + (b * c).sum(axis=-1) * la + (c * a).sum(axis=-1) * lb
    return np.arctan2(det, den)


#: Point × triangle pairs up to which `Mesh.contains` sums every triangle exactly;
#: beyond, far clusters of triangles are summed through their dipole term.
_EXACT_WINDING_WORK = 1_000_000


class _WindingClusters:
    """Generalized winding number with a two-level far field (Barnes–Hut style).

    The triangles are grouped by a voxel grid of ``(F / 8)^(1/3)`` cells a side (a
    surface fills few of them: clusters of a few dozen triangles). A query
    point farther than ``3 ×`` a cluster's radius from its centroid takes the
    cluster's dipole term, ``Σ aₜ · (c − q) / (4π |c − q|³)`` with ``aₜ`` the summed
    area-weighted normals (relative error about (r/d)² ≤ 1/9 of that cluster's small
    share); nearer clusters are summed triangle by triangle with the exact formula.
    Good for the inside test (threshold 0.5); `winding_number` stays exact.
    """

    _PER_CLUSTER, _FAR = 8, 3.0

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        T = vertices[faces]
        cen = T.mean(axis=1)
        lo, hi = cen.min(axis=0), cen.max(axis=0)
        g = max(1, int(round((len(faces) / self._PER_CLUSTER) ** (1.0 / 3.0))))
        cell = np.minimum(((cen - lo) / np.maximum(hi - lo, 1e-300) * g).astype(np.int64), g - 1)
        key = (cell[:, 0] * g + cell[:, 1]) * g + cell[:, 2]
        order = np.argsort(key, kind="stable")
        _, start, count = np.unique(key[order], return_index=True, return_counts=True)
        self.T = T[order]  # triangles, cluster by cluster
        self.start, self.count = start, count
        an = 0.5 * np.cross(self.T[:, 1] - self.T[:, 0], self.T[:, 2] - self.T[:, 0])  # area-weighted normals
        area = np.linalg.norm(an, axis=1)
        c = cen[order]
        self.dipole = np.add.reduceat(an, start, axis=0)
        wsum = np.add.reduceat(area, start)
        mean = np.add.reduceat(c, start, axis=0) / count[:, None]
        self.centre = np.where(wsum[:, None] > 0, np.add.reduceat(c * area[:, None], start, axis=0)
                               / np.maximum(wsum, 1e-300)[:, None], mean)
        far = np.linalg.norm(self.T - np.repeat(self.centre, count, axis=0)[:, None, :], axis=2).max(axis=1)
        self.radius = np.maximum.reduceat(far, start)

    def winding_number(self, Q: np.ndarray) -> np.ndarray:
        out = np.zeros(len(Q))
        step = max(1, 4_000_000 // (3 * len(self.centre)))
        for s in range(0, len(Q), step):
            q = Q[s:s + step]
            R = self.centre[None] - q[:, None]  # (n, K, 3)
            d = np.linalg.norm(R, axis=2)
            far = d > self._FAR * self.radius
            term = (R * self.dipole[None]).sum(axis=2) / np.where(far, d, 1.0) ** 3
            out[s:s + step] = np.where(far, term, 0.0).sum(axis=1) / (4.0 * np.pi)
            # Near clusters, triangle by triangle: every (point, triangle) pair at once.
            pn, pk = np.nonzero(~far)
            reps = self.count[pk]
            pt = np.repeat(pn, reps)
            tri = np.repeat(self.start[pk] - np.concatenate([[0], np.cumsum(reps)[:-1]]), reps) + np.arange(reps.sum())
            chunk = 2_000_000
            for c0 in range(0, len(pt), chunk):
                qq = q[pt[c0:c0 + chunk]]
                TT = self.T[tri[c0:c0 + chunk]]
                half = _half_solid_angles(*(TT[:, k] - qq for k in range(3)))
                out[s:s + step] += np.bincount(pt[c0:c0 + chunk], half, minlength=len(q)) / (2 * np.pi)
        return out


def _check_arrays(vertices: np.ndarray, faces: np.ndarray, label: str) -> None:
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


def _weld(vertices: np.ndarray, faces: np.ndarray) -> WeldedMesh:
    span = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    tol = max(span, 1e-300) * 1e-9
    key = np.round((vertices - vertices.min(axis=0)) / tol).astype(np.int64)
    _, first, index = np.unique(key, axis=0, return_index=True, return_inverse=True)
    # Number welded vertices in order of first occurrence, not by coordinates, so the
    # result does not depend on how the file is turned.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    first = first[order]
    index = rank[index.reshape(-1)].astype(np.int64)
    wf = index[faces]
    ok = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])
    wv = np.ascontiguousarray(vertices[first], dtype=np.float64)
    out = WeldedMesh(wv, np.ascontiguousarray(wf[ok]), index, np.flatnonzero(ok).astype(np.int64))
    for a in (out.vertices, out.faces, out.index, out.face_index):
        a.flags.writeable = False
    return out


def mesh_from_arrays(vertices, faces, uv=None, path: str = "", up=None, forward=None) -> Mesh:
    """A `Mesh` from arrays (one part, no material), checked like a loaded file.

    Parameters
    ----------
    vertices : (V, 3) array-like, file frame. faces : (F, 3) integer array-like.
    uv : (V, 2) array-like or None.
    """
    v = np.array(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise TypeError(f"faces: expected integer indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    t = None if uv is None else np.array(uv, dtype=np.float64)
    if t is not None and t.shape != (len(v), 2):
        raise ValueError(f"uv: expected shape ({len(v)}, 2), got {t.shape}")
    part = MeshPart("mesh", 0, len(f), None)
    return Mesh(v, f, t, (part,), path, up, forward)


def load_mesh(path, up=None, forward=None) -> Mesh:
    """Read a triangle mesh file into one flattened `Mesh` in the file's own frame.

    Parameters
    ----------
    path : str or Path, a .glb, .gltf, .obj, .ply, .stl or .off file.
    up, forward : optional axis overrides (``"+y"``, ``"-x"``, …) stored on the mesh
        for `quadrig.fit.orient.detect_orientation`.

    Returns
    -------
    Mesh, with every scene node's world transform applied (bind pose for skinned glTF).

    Raises
    ------
    FileNotFoundError when the file does not exist. ValueError for an unsupported
    suffix, an unreadable or corrupt file, a point cloud, an empty mesh, NaN/Inf
    vertices or out-of-range face indices.
    """
    import trimesh

    if not isinstance(path, (str, Path)):
        raise TypeError(f"path: expected a file path, got {type(path).__name__}")
    p = Path(path)
    parse_axis(up, "up")
    parse_axis(forward, "forward")
    if not p.exists():
        raise FileNotFoundError(f"mesh file {str(p)!r} does not exist")
    if p.is_dir():
        raise ValueError(f"mesh file {str(p)!r} is a directory, expected a file")
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"mesh file {str(p)!r}: unsupported format {suffix or '(no suffix)'!r}; "
                         f"expected one of {', '.join(MESH_SUFFIXES)}")
    try:
        scene = trimesh.load(str(p), force="scene", process=False)
    except Exception as e:  # trimesh raises many types for corrupt files; report them as one
        raise ValueError(f"mesh file {str(p)!r}: cannot read it as {suffix[1:].upper()} "
                         f"({type(e).__name__}: {e})") from None

    verts, faces, uvs, parts = [], [], [], []
    n_points = 0
    offset = nf = 0
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph[node]
        g = scene.geometry[gname]
        if isinstance(g, trimesh.PointCloud):
            n_points += len(g.vertices)
            continue
        if not isinstance(g, trimesh.Trimesh):
            continue  # paths and other non-surface geometry
        v = np.asarray(g.vertices, dtype=np.float64)
        f = np.asarray(g.faces, dtype=np.int64)
        if len(f) == 0:
            n_points += len(v)
            continue
        v = v @ T[:3, :3].T + T[:3, 3]
        uv = getattr(g.visual, "uv", None) if g.visual is not None else None
        uvs.append(None if uv is None or len(uv) != len(v) else np.asarray(uv, dtype=np.float64))
        mat = getattr(g.visual, "material", None) if g.visual is not None else None
        verts.append(v)
        faces.append(f + offset)
        parts.append(MeshPart(str(node), nf, nf + len(f), mat))
        offset += len(v)
        nf += len(f)
    if not faces:
        if n_points:
            raise ValueError(f"mesh file {str(p)!r}: a point cloud ({n_points} points, no faces); "
                             "expected a triangle mesh")
        raise ValueError(f"mesh file {str(p)!r}: the mesh is empty (no triangles)")
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    UV = None
    if any(u is not None for u in uvs):
        UV = np.concatenate([u if u is not None else np.zeros((len(v), 2)) for u, v in zip(uvs, verts)])
    if not math.isfinite(float(np.abs(V).sum())):
        bad = int((~np.isfinite(V)).any(axis=1).sum())
        raise ValueError(f"mesh file {str(p)!r}: {bad} vertex position(s) are NaN or Inf")
    return Mesh(V, F, UV, tuple(parts), str(p), up, forward)
