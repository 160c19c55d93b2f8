"""Clips and tracks, batched posing, terrain, paths and the canonical frame: semantics and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from quadrig import apply_params, reference_skeleton, rest_params
from quadrig.anim.clip import Clip, Track, bake_clip
from quadrig.anim.frame import canonical_frame, clip_to_file, to_canonical
from quadrig.anim.gait import generate_gait, hip_height
from quadrig.anim.metrics import footfall_diagram, motion_metrics
from quadrig.anim.path import Path, parse_path
from quadrig.anim.pose import LegPoser, Poses, forward_kinematics, local_from_world, poses_world, rest_local_matrices
from quadrig.anim.terrain import Terrain, load_terrain
from quadrig.skeleton import Skeleton

SK = reference_skeleton()
RNG = np.random.default_rng(3)


def test_track_sampling_lerp_slerp_step():
    t = np.array([0.0, 1.0, 2.0])
    tr = Track("pelvis", "translation", t, [[0, 0, 0], [1, 2, 3], [1, 2, 3]])
    np.testing.assert_allclose(tr.sample([0.5, 1.5, 5.0]), [[0.5, 1, 1.5], [1, 2, 3], [1, 2, 3]])
    q = Rotation.from_rotvec(np.outer(np.radians([0, 90, 180]), [0, 1, 0])).as_quat()
    rt = Track("pelvis", "rotation", t, q)
    mid = Rotation.from_quat(rt.sample([0.5])[0]).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(mid, [0, 45, 0], atol=1e-9)
    st = Track("pelvis", "translation", t, [[0, 0, 0], [1, 1, 1], [2, 2, 2]], "STEP")
    np.testing.assert_allclose(st.sample([0.99, 1.0]), [[0, 0, 0], [1, 1, 1]])


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(joint=""), TypeError, "Track.joint"),
    (dict(path="scale"), ValueError, "Track.path"),
    (dict(interpolation="CUBICSPLINE"), ValueError, "Track.interpolation"),
    (dict(times=[]), ValueError, "non-empty"),
    (dict(values=np.zeros((2, 4))), ValueError, "values must have shape"),
    (dict(values=[[0, 0, np.nan], [0, 0, 0]]), ValueError, "non-finite"),
    (dict(times=[1.0, 0.5]), ValueError, "strictly increasing"),
    (dict(times=[-1.0, 0.5]), ValueError, "strictly increasing"),
])
def test_track_rejects_bad_input(kwargs, err, match):
    args = dict(joint="pelvis", path="translation", times=[0.0, 1.0], values=np.zeros((2, 3)))
    args.update(kwargs)
    with pytest.raises(err, match=match):
        Track(**args)
    with pytest.raises(ValueError, match="unit length"):
        Track("pelvis", "rotation", [0.0], [[0, 0, 0, 2.0]])


def test_clip_rejects_bad_input():
    tr = Track("pelvis", "translation", [0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(TypeError, match="Clip.name"):
        Clip("", 1.0, (tr,))
    with pytest.raises(TypeError, match="Clip.tracks"):
        Clip("a", 1.0, ())
    with pytest.raises(ValueError, match="two tracks"):
        Clip("a", 1.0, (tr, tr))
    with pytest.raises(ValueError, match="Clip.duration"):
        Clip("a", -1.0, (tr,))
    with pytest.raises(ValueError, match="ground_velocity"):
        Clip("a", 1.0, (tr,), ground_velocity=[0, 1])
    with pytest.raises(ValueError, match="not in the skeleton"):
        Clip("a", 1.0, (Track("tail_99", "translation", [0.0], [[0, 0, 0]]),)).sample(SK)


def test_bake_clip_tracks_and_checks():
    T = 5
    poses = Poses(np.broadcast_to(SK.translations, (T,) + SK.translations.shape).copy(),
                  np.broadcast_to(SK.rotations, (T,) + SK.rotations.shape).copy())
    poses.rotations[:, SK.index("head")] = Rotation.from_rotvec(np.outer(np.linspace(0, 0.3, T), [1, 0, 0])).as_quat()
    full = bake_clip("a", SK, poses, 30)
    assert len([t for t in full.tracks if t.path == "rotation"]) == SK.num_joints
    assert [t.joint for t in full.tracks if t.path == "translation"] == ["root"]
    sparse = bake_clip("a", SK, poses, 30, every_joint=False)
    assert sorted(t.joint for t in sparse.tracks if t.path == "rotation") == ["head", "root"]
    assert sparse.duration == pytest.approx(4 / 30)
    np.testing.assert_allclose(sparse.sample(SK).rotations, full.sample(SK).rotations, atol=1e-12)
    with pytest.raises(ValueError, match="fps"):
        bake_clip("a", SK, poses, 0)
    with pytest.raises(ValueError, match="joints"):
        bake_clip("a", SK, Poses(poses.translations[:, :3], poses.rotations[:, :3]), 30)
    with pytest.raises(ValueError, match="Poses"):
        Poses(np.zeros((2, 3, 3)), np.zeros((2, 4, 4)))


def test_batched_fk_matches_the_skeleton_and_inverts():
    rest = reference_skeleton()
    sk = apply_params(rest, rest_params(rest, 0.7).replace(neck_bend=0.3, tail_curl=1.0))
    T = 7
    R_loc = rest_local_matrices(sk, T)
    R_loc[:, 5:12] = Rotation.from_rotvec(RNG.normal(scale=0.3, size=(T * 7, 3))).as_matrix().reshape(T, 7, 3, 3)
    R_w, P_w = forward_kinematics(sk, R_loc)
    for k in range(T):
        q = Rotation.from_matrix(R_loc[k]).as_quat()
        ref = sk.with_locals(rotations=q)
        np.testing.assert_allclose(P_w[k], ref.world_positions(), atol=1e-12)
    np.testing.assert_allclose(local_from_world(sk, R_w), R_loc, atol=1e-12)
    with pytest.raises(ValueError, match="R_local"):
        forward_kinematics(sk, R_loc[:, :3])
    with pytest.raises(ValueError, match="t_local"):
        forward_kinematics(sk, R_loc, np.zeros((T, 2, 3)))
    R_w, P_w = forward_kinematics(sk, rest_local_matrices(sk, 2))
    with pytest.raises(ValueError, match="paw_targets"):
        LegPoser(sk).pose(R_w, P_w, np.zeros((2, 3, 3)))


@pytest.mark.parametrize("gait,froude_number", [("rotary_gallop", 2.4), ("rotary_gallop", 4.0),
                                                 ("rotary_gallop", 5.1), ("transverse_gallop", 5.1)])
def test_leg_poser_keeps_bone_lengths_and_twist_continuity(gait, froude_number):
    # Fast gallops swing the fore paw high under the shoulder and out to full reach before touchdown.
    speed = math.sqrt(froude_number * 9.81 * hip_height(SK))
    res = generate_gait(SK, gait, speed, 2.0)
    R, P = poses_world(SK, res.clip.sample(SK))
    par = np.array(SK.parents)
    L = np.linalg.norm(P[:, 1:] - P[:, par[1:]], axis=2)
    np.testing.assert_allclose(L, np.broadcast_to(SK.bone_lengths()[1:], L.shape), atol=1e-9)
    # Leg joints turn smoothly from frame to frame: no twist about the bone (a flip is about pi
    # in a frame or two) and no half turn of the whole joint.
    for name in ("shoulder", "elbow", "wrist", "hip", "knee", "hock"):
        for side in "lr":
            j = SK.index(f"{name}_{side}")
            d = SK.translations[[k for k, p in enumerate(SK.parents) if p == j][0]]
            q = Rotation.from_matrix(np.swapaxes(R[:-1, j], 1, 2) @ R[1:, j]).as_quat()
            twist = np.abs(2.0 * np.arctan2(q[:, :3] @ (d / np.linalg.norm(d)), q[:, 3]))
            twist = np.minimum(twist, 2.0 * np.pi - twist)
            assert twist.max() < 0.8, (name, side, twist.max())
            assert Rotation.from_quat(q).magnitude().max() < 1.5, (name, side)


def test_terrain_heightfield_and_checks(tmp_path):
    x, z = np.linspace(0, 1, 3), np.linspace(0, 2, 5)
    H = np.add.outer(z, x)  # y = x + z
    t = Terrain.from_heightfield(x, z, H)
    assert float(t.height(0.25, 0.75)) == pytest.approx(1.0)
    assert float(t.height(5.0, 0.0)) == pytest.approx(1.0)  # held beyond the edge
    n = t.normal(np.array([0.5]), np.array([1.0]))[0]
    np.testing.assert_allclose(n, np.array([-1, 1, -1]) / math.sqrt(3), atol=1e-6)
    np.savez(tmp_path / "g.npz", x=x, z=z, heights=H)
    assert float(load_terrain(tmp_path / "g.npz").height(1.0, 2.0)) == pytest.approx(3.0)
    np.savez(tmp_path / "bad.npz", x=x, heights=H)
    with pytest.raises(ValueError, match="missing array"):
        load_terrain(tmp_path / "bad.npz")
    (tmp_path / "junk.ply").write_text("not a mesh")
    with pytest.raises(ValueError, match="cannot read as a mesh"):
        load_terrain(tmp_path / "junk.ply")
    with pytest.raises(TypeError, match="height"):
        Terrain(3.0)
    with pytest.raises(ValueError, match="x, z"):
        Terrain.from_heightfield([0], z, H)
    with pytest.raises(ValueError, match="increasing"):
        Terrain.from_heightfield(x[::-1], z, H)
    with pytest.raises(ValueError, match="finite"):
        Terrain.from_heightfield(x, z, np.full_like(H, np.nan))
    with pytest.raises(TypeError, match="mesh"):
        Terrain.from_mesh("ground.ply")
    box = trimesh.creation.box((2.0, 0.2, 2.0))
    assert float(Terrain.from_mesh(box).height(0.1, 0.1)) == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(ValueError, match="spacing"):
        Terrain.from_mesh(box, spacing=-1.0)
    wall = trimesh.Trimesh([[0, 0, 0], [0, 1, 0], [0, 0, 1e-15]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="mesh"):
        Terrain.from_mesh(wall)


def test_paths_and_checks():
    p = parse_path("straight:90")
    s = p.at([0.0, 2.0, -1.0])
    np.testing.assert_allclose(s.xz, [[0, 0], [2, 0], [-1, 0]], atol=1e-12)
    np.testing.assert_allclose(s.heading, math.pi / 2)
    c = Path.circle(1.0)
    full = c.at([2 * math.pi])
    np.testing.assert_allclose(full.xz[0], [0, 0], atol=1e-4)
    assert full.heading[0] == pytest.approx(2 * math.pi, abs=0.02)
    w = parse_path("waypoints:0,0;0,1;1,2")
    assert w.length > 2.0
    with pytest.raises(ValueError, match="points"):
        Path(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="zero length"):
        Path(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="waypoints"):
        Path.waypoints([[0, 0]])
    with pytest.raises(ValueError, match="coincide"):
        Path.waypoints([[0, 0], [0, 0], [1, 1]])
    with pytest.raises(TypeError, match="path"):
        parse_path(3)
    with pytest.raises(ValueError, match="circle:RADIUS"):
        parse_path("circle:0")
    with pytest.raises(ValueError, match="waypoints"):
        parse_path("waypoints:0,0;1")


def test_canonical_frame_round_trip_and_checks():
    from quadrig.fit.landmarks import place_skeleton

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [90, 40, 0], degrees=True).as_matrix()
    T[:3, 3] = [3.0, -1.0, 2.0]
    placed = place_skeleton(SK, T)
    canon, frame = to_canonical(placed)
    np.testing.assert_allclose(canon.world_positions(), SK.world_positions(), atol=1e-12)
    np.testing.assert_allclose(frame.R_file_canon, T[:3, :3], atol=1e-12)
    res = generate_gait(canon, "trot", 1.5, 1.0)
    clip = clip_to_file(res.clip, frame, "root")
    P_file = poses_world(placed, clip.sample(placed))[1]
    P_can = poses_world(canon, res.clip.sample(canon))[1]
    np.testing.assert_allclose(P_file, P_can @ T[:3, :3].T + T[:3, 3], atol=1e-9)
    two_roots = Skeleton(("a", "b"), (-1, -1), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(ValueError, match="missing joint"):
        canonical_frame(two_roots)


def test_metrics_checks(tmp_path):
    res = generate_gait(SK, "trot", 1.5, 1.0)
    with pytest.raises(TypeError, match="clip"):
        motion_metrics(res, SK)
    with pytest.raises(TypeError, match="terrain"):
        motion_metrics(res.clip, SK, terrain="flat")
    with pytest.raises(ValueError, match="paw_targets"):
        motion_metrics(res.clip, SK, paw_targets=np.zeros((3, 4, 3)))
    m = motion_metrics(res.clip, SK, paw_targets=res.paw_targets)
    with pytest.raises(ValueError, match="width"):
        footfall_diagram(m, tmp_path / "f.png", width=10)
    d = m.to_dict()
    assert set(d["duty_factor"]) == {"LH", "LF", "RH", "RF"} and d["frames"] == 61


def test_terrain_to_canonical():
    from quadrig.anim.frame import terrain_to_canonical
    from quadrig.fit.landmarks import place_skeleton

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", 60, degrees=True).as_matrix()
    T[:3, 3] = [1.0, 0.25, -2.0]
    _, frame = to_canonical(place_skeleton(SK, T))
    file_terrain = Terrain(lambda x, z: 0.1 * x + 0.25, "ramp")
    canon = terrain_to_canonical(file_terrain, frame)
    xc, zc = np.array([0.3, -1.0]), np.array([2.0, 0.5])
    pf = np.column_stack([xc, np.zeros(2), zc]) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(canon.height(xc, zc), 0.1 * pf[:, 0] + 0.25 - 0.25, atol=1e-9)
    T[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    _, tilted = to_canonical(place_skeleton(SK, T))
    with pytest.raises(ValueError, match="not horizontal"):
        terrain_to_canonical(file_terrain, tilted)
