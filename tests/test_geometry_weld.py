"""quadrig.geometry.weld against rounding with numpy.unique and trimesh's merge_vertices."""

from __future__ import annotations

import importlib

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


def test_hash_collisions_fall_back_to_the_coordinates(monkeypatch):
    W = importlib.import_module("quadrig.geometry.weld")  # (the package exports the function by that name)

    rng = np.random.default_rng(0)
    V = rng.random((300, 3))
    V3 = np.vstack([V, V])[rng.permutation(600)]
    F = rng.integers(0, 600, (100, 3))
    a = weld(V3, F)
    monkeypatch.setattr(W, "_HASH", np.zeros(3, dtype=np.int64))  # every cell collides
    b = weld(V3, F)
    assert len(a.vertices) == len(b.vertices) == 300
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_hash_separates_every_coordinate(monkeypatch):
    """Cells that differ in one coordinate only get different hashes: no fallback sort."""
    def no_fallback(*args, **kwargs):
        raise AssertionError("the weld fell back to sorting coordinates: a hash collision")

    t = np.linspace(0.0, 1.0, 500)
    for axis in range(3):
        V = np.zeros((500, 3))
        V[:, axis] = t
        V[:, (axis + 1) % 3] = 0.25
        F = np.stack([np.arange(498), np.arange(1, 499), np.arange(2, 500)], axis=1)
        monkeypatch.setattr(np, "lexsort", no_fallback)
        w = weld(V, F)
        monkeypatch.undo()
        assert len(w.vertices) == 500 and np.array_equal(w.vertices[w.index], V)
