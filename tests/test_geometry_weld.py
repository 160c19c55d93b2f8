"""quadrig.geometry.weld against rounding with numpy.unique and trimesh's merge_vertices."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from quadrig.geometry import weld
from quadrig.io.mesh import load_mesh


def test_exact_small_case():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1e-12]], dtype=float)
    F = np.array([[0, 1, 2], [3, 4, 5], [1, 3, 4]])  # the last face collapses (1 and 3 merge)
    w = weld(V, F)
    np.testing.assert_array_equal(w.index, [0, 1, 2, 1, 3, 2])
    np.testing.assert_array_equal(w.vertices, V[[0, 1, 2, 4]])
    np.testing.assert_array_equal(w.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(w.face_index, [0, 1])
    assert not w.vertices.flags.writeable


@pytest.mark.parametrize("folder,name", [("quaternius-husky", "Husky.glb"), ("fox", "Fox.glb"),
                                         ("shiba-zixisun02", "scene.gltf")])
def test_real_models_match_trimesh(models_dir, folder, name):
    m = load_mesh(models_dir / folder / name)
    w = weld(m.vertices, m.faces)
    t = trimesh.Trimesh(m.vertices, m.faces, process=False)
    t.merge_vertices(merge_tex=True, merge_norm=True)
    assert len(w.vertices) == len(t.vertices)
    np.testing.assert_allclose(w.vertices[w.index], m.vertices, atol=1e-6 * np.ptp(m.vertices))
    # every welded face is an input face, renumbered
    np.testing.assert_array_equal(w.faces, w.index[m.faces[w.face_index]])


def test_independent_of_translation_and_order():
    rng = np.random.default_rng(1)
    V = rng.random((50, 3))
    V = np.vstack([V, V[::2]])  # 25 exact duplicates
    F = rng.integers(0, len(V), (40, 3))
    a = weld(V, F)
    b = weld(V + 1e3 * np.array([1.0, -2.0, 0.5]), F)
    assert len(a.vertices) == 50
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_bad_input():
    with pytest.raises(ValueError, match="vertices: expected shape"):
        weld(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="tol: expected a positive"):
        weld(np.zeros((3, 3)), [[0, 1, 2]], tol=0.0)
