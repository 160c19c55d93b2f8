"""Orientation detection on every model of ../shared/models, and on rotated copies.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0), shiba by zixisun02 (CC BY 4.0),
Spot by Keenan Crane (public domain), koala by Yahoo Japan (CC BY 3.0), cat by BillyD
(CC BY 4.0); see each folder's SOURCE.txt.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.fit.auto import fit_auto
from quadrig.fit.orient_confirm import (QUADRUPED_WARN_BELOW, WARN_BELOW, confirmed_fit, fit_score,
                                        orientation_lines, orientation_warning)
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)
from shapes import two_legged  # noqa: E402  (tests/shapes.py)

# Up and forward of each file, read off its *.qa.png views: the cat runs along X with
# its head at -X, Spot faces -Z, every other model faces +Z; all stand on -Y.
EXPECTED = {
    "cat-billyd-thingiverse/cat-low-resolution.obj": "-x",
    "fox/Fox.glb": "+z",
    "koala-yahoojapan-thingiverse/koala.obj": "+z",
    "koala-yahoojapan-thingiverse/koala_low_resolution.obj": "+z",
    "quaternius-cow/Cow.glb": "+z",
    "quaternius-deer/Deer.glb": "+z",
    "quaternius-farm-cow/Cow.glb": "+z",
    "quaternius-farm-horse/Horse.glb": "+z",
    "quaternius-farm-llama/Llama.glb": "+z",
    "quaternius-farm-pig/Pig.glb": "+z",
    "quaternius-farm-pug/Pug.glb": "+z",
    "quaternius-farm-sheep/Sheep.glb": "+z",
    "quaternius-farm-zebra/Zebra.glb": "+z",
    "quaternius-horse/Horse.glb": "+z",
    "quaternius-husky/Husky.glb": "+z",
    "shiba-zixisun02/scene.gltf": "+z",
    "spot-keenan-crane/spot_triangulated.obj": "-z",
}


def test_expected_covers_every_model(models_dir):
    files = sorted(str(p.relative_to(models_dir)) for ext in ("glb", "gltf", "obj")
                   for p in models_dir.glob(f"*/*.{ext}"))
    assert files == sorted(EXPECTED)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_detected_on_every_model(models_dir, rel):
    m = load_mesh(models_dir / rel)
    o = detect_orientation(m)
    assert (axis_name(o.up), axis_name(o.forward)) == ("+y", EXPECTED[rel])
    C = o.to_canonical(m.vertices)
    assert abs(C[:, 1].min()) < 1e-9  # floor at y = 0
    np.testing.assert_allclose(o.to_file(C), m.vertices, atol=1e-9)
    assert np.isclose(np.linalg.det(o.R_canon_file), 1.0)


ROTATIONS_24 = variants.ROTATIONS_24
_FORWARD = {"+z": [0, 0, 1], "-z": [0, 0, -1], "-x": [-1, 0, 0]}


def test_rotations_24_are_every_axis_turn():
    R = ROTATIONS_24
    assert R.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    assert len({tuple(r.ravel()) for r in R}) == 24
    np.testing.assert_array_equal(np.abs(R).sum(axis=1), 1.0)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_detected_in_all_24_axis_orientations(models_dir, rel):
    """Every shared file turned into all 24 axis-aligned orientations (and moved)."""
    m = load_mesh(models_dir / rel)
    fwd = np.array(_FORWARD[EXPECTED[rel]], dtype=float)
    wrong = []
    for k, R in enumerate(ROTATIONS_24):
        o = detect_orientation(mesh_from_arrays(m.vertices @ R.T + [3.0, -2.0, 1.0], m.faces))
        if not (np.allclose(o.up, R @ [0, 1, 0]) and np.allclose(o.forward, R @ fwd)):
            wrong.append((k, o.describe()))
    assert wrong == []


#: Poses the structural detection gets right on every rig (benchmarks/bench_orient.py
#: reports every pose and the bushy tails, with the confirm by fits).
STANDING_POSES = ("standing", "head_turned")


@pytest.fixture(scope="module")
def standing_variants(models_dir):
    out = []
    for path in variants.rigged_models(models_dir):
        out += variants.posed(variants.load_rig(path), STANDING_POSES)
    return out


def test_detected_on_posed_variants(standing_variants):
    """The artist rigs posed by their own skeletons (LBS); each turned by a few axis turns
    (detection is equivariant: the same surface samples, turned)."""
    wrong = []
    for v in standing_variants:
        for k in (0, 5, 13, 22):
            w = variants.turned(v, ROTATIONS_24[k])
            o = detect_orientation(mesh_from_arrays(w.vertices, w.faces))
            if not (np.allclose(o.up, w.up) and np.allclose(o.forward, w.forward)):
                wrong.append((w.name, o.describe()))
    assert wrong == []
    assert len(standing_variants) == len(variants.rigged_models()) * len(STANDING_POSES)


def test_variants_truth_follows_the_turn(standing_variants):
    v = standing_variants[0]
    R = ROTATIONS_24[7]
    w = variants.turned(v, R)
    np.testing.assert_allclose(w.vertices, v.vertices @ R.T)
    for n, p in v.truth.items():
        np.testing.assert_allclose(w.truth[n], R @ p)
    s = variants.rescaled(v, 1e-3)
    np.testing.assert_allclose(s.truth["pelvis"], 1e-3 * v.truth["pelvis"])


def test_standing_pose_is_the_bind_pose(models_dir):
    """The identity pose gives back the file's mesh and its landmarks (LBS with no rotation)."""
    import json

    path = variants.rigged_models(models_dir)[0]
    rig = variants.load_rig(path)
    v = variants.posed(rig, ["standing"])[0]
    np.testing.assert_allclose(v.vertices, rig.vertices, atol=1e-9)
    marks = json.loads(path.with_name(path.stem + ".landmarks.json").read_text())["landmarks"]
    for n, p in marks.items():
        np.testing.assert_allclose(v.truth[n], p, atol=1e-4 * np.ptp(rig.vertices))


