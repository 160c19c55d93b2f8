"""Mesh loading: GLB, glTF, OBJ, PLY, STL and OFF through trimesh, checked and flattened.

Frame. Every position is in the *file's own frame*: the scene as trimesh loads it,
with each node's world transform applied to its geometry. For a skinned glTF mesh
that is also its bind pose: the bind pose of joint j is ``M_mesh @ inv(IBM_j)``
(the convention of ``../shared/models``), so in the bind pose every skinning matrix
``J_j @ IBM_j`` equals ``M_mesh`` and the skinned vertices are ``M_mesh @ v``, what
the scene transform gives. The default node pose of the joints (which differs from
the bind pose in some Quaternius files) is never applied to the vertices.

The loaded mesh is *not* welded, so UV seams and per-primitive materials survive
for export. Geometry work uses `Mesh.welded` (`quadrig.geometry`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..geometry.mesh import Mesh, MeshPart
from ..geometry.parse_axis import parse_axis

__all__ = ["load_mesh", "MESH_SUFFIXES"]

#: File suffixes `load_mesh` reads.
MESH_SUFFIXES: tuple[str, ...] = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")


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
    if suffix == ".glb":
        from .gltf_read import check_glb

        check_glb(p)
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
