"""The pose stage (`quadrig.fit.pose`): exact small cases, a synthetic posed chain
recovered, and the automatic fit on posed variants of the shared rigs.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos);
see each folder's SOURCE.txt.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.auto import fit_auto
from quadrig.fit.orient import axis_name
from quadrig.fit.bones import LEG_CHAINS, turn_subtree
from quadrig.fit.pose import IN_LIMB, _in_limb, _pose_chain, _reaches, pose_to_mesh, sphere_exit
from quadrig.geometry import mesh_from_arrays
from quadrig.skeleton import SEMANTIC_JOINTS, Skeleton, reference_skeleton

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)


def _chain(points) -> Skeleton:
    return Skeleton.from_world_positions([f"j{k}" for k in range(len(points))], [-1] + list(range(len(points) - 1)),
                                         points)


def _box(lo, hi):
    """A closed axis-aligned box mesh (12 triangles, outward normals)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return mesh_from_arrays(V, F)


def test_turn_subtree_turns_only_below_the_joint():
    sk = _chain([[0, 0, 0], [0, 1, 0], [0, 2, 0], [0, 3, 0]])
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    out = turn_subtree(sk, 1, R)
    P = out.world_positions()
    np.testing.assert_allclose(P, [[0, 0, 0], [0, 1, 0], [-1, 1, 0], [-2, 1, 0]], atol=1e-12)
    np.testing.assert_array_equal(out.translations, sk.translations)
    np.testing.assert_allclose(out.bone_lengths(), sk.bone_lengths(), atol=1e-12)


def test_turn_subtree_under_a_turned_parent():
    # The parent already turned: the world rotation still acts in the world frame.
    sk = turn_subtree(_chain([[0, 0, 0], [0, 1, 0], [0, 2, 0]]), 0, Rotation.from_euler("x", 90, degrees=True).as_matrix())
    np.testing.assert_allclose(sk.world_positions()[2], [0, 0, 2], atol=1e-12)
    out = turn_subtree(sk, 1, Rotation.from_euler("y", 90, degrees=True).as_matrix())
    np.testing.assert_allclose(out.world_positions()[2], [1, 0, 1], atol=1e-12)


def test_sphere_exit_on_a_polyline():
    curve = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    p, s = sphere_exit(curve, 0.0, np.zeros(3), 1.25)
    np.testing.assert_allclose(p, [1, 0.75, 0], atol=1e-12)
    assert s == pytest.approx(1.75)
    # A curve that starts outside leaves the sphere where it comes out again.
    p, s = sphere_exit(curve, 0.0, np.array([0.5, 0.0, 0.0]), 0.25)
    np.testing.assert_allclose(p, [0.75, 0, 0], atol=1e-12)
    # Only beyond the start; None when the curve ends inside the sphere or is past it.
    p, s = sphere_exit(curve, 1.0, np.array([1.0, 0.5, 0.0]), 0.25)
    np.testing.assert_allclose(p, [1, 0.75, 0], atol=1e-12)
    assert sphere_exit(curve, 1.0, np.array([0.5, 0.0, 0.0]), 0.25) is None
    assert sphere_exit(curve, 0.0, np.zeros(3), 3.0) is None


def test_a_posed_chain_is_recovered():
    # A standing leg (root, knee, hock, paw) and the same bones posed: the curve is the
    # posed chain itself, its end the posed paw; the stage must find the posed joints.
    stand = _chain([[0, 3, 0], [0, 2, 0.3], [0, 1, -0.2], [0, 0, 0]])
    posed = turn_subtree(stand, 0, Rotation.from_euler("x", -70, degrees=True).as_matrix())
    posed = turn_subtree(posed, 1, Rotation.from_euler("x", 60, degrees=True).as_matrix())
    posed = turn_subtree(posed, 2, Rotation.from_euler("x", -30, degrees=True).as_matrix())
    Q = posed.world_positions()
    curve = Q[::-1].copy()  # tip first
    radius = np.full(len(curve), 1e-3)
    box = _box([-9, -9, -9], [9, 9, 9])
    assert not _in_limb(stand, [0, 1, 2, 3], curve[::-1], radius[::-1], box)
    out = _pose_chain(stand, ("j0", "j1", "j2", "j3"), curve, Q[-1])
    np.testing.assert_allclose(out.world_positions(), Q, atol=1e-6)
    np.testing.assert_allclose(out.bone_lengths(), stand.bone_lengths(), atol=1e-12)


def test_in_limb():
    stand = _chain([[0, 3, 0], [0, 2, 0.3], [0, 1, -0.2], [0, 0, 0]])
    curve = np.array([[0, 3, 0], [0, 2, 0], [0, 1, 0], [0, 0, 0]], dtype=float)  # root end first
    box = _box([-9, -9, -9], [9, 9, 9])
    assert _in_limb(stand, [0, 1, 2, 3], curve, np.full(4, 0.3 / IN_LIMB), box)
    assert not _in_limb(stand, [0, 1, 2, 3], curve, np.full(4, 0.29 / IN_LIMB), box)
    # Inside its limb but outside the mesh is not in the limb.
    assert not _in_limb(stand, [0, 1, 2, 3], curve, np.full(4, 1.0), _box([-1, 0.5, -1], [1, 4, 1]))


