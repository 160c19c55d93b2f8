"""The inside stage (fit/inside.py) and the solver switch its refits use.

Models: Quaternius (CC0).
"""

from __future__ import annotations

import numpy as np
import pytest

from quadrig.fit.auto import estimate_targets, fit_auto
from quadrig.fit.inside import _centred_inside, _in_plane
from quadrig.fit.landmarks import fit_landmarks
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import SEMANTIC_JOINTS, reference_skeleton
from test_fit_landmarks import placed_targets, random_params

SK = reference_skeleton()


def test_a_midline_joint_is_targeted_in_the_midline_plane():
    p = np.array([0.3, 1.0, -2.0])
    np.testing.assert_array_equal(_in_plane("tail_tip", p), [0.0, 1.0, -2.0])
    np.testing.assert_array_equal(_in_plane("nose", p), [0.0, 1.0, -2.0])
    np.testing.assert_array_equal(_in_plane("hock_l", p), p)


def test_without_restarts_the_lm_keeps_its_basin():
    """Seed 62 curls the tail the wrong way from the rest start: the restarts find the
    right basin, and ``restarts=False`` (the inside refits) stays in the first one."""
    rng = np.random.default_rng(62)
    truth = random_params(rng)
    targets = placed_targets(truth, SK.names, rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5, 3))
    kept = fit_landmarks(SK, targets, restarts=False)
    found = fit_landmarks(SK, targets)
    assert abs(found.params.tail_curl - truth.tail_curl) < 1e-6
    assert abs(kept.params.tail_curl - truth.tail_curl) > 1.0
    # From the right basin, a refit without restarts ends where it started.
    again = fit_landmarks(SK, targets, init=found.params, restarts=False)
    assert abs(again.params.tail_curl - truth.tail_curl) < 1e-6


def test_restarts_must_be_a_bool():
    with pytest.raises(TypeError, match="restarts: expected a bool, got int"):
        fit_landmarks(SK, {"head": [0.0, 1.0, 0.0]}, restarts=1)


def test_chord_targets_of_midline_joints_are_inside_and_on_the_midline(models_dir):
    """The pug's tail curls off the midline: a chord through its off-midline centreline
    put the tail tip's target beside the midline, and once projected onto it (where a
    midline joint must stay) outside the mesh, so no heavier weight could bring it in."""
    mesh = load_mesh(models_dir / "quaternius-farm-pug" / "Pug.glb")
    fit = fit_auto(mesh, SK)
    orient = fit.orientation
    est = estimate_targets(mesh, orient)
    P = orient.to_canonical(np.array([fit.skeleton.position(n) for n in SEMANTIC_JOINTS]))
    # Every joint moved a little off its place, so that many need a target.
    joints = {n: p + np.array([0.0, 0.02, 0.0]) * est.body_length for n, p in zip(SEMANTIC_JOINTS, P)}
    proposed = _centred_inside(mesh, orient, est, joints)
    assert proposed
    for n, q in proposed.items():
        assert mesh.contains(orient.to_file(q[None]))[0], n
        if not n.endswith(("_l", "_r")):
            assert q[0] == 0.0, n
    # The tail tip as the shape fit leaves it, a hair off the midline above its curled tail.
    tip = {"tail_tip": np.array([-3e-4, 0.4911, -0.5751])}
    for n, q in _centred_inside(mesh, orient, est, tip).items():
        assert q[0] == 0.0 and mesh.contains(orient.to_file(q[None]))[0]
