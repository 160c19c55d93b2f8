"""The trunk's pose (`quadrig.fit.trunk`): exact small cases for the pitch reading, the
levelled frame and the hung legs; the automatic fit on sitting and lying variants of the
shared rigs, and the standing rigs left alone.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos);
see each folder's SOURCE.txt.
"""

from __future__ import annotations

import sys
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.auto import fit_auto
from quadrig.fit.limbs import Limb, Limbs, find_limbs, forget_limbs, match_limbs_as
from quadrig.fit.orient import Orientation, axis_name, detect_orientation
from quadrig.fit.bones import LEG_CHAINS
import quadrig.fit.pose as pose_stage
import quadrig.fit.trunk as trunk_stage
from quadrig.fit.trunk import (GATE, NOISE, ROOT_RADII, folded, folded_legs, folded_pairs, hangs, leg_root, leg_roots,
                               levelled,
                               trunk_pitch, unposed_legs)
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import reference_skeleton

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)


def _line(a, b, k=6):
    return np.linspace(a, b, k)


def _leg(line, free):
    line = np.asarray(line, float)
    return Limb(line, np.full(len(line), 0.05), free, line[0])


#: Four legs that hang: straight up from the floor to the trunk.
HANGING = {f"{e}_{s}": _leg(_line([0.3 if s == "l" else -0.3, 0, z], [0.3 if s == "l" else -0.3, 1.0, z], 6), 6)
           for e, z in (("front", 0.8), ("hind", -0.8)) for s in "lr"}


def _limbs(head_line, head_free, tail_line, tail_free, legs=None, band=0.1) -> Limbs:
    def limb(line, free):
        return Limb(np.asarray(line, float), np.full(len(line), 0.1), free, np.asarray(line[0], float))

    S = np.zeros((4, 3))
    return Limbs(HANGING if legs is None else legs, limb(head_line, head_free), limb(tail_line, tail_free), (),
                 np.zeros(3), S, np.zeros(4), np.zeros(4, dtype=int), band)


def _pitched(deg, legs=None):
    """Head and tail branches of a trunk rising ``deg`` degrees from the rump to the chest."""
    u = np.array([0.0, np.sin(np.radians(deg)), np.cos(np.radians(deg))])
    centre = np.array([0.0, 1.0, 0.0])
    head = np.vstack([centre + 2.0 * u + [0, 0.8, 0.3], _line(centre + u, centre, 5)])  # nose, then junction → centre
    tail = np.vstack([centre - 2.0 * u - [0, 0.3, 0.5], _line(centre - u, centre, 5)])
    return _limbs(head, 2, tail, 2, legs)


def test_the_trunks_pitch_is_read_from_its_end_branches():
    for deg in (40.0, -25.0):
        tp = trunk_pitch(_pitched(deg))
        np.testing.assert_allclose(np.degrees([tp.chord, tp.axis, tp.pitch]), [deg, deg, deg], atol=1e-9)
        assert not tp.level and tp.noise == NOISE


def test_a_pitch_within_the_noise_or_readings_that_disagree_read_level():
    assert trunk_pitch(_pitched(0.9 * np.degrees(GATE * NOISE))).level
    assert not trunk_pitch(_pitched(1.1 * np.degrees(GATE * NOISE))).level
    # The chord rises 34°, the trunk's centre line lies nearly flat: their disagreement is the noise.
    head = np.vstack([[0, 3, 3], [0, 1.0 + np.sin(np.radians(40)), 1.0], _line([0, 1, 0.9], [0, 1, 0], 30)])
    tail = np.vstack([[0, 0.5, -3], [0, 1.0 - np.sin(np.radians(40)), -1.0], _line([0, 1, -0.9], [0, 1, 0], 30)])
    tp = trunk_pitch(_limbs(head, 2, tail, 2))
    assert tp.level and tp.noise > np.radians(10)
    # No tail branch: nothing to read the trunk between.
    assert trunk_pitch(Limbs({}, _pitched(30).head, None, (), np.zeros(3), np.zeros((1, 3)), np.zeros(1),
                             np.zeros(1, dtype=int), 0.1)).level


