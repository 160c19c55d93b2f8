"""Clips in glTF: 0 validator errors, Blender imports them as actions, `quadrig animate` end to end."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from quadrig import reference_skeleton
from quadrig.anim.frame import clip_to_file, to_canonical
from quadrig.anim.gait import generate_gait
from quadrig.anim.pose import poses_world
from quadrig.cli import main
from quadrig.ik import LEGS
from quadrig.io.bvh import read_bvh
from quadrig.io.gltf import GlbBuilder, write_skeleton_glb
from quadrig.io.gltf_anim import add_clips, add_clips_to_glb, read_glb_skeleton

ROOT = Path(__file__).resolve().parents[1]
SK = reference_skeleton()


def _errors(report: dict) -> list:
    return [m for m in report["issues"]["messages"] if m["severity"] == 0]


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def husky_animated(husky_rig, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("anim")
    a, b, c = d / "a.glb", d / "b.glb", d / "husky.anim.glb"
    assert main(["animate", str(husky_rig), "--gait", "walk", "--speed", "0.9", "--duration", "2", "-o", str(a)]) == 0
    assert main(["animate", str(a), "--gait", "trot", "--speed", "2.5", "--duration", "2", "-o", str(b)]) == 0
    assert main(["animate", str(b), "--gait", "gallop", "--speed", "5", "--duration", "2", "--name", "gallop",
                 "--in-place", "-o", str(c)]) == 0
    return c


def test_builder_clips_validate(gltf_validator, tmp_path):
    b = GlbBuilder()
    nodes = b.add_skeleton(SK)
    clips = [generate_gait(SK, g, v, 1.0, name=g).clip for g, v in (("walk", 0.8), ("trot", 2.0), ("bound", 3.0))]
    idx = add_clips(b, clips, dict(zip(SK.names, nodes)))
    assert idx == [0, 1, 2]
    path = tmp_path / "dog.glb"
    b.write(path)
    report = gltf_validator(path)
    assert _errors(report) == []
    doc = pygltflib.GLTF2.load(str(path))
    assert [a.name for a in doc.animations] == ["walk", "trot", "bound"]
    ch = doc.animations[0].channels
    assert {c.target.path for c in ch} == {"translation", "rotation"}
    # One shared input accessor per clip, with min/max.
    inputs = {s.input for s in doc.animations[0].samplers}
    assert len(inputs) == 1 and doc.accessors[inputs.pop()].max[0] == pytest.approx(1.0)


def test_rigged_glb_with_clips_validates_and_keeps_the_rig(husky_rig, husky_animated, gltf_validator):
    report = gltf_validator(husky_animated)
    assert _errors(report) == []
    src = pygltflib.GLTF2.load(str(husky_rig))
    out = pygltflib.GLTF2.load(str(husky_animated))
    assert [a.name for a in out.animations] == ["walk", "trot", "gallop"]
    assert len(out.skins) == len(src.skins) == 1 and out.skins[0].joints == src.skins[0].joints
    # The original accessors and their bytes are untouched.
    sb, ob = src.binary_blob(), out.binary_blob()
    for i, acc in enumerate(src.accessors):
        v = src.bufferViews[acc.bufferView]
        w = out.bufferViews[out.accessors[i].bufferView]
        assert sb[v.byteOffset:v.byteOffset + v.byteLength] == ob[w.byteOffset:w.byteOffset + w.byteLength]


def test_animate_never_touches_its_input(husky_rig, tmp_path):
    before = _sha(husky_rig)
    assert main(["animate", str(husky_rig), "--gait", "trot", "--duration", "1", "-o", str(tmp_path / "o.glb")]) == 0
    assert _sha(husky_rig) == before
    assert main(["animate", str(husky_rig), "--gait", "trot", "-o", str(husky_rig)]) == 2
    assert _sha(husky_rig) == before


def test_clips_play_back_in_the_file_frame(husky_rig):
    """The file's root transform (the mesh placement) is kept: the clip starts where the bind pose stands."""
    glb = read_glb_skeleton(husky_rig)
    skel, frame = to_canonical(glb.skeleton)
    res = generate_gait(skel, "walk", 0.9, 1.0)
    clip = clip_to_file(res.clip, frame, skel.names[0])
    poses = clip.sample(glb.skeleton)
    _, P = poses_world(glb.skeleton, poses)
    rest = glb.skeleton
    d = poses.translations[0, 0] - rest.translations[0]
    up, side = frame.R_file_canon[:, 1], frame.R_file_canon[:, 0]
    assert np.linalg.norm(d - (d @ up) * up - (d @ side) * side) < 1e-9  # only heave and sway
    # Planted paws lie on the bind pose's ground plane, in the file frame, in every frame.
    paws = [rest.index(v[3]) for v in LEGS.values()]
    height = (P[:, paws] - frame.origin) @ frame.R_file_canon[:, 1]
    assert np.abs(height[res.contact]).max() < 1e-9
    assert height.min() > -1e-9
    # The walk heads along the file's forward axis.
    fwd = (P[-1, 0] - P[0, 0]) @ frame.R_file_canon[:, 2]
    assert fwd == pytest.approx(0.9, rel=0.01)


