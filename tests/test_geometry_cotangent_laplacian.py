"""quadrig.geometry.cotangent_laplacian against robust-laplacian and libigl."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import robust_laplacian
import trimesh

from quadrig.geometry.cotangent_laplacian import cotangent_laplacian
from quadrig.io.mesh import load_mesh


def test_matches_robust_laplacian_on_a_delaunay_mesh():
    # On a Delaunay mesh (an icosphere) the cotangent Laplacian is the intrinsic one.
    sphere = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    lap = cotangent_laplacian(V, F)
    R, _ = robust_laplacian.mesh_laplacian(V, F)
    np.testing.assert_allclose(lap.L.toarray(), R.toarray(), atol=1e-9)
    np.testing.assert_allclose(lap.area.sum(), sphere.area, rtol=1e-9)


def test_matches_libigl_on_a_real_model(models_dir):
    """libigl's cotmatrix is −L; its Voronoi mass matrix is Meyer et al.'s mixed area."""
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    w = m.welded()
    V, F = np.asarray(w.vertices), np.asarray(w.faces)
    lap = cotangent_laplacian(V, F, mollify=0.0)
    C = igl.cotmatrix(V, F)
    np.testing.assert_allclose(lap.L.toarray(), -C.toarray(), atol=1e-9 * abs(C).max())
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
    np.testing.assert_allclose(lap.area, M.diagonal(), rtol=1e-9, atol=1e-12 * M.diagonal().max())


def test_degenerate_and_non_manifold_faces_stay_finite_and_psd():
    # Non-manifold fins, a duplicated face, a zero-area face and one repeating a vertex.
    V = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [-1, 0, 0.5], [0, 1, 0.5], [0.5, 0, 0.25]], float)
    F = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4], [0, 1, 4], [0, 5, 2], [0, 0, 3]])
    lap = cotangent_laplacian(V, F)
    D = lap.L.toarray()
    assert np.isfinite(D).all() and (lap.area > 0).all()
    np.testing.assert_allclose(D, D.T)
    np.testing.assert_allclose(D.sum(axis=1), 0.0, atol=1e-9)
    assert np.linalg.eigvalsh(D).min() > -1e-9 * np.abs(D).max()
    assert (lap.L.diagonal() > 0).all()


def test_bad_input():
    with pytest.raises(ValueError, match="vertices: expected shape"):
        cotangent_laplacian(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="faces: expected indices"):
        cotangent_laplacian(np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(ValueError, match="mollify"):
        cotangent_laplacian(np.eye(3), [[0, 1, 2]], mollify=-1.0)