def test_a_chain_reaches_only_what_its_length_allows():
    stand = _chain([[0, 3, 0], [0, 2, 0], [0, 1, 0], [0, 0, 0]])  # 3 units long
    curve = np.array([[0, 0, 0], [0, 3, 0]], dtype=float)
    assert _reaches(stand, [0, 1, 2, 3], curve, np.array([0.0, 0.0, 0.0]))
    assert _reaches(stand, [0, 1, 2, 3], curve, np.array([0.0, 3.0, 3.0]))
    assert not _reaches(stand, [0, 1, 2, 3], curve, np.array([0.0, 3.0, 3.01]))


def test_pose_to_mesh_checks_its_arguments():
    with pytest.raises(TypeError, match="mesh"):
        pose_to_mesh("mesh.obj", None, None, None)
    with pytest.raises(TypeError, match="fit"):
        pose_to_mesh(_box([0, 0, 0], [1, 1, 1]), "fit", None, None)


# -- real models ------------------------------------------------------------------------
POSES = ("standing", "mid_stride", "leg_raised")
RIGS = ("fox", "quaternius-husky", "quaternius-farm-horse")


@pytest.fixture(scope="module")
def posed_fits(models_dir):
    out = {}
    for path in variants.rigged_models(models_dir):
        if path.parent.name not in RIGS:
            continue
        for v in variants.posed(variants.load_rig(path), POSES):
            mesh = mesh_from_arrays(v.vertices, v.faces)
            fit = fit_auto(mesh, reference_skeleton(), up=axis_name(v.up), forward=axis_name(v.forward))
            out[v.name] = (v, mesh, fit)
    assert len(out) == len(RIGS) * len(POSES)
    return out


def _mean_error(v, skeleton):
    body = float(np.ptp(v.vertices @ v.forward))
    names = [n for n in v.truth if skeleton.has(n)]
    return float(np.mean([np.linalg.norm(skeleton.position(n) - v.truth[n]) for n in names])) / body


def test_posing_keeps_the_bones(posed_fits):
    for v, mesh, fit in posed_fits.values():
        assert fit.standing is not None
        np.testing.assert_array_equal(fit.skeleton.translations[1:], fit.standing.translations[1:])
        np.testing.assert_allclose(fit.skeleton.bone_lengths(), fit.standing.bone_lengths(), rtol=1e-9, atol=1e-12)


def test_posing_follows_the_posed_legs(posed_fits):
    gains = []
    for name, (v, mesh, fit) in posed_fits.items():
        before, after = _mean_error(v, fit.standing), _mean_error(v, fit.skeleton)
        if name.endswith(".standing"):
            assert after <= before + 1e-3, name  # a standing mesh keeps its fit
        else:
            assert after < before + 5e-3, (name, before, after)  # never much worse
            assert after < 0.09, (name, after)
            gains.append(before - after)
    assert np.mean(gains) > 5e-3, gains  # and better on the whole by half a percent of the body


def test_posed_legs_end_inside(posed_fits):
    for name, (v, mesh, fit) in posed_fits.items():
        legs = [n for n in SEMANTIC_JOINTS if n.endswith(("_l", "_r"))]
        P = np.array([fit.skeleton.position(n) for n in legs])
        P0 = np.array([fit.standing.position(n) for n in legs])
        assert (~mesh.contains(P)).sum() <= (~mesh.contains(P0)).sum(), name