def test_blender_imports_the_actions(husky_animated, blender_python):
    script = ROOT / "tools" / "blender_actions_check.py"
    out = subprocess.run([str(blender_python), str(script), str(husky_animated), "--sample", "trot:0.5"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout.split("@@JSON@@\n", 1)[1])
    names = [a["name"] for a in doc["actions"]]
    for clip in ("walk", "trot", "gallop"):
        assert any(n == clip or n.startswith(clip + "_") for n in names), names
    assert all(a["fcurves"] > 0 for a in doc["actions"])
    assert doc["bones"] == read_glb_skeleton(husky_animated).skeleton.num_joints
    # Blender's playback of the trot at 0.5 s matches quadrig's forward kinematics.
    glb = read_glb_skeleton(husky_animated)
    gltf = pygltflib.GLTF2.load(str(husky_animated))
    trot = _clip_from_file(gltf, glb, "trot")
    _, P = poses_world(glb.skeleton, trot.sample(glb.skeleton, [0.5]))
    heads = doc["samples"][0]["heads"]
    size = np.ptp(glb.skeleton.world_positions(), axis=0).max()
    err = max(np.linalg.norm(np.array(heads[n]) - P[0, glb.skeleton.index(n)]) for n in heads)
    assert err < 1e-3 * size


def _clip_from_file(gltf, glb, name):
    """Read one animation back as a Clip (for comparing playback)."""
    from quadrig.anim.clip import Clip, Track

    blob = gltf.binary_blob()
    node_name = {v: k for k, v in glb.nodes.items()}

    def arr(i, k):
        acc = gltf.accessors[i]
        v = gltf.bufferViews[acc.bufferView]
        a = np.frombuffer(blob, np.float32, acc.count * k, v.byteOffset + (acc.byteOffset or 0))
        return a.reshape(acc.count, k).astype(np.float64) if k > 1 else a.astype(np.float64)

    anim = next(a for a in gltf.animations if a.name == name)
    tracks = []
    for ch in anim.channels:
        s = anim.samplers[ch.sampler]
        k = 3 if ch.target.path == "translation" else 4
        vals = arr(s.output, k)
        if k == 4:
            vals /= np.linalg.norm(vals, axis=1, keepdims=True)
        tracks.append(Track(node_name[ch.target.node], ch.target.path, arr(s.input, 1), vals))
    return Clip(name, float(max(t.times[-1] for t in tracks)), tuple(tracks))


def test_cli_animate_outputs(tmp_path, capsys):
    rig = tmp_path / "dog.glb"
    write_skeleton_glb(rig, SK)
    out, bvh, png = tmp_path / "out.glb", tmp_path / "out.bvh", tmp_path / "feet.png"
    np.savez(tmp_path / "ground.npz", x=np.linspace(-3, 3, 61), z=np.linspace(-3, 12, 151),
             heights=0.02 * np.sin(np.linspace(0, 20, 151))[:, None] * np.ones(61))
    argv = ["animate", str(rig), "--gait", "trot", "--speed", "1.5", "--duration", "3", "--path", "circle:2.5",
            "--terrain", str(tmp_path / "ground.npz"), "--fps", "50", "-o", str(out), "--bvh", str(bvh),
            "--footfall", str(png), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    m = doc["metrics"]
    assert doc["gait"] == "trot" and m["frames"] == 151 and m["fps"] == pytest.approx(50)
    assert m["penetration_per_leg_length"] <= 0.005
    assert m["foot_skating_per_hip_height"] <= 0.0005
    want = {"LH": doc["duty_factor"], "RH": doc["duty_factor"], "LF": doc["duty_factor_fore"],
            "RF": doc["duty_factor_fore"]}
    assert all(abs(m["duty_factor"][k] - want[k]) <= 0.03 for k in m["duty_factor"])
    assert doc["slowed_by_reach"] is False
    data = read_bvh(bvh)
    assert data.num_frames == 151 and len(data.names) == SK.num_joints
    assert png.stat().st_size > 0
    # Automatic gait over a speed ramp names every gait used.
    assert main(["animate", str(rig), "--speed", "0.6:6", "--duration", "6", "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["gaits_used"] == ["rotary_gallop", "trot", "walk"]


def test_cli_animate_warns_in_one_line_when_the_clip_is_slowed(tmp_path, capsys):
    rig, out = tmp_path / "rig.glb", tmp_path / "out.glb"
    write_skeleton_glb(rig, SK)
    # A walk at 4 units/s needs a stance beyond the reference legs' reach.
    assert main(["animate", str(rig), "--gait", "walk", "--speed", "4", "--duration", "1", "-o", str(out),
                 "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["slowed_by_reach"] is True
    lines = cap.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("quadrig animate: warning: the legs cannot reach the walk stride")


def test_cli_animate_names_a_file_without_quadrig_joints(tmp_path, capsys):
    other = tmp_path / "artist.glb"
    from quadrig.skeleton import Skeleton

    write_skeleton_glb(other, Skeleton(("a", "b"), (-1, 0), np.array([[0, 0, 0], [0, 1, 0.0]]),
                                       np.tile([0, 0, 0, 1.0], (2, 1))))
    assert main(["animate", str(other), "-o", str(tmp_path / "o.glb")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "artist.glb" in err and "quadrig rig" in err and "(18 of the 18" in err
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.parametrize("argv, match", [
    (["--gait", "moonwalk"], "gait: expected one of"),
    (["--speed", "fast"], "--speed"),
    (["--speed", "-1"], "--speed"),
    (["--path", "spiral"], "path: unknown kind"),
    (["--terrain", "/nonexistent.npz"], "terrain file"),
    (["--duration", "0"], "duration"),
    (["--look-at", "1,2"], "--look-at"),
    (["--look-at", "a,b,c"], "--look-at"),
])
def test_cli_animate_errors(tmp_path, capsys, argv, match):
    rig = tmp_path / "dog.glb"
    write_skeleton_glb(rig, SK)
    assert main(["animate", str(rig), "-o", str(tmp_path / "o.glb"), *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not (tmp_path / "o.glb").exists()


def test_glb_reading_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        read_glb_skeleton(tmp_path / "missing.glb")
    txt = tmp_path / "fake.glb"
    txt.write_text("hello")
    with pytest.raises(ValueError, match="not a binary glTF"):
        read_glb_skeleton(txt)
    # A GLB without quadrig's joint names cannot be animated.
    from quadrig.skeleton import Skeleton

    other = Skeleton(("a", "b"), (-1, 0), np.array([[0, 0, 0], [0, 1, 0.0]]), np.tile([0, 0, 0, 1.0], (2, 1)))
    path = tmp_path / "other.glb"
    write_skeleton_glb(path, other)
    with pytest.raises(ValueError, match="missing joint"):
        to_canonical(read_glb_skeleton(path).skeleton)
    # Clip names must be new, and clip joints must exist in the file.
    dog = tmp_path / "dog.glb"
    write_skeleton_glb(dog, SK)
    clip = generate_gait(SK, "trot", 1.0, 0.5).clip
    add_clips_to_glb(dog, [clip], tmp_path / "one.glb")
    with pytest.raises(ValueError, match="already in the file"):
        add_clips_to_glb(tmp_path / "one.glb", [clip], tmp_path / "two.glb")
    with pytest.raises(ValueError, match="have no node"):
        add_clips_to_glb(path, [clip], tmp_path / "three.glb")
    with pytest.raises(TypeError, match="joint_nodes"):
        add_clips(GlbBuilder(), [clip], [0, 1])


def test_real_model_fox(models_dir, gltf_validator, tmp_path, capsys):
    """The glTF sample Fox (mesh CC0 by PixelMannen; rig and animation CC BY 4.0 by tomkranis)."""
    fox = models_dir / "fox" / "Fox.glb"
    rig, out = tmp_path / "fox.rig.glb", tmp_path / "fox.anim.glb"
    assert main(["rig", str(fox), "-o", str(rig)]) == 0
    capsys.readouterr()
    assert main(["animate", str(rig), "--gait", "trot", "--speed", "150", "--units-per-metre", "100",
                 "--duration", "2", "-o", str(out), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["metrics"]
    assert m["residual"] < 1e-6 * m["hip_height"]
    assert m["foot_skating_per_hip_height"] <= 0.0005
    assert _errors(gltf_validator(out)) == []
