"""Keyframed IK targets (paper §3.3): the JSON spec is validated, interpolated, solved and baked."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig import reference_skeleton
from quadrig.anim.keys import bake_keys, keys_from_json, load_keys
from quadrig.anim.pose import poses_world
from quadrig.cli import main
from quadrig.ik import LEGS

SK = reference_skeleton()
P0 = SK.world_positions()
PAWS = [SK.index(v[3]) for v in LEGS.values()]

SPEC = {
    "format_version": 1,
    "name": "reach",
    "fps": 30,
    "interpolation": "smooth",
    "body": [{"time": 0.0}, {"time": 1.0, "offset": [0.0, -0.05, 0.03], "rotation": [-6.0, 10.0, 0.0]},
             {"time": 2.0}],
    "paws": {
        "LF": [{"time": 0.0, "position": [0.095, 0.0, 0.19]}, {"time": 0.5, "position": [0.095, 0.12, 0.26]},
               {"time": 1.0, "position": [0.1, 0.0, 0.3]}],
        "hind_paw_r": [{"time": 0.2, "position": [-0.085, 0.0, -0.22]}, {"time": 1.5, "position": [-0.1, 0.06, -0.2]}],
    },
    "look_at": [{"time": 0.0, "position": [0.0, 0.7, 2.0]}, {"time": 2.0, "position": [1.2, 0.4, 1.0]}],
}


def test_keys_bake_solves_every_frame():
    spec = keys_from_json(SPEC)
    assert spec.name == "reach" and spec.duration == 2.0 and set(spec.paws) == {"LF", "RH"}
    res = bake_keys(SK, spec)
    assert res.clip.name == "reach" and res.times.size == 61
    assert res.reached is True and res.paw_reached.all() and res.look_reached.all() and res.residual < 1e-9
    _, P = poses_world(SK, res.clip.sample(SK))
    np.testing.assert_allclose(P[:, PAWS], res.paw_targets, atol=1e-9)
    # Keys are met at their times; unkeyed paws stay planted where they stand.
    k = int(0.5 * 30)
    np.testing.assert_allclose(P[k, SK.index("front_paw_l")], [0.095, 0.12, 0.26], atol=1e-9)
    for leg in ("LH", "RF"):
        j = SK.index(LEGS[leg][3])
        np.testing.assert_allclose(P[:, j], np.broadcast_to(P0[j], (61, 3)), atol=1e-9)
    # Before its first key a paw holds it (RH's first key is at 0.2 s).
    np.testing.assert_allclose(P[:6, SK.index("hind_paw_r")], np.broadcast_to([-0.085, 0.0, -0.22], (6, 3)),
                               atol=1e-9)
    # The body key: root offset and pelvis turn at t = 1 s.
    poses = res.clip.sample(SK, [1.0])
    np.testing.assert_allclose(poses.translations[0, 0], [0.0, -0.05, 0.03], atol=1e-9)
    R = Rotation.from_quat(poses.rotations[0, SK.index("pelvis")]).as_euler("YXZ", degrees=True)
    np.testing.assert_allclose(R, [10.0, -6.0, 0.0], atol=1e-6)
    # The head looks at its target.
    h, n = SK.index("head"), SK.index("nose")
    aim = P[-1, n] - P[-1, h]
    want = np.array([1.2, 0.4, 1.0]) - P[-1, h]
    assert np.degrees(np.arccos(aim @ want / np.linalg.norm(aim) / np.linalg.norm(want))) < 0.1


def test_linear_interpolation_and_fps_override():
    doc = dict(SPEC, interpolation="linear")
    del doc["look_at"]
    res = bake_keys(SK, keys_from_json(doc), fps=20)
    assert res.times.size == 41 and res.look_reached is None
    # Halfway between two linear keys the target is their midpoint.
    mid = 0.5 * (np.array([0.095, 0.0, 0.19]) + np.array([0.095, 0.12, 0.26]))
    np.testing.assert_allclose(res.paw_targets[5, 1], mid, atol=1e-12)


def test_unreachable_key_is_flagged_not_raised():
    doc = {"paws": {"LH": [{"time": 0, "position": [0.085, 0.0, -0.22]}, {"time": 1, "position": [0.085, 0.0, 1.5]}]}}
    res = bake_keys(SK, keys_from_json(doc))
    assert res.paw_reached[0, 0] and not res.paw_reached[-1, 0]
    # The whole bake is flagged, and the residual is the worst paw's distance from its key.
    assert res.reached is False and res.residual == pytest.approx(res.paw_residual[:, 0].max()) and res.residual > 0.1


@pytest.mark.parametrize("doc, match", [
    ([], "top level"),
    ({"paws": {}, "speed": 3}, r"unknown field\(s\) \['speed'\]"),
    ({"format_version": 2}, "format_version"),
    ({"fps": 0, "duration": 1}, "keys.fps"),
    ({"fps": "30", "duration": 1}, "keys.fps"),
    ({"interpolation": "cubic", "duration": 1}, "interpolation"),
    ({"name": "", "duration": 1}, "keys.name"),
    ({"duration": -1}, "keys.duration"),
    ({"paws": {"LH": [{"time": 0, "position": [0, 0, 0]}]}}, "duration"),
    ({"paws": {"XX": [{"time": 0, "position": [0, 0, 0]}]}}, "unknown leg 'XX'"),
    ({"paws": {"LF": [{"time": 0, "position": [0, 0, 0]}], "front_paw_l": [{"time": 1, "position": [0, 0, 0]}]}},
     "keyed twice"),
    ({"paws": {"LH": []}}, r"keys.paws.LH: expected a non-empty list"),
    ({"paws": {"LH": [{"position": [0, 0, 0]}]}}, r"keys.paws.LH\[0\]: missing 'time'"),
    ({"paws": {"LH": [{"time": 0}]}}, r"keys.paws.LH\[0\]: missing 'position'"),
    ({"paws": {"LH": [{"time": 0, "position": [0, 0]}]}}, r"keys.paws.LH\[0\].position: expected a list of 3"),
    ({"paws": {"LH": [{"time": 0, "position": [0, "a", 0]}]}}, r"position\[1\]: expected a finite number"),
    ({"paws": {"LH": [{"time": 1, "position": [0, 0, 0]}, {"time": 0.5, "position": [0, 0, 0]}]}},
     r"keys.paws.LH\[1\].time: key times must increase"),
    ({"paws": {"LH": [{"time": -1, "position": [0, 0, 0]}]}}, "seconds >= 0"),
    ({"body": [{"time": 0, "offset": [0, 0, 0], "spin": 3}]}, r"keys.body\[0\]: unknown field"),
    ({"look_at": [{"time": 0, "position": [0, 0, "x"]}], "duration": 1}, r"keys.look_at\[0\].position\[2\]"),
    ({"paws": []}, "keys.paws: expected an object"),
    ({"tail": [{"time": 0}]}, r"keys.tail\[0\]: missing 'position'"),
])
def test_bad_specs_give_clear_errors(doc, match):
    with pytest.raises(ValueError, match=match):
        keys_from_json(doc)


def test_load_keys_files(tmp_path):
    good = tmp_path / "reach.json"
    good.write_text(json.dumps({k: v for k, v in SPEC.items() if k != "name"}))
    assert load_keys(good).name == "reach"  # the file stem
    bad = tmp_path / "bad.json"
    bad.write_text("{ nope")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_keys(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_keys(tmp_path / "missing.json")
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"fps": -3}))
    with pytest.raises(ValueError, match=r"wrong.json: keys.fps"):
        load_keys(wrong)
    with pytest.raises(TypeError, match="spec"):
        bake_keys(SK, SPEC)


def test_cli_keys(tmp_path, capsys):
    from quadrig.io.gltf import write_skeleton_glb

    rig = tmp_path / "dog.glb"
    write_skeleton_glb(rig, SK)
    spec = tmp_path / "reach.json"
    spec.write_text(json.dumps(SPEC))
    out = tmp_path / "out.glb"
    assert main(["animate", str(rig), "--keys", str(spec), "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["source"] == "keys" and doc["clip"] == "reach" and doc["metrics"]["residual"] < 1e-6
    assert doc["reached"] is True and doc["residual"] < 1e-9 and doc["metrics"]["reached"] is True
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"paws": {"LH": [{"time": 0}]}}))
    assert main(["animate", str(rig), "--keys", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "missing 'position'" in err and err.count("\n") == 1


def test_tail_keys_pull_the_tip_with_fabrik():
    from quadrig import apply_params, rest_params

    tips = [apply_params(SK, rest_params(SK).replace(tail_curl=c)).position("tail_tip") for c in (1.0, 0.3, -0.6)]
    doc = {"fps": 20, "tail": [{"time": 0.5 * k, "position": [float(v) for v in p]} for k, p in enumerate(tips)]}
    res = bake_keys(SK, keys_from_json(doc))
    assert res.tail_reached is not None and res.tail_reached[[0, 10, 20]].all()
    _, P = poses_world(SK, res.clip.sample(SK))
    tip = SK.index("tail_tip")
    L = sum(np.linalg.norm(P0[c] - P0[SK.parents[c]]) for c in SK.chain("tail_base", "tail_tip")[1:])
    for k, p in zip((0, 10, 20), tips):
        assert np.linalg.norm(P[k, tip] - p) <= 1e-3 * L
    # Bone lengths stay, and consecutive tail bones bend by at most the limit.
    par = np.array(SK.parents)
    np.testing.assert_allclose(np.linalg.norm(P[:, 1:] - P[:, par[1:]], axis=2),
                               np.broadcast_to(SK.bone_lengths()[1:], (P.shape[0], SK.num_joints - 1)), atol=1e-9)
    chain = SK.chain("tail_base", "tail_tip")
    d = np.diff(P[:, chain], axis=1)
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    bend = np.arccos(np.clip(np.einsum("tki,tki->tk", d[:, 1:], d[:, :-1]), -1, 1))
    assert bend.max() <= 0.6 + 1e-6
    # The legs stay planted: no paw keys, no body keys.
    np.testing.assert_allclose(P[:, PAWS], np.broadcast_to(P0[PAWS], (P.shape[0], 4, 3)), atol=1e-9)


def test_keys_in_a_placed_rigs_file_frame():
    from quadrig.anim.frame import to_canonical
    from quadrig.anim.keys import keys_to_canonical
    from quadrig.fit.landmarks import place_skeleton

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", -35, degrees=True).as_matrix()
    T[:3, 3] = [0.5, 0.1, 1.0]
    placed = place_skeleton(SK, T)
    canon, frame = to_canonical(placed)
    spec_c = keys_from_json(SPEC)
    # The same spec written in the file frame.
    doc = json.loads(json.dumps(SPEC))
    for keys in doc["paws"].values():
        for k in keys:
            k["position"] = (T[:3, :3] @ np.array(k["position"]) + T[:3, 3]).tolist()
    for k in doc["look_at"]:
        k["position"] = (T[:3, :3] @ np.array(k["position"]) + T[:3, 3]).tolist()
    for k in doc["body"]:
        if "offset" in k:
            k["offset"] = (T[:3, :3] @ np.array(k["offset"])).tolist()
    spec_f = keys_to_canonical(keys_from_json(doc), frame)
    a, b = bake_keys(canon, spec_c), bake_keys(canon, spec_f)
    np.testing.assert_allclose(a.paw_targets, b.paw_targets, atol=1e-9)
    np.testing.assert_allclose(a.clip.sample(canon).rotations, b.clip.sample(canon).rotations, atol=1e-6)
