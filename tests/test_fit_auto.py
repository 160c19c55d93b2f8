"""Automatic fitting on real models: joints inside the mesh, any orientation, clear errors.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos),
koala by Yahoo Japan (CC BY 3.0), cat by BillyD (CC BY 4.0), shiba by zixisun02
(CC BY 4.0), Spot by Keenan Crane (public domain).
"""

from __future__ import annotations

import json

import igl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.auto import (
    DEFAULT_CONSTANTS, AutoConstants, calibrate_constants, estimate_targets, fit_auto,
    measure_constants,
)
from quadrig.fit.estimate_neck import _arc_at, _arc_lengths
from quadrig.fit.estimate_torso import _on_spine, _spine_coords
from quadrig.fit.limbs import find_limbs
from quadrig.fit.landmarks import fit_landmarks, load_landmarks
from quadrig.fit.orient import detect_orientation
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import SEMANTIC_JOINTS, param_model, reference_skeleton

SK = reference_skeleton()

# Watertight and not, one part and several (the Quaternius cow has 3 parts and holes):
# every model of ../shared/models.
EVERY = ["quaternius-husky/Husky.glb", "fox/Fox.glb", "quaternius-cow/Cow.glb",
         "koala-yahoojapan-thingiverse/koala_low_resolution.obj", "quaternius-farm-cow/Cow.glb",
         "quaternius-farm-horse/Horse.glb", "quaternius-deer/Deer.glb", "quaternius-horse/Horse.glb",
         "quaternius-farm-pig/Pig.glb", "shiba-zixisun02/scene.gltf", "quaternius-farm-llama/Llama.glb",
         "spot-keenan-crane/spot_triangulated.obj", "quaternius-farm-pug/Pug.glb",
         "quaternius-farm-sheep/Sheep.glb", "quaternius-farm-zebra/Zebra.glb",
         "cat-billyd-thingiverse/cat-low-resolution.obj", "koala-yahoojapan-thingiverse/koala.obj"]
INSIDE = EVERY


@pytest.fixture(scope="module")
def fits(models_dir):
    out = {}
    for rel in EVERY:
        mesh = load_mesh(models_dir / rel)
        out[rel] = (mesh, fit_auto(mesh, SK))
    return out


@pytest.mark.parametrize("rel", INSIDE)
def test_every_semantic_joint_ends_inside_the_mesh(fits, rel):
    mesh, fit = fits[rel]
    P = np.array([fit.skeleton.position(n) for n in SEMANTIC_JOINTS])
    outside = [n for n, ok in zip(SEMANTIC_JOINTS, mesh.contains(P)) if not ok]
    assert outside == []


@pytest.mark.parametrize("rel", EVERY)
def test_fits_every_model_with_valid_params(fits, rel):
    mesh, fit = fits[rel]
    param_model(SK).validate(fit.params)
    P = fit.skeleton.world_positions()
    assert np.isfinite(P).all()
    # The skeleton stays within the mesh's bounding box (5 % slack). Not for the
    # stretching cat: its tail stands straight up, which one even `tail_curl` cannot
    # express, so the fitted tail arcs out behind it (reported to the lead).
    if "cat-" not in rel:
        lo, hi = mesh.bounds
        pad = 0.05 * (hi - lo).max()
        assert (P >= lo - pad).all() and (P <= hi + pad).all()
    o = fit.orientation
    C = o.to_canonical(np.array([fit.skeleton.position(n) for n in ("nose", "tail_base", "withers", "pelvis")]))
    assert C[0, 2] > C[3, 2] and C[2, 2] > C[3, 2] > C[1, 2] - 1e-9  # head forward, tail back
    doc = fit.to_json()
    assert set(doc["joints"]) == set(SK.names)


def test_legs_are_centred_and_symmetric(models_dir):
    """Leg targets sit in the middle of the leg's cross-section, mirrored left/right."""
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(mesh)
    est = estimate_targets(mesh, o)
    V = o.to_canonical(mesh.welded().vertices)
    for left, right in (("wrist_l", "wrist_r"), ("hock_l", "hock_r"), ("front_paw_l", "front_paw_r")):
        a, b = est.targets[left], est.targets[right]
        np.testing.assert_allclose(a * [-1, 1, 1], b, atol=0.02 * est.body_length)
        y = a[1]
        ring = V[(np.abs(V[:, 1] - y) < 0.05 * est.height) & (V[:, 0] > 0)
                 & (np.abs(V[:, 2] - a[2]) < 0.1 * est.body_length)]
        centre = 0.5 * (ring.min(axis=0) + ring.max(axis=0))
        assert abs(a[0] - centre[0]) < 0.15 * np.ptp(ring[:, 0]), left


