"""Files turned off the animal's axes (`quadrig.fit.align`): the mid-plane and floor are found, the fit is the same."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadrig.fit.align import AXIS_TOLERANCE, animal_axes, mirror_normal, support_margin, turned_mesh
from quadrig.fit.auto import fit_auto
from quadrig.fit.orient import detect_orientation
from quadrig.fit.orient_confirm import WARN_BELOW
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_orient_structure import _toy  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)

rotations = st.integers(0, 2**31 - 1).map(lambda seed: Rotation.random(random_state=seed).as_matrix())


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


@settings(max_examples=15, deadline=None)
@given(rotations)
def test_mirror_normal_of_a_turned_mirrored_point_set(R):
    rng = np.random.default_rng(3)
    half = rng.random((1500, 3)) * [1.0, 2.0, 3.0] + [0.2, 0.0, 0.0]
    P = np.concatenate([half, half * [-1, 1, 1] + [1.4, 0, 0]])  # mirrored about x = 0.7
    rng.shuffle(P)
    n, cost, plane = mirror_normal(P @ R.T)
    truth = R @ [1.0, 0.0, 0.0]
    off = min(_angle(n, truth), _angle(-n, truth))
    if np.abs(n).max() == 1.0:  # a file axis is kept when the plane lies within the tolerance of it
        assert off <= AXIS_TOLERANCE
    else:
        assert off < 0.5
        assert plane * np.sign(n @ truth) == pytest.approx(0.7, abs=0.01)


def test_a_file_on_the_animal_axes_is_not_turned():
    V, F = _toy()
    assert animal_axes(mesh_from_arrays(V, F)) is None


@settings(max_examples=8, deadline=None)
@given(rotations)
def test_a_toy_turned_any_way_is_turned_back_upright(R):
    V, F = _toy()
    mesh = mesh_from_arrays(V @ R.T, F)
    turn = animal_axes(mesh)
    up, forward = R @ [0.0, 1.0, 0.0], R @ [0.0, 0.0, 1.0]
    if turn is None:  # R keeps the mid-plane on a file axis (a pitch alone is not turned back)
        assert np.abs(R[:, 0]).max() > np.cos(np.radians(AXIS_TOLERANCE))
        return
    o = detect_orientation(turned_mesh(mesh, turn.R))
    assert _angle(turn.R.T @ o.up, up) < 2.0
    assert _angle(turn.R.T @ o.forward, forward) < 2.0
    assert 0.0 <= turn.margin <= 1.0


def test_shared_files_are_not_turned(models_dir):
    files = sorted(p for p in models_dir.glob("*/*") if p.suffix.lower() in (".glb", ".gltf", ".obj"))
    assert len(files) >= 17
    for path in files:
        assert animal_axes(load_mesh(path)) is None, path.name


@pytest.mark.parametrize("seed", [1, 2])
def test_a_turned_model_is_fitted_as_the_upright_one(models_dir, seed):
    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    upright = fit_auto(mesh)
    R = Rotation.random(random_state=seed).as_matrix()
    fit = fit_auto(turned_mesh(mesh, R))
    L = float(np.ptp(mesh.vertices, axis=0).max())
    J0, J = upright.skeleton.world_positions(), fit.skeleton.world_positions() @ R
    assert np.linalg.norm(J - J0, axis=1).max() < 0.005 * L
    assert _angle(fit.orientation.up, R @ upright.orientation.up) < 1.0
    assert _angle(fit.orientation.forward, R @ upright.orientation.forward) < 1.0
    # The frames agree: the standing skeleton's paws are on the canonical floor.
    paws = fit.orientation.to_canonical(np.array([fit.skeleton.position(n) for n in
                                                  ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r")]))
    paws0 = upright.orientation.to_canonical(np.array([upright.skeleton.position(n) for n in
                                                       ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r")]))
    assert np.allclose(paws[:, 1], paws0[:, 1], atol=0.005 * L)
    # A turned file's axes are given as directions that --up/--forward read back.
    assert fit.orientation.describe().count(",") == 5


def test_cli_rig_of_a_turned_file_is_valid_and_in_its_frame(models_dir, tmp_path, gltf_validator):
    import trimesh

    from quadrig.cli import main
    from quadrig.io.gltf_anim import read_glb_skeleton

    mesh = load_mesh(models_dir / "fox" / "Fox.glb")
    R = Rotation.from_euler("xyz", [25.0, 40.0, -15.0], degrees=True).as_matrix()
    joints = {}
    for name, M in (("upright", np.eye(3)), ("turned", R)):
        src = tmp_path / f"fox_{name}.obj"
        trimesh.Trimesh(np.asarray(mesh.vertices) @ M.T, mesh.faces, process=False).export(src)
        out = tmp_path / f"fox_{name}.glb"
        assert main(["rig", str(src), "-o", str(out)]) == 0
        assert gltf_validator(out)["issues"]["numErrors"] == 0
        joints[name] = read_glb_skeleton(out).skeleton.world_positions()
    # The turned file's rig is the upright one's turned with it: written in the file's own frame.
    L = float(np.ptp(mesh.vertices, axis=0).max())
    assert np.linalg.norm(joints["turned"] @ R - joints["upright"], axis=1).max() < 0.005 * L


def test_support_margin_of_a_box_is_its_half_length_over_its_half_height():
    # A solid box 6 long (z) and 2 high (y): centroid 3 from either end of its floor face, 1 up.
    P = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 2, 21), np.linspace(0, 6, 61)), -1).reshape(-1, 3)
    assert support_margin(P, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])) == pytest.approx(3.0)
    # Lying on its end face (up +z): the centroid 1 from the floor face's ends (y in [0, 2]), 3 up.
    assert support_margin(P, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0 / 3.0)


def test_support_margin_is_negative_when_the_body_overhangs_its_contacts():
    rng = np.random.default_rng(1)
    post = rng.random((300, 3)) * [0.2, 1.0, 0.2]  # a thin post at z in [0, 0.2]
    body = rng.random((3000, 3)) * [1.0, 0.5, 3.0] + [0.0, 1.0, 0.0]  # a slab on it reaching to z = 3
    m = support_margin(np.concatenate([post, body]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    assert m < 0


@settings(max_examples=10, deadline=None)
@given(rotations, st.floats(1e-3, 1e3))
def test_support_margin_turns_and_scales_with_the_body(R, s):
    V, F = _toy()
    from quadrig.fit.orient import surface_samples

    P = surface_samples(V, F, 3000)
    up, fw = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    m = support_margin(P, up, fw)
    assert m > 0.5  # four legs under a level trunk
    assert support_margin(s * P @ R.T, R @ up, R @ fw) == pytest.approx(m, rel=1e-6)


@pytest.mark.parametrize("model", ["quaternius-farm-horse", "quaternius-farm-pug", "quaternius-farm-sheep",
                                   "quaternius-farm-zebra", "quaternius-husky"])
def test_a_turned_sitting_animal_gets_its_floor_or_a_low_margin(models_dir, model):
    rig = variants.load_rig(next((models_dir / model).glob("*.glb")))
    v = variants.posed(rig, ["sitting"])[0]
    for seed in (3, 4):
        tv = variants.turned(v, Rotation.random(random_state=seed).as_matrix())
        turn = animal_axes(mesh_from_arrays(tv.vertices, tv.faces))
        # A sitting animal tilted onto a standing-like floor would topple off it: no sure floor.
        assert _angle(turn.R[1], tv.up) < 10.0 or turn.margin < WARN_BELOW, seed


def test_directions_parse_as_unit_vectors_and_bad_ones_name_the_argument():
    from quadrig.geometry import parse_axis

    np.testing.assert_allclose(parse_axis(" 0, 3,4 ", "up"), [0.0, 0.6, 0.8])
    np.testing.assert_array_equal(parse_axis("0,-2,0", "up"), [0.0, -1.0, 0.0])
    np.testing.assert_allclose(parse_axis("1e308,1e308,0", "up"), [2 ** -0.5, 2 ** -0.5, 0.0])
    for bad in ("1,2", "1,2,3,4", "a,b,c", "0,0,0", "nan,1,0", "inf,0,0", ""):
        with pytest.raises(ValueError, match="^up: expected"):
            parse_axis(bad, "up")


@settings(max_examples=20, deadline=None)
@given(rotations)
def test_directions_name_and_read_back(R):
    from quadrig.fit.orient import direction_name, given_axes
    from quadrig.geometry import parse_axis

    for v in R:
        assert _angle(parse_axis(direction_name(v)), v) < 0.01
    u, f = given_axes(direction_name(R[1]), direction_name(R[2] + 0.2 * R[1]))  # forward made ⟂ up
    assert abs(u @ f) < 1e-12 and _angle(f, R[2]) < 0.01


def test_given_axes_refuse_a_lone_direction_or_parallel_ones():
    from quadrig.fit.orient import given_axes

    with pytest.raises(ValueError, match="^up: a direction off the file axes .* needs forward"):
        given_axes("0,0.8,0.6", None)
    with pytest.raises(ValueError, match="^forward: a direction off the file axes .* needs up"):
        given_axes(None, "0.6,0,0.8")
    with pytest.raises(ValueError, match="two different axes"):
        given_axes("0,0.8,0.6", "0,0.6,0.8")
    assert given_axes("+y", None)[1] is None  # an axis alone: the other is detected


def test_cli_fit_with_directions_is_the_upright_fit_turned(models_dir, tmp_path, capsys):
    import json

    import trimesh

    from quadrig.cli import main

    mesh = load_mesh(models_dir / "fox" / "Fox.glb")
    R = Rotation.from_euler("xyz", [25.0, 40.0, -15.0], degrees=True).as_matrix()
    docs = {}
    for name, M, axes in (("upright", np.eye(3), ["--up=+y", "--forward=+z"]),
                          ("turned", R, [f"--up={','.join(map(str, R[:, 1]))}",
                                         f"--forward={','.join(map(str, R[:, 2]))}"])):
        src = tmp_path / f"fox_{name}.obj"
        trimesh.Trimesh(np.asarray(mesh.vertices) @ M.T, mesh.faces, process=False).export(src)
        capsys.readouterr()
        assert main(["fit", str(src), *axes, "--json"]) == 0
        out, err = capsys.readouterr()
        assert "orientation unsure" not in err  # given axes are certain
        assert json.loads(out)["orientation_confidence"] == 1.0
        docs[name] = json.loads(out)["joints"]
    L = float(np.ptp(mesh.vertices, axis=0).max())
    J0 = np.array([docs["upright"][n] for n in docs["upright"]])
    J = np.array([docs["turned"][n] for n in docs["upright"]]) @ R  # the turned file's joints turned back
    # (Not bit-identical: the side views' grids and the solver see the vertices rounded differently.)
    assert np.linalg.norm(J - J0, axis=1).max() < 0.01 * L, sorted(zip(np.linalg.norm(J - J0, axis=1), docs["upright"]))[-3:]


@pytest.mark.parametrize("axes,match", [
    (["--up=1,2"], "up: expected one of +x, -x, +y, -y, +z, -z or a direction"),
    (["--up=0,0,0", "--forward=+z"], "up: expected a direction of finite non-zero length"),
    (["--forward=0,0.8,0.6"], "forward: a direction off the file axes (0.0000,0.8000,0.6000) needs up given too"),
    (["--up=0,0.8,0.6", "--forward=0,0.7,0.7"], "up, forward: expected two different axes"),
])
def test_cli_bad_directions_exit_non_zero_with_one_line(models_dir, tmp_path, capsys, axes, match):
    from quadrig.cli import main

    for cmd in ("fit", "rig"):
        out = tmp_path / f"{cmd}.glb"
        capsys.readouterr()
        assert main([cmd, str(models_dir / "quaternius-husky" / "Husky.glb"), "-o", str(out), *axes]) != 0
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and match in err, err
        assert not out.exists()


def test_a_turned_sitting_sheep_is_fitted_right_or_warned(models_dir):
    # End to end: what the CLI prints for a turned sitting animal tilted onto a standing-like floor.
    from quadrig.fit.orient_confirm import orientation_warning

    rig = variants.load_rig(next((models_dir / "quaternius-farm-sheep").glob("*.glb")))
    tv = variants.turned(variants.posed(rig, ["sitting"])[0], Rotation.random(random_state=3).as_matrix())
    o = fit_auto(mesh_from_arrays(tv.vertices, tv.faces)).orientation
    assert (_angle(o.up, tv.up) < 10.0 and o.forward @ tv.forward > 0.5) or orientation_warning(o) is not None


@pytest.mark.parametrize("yaw,up", [(30.0, "+y"), (-70.0, "+y"), (None, None)])
def test_up_alone_finds_the_mid_plane_about_it(models_dir, yaw, up):
    """A scan whose up is known but yawed any way about it: --up alone is enough."""
    from quadrig.fit.align import given_turn
    from quadrig.fit.orient import direction_name

    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    upright = fit_auto(mesh)
    R = (Rotation.from_euler("y", yaw, degrees=True) if yaw is not None else
         Rotation.random(random_state=7)).as_matrix()
    turned = turned_mesh(mesh, R)
    up = up or direction_name(R[:, 1])
    assert given_turn(mesh, "+y", None) is None  # on its axes: the file-axis detection as before
    fit = fit_auto(turned, up=up)
    L = float(np.ptp(mesh.vertices, axis=0).max())
    J0, J = upright.skeleton.world_positions(), fit.skeleton.world_positions() @ R
    assert np.linalg.norm(J - J0, axis=1).max() < 0.01 * L
    assert _angle(fit.orientation.forward, R @ upright.orientation.forward) < 1.0
