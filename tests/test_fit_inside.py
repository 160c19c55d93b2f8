"""The inside stage (fit/inside.py) and the solver switch its refits use.

Models: Quaternius (CC0).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.auto import estimate_targets, fit_auto
from quadrig.fit.inside import _centred_inside, _in_plane, _place_chain, _refolds, _swings, _turns
from quadrig.fit.landmarks import fit_landmarks
from quadrig.fit.orient import axis_name
from quadrig.fit.bones import LEG_CHAINS
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import SEMANTIC_JOINTS, reference_skeleton
from test_fit_landmarks import placed_targets, random_params

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)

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


def test_a_swing_moves_one_joint_and_keeps_the_bones():
    """The elbow swings a quarter turn about the shoulder–wrist line: it lands where the
    rotation puts it, and every other joint (the paw and toes below included) stays."""
    chain = LEG_CHAINS["front_l"]
    idx = [SK.index(n) for n in chain]
    P0 = SK.world_positions()
    axis = P0[idx[2]] - P0[idx[0]]
    R = Rotation.from_rotvec(0.5 * np.pi * axis / np.linalg.norm(axis)).as_matrix()
    q = P0[idx[0]] + R @ (P0[idx[1]] - P0[idx[0]])
    swung = _place_chain(SK, idx[:3], np.array([P0[idx[0]], q, P0[idx[2]]]))
    P = swung.world_positions()
    np.testing.assert_allclose(P[idx[1]], P0[idx[0]] + R @ (P0[idx[1]] - P0[idx[0]]), atol=1e-12)
    others = np.ones(len(P0), dtype=bool)
    others[idx[1]] = False
    np.testing.assert_allclose(P[others], P0[others], atol=1e-12)
    np.testing.assert_allclose(swung.bone_lengths(), SK.bone_lengths(), rtol=1e-12)


def test_swings_and_turns_start_nearest():
    P = SK.world_positions()[[SK.index(n) for n in LEG_CHAINS["hind_r"]]]
    for R in (_swings(P, 1), _turns(P, 3)):
        angles = np.linalg.norm(R.as_rotvec(), axis=1)
        assert angles[0] > 0 and np.all(np.diff(angles) >= -1e-12)
    # A swing keeps the distance to both neighbours; a turn the distance to the ankle.
    R = _swings(P, 2)
    Q = P[1] + R.apply(P[2] - P[1])
    np.testing.assert_allclose(np.linalg.norm(Q - P[1], axis=1), np.linalg.norm(P[2] - P[1]), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(Q - P[3], axis=1), np.linalg.norm(P[2] - P[3]), rtol=1e-12)


def test_a_refold_keeps_the_root_the_paw_and_the_bones():
    chain = LEG_CHAINS["hind_l"]
    idx = [SK.index(n) for n in chain]
    P = SK.world_positions()[idx]
    E, A = _refolds(P)
    assert len(E) > 100
    lengths = np.linalg.norm(np.diff(P, axis=0), axis=1)
    for got, want in ((np.linalg.norm(E - P[0], axis=1), lengths[0]), (np.linalg.norm(A - E, axis=1), lengths[1]),
                      (np.linalg.norm(P[3] - A, axis=1), lengths[2])):
        np.testing.assert_allclose(got, want, rtol=1e-9)
    folded = _place_chain(SK, idx, np.array([P[0], E[50], A[50], P[3]]))
    Q = folded.world_positions()
    np.testing.assert_allclose(Q[idx], [P[0], E[50], A[50], P[3]], atol=1e-12)
    below = [j for j in range(SK.num_joints) if j not in idx[1:3]]
    np.testing.assert_allclose(Q[below], SK.world_positions()[below], atol=1e-12)  # the toes stay too


def test_a_refold_tries_the_ankle_round_its_circle():
    """Where the ankle's own side of the root–paw line is outside, a refold finds ankles on
    the other side, every place it returns is inside and keeps the bones, and the
    nearest comes first."""
    chain = LEG_CHAINS["hind_l"]
    P = SK.world_positions()[[SK.index(n) for n in chain]]
    axis = (P[3] - P[0]) / np.linalg.norm(P[3] - P[0])
    side = P[2] - P[0] - ((P[2] - P[0]) @ axis) * axis  # from the root–paw line towards the ankle
    side /= np.linalg.norm(side)

    def contains(X):  # only the half-space away from the ankle's own side is inside
        return (X - P[0]) @ side < -1e-3 * float(np.linalg.norm(P[3] - P[0]))

    assert not contains(P[2:3]).any()  # the ankle's own place is outside
    E, A = _refolds(P)
    same = np.all(E == E[0], axis=1)  # the ankles tried with the nearest upper place
    assert same.sum() > 2 and contains(A[same]).any() and not contains(A[same]).all()
    E, A = _refolds(P, contains)
    assert len(A) > 0 and contains(A).all() and contains(E).all()
    moved = np.linalg.norm(E - P[1], axis=1) + np.linalg.norm(A - P[2], axis=1)
    assert np.all(np.diff(moved) >= 0)
    lengths = np.linalg.norm(np.diff(P, axis=0), axis=1)
    np.testing.assert_allclose(np.linalg.norm(A - E, axis=1), lengths[1], rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(P[3] - A, axis=1), lengths[2], rtol=1e-9)


def test_leg_joints_the_pose_leaves_outside_come_inside(models_dir, monkeypatch):
    """Posed variants whose pose stage leaves leg joints outside the mesh: the final
    inside check brings some in and none out, by rotations only, and leaves every leg
    joint that was inside where it was (but the other middle joint of a refold)."""
    import quadrig.fit.auto as auto
    from quadrig.fit.inside import inside_posed
    from quadrig.fit.orient import detect_orientation

    monkeypatch.setattr(auto, "inside_posed", lambda mesh, fit, *a, **k: fit)
    legs = [n for c in LEG_CHAINS.values() for n in c[1:]]
    before_all = after_all = 0
    for model, pose in (("quaternius-cow", "mid_stride"), ("quaternius-husky", "mid_stride"),
                        ("quaternius-horse", "lying"), ("quaternius-deer", "leg_raised")):
        rig = variants.load_rig(next(p for p in variants.rigged_models(models_dir) if p.parent.name == model))
        v = next(x for x in variants.posed(rig) if x.name.endswith("." + pose))
        mesh = mesh_from_arrays(v.vertices, v.faces)
        up, forward = axis_name(v.up), axis_name(v.forward)
        fit = fit_auto(mesh, SK, up=up, forward=forward)
        orient = detect_orientation(mesh, up, forward)
        checked = inside_posed(mesh, fit, estimate_targets(mesh, orient), orient)
        P0 = np.array([fit.skeleton.position(n) for n in legs])
        P1 = np.array([checked.skeleton.position(n) for n in legs])
        in0, in1 = mesh.contains(P0), mesh.contains(P1)
        assert (in1 | ~in0).all(), v.name  # none goes out
        # A joint inside stays, unless it is a middle joint refolded with the other one.
        mid = np.array([k % 3 < 2 for k in range(len(legs))])
        other_out = np.array([~in0[k + 1 if k % 3 == 0 else k - 1] if k % 3 < 2 else False for k in range(len(legs))])
        stay = in0 & ~(mid & other_out)
        np.testing.assert_allclose(P1[stay], P0[stay], rtol=0, atol=1e-12 * float(np.ptp(v.vertices)))
        np.testing.assert_allclose(checked.skeleton.bone_lengths(), fit.skeleton.bone_lengths(), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(checked.skeleton.translations[1:], fit.skeleton.translations[1:])
        before_all += int((~in0).sum())
        after_all += int((~in1).sum())
    assert before_all > 0 and after_all < before_all, (before_all, after_all)


def test_the_cat_ends_inside_under_last_bit_changes(models_dir):
    """The stretching cat: its withers and elbows start outside, and last-bit changes to
    its vertices send the inside rounds down different paths. With the fallback rules
    leaving the legs to the pose stage, at most one of 20 paths leaves a joint outside
    (4 of these 20 did when every rule moved the legs)."""
    from quadrig.fit import limbs

    w = load_mesh(models_dir / "cat-billyd-thingiverse" / "cat-low-resolution.obj").welded()
    rng = np.random.default_rng(0)
    left = []
    for k in range(20):
        V = w.vertices * (1.0 + (rng.uniform(-1, 1, w.vertices.shape) * 4e-16 if k else 0.0))
        mesh = mesh_from_arrays(V, w.faces)
        limbs._ANALYSES.clear()
        fit = fit_auto(mesh, SK)
        P = np.array([fit.skeleton.position(n) for n in SEMANTIC_JOINTS])
        left += [(k, n) for n, ok in zip(SEMANTIC_JOINTS, mesh.contains(P)) if not ok]
    assert len({k for k, _ in left}) <= 1, left