# -- the pose carried into the rig ------------------------------------------------------
def test_a_posed_rig_binds_posed_and_walks_standing(posed_fits, tmp_path, gltf_validator):
    """The rig of a posed mesh binds in the mesh's pose (inverse bind matrices of the posed
    skeleton), keeps the standing skeleton in its nodes' extras, and its gaits are made for
    the standing one: the animated leg that the mesh raises walks on the floor."""
    from quadrig.io.gltf import write_rigged_glb
    from quadrig.io.gltf_anim import read_glb_skeleton
    from quadrig.pipeline import animate_glb, rig_mesh

    v, mesh, _ = posed_fits["fox.leg_raised"]
    rig = rig_mesh(mesh, "auto", up=axis_name(v.up), forward=axis_name(v.forward))
    assert rig.standing is not None and rig.standing == rig.fit.standing
    out = tmp_path / "fox-leg-raised.glb"
    write_rigged_glb(out, mesh, rig.skeleton, rig.weights, standing=rig.standing)
    issues = gltf_validator(out)["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    glb = read_glb_skeleton(out)
    np.testing.assert_allclose(glb.skeleton.world_positions(), rig.skeleton.world_positions(), atol=1e-5)
    np.testing.assert_allclose(glb.standing.world_positions(), rig.standing.world_positions(), atol=1e-5)
    assert glb.animation_rest is glb.standing
    animated = tmp_path / "fox-walk.glb"
    clips = animate_glb(out, animated, ("walk",), duration=1.0, fps=15.0)
    assert clips[0].foot_skating_per_hip_height < 0.05
    assert gltf_validator(animated)["issues"]["numErrors"] == 0
    # A rig written without a standing skeleton has none.
    plain = tmp_path / "plain.glb"
    write_rigged_glb(plain, mesh, rig.skeleton, rig.weights)
    assert read_glb_skeleton(plain).standing is None


def test_standing_must_have_the_same_bones(posed_fits, tmp_path):
    from quadrig.io.gltf import GlbBuilder

    _, _, fit = posed_fits["fox.leg_raised"]
    other = reference_skeleton()
    with pytest.raises(ValueError, match="standing"):
        GlbBuilder().add_skeleton(fit.skeleton, other)
    moved = fit.standing.with_locals(translations=fit.standing.translations * 1.1)
    with pytest.raises(ValueError, match="bone offsets"):
        GlbBuilder().add_skeleton(fit.skeleton, moved)


def test_find_limbs_traces_what_it_is_asked(models_dir):
    import quadrig.fit.limbs as limbs_mod
    from quadrig.fit.limbs import find_limbs
    from quadrig.fit.orient import detect_orientation
    from quadrig.io.mesh import load_mesh

    m = load_mesh(models_dir / "fox" / "Fox.glb")
    w = m.welded()
    V = detect_orientation(m).to_canonical(w.vertices)
    plain = find_limbs(V, w.faces, trace=False)
    assert all(lb.axis is None for lb in plain.legs.values())
    some = find_limbs(V, w.faces, trace=("front_l", "hind_r"))
    assert some.legs["front_l"].axis is not None and some.legs["hind_r"].axis is not None
    assert some.legs["front_r"].axis is None and some.head.axis is None
    limbs_mod._ANALYSES.clear()  # a fresh analysis gives the same axes
    again = find_limbs(V, w.faces, trace=("front_l",))
    np.testing.assert_array_equal(again.legs["front_l"].axis, some.legs["front_l"].axis)
    with pytest.raises(ValueError, match="trace"):
        find_limbs(V, w.faces, trace=("front_l", "ear"))
    with pytest.raises(ValueError, match="trace"):
        find_limbs(V, w.faces, trace="head")


def test_a_head_turned_aside_hides_no_leg(models_dir):
    # The turned head widens the bounding box on one side: the legs of the other side are
    # still found (off the surface's midline, not the box's), each at its own paw.
    from quadrig.fit.limbs import find_limbs
    from quadrig.fit.orient import detect_orientation

    done = 0
    for path in variants.rigged_models(models_dir):
        if path.parent.name not in ("fox", "quaternius-horse"):
            continue
        (v,) = variants.posed(variants.load_rig(path), ("head_turned",))
        mesh = mesh_from_arrays(v.vertices, v.faces)
        kw = dict(up=axis_name(v.up), forward=axis_name(v.forward))
        orient = detect_orientation(mesh, **kw)
        w = mesh.welded()
        limbs = find_limbs(orient.to_canonical(w.vertices), w.faces)
        paws = {k: orient.to_canonical(v.truth[c[-1]][None])[0] for k, c in LEG_CHAINS.items() if c[-1] in v.truth}
        assert len(paws) >= 2 and sorted(limbs.legs) == sorted(LEG_CHAINS), v.name
        for k, lb in limbs.legs.items():
            assert lb.pieces is not None, (v.name, k)  # found, not mirrored from its pair
            if k in paws:
                assert min(paws, key=lambda o: np.linalg.norm(paws[o] - lb.tip)) == k, (v.name, k)
        done += 1
    assert done == 2



def test_a_head_turned_aside_is_followed(models_dir):
    # The shape fit holds the turned head straightened into the midline plane (not
    # collapsed onto the withers), and the pose stage turns it back into the mesh's head;
    # a standing head is not straightened at all.
    from quadrig.fit.estimate import estimate_targets
    from quadrig.fit.orient import detect_orientation

    done = 0
    for path in variants.rigged_models(models_dir):
        if path.parent.name not in ("quaternius-horse", "quaternius-farm-zebra"):
            continue
        for v in variants.posed(variants.load_rig(path), ("standing", "head_turned")):
            mesh = mesh_from_arrays(v.vertices, v.faces)
            kw = dict(up=axis_name(v.up), forward=axis_name(v.forward))
            est = estimate_targets(mesh, detect_orientation(mesh, **kw))
            if v.name.endswith(".standing"):
                assert est.head_yaw == 0.0, v.name
                continue
            fit = fit_auto(mesh, reference_skeleton(), **kw)
            body = float(np.ptp(v.vertices @ v.forward))
            err = {n: np.linalg.norm(fit.skeleton.position(n) - v.truth[n]) / body for n in ("head", "nose") if n in v.truth}
            assert err and max(err.values()) < 0.1, (v.name, err)
            assert abs(est.head_yaw) > 0.3, (v.name, est.head_yaw)
            done += 1
    assert done == 2