def test_trunk_pitch_refuses_what_is_not_limbs():
    with pytest.raises(TypeError, match="limbs"):
        trunk_pitch({"head": None})


def test_a_pitch_needs_the_legs_at_its_high_end_to_hang():
    # Rising 40° to the chest: the forelegs hold the high end up; folded, nothing does.
    front_folded = {**HANGING, "front_l": _leg([[0.3, 0.5, 0.8], [0.3, 0.1, 0.6], [0.3, 0.1, 0.2]], 3)}
    assert trunk_pitch(_pitched(40.0, front_folded)).level
    assert not trunk_pitch(_pitched(-40.0, front_folded)).level  # (a bow is held by the hind legs)
    hind_folded = {**HANGING, "hind_r": _leg([[-0.3, 0.5, -0.8], [-0.3, 0.1, -0.6], [-0.3, 0.1, -0.2]], 3)}
    assert not trunk_pitch(_pitched(40.0, hind_folded)).level
    assert trunk_pitch(_pitched(-40.0, hind_folded)).level
    assert trunk_pitch(_pitched(40.0, {k: v for k, v in HANGING.items() if k != "front_r"})).level


def test_a_folded_leg_is_told_from_a_hanging_one_and_from_a_stub():
    band = 0.1
    hanging = HANGING["front_l"]
    # Folded under the body: the paw raised forward of where the leg lies.
    tucked = _leg([[0.3, 0.5, 0.9], [0.3, 0.3, 0.7], [0.3, 0.1, 0.5], [0.3, 0.1, 0.2], [0.3, 0.2, 0.0]], 5)
    # A short, thick leg whose free part is its sole: it runs along the floor but ends at the paw.
    stub = _leg([[0.3, 0.02, 0.9], [0.3, 0.05, 0.7], [0.3, 0.08, 0.5], [0.3, 0.15, 0.45]], 4)
    assert hangs(hanging) and not folded(hanging, band)
    assert not hangs(tucked) and folded(tucked, band)
    assert not hangs(stub) and not folded(stub, band)
    assert folded_legs(_limbs(*_ends(), legs={**HANGING, "front_l": tucked, "hind_r": tucked})) == 2
    # Two folded legs of different pairs leave the trunk standing on the others; a whole pair does not.
    assert folded_pairs(_limbs(*_ends(), legs={**HANGING, "front_l": tucked, "hind_r": tucked})) == ()
    assert folded_pairs(_limbs(*_ends(), legs={**HANGING, "front_l": tucked, "front_r": tucked})) == ("front",)
    assert folded_pairs(_limbs(*_ends(), legs={**HANGING, "front_l": stub, "front_r": stub})) == ()
    assert folded_pairs(_limbs(*_ends(), legs={"front_l": tucked})) == ()


def _ends():
    p = _pitched(0.0)
    return p.head.line, p.head.free, p.tail.line, p.tail.free


def test_the_levelled_frame_lays_a_pitched_trunk_flat_on_its_floor():
    # A box trunk rising 35° (file frame = canonical), its lowest corner the floor.
    R = Rotation.from_euler("x", -35, degrees=True).as_matrix()  # - about +X raises +Z
    V = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (0.0, 0.5) for z in (-1.0, 1.0)]) @ R.T + [0.2, 2.0, 0.5]
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    mesh = mesh_from_arrays(V, F)
    o = Orientation(np.array([0.0, 1, 0]), np.array([0.0, 0, 1]), np.eye(3), np.array([-0.2, 0.0, 0.0]), 0.0)
    lev = levelled(o, np.radians(35.0), mesh)
    C = lev.to_canonical(V)
    assert C[:, 1].min() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(np.sort(np.unique(np.round(C[:, 1], 9))), [0.0, 0.5], atol=1e-9)  # level
    np.testing.assert_allclose(C[:, 0], V[:, 0] - 0.2, atol=1e-12)  # the midline kept
    assert C[:, 2].min() == pytest.approx(-C[:, 2].max())
    np.testing.assert_allclose(lev.to_file(C), V, atol=1e-12)
    np.testing.assert_allclose(lev.up, R[:, 1], atol=1e-12)


