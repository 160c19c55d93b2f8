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


def test_matches_libigl_on_a_real_skeleton(models_dir):
    """libigl's point_mesh_squared_distance on one edge per bone, for every mesh vertex."""
    import igl

    from quadrig.io.gltf_read import read_rig
    from quadrig.io.mesh import load_mesh

    path = models_dir / "quaternius-husky" / "Husky.glb"
    mesh = load_mesh(path)
    bones = read_rig(path, mesh, fps=30).bones()
    P = np.asarray(mesh.welded().vertices)
    r = point_segment_distance(P, bones.heads, bones.tails)
    for b in range(len(bones.heads)):
        V = np.stack([bones.heads[b], bones.tails[b]])
        d2, _, C = igl.point_mesh_squared_distance(P, V, np.array([[0, 1]]))
        np.testing.assert_allclose(r.distance[:, b], np.sqrt(d2), rtol=1e-9, atol=1e-12)
        foot = bones.heads[b] + r.t[:, b, None] * (bones.tails[b] - bones.heads[b])
        np.testing.assert_allclose(foot, C, atol=1e-9 * np.ptp(P))
