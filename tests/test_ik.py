"""IK: analytic two-bone, the three-segment leg that keeps φ, FABRIK with limits, look-at."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig import apply_params, reference_skeleton, rest_params
from quadrig.ik import IKResult, fabrik, leg_chain, leg_chains, look_at, solve_leg, solve_two_bone, two_bone_batch

RNG = np.random.default_rng(5)


def test_two_bone_exact_on_reachable_targets():
    l1, l2 = 0.3, 0.25
    for _ in range(200):
        root = RNG.normal(size=3)
        d = RNG.uniform(abs(l1 - l2) + 1e-3, l1 + l2 - 1e-3)
        u = RNG.normal(size=3)
        target = root + d * u / np.linalg.norm(u)
        pole = root + RNG.normal(size=3)
        r = solve_two_bone(root, target, l1, l2, pole)
        assert r.reached and r.residual == 0.0
        np.testing.assert_allclose(r.end, target, atol=1e-12)
        assert abs(np.linalg.norm(r.mid - root) - l1) < 1e-12
        assert abs(np.linalg.norm(r.end - r.mid) - l2) < 1e-12
        # The middle joint bends towards the pole's side of the root → target line.
        axis = (target - root) / d
        side = lambda p: (p - root) - ((p - root) @ axis) * axis  # noqa: E731
        assert side(r.mid) @ side(pole) > 0


def test_two_bone_unreachable_is_flagged_not_raised():
    far = solve_two_bone([0, 0, 0], [0, 0, 2.0], 0.5, 0.5, [0, 1, 0])
    assert not far.reached
    assert far.residual == pytest.approx(1.0)
    np.testing.assert_allclose(far.end, [0, 0, 1.0], atol=1e-12)
    near = solve_two_bone([0, 0, 0], [0, 0, 0.05], 0.5, 0.3, [0, 1, 0])
    assert not near.reached and near.residual == pytest.approx(0.15)


def test_one_chain_is_a_batch_of_one():
    n = 64
    root, target, pole = RNG.normal(size=(n, 3)), RNG.normal(size=(n, 3)), RNG.normal(size=(n, 3))
    target[:3] = root[:3]  # target at the root
    pole[3] = root[3]  # pole at the root
    b = two_bone_batch(root, target, 0.8, 0.7, pole)
    assert b.mid.shape == b.end.shape == (n, 3) and b.reached.shape == b.residual.shape == (n,)
    for k in range(n):
        r = solve_two_bone(root[k], target[k], 0.8, 0.7, pole[k])
        assert np.array_equal(b.mid[k], r.mid) and np.array_equal(b.end[k], r.end)
        assert b.reached[k] == r.reached and b.residual[k] == r.residual
        assert isinstance(r.reached, bool) and isinstance(r.residual, float)


@pytest.mark.parametrize("l1, l2", [(1.0, 1.0), (1.0, 0.5), (2.0, 1.0), (0.5, 1.0)])
def test_target_at_the_root_folds_along_the_pole(l1, l2):
    # The batched solver once ignored the pole here and folded along +Z.
    r = solve_two_bone([0, 0, 0], [0, 0, 0], l1, l2, [1, 0, 0])
    np.testing.assert_allclose(r.mid, [l1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r.end, [l1 - l2, 0, 0], atol=1e-12)
    assert r.reached == (l1 == l2)
    assert r.residual == pytest.approx(abs(l1 - l2))
    b = two_bone_batch(np.zeros((2, 3)), np.zeros((2, 3)), l1, l2, [[1, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(b.mid, [[l1, 0, 0], [0, 0, l1]], atol=1e-12)  # pole at the root too: +Z


def test_two_bone_rejects_bad_input():
    with pytest.raises(ValueError, match="len_upper"):
        solve_two_bone([0, 0, 0], [0, 0, 1], -1.0, 0.5, [0, 1, 0])
    with pytest.raises(ValueError, match="target"):
        solve_two_bone([0, 0, 0], [0, 1], 1.0, 0.5, [0, 1, 0])


def _ankle_angle(ankle, paw):
    v = ankle - paw
    return np.arctan2(v[..., 1], np.hypot(v[..., 0], v[..., 2]))


@pytest.mark.parametrize("key", ["LH", "LF", "RH", "RF"])
def test_leg_reproduces_rest_pose(key):
    sk = reference_skeleton()
    ch = leg_chain(sk, key)
    P = sk.world_positions()[list(ch.joints)]
    r = solve_leg(ch, P[0], P[3])
    assert isinstance(r, IKResult) and r.reached and r.residual < 1e-12
    np.testing.assert_allclose(r.positions, P, atol=1e-12)


@pytest.mark.parametrize("key", ["LH", "LF"])
def test_leg_keeps_phi_on_reachable_targets(key):
    sk = reference_skeleton()
    ch = leg_chain(sk, key)
    P = sk.world_positions()[list(ch.joints)]
    n = 300
    targets = P[3] + np.column_stack([RNG.uniform(-0.02, 0.02, n), RNG.uniform(0, 0.08, n), RNG.uniform(-0.12, 0.12, n)])
    r = solve_leg(ch, np.broadcast_to(P[0], (n, 3)), targets)
    assert r.reached.all()
    np.testing.assert_allclose(r.positions[:, 3], targets, atol=1e-12)
    # φ is kept exactly wherever the ankle at φ is within the two-bone reach ...
    l1, l2, l3 = ch.lengths
    ankle = targets + l3 * (math.cos(ch.phi_rest) * ch.back + math.sin(ch.phi_rest) * np.array([0.0, 1.0, 0.0]))
    d = np.linalg.norm(ankle - P[0], axis=1)
    keep = (d < (l1 + l2) * (1 - 1e-6)) & (d > abs(l1 - l2))
    assert keep.mean() > 0.5
    phi = _ankle_angle(r.positions[:, 2], r.positions[:, 3])
    np.testing.assert_allclose(phi[keep], ch.phi_rest, atol=1e-10)
    # ... and elsewhere moves to a reachable angle inside the leg's range.
    assert (np.abs(phi[~keep] - ch.phi_rest) > 1e-9).all()
    assert ((phi >= ch.phi_range[0] - 1e-12) & (phi <= ch.phi_range[1] + 1e-12)).all()
    lengths = np.linalg.norm(np.diff(r.positions, axis=1), axis=2)
    np.testing.assert_allclose(lengths, np.broadcast_to(ch.lengths, (n, 3)), atol=1e-12)


def test_leg_keeps_a_fitted_phi():
    rest = reference_skeleton()
    sk = apply_params(rest, rest_params(rest).replace(ankle_angle=0.9))
    ch = leg_chain(sk, "LH")
    assert ch.phi_rest == pytest.approx(0.9, abs=1e-9)
    P = sk.world_positions()[list(ch.joints)]
    r = solve_leg(ch, P[0], P[3] + [0.0, 0.03, 0.06])
    assert r.reached
    assert _ankle_angle(r.positions[2], r.positions[3]) == pytest.approx(0.9, abs=1e-10)


def test_leg_moves_phi_only_when_it_must_and_flags_the_unreachable():
    sk = reference_skeleton()
    ch = leg_chain(sk, "LH")
    P = sk.world_positions()[list(ch.joints)]
    # A long step back: reachable only with a different ankle angle.
    r = solve_leg(ch, P[0], P[3] + [0.0, 0.0, -0.25])
    assert r.reached and r.residual < 1e-12
    assert r.ankle_angle != pytest.approx(ch.phi_rest)
    lo, hi = ch.phi_range
    assert lo <= r.ankle_angle <= hi
    # Out of reach of the whole leg: reaches as far as it can, flags it, keeps lengths.
    far = P[3] + [0.0, 0.0, 2.0]
    r = solve_leg(ch, P[0], far)
    assert not r.reached and r.residual > 1.0
    np.testing.assert_allclose(np.linalg.norm(np.diff(r.positions, axis=0), axis=1), ch.lengths, atol=1e-12)


def test_leg_rejects_bad_input():
    sk = reference_skeleton()
    with pytest.raises(ValueError, match="leg: expected one of"):
        leg_chain(sk, "XX")
    with pytest.raises(ValueError, match="phi_range"):
        leg_chain(sk, "LH", phi_range=(1.0, 0.5))
    ch = leg_chains(sk)[0]
    with pytest.raises(ValueError, match="target"):
        solve_leg(ch, [0, 0.5, 0], [[0, 0, 0, 0]])
    with pytest.raises(ValueError, match="heading"):
        solve_leg(ch, [0, 0.5, 0], [0, 0, 0], heading=np.eye(2))
    with pytest.raises(ValueError, match="phi"):
        solve_leg(ch, [0, 0.5, 0], [0, 0, 0], phi=float("nan"))


def _chain(n=5, length=0.1):
    return np.column_stack([np.zeros(n + 1), np.zeros(n + 1), -length * np.arange(n + 1)])


def test_fabrik_reaches_reachable_targets_and_keeps_lengths():
    P = _chain()
    r = fabrik(P, [0.2, 0.15, -0.25])
    assert r.reached and r.residual <= 1e-6 and r.iterations >= 1
    np.testing.assert_allclose(np.linalg.norm(np.diff(r.positions, axis=0), axis=1), 0.1, atol=1e-9)
    np.testing.assert_allclose(r.positions[0], P[0])


def test_fabrik_respects_bend_limits():
    P = _chain()
    limit = 0.3
    r = fabrik(P, [0.0, 0.3, 0.1], max_bend=limit, base_direction=[0, 0, -1])
    d = np.diff(r.positions, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    prev = np.vstack([[0, 0, -1], d[:-1]])
    angles = np.arccos(np.clip(np.einsum("ij,ij->i", d, prev), -1, 1))
    assert angles.max() <= limit + 1e-9
    assert not r.reached  # a target behind the chain is out of the limits' reach: flagged


def test_fabrik_unreachable_points_straight_at_target():
    r = fabrik(_chain(), [0.0, 0.0, -5.0])
    assert not r.reached and r.residual == pytest.approx(4.5)
    np.testing.assert_allclose(r.positions[-1], [0, 0, -0.5], atol=1e-9)


def test_fabrik_rejects_bad_input():
    with pytest.raises(ValueError, match="points"):
        fabrik(np.zeros((1, 3)), [0, 0, 1])
    with pytest.raises(ValueError, match="target"):
        fabrik(_chain(), [0, 1])
    with pytest.raises(ValueError, match="max_bend"):
        fabrik(_chain(), [0, 0, -0.3], max_bend=-1.0)


def _neck():
    sk = reference_skeleton()
    idx = [sk.index(n) for n in ("neck_base", "neck_upper", "head")]
    P, R = sk.world_positions(), sk.world_rotation_matrices()
    aim = R[idx[-1]].T @ (P[sk.index("nose")] - P[idx[-1]])
    return P[idx], R[idx], aim


def test_look_at_aims_the_head():
    P, R, aim = _neck()
    target = np.array([0.6, 0.4, 1.5])
    r = look_at(P, R, aim, target)
    assert r.reached and r.residual < 1e-4
    Rw = Rotation.from_quat(r.rotations).as_matrix()
    d = Rw[-1] @ aim
    want = target - r.positions[-1]
    assert np.degrees(np.arccos(d @ want / np.linalg.norm(d) / np.linalg.norm(want))) < 0.01
    # Offsets along the chain keep their lengths.
    np.testing.assert_allclose(np.linalg.norm(np.diff(r.positions, axis=0), axis=1),
                               np.linalg.norm(np.diff(P, axis=0), axis=1), atol=1e-12)


def test_look_at_limits_and_flags_a_target_behind():
    P, R, aim = _neck()
    r = look_at(P, R, aim, [0.0, 0.6, -3.0], max_angle=0.4)
    assert not r.reached and r.residual > 0.5
    Rw = Rotation.from_quat(r.rotations).as_matrix()
    L0 = [R[0]] + [R[k - 1].T @ R[k] for k in range(1, 3)]
    L = [Rw[0]] + [Rw[k - 1].T @ Rw[k] for k in range(1, 3)]
    for a, b in zip(L0, L):
        assert np.linalg.norm(Rotation.from_matrix(a.T @ b).as_rotvec()) <= 0.4 + 1e-9


def test_look_at_rejects_bad_input():
    P, R, aim = _neck()
    with pytest.raises(ValueError, match="aim"):
        look_at(P, R, [0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="rotations"):
        look_at(P, R[:2], aim, [0, 0, 1])
    with pytest.raises(ValueError, match="max_angle"):
        look_at(P, R, aim, [0, 0, 1], max_angle=-0.1)


def test_leg_bend_side_is_kept_over_a_full_swing():
    sk = reference_skeleton()
    for key, forward in (("LH", True), ("LF", False)):
        ch = leg_chain(sk, key)
        P = sk.world_positions()[list(ch.joints)]
        n = 200
        # The paw swings from far behind to far in front, lifted on the way.
        u = np.linspace(0, 1, n)
        targets = P[3] + np.column_stack([np.zeros(n), 0.15 * np.sin(np.pi * u), np.linspace(-0.25, 0.3, n)])
        r = solve_leg(ch, np.broadcast_to(P[0], (n, 3)), targets)
        root, mid, ankle = r.positions[:, 0], r.positions[:, 1], r.positions[:, 2]
        line = (ankle - root) / np.linalg.norm(ankle - root, axis=1, keepdims=True)
        off = (mid - root) - np.einsum("ij,ij->i", mid - root, line)[:, None] * line
        # The upper joint stays on its side of the root → ankle line all the way (no
        # flip): the knee in front of it for a hind leg, the elbow behind for a front leg.
        sign = 1.0 if forward else -1.0
        assert (sign * off[:, 2] >= -1e-9).all()  # (0 where the leg is straight)
        assert (sign * off[:, 2] > 1e-3).mean() > 0.8


def test_straight_rest_leg_is_an_error():
    sk = reference_skeleton()
    P = sk.world_positions().copy()
    hip, hock = sk.index("hip_l"), sk.index("hock_l")
    P[sk.index("knee_l")] = 0.5 * (P[hip] + P[hock])
    from quadrig.skeleton import Skeleton

    straight = Skeleton.from_world_positions(sk.names, sk.parents, P)
    with pytest.raises(ValueError, match="straight at rest"):
        leg_chain(straight, "LH")