def test_same_fit_whichever_way_the_file_is_turned(models_dir):
    """A husky turned to +Z up and facing -X fits the same skeleton, turned."""
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    R = np.round(Rotation.from_euler("xyz", (90, 0, 90), degrees=True).as_matrix())
    turned = mesh_from_arrays(mesh.vertices @ R.T + [5.0, 1.0, -2.0], mesh.faces)
    a, b = fit_auto(mesh, SK), fit_auto(turned, SK)
    body = np.ptp(mesh.vertices[:, 2])
    # The estimated targets turn exactly with the file ...
    for n in a.targets:
        np.testing.assert_allclose(b.targets[n], R @ a.targets[n] + [5.0, 1.0, -2.0], atol=1e-12 * body, err_msg=n)
    # ... and the solves agree to the depth of the optimum's shallow valley (a nearly
    # straight front leg barely feels its ankle angle): about 1e-3 of the body length.
    for n in SEMANTIC_JOINTS:
        np.testing.assert_allclose(b.skeleton.position(n), R @ a.skeleton.position(n) + [5.0, 1.0, -2.0],
                                   atol=2e-3 * body, err_msg=n)


def test_scale_is_the_similarity_size(models_dir):
    """The scale is held at the best similarity fit of the rest skeleton (the semantic
    joints barely constrain it once every length is free), so the joints no target
    reaches (ears, jaw, toes) take the animal's overall size; and a file scaled by k
    fits the same skeleton scaled by k, every joint included."""
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    fit = fit_auto(mesh, SK)
    est = estimate_targets(mesh, fit.orientation)
    targets = {n: fit.orientation.to_file(p) for n, p in est.targets.items()}
    similar = fit_landmarks(SK, targets, est.weights, free=(), orientation=fit.orientation)
    assert fit.params.scale == pytest.approx(similar.params.scale, rel=1e-12)
    k = 2.5
    big = fit_auto(mesh_from_arrays(mesh.vertices * k, mesh.faces), SK)
    assert big.params.scale == pytest.approx(k * fit.params.scale, rel=1e-9)
    body = np.ptp(mesh.vertices[:, 2])
    # (To the depth of the optimum's shallow valleys, as for a turned file: the tail's
    # curl settles 0.5 % of the body length apart, every other joint within 0.1 %.)
    P, Q = big.skeleton.world_positions(), k * fit.skeleton.world_positions()
    tail = [SK.index(n) for n in ("tail_base", "tail_1", "tail_2", "tail_3", "tail_tip")]
    rest = np.setdiff1d(np.arange(SK.num_joints), tail)
    np.testing.assert_allclose(P[rest], Q[rest], atol=1e-3 * k * body)
    np.testing.assert_allclose(P[tail], Q[tail], atol=6e-3 * k * body)


def test_head_and_tail_targets_lie_on_the_midline(models_dir, fits):
    """The pug's stub tail: its tip is found on a haunch; the target (and so the fit) stays on the midline."""
    mesh, fit = fits["quaternius-farm-pug/Pug.glb"]
    o = fit.orientation
    est = estimate_targets(mesh, o)
    for n in ("nose", "tail_tip", "tail_2"):
        assert est.targets[n][0] == 0.0 and o.to_canonical(fit.targets[n])[0] == pytest.approx(0.0, abs=1e-9), n
    body = np.ptp(o.to_canonical(mesh.vertices)[:, 2])
    assert abs(o.to_canonical(fit.skeleton.position("pelvis"))[0]) < 0.005 * body