def _capsule(n=24):
    """A unit cylinder with hemispherical ends along +X: no legs."""
    import trimesh

    return trimesh.creation.capsule(height=2.0, radius=0.5, count=[n, n]).apply_transform(
        trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))


def test_quadruped_confidence_separates_animals_from_other_shapes(models_dir):
    import trimesh

    def q(v, f):
        return detect_orientation(mesh_from_arrays(v, f)).quadruped_confidence

    sphere = trimesh.creation.icosphere(3)
    box = trimesh.creation.box((2.0, 1.0, 1.0))
    cap = _capsule()
    # A biped: a body on two legs.
    legs = [trimesh.creation.cylinder(0.12, 1.0).apply_translation([0, 0.5, z]) for z in (-0.4, 0.4)]
    body = trimesh.creation.box((0.6, 0.8, 1.4)).apply_translation([0, 1.3, 0])
    biped = trimesh.util.concatenate(legs + [body])
    for shape in (sphere, box, cap, biped):
        assert q(shape.vertices, shape.faces) < QUADRUPED_WARN_BELOW
    for rel in EXPECTED:
        m = load_mesh(models_dir / rel)
        assert detect_orientation(m).quadruped_confidence >= QUADRUPED_WARN_BELOW, rel


def test_orientation_confidence_low_on_a_sphere_high_on_models(models_dir):
    import trimesh

    s = trimesh.creation.icosphere(3)
    o = detect_orientation(mesh_from_arrays(s.vertices, s.faces))
    assert o.confidence < WARN_BELOW
    assert orientation_warning(o, "ball.obj").startswith("ball.obj: orientation unsure")
    assert "--up" in orientation_warning(o) and "--forward" in orientation_warning(o)
    for rel in ("quaternius-horse/Horse.glb", "spot-keenan-crane/spot_triangulated.obj",
                "koala-yahoojapan-thingiverse/koala_low_resolution.obj"):
        o = detect_orientation(load_mesh(models_dir / rel))
        assert o.confidence > 0.5, rel
        assert orientation_warning(o) is None


