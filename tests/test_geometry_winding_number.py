"""quadrig.geometry.winding_number against trimesh's ray parity and the exact solid-angle sum.

Koala by Yahoo Japan (CC BY 3.0); Quaternius deer (CC0).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from quadrig.geometry import WindingNumberTree, mesh_from_arrays, winding_number
from quadrig.io.mesh import load_mesh


def _solid_angles(V, F, Q):
    """Reference: Σ signed solid angles / 4π (Van Oosterom & Strackee 1983), brute force."""
    out = np.zeros(len(Q))
    for i, q in enumerate(Q):
        a, b, c = (V[F[:, k]] - q for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la \
            + np.einsum("ij,ij->i", c, a) * lb
        out[i] = np.arctan2(det, den).sum() / (2 * np.pi)
    return out


def test_box_with_and_without_a_hole():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    q = np.array([[0.0, 0.0, 0.0], [0.5, -0.5, 0.2], [3.0, 0.0, 0.0], [0.0, 1.5, 0.0]])
    np.testing.assert_allclose(winding_number(box.vertices, box.faces, q, exact=True), [1, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(winding_number(box.vertices, box.faces, q), [1, 1, 0, 0], atol=1e-2)
    holed = mesh_from_arrays(box.vertices, box.faces[1:])  # one triangle missing
    assert not holed.trimesh().is_watertight
    np.testing.assert_array_equal(holed.contains(q), [True, True, False, False])
    w = winding_number(box.vertices, box.faces[1:], q[:1], exact=True)
    assert 0.5 < w[0] < 1.0  # a missing triangle takes its solid angle's share away


def test_exact_matches_the_solid_angle_sum_and_the_tree_is_close(models_dir):
    m = load_mesh(models_dir / "quaternius-deer" / "Deer.glb")
    w = m.welded()
    rng = np.random.default_rng(0)
    lo, hi = m.bounds
    q = lo + rng.random((60, 3)) * (hi - lo)
    ref = _solid_angles(w.vertices, w.faces, q)
    np.testing.assert_allclose(winding_number(w.vertices, w.faces, q, exact=True), ref, atol=1e-10)
    np.testing.assert_allclose(WindingNumberTree(w.vertices, w.faces)(q), ref, atol=1e-2)
    np.testing.assert_allclose(m.winding_number(q, exact=True), ref, atol=1e-10)


def test_contains_agrees_with_ray_parity_on_a_watertight_model(models_dir):
    m = load_mesh(models_dir / "koala-yahoojapan-thingiverse" / "koala_low_resolution.obj")
    t = m.trimesh()
    assert t.is_watertight
    rng = np.random.default_rng(2)
    lo, hi = m.bounds
    v = m.welded().vertices
    near = v[rng.integers(0, len(v), 300)] + rng.normal(0.0, 0.01, (300, 3)) * (hi - lo)
    q = np.vstack([lo + rng.random((300, 3)) * (hi - lo), near])
    exact = winding_number(v, m.welded().faces, q, exact=True)
    clear = np.abs(exact - 0.5) > 0.05  # points right on the skin may go either way
    assert clear.sum() > 500
    np.testing.assert_array_equal(m.contains(q)[clear], t.contains(q)[clear])
    np.testing.assert_array_equal(m.contains(q)[clear], (exact > 0.5)[clear])


def test_a_single_point_and_no_points():
    box = trimesh.creation.box()
    assert winding_number(box.vertices, box.faces, [0.0, 0.0, 0.0]).shape == (1,)
    assert winding_number(box.vertices, box.faces, np.zeros((0, 3))).shape == (0,)


def test_bad_input_names_the_argument():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="points: expected shape"):
        winding_number(box.vertices, box.faces, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="faces: expected indices"):
        winding_number(box.vertices, box.faces + 100, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="vertices: expected shape"):
        WindingNumberTree(np.zeros((3, 2)), [[0, 1, 2]])