def test_a_sitting_dog_gets_its_tail_off_the_floor(fits):
    """The shiba sits, its rump on the floor and its tail curled up behind: the tail tip
    is the rear point farthest along the surface from the body, but not one on the
    floor (there the sitting rump is farther than the tail)."""
    mesh, fit = fits["shiba-zixisun02/scene.gltf"]
    o = fit.orientation
    H = o.to_canonical(mesh.vertices)[:, 1].max()
    tip = o.to_canonical(fit.targets["tail_tip"])
    hind = [o.to_canonical(fit.skeleton.position(n)) for n in ("hip_l", "knee_l", "hock_l", "hind_paw_l")]
    assert tip[1] > 0.2 * H
    assert tip[2] < min(p[2] for p in hind) - 0.1 * H  # behind the hind legs
    fitted = o.to_canonical(fit.skeleton.position("tail_tip"))
    assert fitted[1] > 0.2 * H and fitted[2] < min(p[2] for p in hind)


def test_calibrating_on_one_rig_reproduces_its_joints(models_dir):
    """measure_constants inverts estimate_targets: constants from one rig put its torso joints on its own."""
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(mesh)
    est = estimate_targets(mesh, o)
    truth = {n: o.to_canonical(p) for n, p in load_landmarks(models_dir / "quaternius-husky" /
                                                             "Husky.landmarks.json").items()}
    m = measure_constants(est, truth)
    assert calibrate_constants([m]) == DEFAULT_CONSTANTS  # one rig measures nothing (MIN_RIGS = 2)
    c = calibrate_constants([m, m])
    assert c.leg["wrist"] == DEFAULT_CONSTANTS.leg["wrist"]  # the husky maps no wrist
    own = estimate_targets(mesh, o, constants=c)
    L = est.body_length
    for n in ("pelvis", "tail_base"):
        np.testing.assert_allclose(own.targets[n][1:], truth[n][1:], atol=1e-9 * L, err_msg=n)
    # The withers: where the rig's own spine puts it, on the estimate's spine (pelvis to neck base).
    w = _on_spine(own.targets["pelvis"], own.targets["neck_base"], *_spine_coords(truth["pelvis"], truth["neck_base"],
                                                                                 truth["withers"]))
    np.testing.assert_allclose(own.targets["withers"], w, atol=1e-9 * L)
    hips = 0.5 * (own.targets["hip_l"] + own.targets["hip_r"])
    np.testing.assert_allclose(hips[1:], 0.5 * (truth["hip_l"] + truth["hip_r"])[1:], atol=1e-9 * L)
    # Head and neck base: at the truth's own place along the head–neck centreline
    # (on the midline).
    line = own.head_line
    arc = _arc_lengths(line)
    for n in ("head", "neck_base"):
        a = _arc_at(line, truth[n])
        np.testing.assert_allclose(own.targets[n], [0.0, np.interp(a, arc, line[:, 1]), np.interp(a, arc, line[:, 2])],
                                   atol=1e-9 * L, err_msg=n)
    assert own.targets["front_paw_l"][1] == pytest.approx(0.5 * (truth["front_paw_l"][1] + truth["hind_paw_l"][1]),
                                                         abs=0.01 * L)


def test_spine_coords_invert_on_spine():
    """A point on the spine's chord: exact coordinates, and the inverse for any point of the midline plane."""
    P, N = np.array([0.0, 1.0, -2.0]), np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(_on_spine(P, N, 0.75, -0.125), [0.0, 0.5, 1.0])
    rng = np.random.default_rng(3)
    for _ in range(20):
        P, N, p = rng.normal(size=(3, 3)) * [0.0, 1.0, 1.0]
        np.testing.assert_allclose(_on_spine(P, N, *_spine_coords(P, N, p)), p, atol=1e-12)


def test_constants_errors(models_dir):
    with pytest.raises(ValueError, match=r"torso: expected a dict with keys \['pelvis'"):
        AutoConstants(torso={"pelvis": (0.5, 0.1)})
    bad_leg = dict(DEFAULT_CONSTANTS.leg, knee=(float("nan"), 0.0))
    with pytest.raises(ValueError, match=r"leg\['knee'\]: expected two finite numbers"):
        AutoConstants(leg=bad_leg)
    with pytest.raises(ValueError, match=r"leg\['hock'\]: expected two finite numbers, got 0.4"):
        AutoConstants(leg=dict(DEFAULT_CONSTANTS.leg, hock=0.4))
    with pytest.raises(ValueError, match="head_arc: expected a finite number, got 'x'"):
        AutoConstants(head_arc="x")
    with pytest.raises(ValueError, match="measurements: expected at least one dict"):
        calibrate_constants([])
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['bogus'\]"):
        calibrate_constants([{"bogus": 1.0}, {"bogus": 2.0}])
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['bogus'\]"):  # one rig's key is checked too
        calibrate_constants([{"bogus": 1.0, "head_arc": 0.2}, {"head_arc": 0.3}])
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    with pytest.raises(TypeError, match="constants: expected AutoConstants, got dict"):
        fit_auto(mesh, SK, constants={})


