"""Files turned off the animal's axes (`quadrig.fit.align`): the mid-plane and floor are found, the fit is the same."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadrig.fit.align import AXIS_TOLERANCE, animal_axes, mirror_normal, turned_mesh
from quadrig.fit.auto import fit_auto
from quadrig.fit.orient import detect_orientation
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_orient_structure import _toy  # noqa: E402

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
    assert "(" in fit.orientation.describe()  # a turned file's axes are given as vectors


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