def test_a_legs_root_is_where_its_axis_widens_into_the_trunk():
    # A leg 0.05 thick for six rings, then the trunk: the first ring past ROOT_RADII leg radii.
    axis = _line([0.3, 0.0, 0.5], [0.3, 1.0, 0.5], 11)
    radius = np.array([0.05] * 6 + [0.1, 0.05 * ROOT_RADII + 0.01, 0.3, 0.4, 0.5])
    leg = Limb(axis, np.full(11, 0.05), 6, axis[0], axis=axis, axis_radius=radius)
    np.testing.assert_allclose(leg_root(leg), axis[7])
    thin = Limb(axis, np.full(11, 0.05), 6, axis[0], axis=axis, axis_radius=np.full(11, 0.05))
    assert leg_root(thin) is None
    assert leg_root(_leg(axis, 6)) is None  # no traced axis


def _widening(x, z):
    """A leg at (x, z) whose axis (paw up) is 0.05 thick for six rings, then widens at ring 7."""
    axis = _line([x, 0.0, z], [x, 1.0, z], 11)
    radius = np.array([0.05] * 6 + [0.1, 0.05 * ROOT_RADII + 0.01, 0.3, 0.4, 0.5])
    return Limb(axis, np.full(11, 0.05), 6, axis[0], axis=axis, axis_radius=radius)


