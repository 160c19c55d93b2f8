from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quadrig.geometry import merge_on_grid


def test_merges_the_vertices_of_a_cell_and_drops_collapsed_triangles():
    V = np.array([[0.0, 0, 0], [0.1, 0, 0], [2, 0, 0], [2, 2, 0]])
    F = np.array([[0, 1, 2], [1, 2, 3]])
    Vc, Fc = merge_on_grid(V, F, 1.5)  # median first edge 1.0 < 1.5: merged
    np.testing.assert_allclose(Vc, [[0.05, 0, 0], [2, 0, 0], [2, 2, 0]])
    np.testing.assert_array_equal(Fc, [[0, 1, 2]])


def test_a_mesh_coarser_than_the_cell_is_returned_as_it_is():
    V = np.array([[0.0, 0, 0], [3, 0, 0], [0, 3, 0]])
    F = np.array([[0, 1, 2]])
    Vc, Fc = merge_on_grid(V, F, 1.0)
    assert Vc is V and Fc is F


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.05, 2.0))
def test_every_merged_vertex_is_the_mean_of_one_cell(seed, cell):
    rng = np.random.default_rng(seed)
    V = rng.random((60, 3))
    F = rng.integers(0, 60, (80, 3))
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    Vc, Fc = merge_on_grid(V, F, cell)
    if Vc is V:
        return
    cells = {tuple(k) for k in np.floor((V - V.min(axis=0)) / cell).astype(int)}
    assert len(Vc) == len(cells)
    for k in cells:
        inside = (np.floor((V - V.min(axis=0)) / cell).astype(int) == k).all(axis=1)
        assert np.isclose(Vc, V[inside].mean(axis=0)).all(axis=1).any()
    assert ((Fc >= 0) & (Fc < len(Vc))).all()
    assert (Fc[:, 0] != Fc[:, 1]).all() and (Fc[:, 1] != Fc[:, 2]).all() and (Fc[:, 0] != Fc[:, 2]).all()
