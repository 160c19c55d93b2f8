"""LBS and dual-quaternion skinning: identities, exact small cases, input checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.skin import deform_dqs, deform_lbs, skinning_matrices


def _T(rotvec=(0, 0, 0), t=(0, 0, 0)) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    M[:3, 3] = t
    return M


def _random_setup(seed=0, V=50, J=5):
    rng = np.random.default_rng(seed)
    verts = rng.normal(size=(V, 3))
    W = rng.random((V, J))
    W /= W.sum(axis=1, keepdims=True)
    bind = np.stack([_T(rng.normal(size=3), rng.normal(size=3)) for _ in range(J)])
    return verts, W, bind


@pytest.mark.parametrize("deform", [deform_lbs, deform_dqs])
def test_bind_pose_returns_rest_vertices(deform):
    verts, W, bind = _random_setup()
    out = deform(verts, W, bind, np.linalg.inv(bind))
    np.testing.assert_allclose(out, verts, atol=1e-12)
    # Identity joints with identity inverse binds too.
    eye = np.broadcast_to(np.eye(4), bind.shape)
    np.testing.assert_allclose(deform(verts, W, eye, eye), verts, atol=1e-12)


@pytest.mark.parametrize("deform", [deform_lbs, deform_dqs])
def test_single_joint_is_rigid(deform):
    verts, _, _ = _random_setup(J=1)
    W = np.ones((len(verts), 1))
    M = _T((0.3, -1.2, 0.5), (1.0, 2.0, -3.0))
    out = deform(verts, W, M[None], np.eye(4)[None])
    np.testing.assert_allclose(out, verts @ M[:3, :3].T + M[:3, 3], atol=1e-12)


@pytest.mark.parametrize("deform", [deform_lbs, deform_dqs])
def test_same_transform_on_every_joint_is_rigid(deform):
    verts, W, bind = _random_setup(seed=1)
    M = _T((1.0, 0.2, -0.4), (0.5, 0.0, 2.0))
    T = M @ bind  # every skinning matrix equals M
    out = deform(verts, W, T, np.linalg.inv(bind))
    np.testing.assert_allclose(out, verts @ M[:3, :3].T + M[:3, 3], atol=1e-10)


def test_lbs_half_translation():
    verts = np.array([[1.0, 2.0, 3.0]])
    T = np.stack([np.eye(4), _T(t=(2.0, 0.0, 0.0))])
    out = deform_lbs(verts, [[0.5, 0.5]], T, np.broadcast_to(np.eye(4), (2, 4, 4)))
    np.testing.assert_allclose(out, [[2.0, 2.0, 3.0]])


def test_dqs_blends_rotation_without_collapse():
    # Two joints at the origin; one turned 180° about x. LBS collapses a point on the
    # y axis to the origin (candy wrapper); DQS turns it by 90° and keeps its length.
    v = np.array([[0.0, 1.0, 0.0]])
    T = np.stack([np.eye(4), _T(rotvec=(np.pi * 0.999, 0, 0))])
    IB = np.broadcast_to(np.eye(4), (2, 4, 4))
    lbs = deform_lbs(v, [[0.5, 0.5]], T, IB)
    dqs = deform_dqs(v, [[0.5, 0.5]], T, IB)
    assert np.linalg.norm(lbs) < 0.01
    np.testing.assert_allclose(np.linalg.norm(dqs), 1.0, atol=1e-12)
    expected = Rotation.from_rotvec([np.pi * 0.999 / 2, 0, 0]).apply(v)
    np.testing.assert_allclose(dqs, expected, atol=1e-12)


def test_dqs_antipodal_quaternions_blend_the_short_way():
    # A rotation of 350° about z is -10°: blending 0° and -10° gives -5°, whichever
    # sign scipy picks for the quaternion.
    v = np.array([[1.0, 0.0, 0.0]])
    T = np.stack([np.eye(4), _T(rotvec=(0, 0, np.deg2rad(350)))])
    IB = np.broadcast_to(np.eye(4), (2, 4, 4))
    out = deform_dqs(v, [[0.6, 0.4]], T, IB)
    ang = np.rad2deg(np.arctan2(out[0, 1], out[0, 0]))
    assert -10 < ang < 0


def test_dqs_translation_blend():
    v = np.array([[0.0, 0.0, 0.0]])
    T = np.stack([np.eye(4), _T(t=(0.0, 4.0, 0.0))])
    IB = np.broadcast_to(np.eye(4), (2, 4, 4))
    np.testing.assert_allclose(deform_dqs(v, [[0.75, 0.25]], T, IB), [[0.0, 1.0, 0.0]], atol=1e-12)


def test_skinning_matrices():
    _, _, bind = _random_setup()
    np.testing.assert_allclose(skinning_matrices(bind, np.linalg.inv(bind)), np.broadcast_to(np.eye(4), bind.shape),
                               atol=1e-12)


@pytest.mark.parametrize("deform", [deform_lbs, deform_dqs])
def test_input_errors(deform):
    verts, W, bind = _random_setup(J=3)
    IB = np.linalg.inv(bind)
    with pytest.raises(ValueError, match="vertices: expected shape"):
        deform(verts[:, :2], W, bind, IB)
    with pytest.raises(ValueError, match="T_world_joint: expected shape"):
        deform(verts, W, bind[:, :3], IB)
    with pytest.raises(ValueError, match="inverse_bind: expected shape"):
        deform(verts, W, bind, IB[:2])
    with pytest.raises(ValueError, match="weights: expected shape"):
        deform(verts, W[:, :2], bind, IB)

    class FakeSkinWeights:
        def dense(self):
            return W

    with pytest.raises(TypeError, match="weights: expected a dense"):
        deform(verts, FakeSkinWeights(), bind, IB)