def test_overridden_axes_are_certain(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(m, up="+y", forward="+z")
    assert o.confidence == 1.0 and o.hypotheses == (("+y", "+z"),)
    assert orientation_warning(o) is None


def test_hypotheses_start_with_the_choice_and_reverse_an_unsure_head():
    cap = _capsule()
    o = detect_orientation(mesh_from_arrays(cap.vertices, cap.faces))
    assert o.hypotheses[0] == (axis_name(o.up), axis_name(o.forward))
    assert (axis_name(o.up), axis_name(-o.forward)) in o.hypotheses


@dataclasses.dataclass(frozen=True)
class _FakeFit:  # what confirmed_fit reads and replaces
    orientation: object
    total_rss: float


def test_confirm_keeps_the_better_scoring_hypothesis(monkeypatch):
    """confirmed_fit fits every hypothesis and keeps the best score; an alternative whose fit
    fails (ValueError: no legs on that floor) drops out; the detection's fields are kept.
    (The limbs' head vote is silenced: on a capsule it reads sampling noise.)"""
    from quadrig.fit import orient_confirm

    monkeypatch.setattr(orient_confirm, "_root_vote", lambda limbs: 0.0)
    monkeypatch.setattr(orient_confirm, "_feet_vote", lambda limbs: 0.0)
    cap = _capsule()
    mesh = mesh_from_arrays(cap.vertices, cap.faces)
    o = detect_orientation(mesh)
    assert len(o.hypotheses) >= 2
    calls = []

    def fit_oriented(given):
        u, f = axis_name(given.up), axis_name(given.forward)
        calls.append((u, f))
        if len(calls) == 2 and len(o.hypotheses) > 2:
            raise ValueError("found no paws")
        return _FakeFit(given, 1.0 / len(calls))

    got = confirmed_fit(mesh, fit_oriented, score=lambda m, fit: -fit.total_rss)
    assert calls == list(o.hypotheses)
    assert (axis_name(got.orientation.up), axis_name(got.orientation.forward)) == o.hypotheses[-1]
    assert got.orientation.detected == o.detected and got.orientation.hypotheses == o.hypotheses
    assert 0.0 <= got.orientation.confidence <= 1.0

    def failing(given):
        raise ValueError("found no paws")

    with pytest.raises(ValueError, match="no paws"):  # the detected hypothesis' error is the caller's
        confirmed_fit(mesh, failing)


def test_the_detected_orientation_handed_to_the_fit_is_the_given_axes_one(models_dir):
    """confirmed_fit hands its detection to the detected hypothesis' fit (`_as_given`) instead
    of detecting it again with the axes given: every field is what that detection gives,
    but the quadruped confidence, which the result takes from the detection anyway. On
    every shared file, whichever end the limbs' vote turned to."""
    from quadrig.fit.orient_confirm import _as_given, _head_by_limbs

    files = sorted(p for p in models_dir.glob("*/*") if p.suffix in (".glb", ".gltf", ".obj"))
    assert len(files) >= 17
    for path in files:
        m = load_mesh(path)
        got = _as_given(_head_by_limbs(m, detect_orientation(m)))
        want = detect_orientation(m, *got.hypotheses[0])
        for f in dataclasses.fields(want):
            if f.name != "quadruped_confidence":
                a, b = getattr(got, f.name), getattr(want, f.name)
                assert np.array_equal(a, b) if isinstance(b, np.ndarray) else a == b, (path.name, f.name, a, b)


def test_fit_score_prefers_the_right_way_round(models_dir):
    """On the husky, the skeleton fitted the right way round scores above the one fitted back to front."""
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    right = fit_score(m, fit_auto(m, up="+y", forward="+z"))
    assert right > fit_score(m, fit_auto(m, up="+y", forward="-z"))


def test_overrides(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(m, up="+y", forward="-z")
    assert o.detected == () and axis_name(o.forward) == "-z"
    o = detect_orientation(m, forward="+x")
    assert o.detected == ("up",) and axis_name(o.up) == "+y"
    m2 = load_mesh(models_dir / "quaternius-husky" / "Husky.glb", up="+y", forward="-x")
    assert axis_name(detect_orientation(m2).forward) == "-x"


def test_bad_overrides(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    with pytest.raises(ValueError, match="two different axes"):
        detect_orientation(m, up="+y", forward="-y")
    with pytest.raises(ValueError, match="forward: expected one of"):
        detect_orientation(m, forward="ahead")
    with pytest.raises(TypeError, match="expected a quadrig Mesh"):
        detect_orientation(m.vertices)


def test_cli_fit_and_rig_report_confidences_and_warn_once(tmp_path, capsys):
    """A sphere is fitted and rigged anyway, with one line naming --up/--forward and one saying
    it does not look like a quadruped; both confidences are in --json."""
    import json

    import trimesh

    from quadrig.cli import main

    ball = tmp_path / "ball.obj"
    trimesh.creation.icosphere(3).export(ball)
    assert main(["fit", str(ball), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["orientation_confidence"] < WARN_BELOW and doc["quadruped_confidence"] < QUADRUPED_WARN_BELOW
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "--up" in lines[0] and "--forward" in lines[0]
    assert "does not look like a quadruped" in lines[1]
    assert main(["rig", str(ball), "-o", str(tmp_path / "ball.glb"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert {"orientation_confidence", "quadruped_confidence"} <= set(doc)
    assert len(err.strip().splitlines()) == 2 and (tmp_path / "ball.glb").exists()


def test_cli_fit_is_quiet_on_a_clear_quadruped(models_dir, capsys):
    import json

    from quadrig.cli import main

    assert main(["fit", str(models_dir / "quaternius-horse" / "Horse.glb"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["orientation_confidence"] > 0.5 and doc["quadruped_confidence"] >= QUADRUPED_WARN_BELOW
    assert doc["orientation"] == "up +y, forward +z"
    assert err == ""


@pytest.mark.parametrize("scale", [1e-3, 37.0, 1e3])
def test_detected_on_rescaled_variants(standing_variants, scale):
    """Detection uses only ratios of the shape: a rescaled copy gets the same axes and confidence."""
    v = standing_variants[0]
    a = detect_orientation(mesh_from_arrays(v.vertices, v.faces))
    w = variants.rescaled(v, scale)
    b = detect_orientation(mesh_from_arrays(w.vertices, w.faces))
    np.testing.assert_allclose(b.up, w.up)
    np.testing.assert_allclose(b.forward, w.forward)
    assert b.confidence == pytest.approx(a.confidence, abs=0.05)


def test_limb_subdivision_of_long_slivers_is_bounded():
    """A low-poly capsule's sides are slivers as long as the body: split to a band's edge they
    became 587k faces (the two-legged shape's confirm fitted four hypotheses on that). The split
    keeps the surface, shares its midpoints, and stops at the face budget."""
    from quadrig.fit.limbs import _subdivide

    s = two_legged()
    V, F = np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces)
    area = float(s.area)
    h = 0.02 * float(np.ptp(V[:, 2]))
    Vb, Fb = _subdivide(V, F, h, max_faces=60000)
    assert 12288 < len(Fb) <= 60000
    tri = Vb[Fb]
    assert np.isclose(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum(), area)
    assert len(np.unique(np.round(Vb, 9), axis=0)) == len(Vb)  # neighbours share each split point
    # Within the budget every edge is split to the band.
    import trimesh

    leg = trimesh.creation.capsule(height=1.0, radius=0.15)
    Vu, Fu = _subdivide(np.asarray(leg.vertices, dtype=np.float64), np.asarray(leg.faces), 0.1, max_faces=60000)
    assert np.linalg.norm(Vu[Fu[:, [1, 2, 0]]] - Vu[Fu], axis=2).max() <= 0.1 * (1 + 1e-9)


def test_two_legged_shape_gets_axes_and_both_warnings():
    """A two-legged shape is rigged, with the orientation and the quadruped lines; at most
    the two head ends are fitted (an unsure up is warned about, not fitted)."""
    s = two_legged()
    fit = fit_auto(mesh_from_arrays(s.vertices, s.faces))
    lines = orientation_lines(fit.orientation, "two-legs")
    assert 1 <= len(fit.orientation.hypotheses) <= 2
    assert len(lines) == 2 and "--up" in lines[0] and "does not look like a quadruped" in lines[1]


def test_paws_of_the_deer_with_its_head_turned_are_on_the_floor(models_dir):
    """On the deer with its head turned (which once hid both hind legs from find_limbs, and
    the template's footprint then put the paws 20 % of the body length off and a front paw
    60 %), every paw target lies on a floor contact and near the rig's paw."""
    from quadrig.fit.estimate import DEFAULT_CONSTANTS, estimate_targets

    rig = variants.load_rig(models_dir / "quaternius-deer" / "Deer.glb")
    v = variants.posed(rig, {"head_turned": variants.POSES["head_turned"]})[0]
    m = mesh_from_arrays(v.vertices, v.faces)
    o = detect_orientation(m, axis_name(v.up), axis_name(v.forward))
    w = m.welded()
    V = o.to_canonical(w.vertices)
    H, L = float(V[:, 1].max()), float(np.ptp(V[:, 2]))
    est = estimate_targets(m, o, 8000, DEFAULT_CONSTANTS)
    floor = V[V[:, 1] < 0.05 * H]
    for n in ("hind_paw_l", "hind_paw_r", "front_paw_l", "front_paw_r"):
        p, t = est.targets[n], o.to_canonical(v.truth[n][None])[0]
        assert np.min(np.hypot(floor[:, 0] - p[0], floor[:, 2] - p[2])) < 0.02 * L, n
        assert np.linalg.norm(p - t) < 0.1 * L, n


def test_lateral_origin_is_the_midline_not_the_bounding_box_centre():
    """A head turned to one side pulls the bounding box's centre off the animal's midline;
    the canonical x = 0 stays on the mirror plane (the trunk's midline), in any file frame."""
    import trimesh

    parts = [trimesh.creation.box((0.8, 0.7, 2.0)).apply_translation([0, 1.35, 0])]
    for x in (-0.28, 0.28):
        for z in (-0.8, 0.8):
            parts.append(trimesh.creation.box((0.2, 1.0, 0.2)).apply_translation([x, 0.5, z]))
    parts.append(trimesh.creation.icosphere(2, radius=0.25).apply_translation([0.9, 1.6, 1.2]))  # the turned head
    s = trimesh.util.concatenate(parts)
    V, F = np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces)
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # file: up +z, forward +x, left +y
    for Vf, up, fw in ((V, "+y", "+z"), (V @ R.T, "+z", "+x")):
        o = detect_orientation(mesh_from_arrays(Vf + 3.0, F), up, fw)
        trunk = o.to_canonical((R @ [0.0, 1.35, 0.0] if up == "+z" else np.array([0.0, 1.35, 0.0])) + 3.0)
        assert abs(trunk[0]) < 0.02, (up, trunk)
