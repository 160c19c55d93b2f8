"""Skeleton: validation, forward kinematics and the reference dog."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig import SEMANTIC_JOINTS, Skeleton, reference_skeleton

IDENTITY = [0.0, 0.0, 0.0, 1.0]


def chain(n=3):
    return Skeleton(tuple(f"j{i}" for i in range(n)), tuple(range(-1, n - 1)), np.tile([1.0, 0, 0], (n, 1)),
                    np.tile(IDENTITY, (n, 1)))


def test_fk_exact_two_bone_chain():
    q = np.tile(IDENTITY, (3, 1))
    q[1] = Rotation.from_euler("y", 90, degrees=True).as_quat()  # j1 turns its child by +90° about y
    sk = Skeleton(("a", "b", "c"), (-1, 0, 1), [[0, 1, 0], [0, 0, 2], [0, 0, 3]], q)
    P = sk.world_positions()
    np.testing.assert_allclose(P, [[0, 1, 0], [0, 1, 2], [3, 1, 2]], atol=1e-12)
    T = sk.world_matrices()
    assert T.shape == (3, 4, 4)
    np.testing.assert_allclose(T[2, :3, 3], P[2])
    np.testing.assert_allclose(sk.world_rotation_matrices()[2], Rotation.from_quat(q[1]).as_matrix(), atol=1e-12)


def test_from_world_positions_keeps_positions_and_lengths():
    P = np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [1, 0, 0]], dtype=float)
    sk = Skeleton.from_world_positions(["r", "a", "b", "c"], [-1, 0, 1, 0], P)
    np.testing.assert_array_equal(sk.world_positions(), P)
    np.testing.assert_allclose(Skeleton(sk.names, sk.parents, sk.translations, sk.rotations).world_positions(), P)
    np.testing.assert_allclose(sk.bone_lengths(), [0, 1, 1, 1])
    assert sk.chain("r", "b") == [0, 1, 2]
    assert list(sk.descendants(1)) == [1, 2]
    bones = sk.bone_segments()
    assert list(bones.joint_index) == [0, 1]  # r → mean(a, c); a → b
    np.testing.assert_array_equal(bones.heads, P[[0, 1]])
    np.testing.assert_allclose(bones.tails, [[0.5, 0.5, 0.0], [0, 1, 1]])


@pytest.mark.parametrize(
    "names, parents, match",
    [
        (("a", "a"), (-1, 0), "duplicate joint name 'a'"),
        (("a", "b"), (-1, 1), "own parent"),
        (("a", "b"), (-1, 5), "parent index 5"),
        (("a", "b", "c"), (-1, 2, 1), "parents must come before children"),
        (("a", "b"), (-1,), "expected 2 entries"),
    ],
)
def test_validation_topology(names, parents, match):
    n = len(names)
    with pytest.raises(ValueError, match=match):
        Skeleton(names, parents, np.zeros((n, 3)), np.tile(IDENTITY, (n, 1)))


def test_validation_values():
    with pytest.raises(ValueError, match="non-finite value at joint 'j1'"):
        Skeleton(("j0", "j1"), (-1, 0), [[0, 0, 0], [np.nan, 0, 0]], np.tile(IDENTITY, (2, 1)))
    with pytest.raises(ValueError, match="non-finite value at joint 'j0'"):
        Skeleton(("j0",), (-1,), [[0, 0, 0]], [[0, 0, 0, np.inf]])
    with pytest.raises(ValueError, match="norm"):
        Skeleton(("j0",), (-1,), [[0, 0, 0]], [[0, 0, 0, 2.0]])
    with pytest.raises(ValueError, match=r"translations: expected shape \(2, 3\)"):
        Skeleton(("j0", "j1"), (-1, 0), np.zeros((3, 3)), np.tile(IDENTITY, (2, 1)))
    with pytest.raises(ValueError, match="at least one joint"):
        Skeleton((), (), np.zeros((0, 3)), np.zeros((0, 4)))
    with pytest.raises(KeyError, match="no joint named 'tail'"):
        chain().index("tail")


def test_skeleton_is_frozen():
    sk = chain()
    with pytest.raises(Exception):
        sk.names = ("x",)
    with pytest.raises(ValueError):
        sk.translations[0, 0] = 5.0


def test_reference_skeleton_contract():
    sk = reference_skeleton()
    for n in SEMANTIC_JOINTS:
        assert sk.has(n), n
    assert all(p < i for i, p in enumerate(sk.parents))
    P = sk.world_positions()
    assert P.shape == (sk.num_joints, 3)
    names = set(sk.names)
    assert len([n for n in names if n.startswith("spine_")]) >= 3
    assert {"neck_base", "neck_upper"} <= names
    assert len(sk.chain("tail_base", "tail_tip")) >= 5  # at least 4 tail joints before the tip
    for side in "lr":
        for toe, paw in ((f"front_toe_{side}", f"front_paw_{side}"), (f"hind_toe_{side}", f"hind_paw_{side}")):
            assert sk.parents[sk.index(toe)] == sk.index(paw)
            assert sk.position(paw)[1] == 0.0 and sk.position(toe)[1] == 0.0
    # Faces +Z, +X is the left, standing in metres like a medium dog.
    assert sk.position("nose")[2] > sk.position("pelvis")[2] > sk.position("tail_tip")[2]
    assert sk.position("hip_l")[0] > 0 > sk.position("hip_r")[0]
    assert 0.45 < sk.position("withers")[1] < 0.7
    # Symmetric left/right.
    for n in sk.names:
        if n.endswith("_l"):
            a, b = sk.position(n), sk.position(n[:-2] + "_r")
            np.testing.assert_array_equal(a * [-1, 1, 1], b)


def test_reference_is_cached_and_immutable():
    assert reference_skeleton() is reference_skeleton()
    assert not reference_skeleton().world_positions().flags.writeable


def test_mirror_name_swaps_sides_and_keeps_midline_names():
    from quadrig.skeleton import SEMANTIC_JOINTS, mirror_name

    assert mirror_name("elbow_l") == "elbow_r" and mirror_name("hind_paw_r") == "hind_paw_l"
    assert mirror_name("pelvis") == "pelvis" and mirror_name("tail_tip") == "tail_tip"
    sided = [n for n in SEMANTIC_JOINTS if n.endswith(("_l", "_r"))]
    assert {mirror_name(n) for n in sided} == set(sided)
    assert all(mirror_name(mirror_name(n)) == n for n in SEMANTIC_JOINTS)
