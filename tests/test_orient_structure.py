"""The structure orientation is decided from: the mirror plane, the side view's midline body
and limbs, the limbs' head vote; on exact small shapes and on the posed shared rigs.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0); see each folder's SOURCE.txt.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from quadrig.fit import orient as O
from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.fit.orient_confirm import WARN_BELOW, _head_by_limbs, limb_head_votes
from quadrig.geometry import mesh_from_arrays

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)


def _toy(head_up: float = 0.6, tail_r: float = 0.05):
    """A box trunk on four legs facing +Z, a thick neck rising to a head at +Z, a thin tail at −Z."""
    parts = [trimesh.creation.box((0.8, 0.7, 2.0)).apply_translation([0, 1.35, 0])]
    for x in (-0.28, 0.28):
        for z in (-0.8, 0.8):
            parts.append(trimesh.creation.cylinder(0.11, 1.05, sections=16).apply_transform(
                trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])).apply_translation([x, 0.525, z]))
    neck = trimesh.creation.cylinder(0.25, 0.9, sections=16)
    neck.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [1, 0, 0]))
    parts.append(neck.apply_translation([0, 1.5 + 0.3 * head_up, 1.2]))
    parts.append(trimesh.creation.icosphere(2, radius=0.3).apply_translation([0, 1.6 + head_up, 1.6]))
    tail = trimesh.creation.cylinder(tail_r, 0.9, sections=12).apply_transform(
        trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    parts.append(tail.apply_translation([0, 1.55, -1.4]))
    s = trimesh.util.concatenate(parts)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces)


def test_mirror_finds_the_plane_of_a_mirrored_point_set():
    rng = np.random.default_rng(3)
    half = rng.random((600, 3)) * [1.0, 2.0, 3.0] + [0.2, 0.0, 0.0]
    P = np.concatenate([half, half * [-1, 1, 1] + [1.4, 0, 0]])  # mirrored about x = 0.7
    rng.shuffle(P)
    scores, planes = O._mirror(P)
    assert planes[0] == pytest.approx(0.7, abs=1e-9)
    assert scores[0] == pytest.approx(0.0, abs=1e-12)
    assert scores[0] < 0.1 * min(scores[1], scores[2])


def test_grid_turns_with_the_points():
    """A mirrored or swapped point set falls into the mirrored or swapped cells."""
    Q = np.random.default_rng(1).random((500, 2)) * [3.0, 1.0]
    ij, shape, centres = O._grid(Q, 0.1)
    ij2, shape2, _ = O._grid(Q * [-1, 1], 0.1)
    np.testing.assert_array_equal(shape, shape2)
    np.testing.assert_array_equal(ij2[:, 0], shape[0] - 1 - ij[:, 0])
    ij3, shape3, _ = O._grid(Q[:, ::-1], 0.1)
    np.testing.assert_array_equal(ij3, ij[:, ::-1])
    assert np.all(np.abs(centres[0][ij[:, 0]] - Q[:, 0]) <= 0.05 + 1e-12)


def test_side_view_separates_midline_body_from_limbs():
    V, F = _toy()
    m = mesh_from_arrays(V, F)
    P = O.surface_samples(m.welded().vertices, m.welded().faces, 6000)
    sag = O.sagittal(m, P, 0, 0.0)
    assert sag.axes == (1, 2)
    _, _, (gy, gz) = O._grid(P[:, [1, 2]], float(np.ptp(P[:, [1, 2]], axis=0).max()) / O._GRID)

    def cell(y, z):
        return int(np.argmin(np.abs(gy - y))), int(np.argmin(np.abs(gz - z)))

    assert sag.axial[cell(1.35, 0.0)]  # the trunk's middle
    assert sag.axial[cell(1.55, -1.4)]  # the tail, on the mid-plane
    assert sag.limb[cell(0.5, 0.8)] and sag.limb[cell(0.5, -0.8)]  # the legs, off it
    scores = {(d, s): O.up_score(P, sag, d, s) for d in (0, 1) for s in (1.0, -1.0)}
    assert max(scores, key=scores.get) == (0, 1.0)  # +y: standing on its legs


@pytest.mark.parametrize("k", range(24))
def test_toy_quadruped_in_every_axis_turn(k):
    V, F = _toy()
    R = variants.ROTATIONS_24[k]
    o = detect_orientation(mesh_from_arrays(V @ R.T + [1.0, -4.0, 2.0], F))
    assert (axis_name(o.up), axis_name(o.forward)) == (axis_name(R @ [0, 1, 0]), axis_name(R @ [0, 0, 1]))
    assert o.confidence > WARN_BELOW


def test_limb_head_vote_is_thick_neck_against_thin_tail():
    """Head carried level with the back (the height vote has little to go on): the limbs'
    vote still says the head is at +Z, and against it when the frame is reversed."""
    V, F = _toy(head_up=0.0, tail_r=0.04)
    m = mesh_from_arrays(V, F)
    ahead = limb_head_votes(m, detect_orientation(m, "+y", "+z"))[0]
    behind = limb_head_votes(m, detect_orientation(m, "+y", "-z"))[0]
    assert ahead > 0.3 and behind < -0.3


def _legs(legs: dict, band: float = 0.05):
    """A `Limbs` stand-in for `_feet_vote`: name → (samples (n, 3), free line (K, 3) from the tip)."""
    from types import SimpleNamespace

    from quadrig.fit.limbs import Limb

    S = np.concatenate([P for P, _ in legs.values()] + [[[0.0, 1.0, 0.0]]])
    node = np.concatenate([np.full(len(P), i) for i, (P, _) in enumerate(legs.values())] + [[-1]])
    out = {k: Limb(np.asarray(line, dtype=float), np.ones(len(line)), len(line), np.asarray(line[0], dtype=float),
                   np.full(len(line), i)) for i, (k, (_, line)) in enumerate(legs.items())}
    return SimpleNamespace(samples=S, node=node, band=band, legs=out)


def _standing_leg(z: float, toe: float):
    """A column at ``z`` from the floor to y = 1 whose sole reaches ``toe`` ahead of it (behind if negative)."""
    col = np.column_stack([np.zeros(200), np.linspace(0.06, 1.0, 200), np.full(200, z)])
    sole = np.column_stack([np.zeros(40), np.full(40, 0.01), z + np.linspace(-0.05, 0.05 + 2 * toe, 40)])
    return np.concatenate([col, sole]), [[0, 0.0, z + toe], [0, 0.5, z], [0, 1.0, z]]


def test_feet_vote_is_the_way_the_toes_point():
    """Soles that reach forward of their legs vote for the head at +Z, soles behind them
    against it, soles under their columns next to nothing."""
    from quadrig.fit.orient_confirm import _feet_vote

    ahead = _legs({"front_l": _standing_leg(0.5, 0.05), "hind_l": _standing_leg(-0.5, 0.05)})
    behind = _legs({"front_l": _standing_leg(0.5, -0.05), "hind_l": _standing_leg(-0.5, -0.05)})
    under = _legs({"front_l": _standing_leg(0.5, 0.0), "hind_l": _standing_leg(-0.5, 0.0)})
    assert _feet_vote(ahead) > 0.5 and _feet_vote(behind) < -0.5 and abs(_feet_vote(under)) < 0.1


def test_feet_vote_ignores_folded_and_raised_legs():
    """A leg that lies along the floor (its free part runs more than it rises) or whose foot
    is off the floor does not vote, wherever its foot points; a standing leg does."""
    from quadrig.fit.orient_confirm import _feet_vote

    stand = _standing_leg(0.5, 0.05)
    fold = (np.column_stack([np.zeros(200), np.linspace(0.0, 0.3, 200), np.linspace(0.0, -1.0, 200)]),
            [[0, 0.0, 0.0], [0, 0.15, -0.5], [0, 0.3, -1.0]])
    P, line = _standing_leg(-0.5, -0.05)
    raised = (P + [0, 0.3, 0], [[a, b + 0.3, c] for a, b, c in line])
    assert _feet_vote(_legs({"front_l": fold})) == 0.0
    assert _feet_vote(_legs({"front_l": stand, "hind_l": fold})) == _feet_vote(_legs({"front_l": stand})) > 0.5
    assert _feet_vote(_legs({"front_l": stand, "hind_l": raised})) == _feet_vote(_legs({"front_l": stand}))


def test_reversed_head_is_turned_back_by_the_limbs():
    """A detection given the head at the wrong end with a weak vote is turned round by the
    limbs, and its frame is the one a fit with those axes given would use."""
    import dataclasses

    V, F = _toy(head_up=0.0, tail_r=0.04)
    m = mesh_from_arrays(V, F)
    wrong = dataclasses.replace(detect_orientation(m, "+y", "-z"), detected=("up", "forward"), head_vote=0.05,
                                up_margin=0.9)
    o = _head_by_limbs(m, wrong)
    assert axis_name(o.forward) == "+z" and o.hypotheses[0] == ("+y", "+z")
    np.testing.assert_array_equal(o.R_canon_file, detect_orientation(m, "+y", "+z").R_canon_file)
    assert 0.0 < o.head_vote <= 1.0 and o.confidence == pytest.approx(min(0.9, o.head_vote) * o.quadruped_confidence)


@pytest.fixture(scope="module")
def posed_variants(models_dir):
    return variants.all_variants(models_dir)


#: Variants wrong and not warned before any confirm by fits since they rest on their own
#: support (`variants.rest_rotation`): a sitting llama tipped back onto its rump reads as
#: standing on its back (up −z, 0.28), a lying pig tipped nose down heads the wrong end
#: (0.35). Open; the set may only shrink.
_PLANTED_OPEN = {"quaternius-farm-llama.sitting", "quaternius-farm-pig.lying"}


def test_every_posed_variant_rests_on_its_own_support(posed_variants):
    """An animal at rest has its centre of mass over its floor contacts (along forward)."""
    for v in posed_variants:
        c = variants.surface_centroid(v.vertices, v.faces)
        assert variants._overhang(v.vertices, c, v.up, v.forward) == 0, v.name


def test_a_body_on_one_foot_falls_forward_onto_its_front_edge():
    # A 4-long slab on a foot under its rear end: its centre overhangs the foot's front edge
    # (z = 0.5, 0.5 below the slab), so it tips nose down until the slab's front-bottom edge
    # (z = 4) meets the floor: by atan(0.5 / 3.5), about the lateral (X) axis.
    slab = trimesh.creation.box(bounds=[[-1, 0, 0], [1, 1, 4]])
    foot = trimesh.creation.box(bounds=[[-1, -0.5, 0], [1, 0, 0.5]])
    s = trimesh.util.concatenate([slab, foot])
    V = np.asarray(s.vertices, dtype=np.float64)
    R, t = variants.rest_rotation(V, np.asarray(s.faces), np.array([0.0, 1, 0]), np.array([0.0, 0, 1]))
    np.testing.assert_allclose(R @ [1.0, 0, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.arcsin(-(R @ [0.0, 0, 1])[1]), np.arctan(0.5 / 3.5), atol=1e-12)
    W = V @ R.T + t
    assert (W[:, 1].min()) == pytest.approx(-0.5)
    assert np.isclose(W[:, 1], -0.5).sum() == 2 + 2  # the slab's front-bottom edge and the foot's front one
    # The slab alone rests as it is.
    R0, t0 = variants.rest_rotation(np.asarray(slab.vertices, dtype=np.float64), np.asarray(slab.faces),
                                    np.array([0.0, 1, 0]), np.array([0.0, 0, 1]))
    np.testing.assert_array_equal(R0, np.eye(3))
    np.testing.assert_array_equal(t0, 0)


def test_up_is_right_or_warned_on_every_posed_variant(posed_variants):
    """Standing, mid-stride, a raised leg, head lowered or turned, sitting, lying, a play bow
    and bushy tails, each rig posed by its own skeleton: up is right, or the detection says
    it is unsure (and the CLI warns)."""
    wrong = []
    for v in posed_variants:
        o = detect_orientation(mesh_from_arrays(v.vertices, v.faces))
        if not np.allclose(o.up, v.up) and o.confidence >= WARN_BELOW:
            wrong.append(v.name)
    assert set(wrong) <= _PLANTED_OPEN
    assert len(posed_variants) >= 8 * len(variants.rigged_models())


def test_posed_variants_turned_and_rescaled(posed_variants):
    """Own variants beyond the shared ones: each pose turned by an axis turn and rescaled
    gets the same axes (turned) and confidence as the pose as it is."""
    rng = np.random.default_rng(7)
    for v in posed_variants[::5]:
        a = detect_orientation(mesh_from_arrays(v.vertices, v.faces))
        k = int(rng.integers(24))
        w = variants.rescaled(variants.turned(v, variants.ROTATIONS_24[k]), float(10.0 ** rng.uniform(-3, 3)))
        b = detect_orientation(mesh_from_arrays(w.vertices + rng.normal(size=3), w.faces))
        R = variants.ROTATIONS_24[k]
        np.testing.assert_allclose(b.up, R @ a.up, err_msg=w.name)
        np.testing.assert_allclose(b.forward, R @ a.forward, err_msg=w.name)
        assert b.confidence == pytest.approx(a.confidence, abs=0.1), w.name


@pytest.mark.parametrize("pose", ["play_bow", "sitting", "head_lowered"])
def test_cli_rig_of_a_posed_file_warns_exactly_when_unsure(models_dir, tmp_path, capsys, pose):
    """`quadrig rig` on posed files as a user gets them: one stderr line naming --up and
    --forward exactly when the reported orientation confidence is below `WARN_BELOW`, and
    the rig faces the reported way. (How often a wrong rig goes unwarned is measured on
    every variant by benchmarks/bench_orient.py, section 2.)"""
    import json

    from quadrig.cli import main

    for path in variants.rigged_models(models_dir)[::4]:
        v = variants.posed(variants.load_rig(path), [pose])[0]
        obj = variants.write_variant(v, tmp_path)
        assert main(["rig", str(obj), "-o", str(tmp_path / f"{v.name}.glb"), "--json"]) == 0
        out, err = capsys.readouterr()
        doc = json.loads(out)
        warned = [ln for ln in err.splitlines() if "orientation unsure" in ln]
        assert (doc["orientation_confidence"] < WARN_BELOW) == bool(warned), (v.name, doc["orientation_confidence"], err)
        assert all("--up" in ln and "--forward" in ln for ln in warned) and len(warned) <= 1
        fit = detect_orientation(mesh_from_arrays(v.vertices, v.faces))
        assert doc["orientation"].startswith(f"up {axis_name(fit.up)}")  # up as the structure has it


def test_head_end_is_right_or_warned_on_every_posed_variant(posed_variants):
    """The structure's head end with the limbs' vote (what the fit takes before any confirm
    by fits) is right, or its confidence is below `WARN_BELOW`: a play bow breaks the
    standing-posture cues (the farm sheep's gave 0.36 on the wrong end when their
    disagreement did not lower the head vote's strength)."""
    wrong = []
    for v in posed_variants:
        m = mesh_from_arrays(v.vertices, v.faces)
        o = _head_by_limbs(m, detect_orientation(m))
        if not (np.allclose(o.up, v.up) and np.allclose(o.forward, v.forward)) and o.confidence >= WARN_BELOW:
            wrong.append(v.name)
    assert set(wrong) <= _PLANTED_OPEN


#: Variants whose head end the structure got wrong while the thin-tail cue decided alone and
#: the feet had no vote (a play bow lowers the head end, a bushy tail is thick at its root,
#: a raised head on its neck reads as a thin raised tube).
_HEAD_END_CASES = ["fox.play_bow", "fox.bushy_tail_horizontal", "fox.bushy_tail_raised",
                   "quaternius-farm-llama.play_bow", "quaternius-farm-pig.head_lowered", "quaternius-farm-sheep.play_bow",
                   "quaternius-horse.bushy_tail_horizontal", "quaternius-husky.sitting"]


def test_head_end_follows_the_feet_in_bows_sitting_and_bushy_tails(posed_variants):
    """On these posed variants the head end (structure and limbs, before any confirm by fits)
    is right: the feet vote with the neck's root and the posture, none decides alone."""
    by_name = {v.name: v for v in posed_variants}
    wrong = []
    for name in _HEAD_END_CASES:
        v = by_name[name]
        m = mesh_from_arrays(v.vertices, v.faces)
        o = _head_by_limbs(m, detect_orientation(m))
        if not (np.allclose(o.up, v.up) and np.allclose(o.forward, v.forward)):
            wrong.append((name, o.describe(), np.round(o.head_cues, 2).tolist()))
    assert wrong == []


def test_head_end_follows_the_feet_turned_and_rescaled(posed_variants):
    """The same on a play bow and a bushy tail turned by an axis turn and rescaled (a frame and
    a size the shared files do not have)."""
    by_name = {v.name: v for v in posed_variants}
    for name, k, s in (("fox.play_bow", 3, 1e-3), ("quaternius-farm-sheep.play_bow", 11, 1e2),
                       ("fox.bushy_tail_horizontal", 17, 1e-2)):
        R = variants.ROTATIONS_24[k]
        w = variants.rescaled(variants.turned(by_name[name], R), s)
        m = mesh_from_arrays(w.vertices, w.faces)
        o = _head_by_limbs(m, detect_orientation(m))
        assert np.allclose(o.up, w.up) and np.allclose(o.forward, w.forward), (w.name, o.describe())


def test_up_is_right_or_warned_on_inflated_sitting_rigs(models_dir):
    """A sitting body inflated along its normals (thick legs, folded under it) scores weakly
    under every up; a lead between two weak scores is no certainty (the fox's gave 0.46 on
    the wrong up when the up margin was the runner-up/best ratio), and legs that stand in
    the wrong frame but not on its floor confirm nothing (the fox's gave 0.48 on +z when
    the legs' confirmation counted feet a twentieth of the height above the floor)."""
    wrong = []
    for path in variants.rigged_models(models_dir):
        v = variants.posed(variants.load_rig(path), ["sitting"])[0]
        n = trimesh.Trimesh(v.vertices, v.faces, process=False).vertex_normals
        m = mesh_from_arrays(v.vertices + 0.08 * float(np.ptp(v.vertices @ v.up)) * n, v.faces)
        for o in (detect_orientation(m), _head_by_limbs(m, detect_orientation(m))):
            if not np.allclose(o.up, v.up) and o.confidence >= WARN_BELOW:
                wrong.append((v.name, o.describe(), round(o.confidence, 2)))
    assert wrong == []


@pytest.mark.parametrize("name", ["fox.head_turned", "fox.leg_raised"])
def test_standing_legs_confirm_an_unsure_up(posed_variants, name):
    """A turned head or a raised foreleg breaks the side view's mirror and leaves the up
    margin weak (0.12 and 0.33, times quadruped 0.75), so the CLI warned on a
    plain standing animal. Three or four legs standing on the floor in the detected frame,
    and none in the runner-up's, confirm it."""
    from quadrig.fit.orient_confirm import _limbs, _up_by_legs

    v = next(w for w in posed_variants if w.name == name)
    m = mesh_from_arrays(v.vertices, v.faces)
    d = detect_orientation(m)
    assert d.up_margin * d.quadruped_confidence < WARN_BELOW  # unsure before the legs
    o = _up_by_legs(m, d, _limbs(m, d))
    assert np.allclose(o.up, v.up) and o.up_margin * o.quadruped_confidence >= WARN_BELOW
    assert o.up_margin <= o.lateral_margin  # the legs say nothing of the lateral axis
    o = _head_by_limbs(m, d)
    assert np.allclose(o.forward, v.forward) and o.confidence >= WARN_BELOW
