"""BVH export: the file re-parses with the skeleton's joints, the clip's frames and its rotations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig import apply_params, reference_skeleton, rest_params
from quadrig.anim.gait import generate_gait
from quadrig.io.bvh import bvh_text, parse_bvh, read_bvh, write_bvh

SK = reference_skeleton()


def _check(data, clip, sk, scale=1.0):
    assert set(data.names) == set(sk.names) and len(data.names) == sk.num_joints
    T = clip.times().size
    assert data.num_frames == T
    assert data.frame_time == pytest.approx(1 / 60, rel=1e-6)
    assert data.motion.shape == (T, 6 + 3 * (sk.num_joints - 1))
    # Hierarchy and offsets are the skeleton's.
    for k, name in enumerate(data.names):
        p = data.parents[k]
        assert (sk.parents[sk.index(name)] < 0) == (p < 0)
        if p >= 0:
            assert data.names[p] == sk.names[sk.parents[sk.index(name)]]
        np.testing.assert_allclose(data.offsets[k], sk.translations[sk.index(name)] * scale, atol=1e-6)
    # Channels decode back to the clip's local rotations and root translation.
    poses = clip.sample(sk)
    col = 0
    for k, name in enumerate(data.names):
        j = sk.index(name)
        if len(data.channels[k]) == 6:
            np.testing.assert_allclose(data.motion[:, col:col + 3], poses.translations[:, j] * scale, atol=1e-5)
            col += 3
        assert data.channels[k][-3:] == ("Zrotation", "Xrotation", "Yrotation")
        q = Rotation.from_euler("ZXY", data.motion[:, col:col + 3], degrees=True).as_quat()
        dots = np.abs(np.einsum("ti,ti->t", q, poses.rotations[:, j]))
        assert dots.min() > 1 - 1e-9
        col += 3


def test_bvh_reparses_with_joint_and_frame_counts(tmp_path):
    res = generate_gait(SK, "rotary_gallop", 4.0, 1.5)
    path = tmp_path / "gallop.bvh"
    write_bvh(path, res.clip, SK)
    _check(read_bvh(path), res.clip, SK)


def test_bvh_fitted_skeleton_with_rest_rotations_and_scale():
    rest = reference_skeleton()
    sk = apply_params(rest, rest_params(rest, 1.3).replace(neck_bend=0.3, tail_curl=-0.5))
    res = generate_gait(sk, "walk", 0.9, 1.0)
    _check(parse_bvh(bvh_text(res.clip, sk, scale=100.0)), res.clip, sk, scale=100.0)


def test_bvh_resamples_at_a_given_rate():
    res = generate_gait(SK, "trot", 1.5, 2.0)
    data = parse_bvh(bvh_text(res.clip, SK, fps=30))
    assert data.num_frames == 61 and data.frame_time == pytest.approx(1 / 30, rel=1e-6)


def test_bvh_rejects_bad_input():
    res = generate_gait(SK, "trot", 1.5, 0.5)
    with pytest.raises(ValueError, match="scale"):
        bvh_text(res.clip, SK, scale=0.0)
    with pytest.raises(ValueError, match="fps"):
        bvh_text(res.clip, SK, fps=-1)
    with pytest.raises(TypeError, match="clip"):
        bvh_text("clip", SK)
    text = bvh_text(res.clip, SK)
    with pytest.raises(ValueError, match="frames"):
        parse_bvh(text.rsplit("\n", 3)[0])
    with pytest.raises(ValueError, match="HIERARCHY"):
        parse_bvh("MOTION\nFrames: 0\n")
    with pytest.raises(ValueError, match="unexpected end"):
        parse_bvh("HIERARCHY\nROOT root\n{\nOFFSET 0 0")
