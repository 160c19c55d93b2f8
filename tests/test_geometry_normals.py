"""quadrig.geometry.face_normals and vertex_normals against trimesh and libigl."""

from __future__ import annotations

import igl
import numpy as np
import trimesh

from quadrig.geometry.face_normals import face_normals
from quadrig.geometry.vertex_normals import vertex_normals
from quadrig.io.mesh import load_mesh


def test_single_triangle_and_a_degenerate_one():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    np.testing.assert_array_equal(face_normals(V, [[0, 1, 2], [0, 1, 3]]), [[0, 0, 1], [0, 0, 0]])
    n = vertex_normals(V, [[0, 1, 2]])
    np.testing.assert_array_equal(n, [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 0]])  # vertex 3 is in no face


def test_match_trimesh_and_libigl_on_a_real_model(models_dir):
    m = load_mesh(models_dir / "fox" / "Fox.glb")
    w = m.welded()
    V, F = np.asarray(w.vertices), np.asarray(w.faces)
    t = trimesh.Trimesh(V, F, process=False)
    fn = face_normals(V, F)
    np.testing.assert_allclose(fn, t.face_normals, atol=1e-12)
    ref = trimesh.geometry.mean_vertex_normals(len(V), F, t.face_normals)
    np.testing.assert_allclose(vertex_normals(V, F), ref, atol=1e-12)
    uniform = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_UNIFORM)
    np.testing.assert_allclose(vertex_normals(V, F), uniform, atol=1e-9)