def test_open_mesh_turned_on_its_side_keeps_every_joint_inside(models_dir):
    """Holes (not watertight: inside is the winding number) and a body running along -X, up +Z."""
    mesh = load_mesh(models_dir / "quaternius-horse" / "Horse.glb")
    w = mesh.welded()
    R = np.round(Rotation.from_euler("xyz", (90, 0, 90), degrees=True).as_matrix())
    holed = mesh_from_arrays(w.vertices @ R.T, w.faces[25:])
    assert not holed.trimesh().is_watertight
    fit = fit_auto(holed, SK)
    np.testing.assert_allclose(fit.orientation.up, R @ [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(fit.orientation.forward, R @ [0, 0, 1], atol=1e-12)
    P = np.array([fit.skeleton.position(n) for n in SEMANTIC_JOINTS])
    assert [n for n, ok in zip(SEMANTIC_JOINTS, holed.contains(P)) if not ok] == []


def test_overrides_are_used(models_dir):
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    fit = fit_auto(mesh, SK, up="+y", forward="+z")
    assert fit.orientation.detected == ()


def test_errors():
    with pytest.raises(TypeError, match="expected a quadrig Mesh"):
        fit_auto(np.zeros((3, 3)))
    flat = mesh_from_arrays([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], [[0, 1, 2], [0, 2, 3]])
    with pytest.raises(ValueError, match="flat along an axis"):
        fit_auto(flat)
    with pytest.raises(ValueError, match="up: expected one of"):
        fit_auto(flat, up="north")


# -- report and CLI ----------------------------------------------------------------------------
def test_report_table_and_png(models_dir, tmp_path):
    from PIL import Image

    from quadrig.fit.landmarks import load_landmarks
    from quadrig.fit.report import truth_table, write_report

    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    truth = load_landmarks(models_dir / "quaternius-husky" / "Husky.landmarks.json")
    fit = fit_auto(mesh, SK)
    table = truth_table(fit, truth)
    assert table.splitlines()[0].split()[:2] == ["joint", "ideal"]
    assert "sum e" in table and "E = rss(e)" in table and len(table.splitlines()) == len(truth) + 3
    paths = write_report(tmp_path / "rep", mesh, fit, truth)
    img = Image.open(paths["image"])
    pixels = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert img.size[0] == 3 * (img.size[1] - 24) and len(np.unique(pixels, axis=0)) > 20  # drawn, not blank
    assert "against the truth" in open(paths["table"]).read()
    with pytest.raises(ValueError, match=r"truth: unknown joint name\(s\) \['paw'\]"):
        truth_table(fit, {"paw": [0, 0, 0]})
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        write_report(tmp_path / "file", mesh, fit)


def test_report_shows_a_turned_head_where_the_mesh_holds_it(models_dir, tmp_path):
    """A head turned aside: the shape fit holds it straightened, but the result's targets (the
    report's "ideal") and errors are the mesh's head, which the pose stage turned back to."""
    import sys
    from pathlib import Path

    from quadrig.fit.orient import axis_name
    from quadrig.fit.report import write_report

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import variants  # benchmarks/variants.py: posed rigs with ground truth

    path = next(p for p in variants.rigged_models(models_dir) if p.parent.name == "quaternius-farm-zebra")
    (v,) = variants.posed(variants.load_rig(path), ("head_turned",))
    mesh = mesh_from_arrays(v.vertices, v.faces)
    fit = fit_auto(mesh, SK, up=axis_name(v.up), forward=axis_name(v.forward))
    body = float(np.ptp(v.vertices @ v.forward))
    # The straightened head target lay ~10 % of the body length from the turned head, the nose's ~20 %.
    assert np.linalg.norm(fit.targets["head"] - v.truth["head"]) < 0.05 * body
    errors = dict(zip(fit.errors.names, fit.errors.per_joint))
    assert max(errors["head"], errors["nose"]) < 0.03 * body
    table = open(write_report(tmp_path, mesh, fit, name="zebra")["table"]).read()
    ideal = next(line for line in table.splitlines() if line.split()[:1] == ["head"]).split()[1:4]
    np.testing.assert_allclose([float(x.strip("(),")) for x in ideal], fit.targets["head"], atol=1e-3 * body)


def _cli(capsys, *args):
    from quadrig.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_fit_json_params_glb_report(models_dir, tmp_path, capsys):
    mesh = str(models_dir / "quaternius-husky" / "Husky.glb")
    marks = str(models_dir / "quaternius-husky" / "Husky.landmarks.json")
    code, out, err = _cli(capsys, "fit", mesh, "--json", "-o", str(tmp_path / "p.json"))
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc) == {"params", "joints", "seconds", "orientation", "orientation_confidence",
                        "quadruped_confidence"} and set(doc["joints"]) == set(SK.names)
    from quadrig import load_params

    assert load_params(tmp_path / "p.json", SK).scale == pytest.approx(doc["params"]["scale"])
    code, out, err = _cli(capsys, "fit", mesh, "--landmarks", marks, "--truth", marks, "-o", str(tmp_path / "s.glb"),
                          "--report", str(tmp_path / "rep"), "--up", "+y", "--forward", "+z")
    assert code == 0, err
    assert "landmarks fit" in out and "E = rss(e)" in out
    assert (tmp_path / "s.glb").stat().st_size > 0
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == ["Husky.fit.png", "Husky.fit.txt"]
    # --landmarks adds them to the mesh's estimate; --landmarks-only fits them alone.
    given = json.loads(open(marks).read())["landmarks"]
    head = {"landmarks": {n: given[n] for n in ("head", "pelvis", "withers")}}
    (tmp_path / "head.json").write_text(json.dumps(head))
    added = json.loads(_cli(capsys, "fit", mesh, "--landmarks", str(tmp_path / "head.json"), "--json")[1])
    alone = json.loads(_cli(capsys, "fit", mesh, "--landmarks", str(tmp_path / "head.json"), "--landmarks-only",
                            "--json")[1])
    auto = doc["joints"]
    paw = "front_paw_l"
    assert np.linalg.norm(np.subtract(added["joints"][paw], auto[paw])) < np.linalg.norm(
        np.subtract(alone["joints"][paw], auto[paw]))  # the paw still comes from the mesh


@pytest.mark.parametrize("args,match", [
    (["fit", "/no/such/mesh.obj"], "does not exist"),
    (["fit", "{mesh}", "--up", "sideways"], "up: expected one of"),
    (["fit", "{mesh}", "--up", "+y", "--forward=-y"], "two different axes"),
    (["fit", "{mesh}", "-o", "out.txt"], "-o: expected a .json"),
    (["fit", "{mesh}", "--landmarks", "{bad}"], "not valid JSON"),
    (["fit", "{mesh}", "--truth", "{nomarks}"], "expected a 'landmarks' object"),
    (["fit", "{mesh}", "--landmarks-only"], "--landmarks-only: expected --landmarks"),
])
def test_cli_errors_exit_2_with_one_line(models_dir, tmp_path, capsys, args, match):
    (tmp_path / "bad.json").write_text("{")
    (tmp_path / "nomarks.json").write_text("{}")
    fill = dict(mesh=str(models_dir / "quaternius-husky" / "Husky.glb"), bad=str(tmp_path / "bad.json"),
                nomarks=str(tmp_path / "nomarks.json"))
    code, out, err = _cli(capsys, *[a.format(**fill) for a in args])
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("quadrig fit: error:") and match in err


# -- structure: a capsule animal ------------------------------------------------------------
def _capsule_sdf(P, a, b, r):
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.clip(((P - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[:, None] * (b - a)), axis=1) - r


def capsule_animal(raise_front_left=False, antlers=False, n=48):
    """(V, F) of a union of capsules (trunk, neck, head with its snout forward, tail,
    four legs; optionally antlers, or the front left leg raised forward), canonical
    frame (+Y up, +Z forward, +X left), by marching cubes."""
    caps = [((0, 1.0, -0.9), (0, 1.0, 0.9), 0.35), ((0, 1.1, 0.9), (0, 1.7, 1.3), 0.16),
            ((0, 1.75, 1.3), (0, 1.6, 1.8), 0.16), ((0, 1.05, -1.0), (0, 0.7, -1.8), 0.07)]
    for x in (0.2, -0.2):
        for z in (0.7, -0.7):
            foot = (x, 0.45, z + 0.35) if raise_front_left and x > 0 and z > 0 else (x, 0.06, z)
            caps.append(((x, 0.9, z), foot, 0.08))
    if antlers:
        caps += [((0.06, 1.85, 1.35), (0.35, 2.3, 1.2), 0.03), ((-0.06, 1.85, 1.35), (-0.35, 2.3, 1.2), 0.03)]
    lo, hi = np.array([-0.7, -0.05, -2.0]), np.array([0.7, 2.5, 2.1])
    gx, gy, gz = (np.linspace(lo[i], hi[i], n if i != 2 else 2 * n) for i in range(3))
    Z, Y, X = np.meshgrid(gz, gy, gx, indexing="ij")
    GV = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    S = np.min([_capsule_sdf(GV, a, b, r) for a, b, r in caps], axis=0)
    V, F, _ = igl.marching_cubes(S, GV, n, n, 2 * n, 0.0)
    return V - [0.0, V[:, 1].min(), 0.0], F


@pytest.mark.parametrize("antlers", [False, True])
def test_find_limbs_matches_legs_head_and_tail_and_leaves_antlers_out(antlers):
    V, F = capsule_animal(antlers=antlers)
    limbs = find_limbs(V, F)
    for key, (x, z) in {"front_l": (0.2, 0.7), "front_r": (-0.2, 0.7), "hind_l": (0.2, -0.7),
                        "hind_r": (-0.2, -0.7)}.items():
        tip = limbs.legs[key].tip
        assert abs(tip[0] - x) < 0.06 and abs(tip[2] - z) < 0.1 and tip[1] < 0.1, (key, tip)
    assert limbs.head.tip[2] > 1.85 and abs(limbs.head.tip[1] - 1.6) < 0.15  # the snout, not an antler
    assert limbs.tail.tip[2] < -1.8
    tips = sorted(tuple(e.tip.round(1)) for e in limbs.extras if e.tip[1] > 2.0)
    assert len(tips) == (2 if antlers else 0)
    # Every leg's axis runs up the leg's middle: centred within a quarter of its radius.
    for key, lb in limbs.legs.items():
        low = lb.axis[(lb.axis[:, 1] > 0.2) & (lb.axis[:, 1] < 0.6)]
        assert len(low) >= 3
        assert np.abs(np.abs(low[:, 0]) - 0.2).max() < 0.02, key


def test_a_raised_paw_is_found_by_the_structure_and_the_mesh_still_fits():
    V, F = capsule_animal(raise_front_left=True)
    mesh = mesh_from_arrays(V, F)
    orient = detect_orientation(mesh)
    assert orient.describe() == "up +y, forward +z"
    est = estimate_targets(mesh, orient)
    paw = est.targets["front_paw_l"]
    # At the raised foot (its sole at y 0.37-0.53, z 0.95-1.15), not mirrored from the
    # other one (y 0, z 0.7); the paw sits on the leg's column just above the sole.
    assert paw[1] > 0.4 and paw[2] > 0.85
    assert est.targets["front_paw_r"][1] < 0.1
    fit = fit_auto(mesh, SK)  # not refused
    param_model(SK).validate(fit.params)


def test_several_parts_and_open_and_non_manifold_meshes_fit(models_dir):
    """The shapes that stop Pinocchio: a mesh in separate parts (legs not joined to the
    body), one with holes, one with a non-manifold fin; each fits with valid params."""
    V, F = capsule_animal()
    parts = mesh_from_arrays(np.concatenate([V, V + [0.0, 0.0, 0.0]]), np.concatenate([F, F[:50] + len(V)]))
    holed = mesh_from_arrays(V, F[40:])
    fin = mesh_from_arrays(np.concatenate([V, [[0, 1.35, 0], [0, 1.6, 0], [0, 1.35, 0.3]]]),
                           np.concatenate([F, [[len(V), len(V) + 1, len(V) + 2], [len(V), len(V) + 2, len(V) + 1]]]))
    for mesh in (parts, holed, fin):
        fit = fit_auto(mesh, SK)
        param_model(SK).validate(fit.params)
        assert np.isfinite(fit.skeleton.world_positions()).all()


def test_conditioned_constants_take_the_nearer_half_of_the_rigs():
    """Exact small case: four rigs, the landmarks' paw lift matches two of them; their medians win."""
    from quadrig.fit.calibrate import conditioned_constants

    rigs = [{"paw_lift": 0.01, "head_arc": 0.20}, {"paw_lift": 0.012, "head_arc": 0.22},
            {"paw_lift": 0.09, "head_arc": 0.30}, {"paw_lift": 0.10, "head_arc": 0.32}]
    c = conditioned_constants({"paw_lift": 0.095}, rigs)
    assert c.head_arc == pytest.approx(0.31) and c.paw_lift == pytest.approx(0.095)
    c = conditioned_constants({"paw_lift": 0.011}, rigs)
    assert c.head_arc == pytest.approx(0.21)
    # No key that every rig measures: all of them.
    assert conditioned_constants({"torso.pelvis.0": 0.5}, rigs) == calibrate_constants(rigs)
    with pytest.raises(ValueError, match="rigs: expected at least 2"):
        conditioned_constants({"paw_lift": 0.01}, rigs[:1])


def test_shared_rig_measures_are_the_rigs_own_and_give_the_defaults(models_dir):
    """fit/data/rig_measures.json is current (scripts/measure_rigs.py); its medians are DEFAULT_CONSTANTS (rounded)."""
    from quadrig.fit.calibrate import shared_rig_measures

    table = list(shared_rig_measures().values())
    assert len(table) == 12
    rel = "quaternius-husky/Husky"
    mesh = load_mesh(models_dir / f"{rel}.glb")
    o = detect_orientation(mesh)
    truth = {n: o.to_canonical(p) for n, p in load_landmarks(models_dir / f"{rel}.landmarks.json").items()}
    m = measure_constants(estimate_targets(mesh, o), truth)
    assert any(set(m) == set(r) and all(abs(m[k] - r[k]) < 1e-5 for k in m) for r in table)
    full = calibrate_constants(table)
    for group in ("torso", "spine", "leg"):
        for n, v in getattr(full, group).items():
            np.testing.assert_allclose(v, getattr(DEFAULT_CONSTANTS, group)[n], atol=0.01, err_msg=f"{group}.{n}")
    for f in ("head_arc", "neck_arc", "paw_lift"):
        assert getattr(full, f) == pytest.approx(getattr(DEFAULT_CONSTANTS, f), abs=0.01)


def test_landmarks_condition_the_constants_unless_no_rigs(models_dir):
    """With landmarks, the default rigs change the joints they do not name; rigs=() keeps `constants`."""
    rel = "quaternius-horse/Horse"
    mesh = load_mesh(models_dir / f"{rel}.glb")
    truth = load_landmarks(models_dir / f"{rel}.landmarks.json")
    six = {n: truth[n] for n in ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r", "head", "pelvis")}
    body = float(np.ptp(mesh.vertices @ detect_orientation(mesh).forward))
    rest = [n for n in truth if n not in six]

    def err(f):
        return np.mean([np.linalg.norm(f.skeleton.position(n) - truth[n]) for n in rest]) / body

    plain, conditioned = fit_auto(mesh, SK, landmarks=six, rigs=()), fit_auto(mesh, SK, landmarks=six)
    # The horse's paws sit at its fetlocks, as its series' rigs put them: their conventions place the rest.
    assert err(conditioned) < err(plain) - 0.005


def test_given_joints_replace_the_estimate_and_move_their_neighbours(models_dir):
    """estimate_targets(given=): a given pelvis and head are the targets, and the withers and
    neck base are placed from them (the spine chords), not from the estimated ones."""
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(mesh)
    base = estimate_targets(mesh, o)
    L = base.body_length
    given = {"pelvis": base.targets["pelvis"] + [0.0, 0.02 * L, -0.03 * L],
             "head": base.targets["head"] + [0.0, 0.02 * L, 0.0]}
    est = estimate_targets(mesh, o, given=given)
    for n, p in given.items():
        np.testing.assert_array_equal(est.targets[n], p)
    assert np.linalg.norm(est.targets["neck_base"] - base.targets["neck_base"]) > 1e-3 * L
    w = _on_spine(given["pelvis"], est.targets["neck_base"], *DEFAULT_CONSTANTS.spine["withers"])
    np.testing.assert_allclose(est.targets["withers"], w, atol=1e-9 * L)
    # Joints that depend on neither stay.
    for n in ("hip_l", "shoulder_r", "front_paw_l", "tail_base"):
        np.testing.assert_array_equal(est.targets[n], base.targets[n])
    # A given shoulder: its elbow and wrist at their fractions of its height. A given hip
    # moves neither knee nor hock: they sit where the leg's own shape puts them.
    sh = base.targets["shoulder_l"] + [0.0, 0.05 * L, 0.0]
    legs = estimate_targets(mesh, o, given={"shoulder_l": sh}).targets
    for n in ("elbow", "wrist"):
        assert legs[f"{n}_l"][1] == pytest.approx(DEFAULT_CONSTANTS.leg[n][0] * sh[1])
        np.testing.assert_array_equal(legs[f"{n}_r"], base.targets[f"{n}_r"])
    legs = estimate_targets(mesh, o, given={"hip_l": base.targets["hip_l"] + [0.0, 0.05 * L, 0.0]}).targets
    for n in ("knee_l", "hock_l"):
        np.testing.assert_array_equal(legs[n], base.targets[n])
    # A given paw: its leg's joints move sideways with it (towards the midline here, so they stay inside).
    paw = base.targets["front_paw_l"] - [0.01 * L, 0.0, 0.0]
    legs = estimate_targets(mesh, o, given={"front_paw_l": paw}).targets
    for n in ("shoulder_l", "elbow_l", "wrist_l"):
        np.testing.assert_allclose(legs[n], base.targets[n] - [0.01 * L, 0.0, 0.0], atol=1e-9 * L, err_msg=n)
    for n in ("shoulder_r", "elbow_r", "hip_l", "knee_l"):
        np.testing.assert_array_equal(legs[n], base.targets[n])


def test_rear_bend_finds_a_bent_back_contour_and_not_a_straight_one():
    """_rear_bend: the height of the back contour's point farthest behind its chord; None
    for a straight leg (its facets' noise well within the leg's radius) or too few rows."""
    from quadrig.fit.estimate_legs import _rear_bend

    y = np.linspace(0.0, 1.0, 11)
    # The contour runs back to y = 0.3, then forward (a hock 0.3 behind the chord, radius 0.1).
    rows = np.column_stack([y, np.zeros(11), np.zeros(11), np.full(11, 0.1), -0.3 + np.abs(y - 0.3) - 0.7 * y])
    assert _rear_bend(rows, above=-1.0) == pytest.approx(0.3)
    assert _rear_bend(rows, above=0.35) is None  # what is left above the bend is straight
    straight = rows.copy()
    straight[:, 4] = -0.5 * y + 0.02 * np.sin(7 * y)  # facets: 0.2 of the radius off a line
    assert _rear_bend(straight, above=-1.0) is None
    assert _rear_bend(rows[:2], above=-1.0) is None


def test_the_hock_sits_where_the_hind_leg_bends(models_dir):
    """On the rigs whose hind legs bend at the hock, the estimated hock is at the rig's hock
    height within 4 % of the body length (at a fixed fraction of the hip's height it was
    10 % off on the deer, whose hock sits high)."""
    for rel in ("quaternius-deer/Deer", "quaternius-husky/Husky", "fox/Fox"):
        mesh = load_mesh(models_dir / f"{rel}.glb")
        o = detect_orientation(mesh)
        est = estimate_targets(mesh, o)
        truth = load_landmarks(models_dir / f"{rel}.landmarks.json")
        for s in "lr":
            dy = est.targets[f"hock_{s}"][1] - o.to_canonical(truth[f"hock_{s}"])[1]
            assert abs(dy) < 0.04 * est.body_length, (rel, s, dy / est.body_length)
