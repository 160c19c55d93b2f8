"""Rigged GLB export: Khronos validator, Blender import and pose, artist-rig reading, ``quadrig rig``.

Models: Husky (Quaternius, CC0), Fox (mesh CC0 by PixelMannen, rig and animation CC BY
4.0 by @tomkranis), Spot (Keenan Crane, public domain), Shiba (zixisun02, CC BY 4.0);
see ../shared/models/*/SOURCE.txt.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from quadrig.pipeline import rig_mesh
from quadrig.io.gltf import GlbBuilder, write_rigged_glb, write_skeleton_glb
from quadrig.io.gltf_read import read_rig
from quadrig.io.mesh import load_mesh
from quadrig.skin import deform_lbs

from conftest import ROOT

BLENDER_CHECK = ROOT / "tools" / "blender_check.py"

MODELS = {
    "husky": "quaternius-husky/Husky.glb",
    "fox": "fox/Fox.glb",
    "spot": "spot-keenan-crane/spot_triangulated.obj",
    "shiba": "shiba-zixisun02/scene.gltf",
}


def _export(models_dir, tmp_path, key: str, mode: str = "auto"):
    mesh = load_mesh(models_dir / MODELS[key])
    res = rig_mesh(mesh, mode)
    out = tmp_path / f"{key}-{mode}.glb"
    write_rigged_glb(out, mesh, res.skeleton, res.weights, inputs=[mesh.path])
    return out, mesh, res


def _blender(blender_python, *args) -> dict:
    out = subprocess.run([str(blender_python), str(BLENDER_CHECK), *map(str, args)], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.split("@@JSON@@", 1)[1])


@pytest.mark.parametrize("key, mode", [("husky", "auto"), ("fox", "auto"), ("spot", "auto"), ("shiba", "auto"),
                                       ("husky", "keep-skeleton")])
def test_validator_reports_no_errors(models_dir, tmp_path, gltf_validator, key, mode):
    out, mesh, res = _export(models_dir, tmp_path, key, mode)
    report = gltf_validator(out)
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    # None expected either; a new warning should be looked at, not waved through.
    assert issues["numWarnings"] == 0, issues["messages"]
    info = report["info"]
    assert info["hasSkins"] and info["totalVertexCount"] == mesh.num_vertices
    assert info["maxInfluences"] <= 4
    assert info["hasTextures"] == (key in ("fox", "spot", "shiba"))
    assert info["materialCount"] == len({id(p.material) for p in mesh.parts if p.material is not None})


def test_read_back_what_was_written(models_dir, tmp_path):
    out, mesh, res = _export(models_dir, tmp_path, "fox")
    back = load_mesh(out)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-4 * np.ptp(mesh.vertices))
    np.testing.assert_allclose(back.uv, mesh.uv, atol=1e-6)
    rig = read_rig(out, back)
    assert rig.names == res.skeleton.names
    np.testing.assert_allclose(rig.bind_positions(), res.skeleton.world_positions(), atol=1e-4)
    assert rig.unmatched_vertices == 0
    np.testing.assert_allclose(rig.weights.dense(), res.weights.dense(), atol=1e-6)
    assert rig.clips == ()


def _pose(skeleton):
    """New local rotations for a few joints (glTF local frame), and the posed skeleton."""
    rot = {
        "shoulder_l": Rotation.from_euler("xz", [35, 10], degrees=True),
        "neck_base": Rotation.from_euler("yx", [25, -15], degrees=True),
        "hip_r": Rotation.from_euler("x", [-30], degrees=True),
        "tail_base": Rotation.from_euler("yz", [40, 20], degrees=True),
        "knee_l": Rotation.from_euler("x", [45], degrees=True),
    }
    q = skeleton.rotations.copy()
    out = {}
    for name, r in rot.items():
        j = skeleton.index(name)
        new = Rotation.from_quat(skeleton.rotations[j]) * r
        q[j] = new.as_quat()
        out[name] = [float(v) for v in q[j]]
    return out, skeleton.with_locals(rotations=q)


@pytest.mark.parametrize("key", ["husky", "fox"])
def test_blender_imports_and_poses_like_our_lbs(models_dir, tmp_path, blender_python, key):
    out, mesh, res = _export(models_dir, tmp_path, key)
    sk = res.skeleton
    rotations, posed = _pose(sk)
    pose_file = tmp_path / "pose.json"
    pose_file.write_text(json.dumps({"rotations": rotations}))
    doc = _blender(blender_python, "check", out, "--pose", pose_file)

    assert set(doc["bones"]) == set(sk.names)
    (bm,) = doc["meshes"]
    weighted = {sk.names[j] for j in np.unique(res.weights.indices[res.weights.weights > 0])}
    assert set(bm["weighted_groups"]) == weighted
    assert "ARMATURE" in bm["modifiers"]

    ours = deform_lbs(mesh.vertices, res.weights.dense(), posed.world_matrices(), np.linalg.inv(sk.world_matrices()))
    rest, blender_posed = np.array(bm["rest"]), np.array(bm["posed"])
    body = float(np.ptp(mesh.vertices, axis=0).max())
    d, idx = cKDTree(mesh.vertices).query(rest)
    assert d.max() <= 1e-5 * body  # Blender's vertices are ours (maybe reordered or merged)
    moved = np.linalg.norm(ours - mesh.vertices, axis=1).max()
    assert moved > 0.02 * body  # the pose really moves the mesh
    diff = np.linalg.norm(blender_posed - ours[idx], axis=1).max()
    assert diff <= 1e-4 * body, f"Blender vs our LBS: {diff / body:.2e} of body length"


def test_keep_skeleton_reweights_the_artist_rig(models_dir, tmp_path):
    out, mesh, res = _export(models_dir, tmp_path, "husky", "keep-skeleton")
    artist = read_rig(models_dir / MODELS["husky"], mesh, clips=False)
    assert set(res.skeleton.names) == set(artist.names)
    for name, p in zip(artist.names, artist.bind_positions()):
        np.testing.assert_allclose(res.skeleton.position(name), p, atol=1e-6)
    # Only the joints the artist weighted get weight (no IK or pole targets).
    ours = {res.skeleton.names[j] for j in np.unique(res.weights.indices[res.weights.weights > 0])}
    theirs = {n for n, d in zip(artist.names, artist.deforming()) if d}
    assert ours <= theirs and len(ours) >= 0.8 * len(theirs)


def test_artist_rig_bind_pose_and_clips(models_dir):
    path = models_dir / MODELS["husky"]
    mesh = load_mesh(path)
    rig = read_rig(path, mesh, fps=10)
    bind = json.loads(path.with_name("Husky.joints_bind.json").read_text())
    ref = {j["name"]: j["bind_position"] for j in bind["joints"]}
    for name, p in zip(rig.names, rig.bind_positions()):
        np.testing.assert_allclose(p, ref[name], atol=1e-4)
    assert rig.unmatched_vertices == 0
    np.testing.assert_allclose(deform_lbs(mesh.vertices, rig.weights.dense(), rig.T_bind, rig.inverse_bind),
                               mesh.vertices, atol=1e-9)
    assert len(rig.clips) == 12
    walk = next(c for c in rig.clips if c.name.endswith("Walk"))
    assert walk.T_world_joint.shape == (len(walk.times), rig.num_joints, 4, 4)
    assert walk.times[0] == 0 and walk.times[-1] == pytest.approx(1.0417, abs=1e-3)
    posed = deform_lbs(mesh.vertices, rig.weights.dense(), walk.T_world_joint[3], rig.inverse_bind)
    body = float(np.ptp(mesh.vertices, axis=0).max())
    # A walk keeps the dog's size and moves its legs.
    assert np.ptp(posed, axis=0).max() == pytest.approx(body, rel=0.15)
    assert np.linalg.norm(posed - mesh.vertices, axis=1).max() > 0.01 * body


def test_export_and_read_errors(models_dir, tmp_path):
    out, mesh, res = _export(models_dir, tmp_path, "husky")
    b = GlbBuilder()
    nodes = b.add_skeleton(res.skeleton)
    with pytest.raises(ValueError, match="inverse_bind: expected shape"):
        b.add_skinned_mesh(mesh, res.weights, nodes, np.eye(4)[None])
    bad = type(res.weights)(res.weights.indices[:10], res.weights.weights[:10], res.weights.num_influences)
    with pytest.raises(ValueError, match="weights: expected"):
        b.add_skinned_mesh(mesh, bad, nodes, np.linalg.inv(res.skeleton.world_matrices()))
    with pytest.raises(ValueError, match="weights: joint indices"):
        b.add_skinned_mesh(mesh, res.weights, nodes[:5], np.linalg.inv(res.skeleton.world_matrices())[:5])
    with pytest.raises(FileNotFoundError):
        read_rig(tmp_path / "missing.glb")
    write_skeleton_glb(tmp_path / "bare.glb", res.skeleton)
    with pytest.raises(ValueError, match="no skinned mesh"):
        read_rig(tmp_path / "bare.glb")
    with pytest.raises(ValueError, match="fps: expected"):
        read_rig(out, fps=0)
    with pytest.raises(TypeError, match="path: expected"):
        read_rig(3)
    with pytest.raises(ValueError, match="expected a skinned .glb or .gltf"):
        read_rig(models_dir / MODELS["spot"])
    with pytest.raises(ValueError, match="mode: expected"):
        rig_mesh(mesh, "magic")


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "quadrig", *map(str, args)], capture_output=True, text=True, timeout=600)


def test_rig_cli(models_dir, tmp_path, gltf_validator):
    src = models_dir / MODELS["husky"]
    out = tmp_path / "husky.glb"
    r = _cli("rig", src, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["mode"] == "auto" and doc["vertices"] == 3900 and doc["fallback_vertices"] == 0
    assert gltf_validator(out)["issues"]["numErrors"] == 0
    lm = src.with_name("Husky.landmarks.json")
    r = _cli("rig", src, "-o", tmp_path / "lm.glb", "--landmarks", lm)
    assert r.returncode == 0 and "landmarks" in r.stdout, r.stderr
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"format_version": 1, "params": {"scale": 3.0}}))
    r = _cli("rig", src, "-o", tmp_path / "p.glb", "--params", params, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["mode"] == "params"
    r = _cli("rig", src, "-o", tmp_path / "k.glb", "--keep-skeleton", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["joints"] == 49, r.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--keep-skeleton"], "expected a skinned .glb or .gltf"),
        (["-o", "x.obj"], "--out: expected a .glb"),
    ],
)
def test_rig_cli_errors(models_dir, tmp_path, args, message):
    src = models_dir / MODELS["spot"]
    full = ["rig", src] + (args if "-o" in args else ["-o", tmp_path / "o.glb", *args])
    r = _cli(*full)
    assert r.returncode == 2
    assert message in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "o.glb").exists()


def test_rig_cli_refuses_to_overwrite_input(tmp_path, models_dir):
    import shutil

    src = tmp_path / "Husky.glb"
    shutil.copy(models_dir / MODELS["husky"], src)
    before = src.read_bytes()
    r = _cli("rig", src, "-o", src)
    assert r.returncode == 2 and "also an input" in r.stderr
    assert src.read_bytes() == before


def test_clip_sampling_step_linear_cubic(tmp_path):
    """A two-joint rig whose child is animated with each glTF interpolation."""
    import pygltflib

    from quadrig.geometry import mesh_from_arrays
    from quadrig.skeleton import Skeleton
    from quadrig.skin import SkinWeights

    sk = Skeleton(("root", "tip"), (-1, 0), [[0, 0, 0], [0, 1, 0]], [[0, 0, 0, 1], [0, 0, 0, 1]])
    mesh = mesh_from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    w = SkinWeights(np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1, 1, 1, 1]]),
                    np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0], [1.0, 0, 0, 0]]), 2)
    b = GlbBuilder()
    nodes = b.add_skeleton(sk)
    b.add_skinned_mesh(mesh, w, nodes, np.linalg.inv(sk.world_matrices()))
    times = b.add_accessor(np.array([0.0, 1.0], np.float32), with_bounds=True)
    step = b.add_accessor(np.array([[0, 1, 0], [0, 3, 0]], np.float32))
    q1 = Rotation.from_euler("z", 90, degrees=True).as_quat()
    lin = b.add_accessor(np.array([[0, 0, 0, 1], q1], np.float32))
    # Cubic spline scale: (in-tangent, value, out-tangent) per key; zero tangents give smoothstep.
    cub = b.add_accessor(np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0], [0, 0, 0], [3, 3, 3], [0, 0, 0]], np.float32))
    samplers = [pygltflib.AnimationSampler(input=times, output=o, interpolation=i)
                for o, i in ((step, "STEP"), (lin, "LINEAR"), (cub, "CUBICSPLINE"))]
    channels = [pygltflib.AnimationChannel(sampler=k, target=pygltflib.AnimationChannelTarget(node=nodes[1], path=p))
                for k, p in enumerate(("translation", "rotation", "scale"))]
    b.gltf.animations.append(pygltflib.Animation(name="test", samplers=samplers, channels=channels))
    out = tmp_path / "anim.glb"
    b.write(out)
    rig = read_rig(out, load_mesh(out), fps=4)
    (clip,) = rig.clips
    np.testing.assert_allclose(clip.times, [0, 0.25, 0.5, 0.75, 1.0])
    T = clip.T_world_joint[:, 1]
    np.testing.assert_allclose(T[:, 1, 3], [1, 1, 1, 1, 3], atol=1e-6)  # STEP holds until the next key
    angles = Rotation.from_matrix(T[:, :3, :3] / np.linalg.norm(T[:, :3, 0], axis=1)[:, None, None]).as_euler("xyz")
    np.testing.assert_allclose(np.rad2deg(angles[:, 2]), [0, 22.5, 45, 67.5, 90], atol=1e-4)  # slerp
    s = np.linalg.norm(T[:, :3, 0], axis=1)
    u = clip.times
    np.testing.assert_allclose(s, 1 + 2 * (3 * u**2 - 2 * u**3), atol=1e-6)  # Hermite, zero tangents