def test_leg_roots_need_the_forelegs_ahead_of_the_hind_legs():
    legs = {f"{e}_{s}": _widening(0.3 if s == "l" else -0.3, z) for e, z in (("front", 0.8), ("hind", -0.8))
            for s in "lr"}
    got = leg_roots(_pitched(0, legs))
    assert set(got) == set(legs)
    np.testing.assert_allclose(got["front_l"], legs["front_l"].axis[7])
    moved = leg_roots(_pitched(0, legs), lambda p: p + [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved["hind_r"], legs["hind_r"].axis[7] + [0, 0, 1])
    # The pairs swapped, or within a leg radius of each other (a leg found twice): none.
    swapped = {k: _widening(lb.axis[0, 0], -lb.axis[0, 2]) for k, lb in legs.items()}
    assert leg_roots(_pitched(0, swapped)) == {}
    close = {k: _widening(lb.axis[0, 0], 0.01 * np.sign(lb.axis[0, 2])) for k, lb in legs.items()}
    assert leg_roots(_pitched(0, close)) == {}
    assert leg_roots(_pitched(0, {k: v for k, v in legs.items() if k.startswith("front")})) == {}


def test_unposed_legs_hang_the_rest_leg_at_the_measured_length():
    sk = reference_skeleton()
    root = np.array([0.1, 2.0, -0.5])
    out = unposed_legs(sk, {"hind_l": root}, {"hind_l": 3.0})
    names = ["hip_l", "knee_l", "hock_l", "hind_paw_l"]
    assert set(out) == set(names)
    np.testing.assert_allclose(out["hip_l"], root)
    P = sk.world_positions()
    toe = P[sk.index("hind_toe_l")] - P[sk.index("hind_paw_l")]
    chain = np.vstack([out[n] for n in names])
    rest = np.vstack([P[sk.index(n)] for n in names])
    k = 3.0 / (np.linalg.norm(np.diff(rest, axis=0), axis=1).sum() + np.linalg.norm(toe))
    np.testing.assert_allclose(chain - root, k * (rest - rest[0]), atol=1e-12)


def _rig(model):
    return variants.load_rig(next(p for p in variants.rigged_models() if p.parent.name == model))


def _mean_error(fit, v) -> float:
    names = [n for n in v.truth if fit.skeleton.has(n)]
    body = float(np.ptp(v.vertices @ v.forward))
    return float(np.mean([np.linalg.norm(fit.skeleton.position(n) - v.truth[n]) for n in names])) / body


@pytest.mark.parametrize("model, bound", [("fox", 0.12), ("quaternius-farm-cow", 0.07)])
def test_a_sitting_animal_is_fitted_with_its_trunk(model, bound):
    # Standing-frame measures put the sitting fox's hind paws on its tail (25.6 %) and the
    # farm cow's head in its chest (9.2 %).
    v = variants.posed(_rig(model), ["sitting"])[0]
    mesh = mesh_from_arrays(v.vertices, v.faces)
    fit = fit_auto(mesh, up=axis_name(v.up), forward=axis_name(v.forward))
    assert _mean_error(fit, v) < bound
    # The standing skeleton shares every bone with the posed one and stands on the floor.
    st, sk = fit.standing, fit.skeleton
    np.testing.assert_allclose(st.translations, sk.translations, atol=1e-9 * np.abs(sk.translations).max())
    np.testing.assert_allclose(st.bone_lengths(), sk.bone_lengths(), rtol=1e-9)
    o = fit.orientation
    paws = o.to_canonical(np.array([st.position(n) for n in ("front_paw_l", "front_paw_r", "hind_paw_l",
                                                             "hind_paw_r")]))
    height = float(np.ptp(o.to_canonical(mesh.vertices)[:, 1]))
    assert np.abs(paws[:, 1]).max() < 0.1 * height


def test_standing_rigs_keep_a_level_trunk_at_any_scale():
    for path in variants.rigged_models():
        st = variants.posed(variants.load_rig(path), ["standing"])[0]
        for v in (st, variants.rescaled(st, 0.01)):
            mesh = mesh_from_arrays(v.vertices, v.faces)
            o = detect_orientation(mesh, axis_name(v.up), axis_name(v.forward))
            w = mesh.welded()
            limbs = find_limbs(o.to_canonical(w.vertices), w.faces, trace=tuple(LEG_CHAINS))
            assert trunk_pitch(limbs).level, v.name
            assert not folded_pairs(limbs), v.name


def test_limbs_matched_in_one_frame_are_seen_in_another():
    rig = _rig("quaternius-husky")
    v = variants.posed(rig, ["sitting"])[0]
    mesh = mesh_from_arrays(v.vertices, v.faces)
    o = detect_orientation(mesh, axis_name(v.up), axis_name(v.forward))
    w = mesh.welded()
    V = o.to_canonical(w.vertices)
    R = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    t = np.array([0.0, 0.2, -0.1])
    V2 = V @ R.T + t
    here = find_limbs(V, w.faces, trace=("hind_l",))
    match_limbs_as(V2, w.faces, V, R, t)
    there = find_limbs(V2, w.faces, trace=("hind_l",))
    assert set(there.legs) == set(here.legs)
    for k in here.legs:
        np.testing.assert_allclose(there.legs[k].tip, R @ here.legs[k].tip + t, atol=1e-9)
    np.testing.assert_allclose(there.legs["hind_l"].axis, here.legs["hind_l"].axis @ R.T + t, atol=1e-9)
    np.testing.assert_allclose(there.head.line, here.head.line @ R.T + t, atol=1e-9)
    # Forgotten, the turned mesh is analysed on its own again (its own belt and matching).
    forget_limbs(V2, w.faces)
    own = find_limbs(V2, w.faces, trace=False)
    assert not np.allclose(own.samples, there.samples)


def test_no_standing_shared_file_is_fitted_again_levelled(models_dir):
    # Every file in ../shared/models stands (the short-legged shiba and Spot, the crouched
    # koala, the stretching cat): its legs hang or end at their paws and its trunk is level,
    # so no levelled shape fit is made, whichever orientation hypotheses the fit weighs; nor
    # a standing one again with the roots of a pair of legs that do not hang.
    files = sorted(p for ext in ("glb", "gltf", "obj") for p in models_dir.glob(f"*/*.{ext}"))
    assert len(files) == 17
    for path in files:
        with mock.patch.object(trunk_stage, "levelled", wraps=trunk_stage.levelled) as spy, \
                mock.patch.object(pose_stage, "fit_landmarks", wraps=pose_stage.fit_landmarks) as again:
            fit_auto(load_mesh(path))
        assert spy.call_count == 0, path.name
        assert again.call_count == 0, path.name
