"""Procedural gaits: planted feet, footfalls as requested, terrain, paths, loops, transitions."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from quadrig import apply_params, reference_skeleton, rest_params
from quadrig.anim.clip import Clip
from quadrig.anim.gait import (
    GAITS, choose_gait, duty_from_froude, frequency_from_froude, froude, gait_params, gait_speeds, generate_gait,
    hip_height, resolve_gait, stride_from_froude,
)
from quadrig.anim.metrics import footfall_diagram, motion_metrics
from quadrig.anim.path import Path, parse_path
from quadrig.anim.pose import poses_world
from quadrig.anim.terrain import Terrain, load_terrain
from quadrig.ik import LEGS
from quadrig.skeleton import Skeleton

SK = reference_skeleton()
BUMPY = Terrain(lambda x, z: 0.03 * np.sin(2.1 * x + 0.3) * np.cos(1.7 * z) + 0.02 * np.sin(3.3 * z), "bumpy")
PAWS = [SK.index(v[3]) for v in LEGS.values()]


@functools.lru_cache(maxsize=None)
def _run(gait: str, k: int, uneven: bool):
    v = float(gait_speeds(SK, gait)[k])
    terrain = BUMPY if uneven else None
    res = generate_gait(SK, gait, v, 4.0, fps=60, terrain=terrain)
    return res, motion_metrics(res.clip, SK, terrain, paw_targets=res.paw_targets)


def _paws(clip: Clip, skeleton=SK):
    return poses_world(skeleton, clip.sample(skeleton))[1][:, [skeleton.index(v[3]) for v in LEGS.values()]]


def _stance_drift(paws: np.ndarray, contact: np.ndarray) -> float:
    """Largest paw movement within one stance interval (units)."""
    worst = 0.0
    for i in range(4):
        c = contact[:, i].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], c, [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            seg = paws[a:b, i]
            worst = max(worst, float(np.linalg.norm(seg - seg[0], axis=1).max()))
    return worst


@pytest.mark.parametrize("uneven", [False, True], ids=["flat", "uneven"])
@pytest.mark.parametrize("gait", list(GAITS))
def test_gait_acceptance(gait, uneven):
    skating = []
    for k in range(3):
        res, m = _run(gait, k, uneven)
        # Planted feet do not move during stance (as played back from the baked clip).
        assert _stance_drift(_paws(res.clip), res.contact) < 1e-9
        # Achieved footfalls are those requested.
        want_off = res.offsets[0]
        want_duty = res.duty.mean(axis=0)
        assert np.all(np.abs(m.duty - want_duty) <= 0.03), (m.duty, want_duty)
        err = (m.phase_offset - want_off + 0.5) % 1.0 - 0.5
        assert np.all(np.abs(err) <= 0.03), (m.phase_offset, want_off)
        assert m.stride_frequency == pytest.approx(res.params.frequency, rel=0.02)
        # No paw below the ground by more than 0.5 % of the leg length.
        assert m.penetration_leg <= 0.005
        assert m.residual is not None and m.jerk > 0
        skating.append(m.foot_skating)
    # Foot skating averaged over the three speeds, per frame at 60 fps.
    assert np.mean(skating) <= 0.0005 * hip_height(SK)


def test_gait_defaults_follow_the_froude_fits():
    h = hip_height(SK)
    assert h == pytest.approx(0.5)
    # The dog's stride 2.78 Fr^0.30 h; frequency = speed / stride; duty factors from the gait's reference.
    assert float(stride_from_froude(1.0, h)) == pytest.approx(2.78 * h)
    assert float(stride_from_froude(1.0, h, "trot")) == pytest.approx(GAITS["trot"].stride_factor * 2.78 * h)
    assert float(frequency_from_froude(1.0, h, "walk")) == pytest.approx(math.sqrt(9.81 * h) / (2.78 * h))
    hind, fore = duty_from_froude(GAITS["trot"].froude_ref, "trot")
    assert float(hind) == pytest.approx(GAITS["trot"].duty_hind)
    assert float(fore) == pytest.approx(GAITS["trot"].duty_hind + GAITS["trot"].duty_fore_extra)
    p = gait_params(SK, "walk", 0.5)
    assert p.froude == pytest.approx(0.25 / (9.81 * 0.5))
    assert p.duty == pytest.approx(0.52 - 0.087 * math.log(p.froude / 0.22))
    assert p.stride * p.frequency == pytest.approx(0.5)
    assert not p.slowed and p.speed == p.requested_speed
    assert p.stride == pytest.approx(float(stride_from_froude(p.froude, h, "walk")))
    for g in GAITS:
        strides = []
        for v in gait_speeds(SK, g):
            q = gait_params(SK, g, float(v))
            lo, hi = GAITS[g].duty_range
            assert lo <= q.duty <= hi and lo <= q.duty_fore <= hi
            assert q.stride * q.frequency == pytest.approx(q.speed)
            strides.append(q.stride)
        # Within a gait a faster animal takes longer strides, not only quicker ones.
        assert np.all(np.diff(strides) > 0), (g, strides)


def test_a_leg_that_cannot_reach_slows_the_clip_and_keeps_its_stride():
    rest = reference_skeleton()
    sk = apply_params(rest, rest_params(rest).replace(front_leg_stretch=0.8, hind_leg_stretch=0.8, pelvis_height=0.9))
    h = hip_height(sk)
    v = math.sqrt(6.0 * 9.81 * h)  # a gallop at Fr 6
    p = gait_params(sk, "gallop", v)
    if p.slowed:
        assert p.speed < v and p.requested_speed == v
        assert max(p.stance[0] / p.reach[0], p.stance[1] / p.reach[1]) == pytest.approx(1.0, rel=1e-6)
        assert p.stride == pytest.approx(float(stride_from_froude(p.froude, h, "rotary_gallop")))
        res = generate_gait(sk, "gallop", v, 1.0)
        assert res.slowed and np.all(res.speed < v)
    # A stride the legs reach is not slowed.
    q = gait_params(sk, "walk", math.sqrt(0.2 * 9.81 * h))
    assert not q.slowed


def test_automatic_gait_choice_by_froude():
    assert choose_gait(0.2) == "walk"
    assert choose_gait(1.0) == "trot"
    assert choose_gait(4.0) == "rotary_gallop"
    assert choose_gait(0.4, current="trot") == "trot"  # hysteresis: stays until Fr < 0.35
    assert choose_gait(0.3, current="trot") == "walk"
    assert resolve_gait("Transverse-Gallop") == "transverse_gallop"
    assert resolve_gait("gallop") == "rotary_gallop"


def test_transitions_blend_over_at_least_one_stride_with_planted_feet():
    h = hip_height(SK)
    v0, v1 = math.sqrt(0.15 * 9.81 * h), math.sqrt(4.0 * 9.81 * h)
    res = generate_gait(SK, "auto", [(0.0, v0), (1.0, v0), (5.0, v1), (6.0, v1)], 6.0)
    used = list(dict.fromkeys(res.gait.tolist()))
    assert used == ["walk", "trot", "rotary_gallop"]
    # Each blend (offsets changing) spans at least one stride.
    changing = np.abs(np.diff(res.offsets, axis=0)).max(axis=1) > 1e-9
    edges = np.flatnonzero(np.diff(np.concatenate([[0], changing.astype(int), [0]])))
    spans = [(a, b) for a, b in zip(edges[::2], edges[1::2])]
    assert len(spans) >= 2
    for a, b in spans:
        strides = np.sum(res.frequency[a:b] / 60.0)
        assert strides >= 0.95  # ≥ 1 stride, up to the frame discretisation
    assert _stance_drift(_paws(res.clip), res.contact) < 1e-9
    m = motion_metrics(res.clip, SK, paw_targets=res.paw_targets)
    assert m.penetration_leg <= 0.005 and m.foot_skating <= 0.0005 * h


def test_in_place_cycles_loop_seamlessly():
    for gait in ("walk", "trot", "rotary_gallop"):
        v = float(gait_speeds(SK, gait)[1])
        res = generate_gait(SK, gait, v, 2.0, in_place=True)
        clip = res.clip
        assert clip.loop
        first, last = clip.sample(SK, [0.0]), clip.sample(SK, [clip.duration])
        np.testing.assert_allclose(first.translations, last.translations, atol=1e-9)
        dots = np.abs(np.einsum("tji,tji->tj", first.rotations, last.rotations))
        assert np.all(dots > 1 - 1e-9)
        # A whole number of strides, and the root stays put.
        strides = clip.duration * res.frequency[0]
        assert abs(strides - round(strides)) < 1e-6
        root = clip.sample(SK).translations[:, 0]
        assert np.ptp(root[:, 2]) < 1e-12  # no travel; the pelvis still sways from side to side
        assert 0.02 * hip_height(SK) < np.ptp(root[:, 0]) < 0.2 * hip_height(SK)
        np.testing.assert_allclose(clip.ground_velocity, [0, 0, -v])
        # Relative to the moving ground the feet are planted, as with root motion.
        m = motion_metrics(clip, SK)
        assert m.foot_skating <= 0.0005 * hip_height(SK)


def test_circle_and_waypoint_paths():
    r = 2.0
    res = generate_gait(SK, "trot", 1.5, 4.0, path=Path.circle(r))
    root = res.clip.sample(SK).translations[:, 0]
    centre = np.array([r, 0.0])
    radius = np.linalg.norm(root[:, [0, 2]] - centre, axis=1)
    # The root follows the circle, swaying from side to side about it.
    np.testing.assert_allclose(radius, r, atol=0.1 * hip_height(SK))
    assert abs(radius.mean() - r) < 5e-3
    assert _stance_drift(_paws(res.clip), res.contact) < 1e-9
    right = generate_gait(SK, "walk", 0.8, 3.0, path=parse_path("circle:-1.5"))
    assert right.clip.sample(SK).translations[-1, 0, 0] < -0.1  # turns towards -X, the animal's right
    wp = [(0.0, 0.0), (0.0, 2.0), (1.5, 3.5)]
    res = generate_gait(SK, "walk", 0.9, 5.0, path=Path.waypoints(wp))
    root = res.clip.sample(SK).translations[:, 0][:, [0, 2]]
    for p in wp[1:]:
        assert np.linalg.norm(root - p, axis=1).min() < 0.05
    m = motion_metrics(res.clip, SK, paw_targets=res.paw_targets)
    assert m.foot_skating <= 0.0005 * hip_height(SK)


def test_heightfield_mesh_terrain(tmp_path):
    import trimesh

    xs = np.linspace(-2.0, 2.0, 81)
    zs = np.linspace(-2.0, 8.0, 201)
    X, Z = np.meshgrid(xs, zs)
    Y = 0.04 * np.sin(1.9 * X) * np.cos(1.3 * Z) + 0.02 * Z / 8
    V = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    i = np.arange(X.size).reshape(X.shape)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    F = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    path = tmp_path / "ground.ply"
    trimesh.Trimesh(V, F).export(path)
    terrain = load_terrain(path)
    assert abs(float(terrain.height(0.3, 1.0)) - (0.04 * math.sin(1.9 * 0.3) * math.cos(1.3) + 0.02 / 8)) < 2e-3
    res = generate_gait(SK, "trot", 1.5, 3.0, terrain=terrain)
    m = motion_metrics(res.clip, SK, terrain, paw_targets=res.paw_targets)
    assert m.penetration_leg <= 0.005
    assert _stance_drift(_paws(res.clip), res.contact) < 1e-9
    # The body follows the ground: against the same trot on the flat floor, the root climbs with the slope.
    root = res.clip.sample(SK).translations[:, 0]
    flat = generate_gait(SK, "trot", 1.5, 3.0).clip.sample(SK).translations[:, 0]
    hind = res.paw_targets[:, [0, 2]]
    ground = terrain.height(hind[..., 0], hind[..., 2]).mean(axis=1)  # under the hind paws
    rise = root[:, 1] - flat[:, 1]
    # Over a stride (about 0.5 s) the body's rise above the flat trot follows the ground's.
    first, last = slice(20, 50), slice(-50, -20)
    climbed = rise[last].mean() - rise[first].mean()
    assert climbed == pytest.approx(ground[last].mean() - ground[first].mean(), rel=0.5)


def test_fitted_skeleton_with_rest_rotations():
    rest = reference_skeleton()
    params = rest_params(rest, scale=1.6).replace(neck_bend=0.25, tail_curl=0.8, ankle_angle=1.0)
    sk = apply_params(rest, params)
    assert np.abs(sk.rotations[:, :3]).max() > 0.05  # rest rotations on neck / tail joints
    res = generate_gait(sk, "trot", 2.0, 3.0)
    paws = _paws(res.clip, sk)
    assert _stance_drift(paws, res.contact) < 1e-9
    m = motion_metrics(res.clip, sk, paw_targets=res.paw_targets)
    assert m.residual < 1e-9 and m.reached is True
    # The solver's own view: the worst paw residual of the bake, all paws on target.
    assert res.residual == pytest.approx(res.paw_residual.max()) and res.reached == bool(res.residual < 1e-9)
    assert np.abs(m.duty - res.duty.mean(axis=0)).max() <= 0.03
    # Bone lengths are those of the rest skeleton in every frame.
    P = poses_world(sk, res.clip.sample(sk))[1]
    par = np.array(sk.parents)
    L = np.linalg.norm(P[:, 1:] - P[:, par[1:]], axis=2)
    np.testing.assert_allclose(L, np.broadcast_to(sk.bone_lengths()[1:], L.shape), atol=1e-9)


@pytest.mark.parametrize("gait", ["walk", "trot", "canter", "gallop"])
def test_legs_straight_at_rest_still_plant_their_paws(gait):
    """A fit can leave legs (nearly) straight at rest; heave and pitch would then lift a
    planted paw off its foothold. The body comes down instead, smoothly."""
    rest = reference_skeleton()
    params = rest_params(rest).replace(front_leg_stretch=0.8, hind_leg_stretch=0.8, pelvis_height=0.9)
    sk = apply_params(rest, params)
    P0 = sk.world_positions()
    legs = [[sk.index(n) for n in v] for v in LEGS.values()]
    for leg in legs:  # every leg stands straight
        span = np.linalg.norm(P0[leg[-1]] - P0[leg[0]])
        assert span == pytest.approx(np.linalg.norm(np.diff(P0[leg], axis=0), axis=1).sum(), rel=1e-9)
    res = generate_gait(sk, gait, 1.5, 2.0)
    paws = _paws(res.clip, sk)
    assert _stance_drift(paws, res.contact) < 1e-9
    assert np.where(res.contact, res.paw_residual, 0.0).max() < 1e-9
    # Planted paws are on the ground, not just on a lowered foothold.
    assert np.abs(paws[..., 1][res.contact]).max() < 1e-9
    # The drop is smooth: no frame-to-frame jump of the root beyond 1 % of a leg.
    y = res.clip.sample(sk).translations[:, sk.index("root"), 1]
    assert np.abs(np.diff(y)).max() < 0.01 * min(np.linalg.norm(np.diff(P0[leg], axis=0), axis=1).sum()
                                                 for leg in legs)


def test_reach_only_lowers_the_body_where_a_planted_paw_needs_it(monkeypatch):
    """The reach passes bring the body down or bow the spine (never lift it), and only near
    the frames where a planted paw would be out of reach: elsewhere the pose is the one
    made without them."""
    import quadrig.anim.gait as gait_module

    res = generate_gait(SK, "trot", 1.5, 2.0)
    monkeypatch.setattr(gait_module, "_REACH_PASSES", 1)
    plain = generate_gait(SK, "trot", 1.5, 2.0)
    a, b = res.clip.sample(SK), plain.clip.sample(SK)
    assert np.all(a.translations[:, 0, 1] <= b.translations[:, 0, 1] + 1e-12)
    withers = SK.index("withers")
    Pa, Pb = poses_world(SK, a)[1], poses_world(SK, b)[1]
    assert np.all(Pa[:, withers, 1] <= Pb[:, withers, 1] + 1e-9)  # the shoulders come down, never up
    short = np.where(plain.contact, plain.paw_residual, 0.0).max(axis=1) > 0
    assert short.any() and np.abs(Pa[short, withers, 1] - Pb[short, withers, 1]).max() > 1e-4
    far = np.convolve(short.astype(float), np.ones(61), mode="same") == 0  # half a second from any shortfall
    if far.any():
        np.testing.assert_allclose(Pa[far], Pb[far], atol=1e-12)


def test_footfall_diagram(tmp_path):
    from PIL import Image

    res, m = _run("rotary_gallop", 1, False)
    out = tmp_path / "footfall.png"
    footfall_diagram(m, out, title="rotary gallop")
    img = np.asarray(Image.open(out).convert("L"))
    assert img.shape[1] == 900
    assert (img < 50).mean() > 0.05  # black stance bars are drawn
    with pytest.raises(TypeError, match="metrics"):
        footfall_diagram(res, out)


def test_gait_rejects_bad_input():
    with pytest.raises(ValueError, match="gait: expected one of"):
        generate_gait(SK, "moonwalk", 1.0, 1.0)
    with pytest.raises(ValueError, match="speed"):
        generate_gait(SK, "trot", 0.0, 1.0)
    with pytest.raises(ValueError, match="speed"):
        generate_gait(SK, "trot", [(0.0, 1.0), (0.0, 2.0)], 1.0)
    with pytest.raises(ValueError, match="duration"):
        generate_gait(SK, "trot", 1.0, -1.0)
    with pytest.raises(ValueError, match="fps"):
        generate_gait(SK, "trot", 1.0, 1.0, fps=0)
    with pytest.raises(ValueError, match="blend_strides"):
        generate_gait(SK, "auto", 1.0, 1.0, blend_strides=0.5)
    with pytest.raises(ValueError, match="in_place"):
        generate_gait(SK, "trot", 1.0, 1.0, in_place=True, path=Path.circle(2.0))
    with pytest.raises(TypeError, match="path"):
        generate_gait(SK, "trot", 1.0, 1.0, path="circle:2")
    with pytest.raises(TypeError, match="terrain"):
        generate_gait(SK, "trot", 1.0, 1.0, terrain=lambda x, z: 0 * x)
    with pytest.raises(ValueError, match="path"):
        parse_path("spiral:3")
    with pytest.raises(ValueError, match="radius"):
        Path.circle(-1.0)
    with pytest.raises(ValueError, match="heights"):
        Terrain.from_heightfield([0, 1], [0, 1, 2], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="terrain file"):
        load_terrain("/nonexistent/ground.ply")
    with pytest.raises(ValueError, match="clip"):
        motion_metrics(generate_gait(SK, "trot", 1.0, 0.03).clip, SK)
    assert froude(1.0, 0.5) == pytest.approx(1 / (9.81 * 0.5))


def test_head_looks_at_a_point_while_walking():
    target = np.array([1.5, 0.9, 3.0])
    res = generate_gait(SK, "walk", 0.8, 2.0, look_at=target)
    _, P = poses_world(SK, res.clip.sample(SK))
    h, n = SK.index("head"), SK.index("nose")
    aim = P[:, n] - P[:, h]
    want = target - P[:, h]
    cos = np.einsum("ti,ti->t", aim, want) / np.linalg.norm(aim, axis=1) / np.linalg.norm(want, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5
    assert _stance_drift(_paws(res.clip), res.contact) < 1e-9
    with pytest.raises(ValueError, match="look_at"):
        generate_gait(SK, "walk", 0.8, 1.0, look_at=[1.0, 2.0])
    with pytest.raises(ValueError, match="look_at"):
        generate_gait(SK, "walk", 0.8, 1.0, look_at=np.zeros((5, 3)))


def test_skeleton_rooted_at_the_pelvis():
    """A GLB whose joint tree starts at the pelvis (no floor-level root joint) animates too."""
    P = SK.world_positions()
    keep = [j for j in range(SK.num_joints) if SK.names[j] != "root"]
    parents = [keep.index(SK.parents[j]) if SK.parents[j] in keep else -1 for j in keep]
    sk = Skeleton.from_world_positions([SK.names[j] for j in keep], parents, P[keep])
    res = generate_gait(sk, "trot", 1.5, 2.0, path=Path.circle(3.0))
    m = motion_metrics(res.clip, sk, paw_targets=res.paw_targets)
    assert m.residual < 1e-9 and m.foot_skating <= 0.0005 * hip_height(sk)
    assert _stance_drift(_paws(res.clip, sk), res.contact) < 1e-9
    # On a straight path heading sideways it moves exactly like the skeleton with a root
    # joint (pitch and roll turn the body about its own axes, inside the heading).
    path = Path.straight(math.radians(70))
    a = generate_gait(sk, "bound", 3.0, 1.0, path=path).clip
    b = generate_gait(SK, "bound", 3.0, 1.0, path=path).clip
    Pa = poses_world(sk, a.sample(sk))[1]
    Pb = poses_world(SK, b.sample(SK))[1][:, keep]
    pel = sk.index("pelvis")  # (the two rigs turn about different pivots: compare about the pelvis)
    np.testing.assert_allclose(Pa - Pa[:, pel:pel + 1], Pb - Pb[:, pel:pel + 1], atol=1e-6)
