"""quadrig.geometry.subdivide_to_size and unique_rows against trimesh and numpy, their references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trimesh.remesh import subdivide_to_size as trimesh_subdivide_to_size

from quadrig.geometry import subdivide_to_size, unique_rows
from quadrig.io.mesh import load_mesh


def test_exact_small_case():
    """One triangle with one long edge: its midpoint fanned to the opposite corner."""
    V = np.array([[0.0, 0, 0], [2, 0, 0], [1, 0.5, 0]])
    Vs, Fs = subdivide_to_size(V, [[0, 1, 2]], 1.5)
    np.testing.assert_array_equal(Vs, [[0, 0, 0], [2, 0, 0], [1, 0.5, 0], [1, 0, 0]])
    np.testing.assert_array_equal(Fs, [[0, 3, 2], [3, 1, 2]])
    Vs, Fs = subdivide_to_size(V, [[0, 1, 2]], 5.0)  # nothing to split
    np.testing.assert_array_equal(Vs, V)
    np.testing.assert_array_equal(Fs, [[0, 1, 2]])


def _same_as_trimesh(V, F, edge, max_iter=10):
    try:
        want = trimesh_subdivide_to_size(V, F, edge, max_iter=max_iter)
    except ValueError:
        with pytest.raises(ValueError, match="max_iter"):
            subdivide_to_size(V, F, edge, max_iter=max_iter)
        return
    got = subdivide_to_size(V, F, edge, max_iter=max_iter)
    for a, b in zip(got, want):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    e = np.linalg.norm(got[0][got[1]] - got[0][got[1][:, [1, 2, 0]]], axis=2)
    assert e.max() <= edge


@pytest.mark.parametrize("folder,name,band", [("quaternius-farm-pug", "Pug.glb", 0.02), ("fox", "Fox.glb", 0.05),
                                              ("cat-billyd-thingiverse", "cat-low-resolution.obj", 0.02)])
def test_real_models_match_trimesh(models_dir, folder, name, band):
    """Array for array trimesh's result (vertex numbering and face order too), at the size
    `find_limbs` asks for (a band of its body length) and at a coarser one."""
    w = load_mesh(models_dir / folder / name).welded()
    L = float(np.ptp(w.vertices, axis=0).max())
    for edge in (band * L, 3 * band * L):
        _same_as_trimesh(w.vertices, w.faces, edge, max_iter=8)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 30), edge=st.floats(0.05, 2.0), max_iter=st.integers(0, 6))
def test_random_soups_match_trimesh(seed, n, edge, max_iter):
    """Random triangles sharing vertices (so one split edge is shared between faces), any
    edge size, including a max_iter too small (both raise)."""
    rng = np.random.default_rng(seed)
    V = rng.random((max(3, n), 3))
    F = np.array([rng.choice(len(V), 3, replace=False) for _ in range(n)])
    _same_as_trimesh(V, F, edge, max_iter)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 200), k=st.integers(1, 4), span=st.integers(1, 5))
def test_unique_rows_is_numpys(seed, n, k, span):
    """Rows with many repeats (small value span), negative values too."""
    q = np.random.default_rng(seed).integers(-span, span + 1, size=(n, k))
    got = unique_rows(q)
    if n == 0:
        assert got[0].shape == (0, k) and len(got[1]) == 0 and len(got[2]) == 0
        return
    want = np.unique(q, axis=0, return_index=True, return_inverse=True)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b.reshape(a.shape))


def test_unique_rows_bad_input():
    with pytest.raises(ValueError, match="rows: expected an"):
        unique_rows(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="rows: expected an"):
        unique_rows(np.zeros(3, dtype=int))
