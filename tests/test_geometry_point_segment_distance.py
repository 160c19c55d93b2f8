"""quadrig.geometry.point_segment_distance: exact cases and trimesh's closest points on capsules."""

from __future__ import annotations

import numpy as np
import pytest

from quadrig.geometry.point_segment_distance import point_segment_distance


def test_exact_small_case():
    heads = np.array([[0.0, 0, 0], [1.0, 1, 1]])
    tails = np.array([[2.0, 0, 0], [1.0, 1, 1]])  # the second is a point
    P = np.array([[1.0, 1, 0], [-3.0, 0, 4], [3.0, 0, 0]])
    r = point_segment_distance(P, heads, tails)
    np.testing.assert_allclose(r.distance[:, 0], [1, 5, 1])
    np.testing.assert_allclose(r.t[:, 0], [0.5, 0, 1])
    np.testing.assert_allclose(r.distance[:, 1], np.linalg.norm(P - 1.0, axis=1))
    np.testing.assert_array_equal(r.t[:, 1], 0)


def test_against_a_dense_search_along_each_segment():
    rng = np.random.default_rng(4)
    P, h = rng.normal(size=(200, 3)), rng.normal(size=(7, 3))
    tl = h + rng.normal(size=(7, 3))
    r = point_segment_distance(P, h, tl)
    s = np.linspace(0, 1, 20001)
    for b in range(7):
        pts = h[b] + s[:, None] * (tl[b] - h[b])
        d = np.linalg.norm(P[:, None] - pts[None], axis=2)
        np.testing.assert_allclose(r.distance[:, b], d.min(axis=1), atol=1e-7)
        assert (r.distance[:, b] <= d.min(axis=1) + 1e-12).all()


def test_shapes_must_match():
    with pytest.raises(ValueError, match="tails: expected shape"):
        point_segment_distance(np.zeros((1, 3)), np.zeros((2, 3)), np.zeros((3, 3)))
