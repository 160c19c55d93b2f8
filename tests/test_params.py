"""Control parameters: the paper's three (eqs. 1–11) and the extended ones, as properties."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadrig import PARAM_NAMES, ControlParams, apply_params, param_model, reference_skeleton, rest_params

SK = reference_skeleton()
MODEL = param_model(SK)
REST = rest_params(SK)
P_REST = SK.world_positions()
IX = SK.index
LEGS = {
    "front_l": ["shoulder_l", "elbow_l", "wrist_l", "front_paw_l", "front_toe_l"],
    "front_r": ["shoulder_r", "elbow_r", "wrist_r", "front_paw_r", "front_toe_r"],
    "hind_l": ["hip_l", "knee_l", "hock_l", "hind_paw_l", "hind_toe_l"],
    "hind_r": ["hip_r", "knee_r", "hock_r", "hind_paw_r", "hind_toe_r"],
}
LEG_JOINTS = [IX(n) for leg in LEGS.values() for n in leg]
PAWS = [IX(n) for n in ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r")]
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def valid_params(draw, scale=None):
    s = draw(st.floats(0.01, 100.0)) if scale is None else scale
    bounds = MODEL.bounds(s)
    values = {"scale": s}
    for name in PARAM_NAMES[1:]:
        lo, hi = bounds[name]
        values[name] = draw(st.floats(lo, hi, allow_nan=False))
    return ControlParams(**values)


def angle_to_floor(P, top, bottom):
    """Angle of bottom → top to the floor, measured from the rest pose's horizontal
    direction (so angles past 90°, with the ankle ahead of the paw, read as > π/2)."""
    v = P[IX(top)] - P[IX(bottom)]
    b = (P_REST[IX(top)] - P_REST[IX(bottom)]) * [1, 0, 1]
    return math.atan2(v[1], math.copysign(math.hypot(v[0], v[2]), v @ b))


def lower_ratio(P, *chain):
    l = [np.linalg.norm(P[IX(b)] - P[IX(a)]) for a, b in zip(chain, chain[1:])]
    return l[2] / sum(l)


def upper_ratio(P, root, mid, end):
    d1 = np.linalg.norm(P[IX(mid)] - P[IX(root)])
    return d1 / (d1 + np.linalg.norm(P[IX(end)] - P[IX(mid)]))


def test_rest_params_give_rest_skeleton_exactly():
    out = apply_params(SK, REST)
    assert out == SK
    np.testing.assert_array_equal(out.world_positions(), P_REST)
    np.testing.assert_array_equal(MODEL.world_positions(REST), P_REST)


def test_rest_values_are_measured():
    assert REST.pelvis_height == P_REST[IX("pelvis"), 1]
    assert REST.neck_bend == 0.0 and REST.tail_curl == 0.0
    assert REST.ankle_angle == pytest.approx(angle_to_floor(P_REST, "hock_l", "hind_paw_l"))
    assert 1.0 < REST.ankle_angle < 1.45  # digitigrade dog
    scaled = rest_params(SK, scale=2.0)
    np.testing.assert_allclose(apply_params(SK, scaled).world_positions(), 2.0 * P_REST, atol=1e-14)


@SETTINGS
@given(valid_params())
def test_pelvis_height_and_paws_on_floor(p):
    P = apply_params(SK, p).world_positions()
    assert P[IX("pelvis"), 1] == pytest.approx(p.pelvis_height, rel=1e-12)
    assert np.all(P[PAWS, 1] == 0.0)
    # The fast path and FK of the returned skeleton agree.
    np.testing.assert_allclose(MODEL.world_positions(p), P, atol=1e-12 * p.scale)
    fresh = type(SK)(SK.names, SK.parents, apply_params(SK, p).translations, apply_params(SK, p).rotations)
    np.testing.assert_allclose(fresh.world_positions(), P, atol=1e-12 * p.scale)


@SETTINGS
@given(valid_params(), st.floats(-0.7, 0.7))
def test_neck_bend_pitches_head_by_3theta_and_leaves_legs(p, theta):
    a = apply_params(SK, p.replace(neck_bend=0.0))
    b = apply_params(SK, p.replace(neck_bend=theta))
    R_rel = b.world_rotation_matrices()[IX("head")] @ a.world_rotation_matrices()[IX("head")].T
    rv = Rotation.from_matrix(R_rel).as_rotvec()
    np.testing.assert_allclose(rv, [3 * theta, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(a.world_positions()[LEG_JOINTS], b.world_positions()[LEG_JOINTS])
    for n in ("withers", "neck_base", "neck_upper"):
        a_n = theta - p.neck_pitch if n == "withers" else theta  # the neck's pitch turns at the withers
        np.testing.assert_allclose(b.rotations[IX(n)], [math.sin(a_n / 2), 0, 0, math.cos(a_n / 2)], atol=1e-15)
    # Positive bends the neck down: a small bend lowers a nose that is ahead of the
    # joints it turns about (a neck pitched far down can hold it behind them).
    if a.position("nose")[2] > max(a.position(n)[2] for n in ("withers", "neck_base", "neck_upper")):
        small = apply_params(SK, p.replace(neck_bend=0.05))
        assert small.position("nose")[1] < a.position("nose")[1]


@SETTINGS
@given(valid_params(), st.floats(0.0, 1.75), st.sampled_from(["hip_l", "hip_r"]))
def test_ankle_angle_keeps_paw_hip_and_lengths(p, phi, hip):
    side = hip[-1]
    chain = [IX(n) for n in LEGS[f"hind_{side}"]]
    a = apply_params(SK, p).world_positions()
    b = apply_params(SK, p.replace(ankle_angle=phi)).world_positions()
    lo, hi = MODEL.ankle_reach(p.replace(ankle_angle=phi), hip)
    if not lo < hi:
        # A leg shortened (hind_leg_stretch < 1) below its root → paw distance: its upper
        # bones are straight (hip, knee and hock in line, to a bend of ~1e-6 rad that keeps
        # the leg a bend plane) whatever φ, hip and paw stay.
        assert p.hind_leg_stretch < 1.0
        u, v = b[chain[1]] - b[chain[0]], b[chain[2]] - b[chain[0]]
        assert np.linalg.norm(np.cross(u, v)) <= 1e-5 * np.linalg.norm(u) * np.linalg.norm(v)  # a hair short of straight
        np.testing.assert_array_equal(a[[chain[0], chain[3]]], b[[chain[0], chain[3]]])
        return
    got = angle_to_floor(b, f"hock_{side}", f"hind_paw_{side}")
    if got != pytest.approx(phi, abs=1e-9):
        # φ is only given up at a reach limit: the leg is straight or fully folded there,
        # at the reachable angle nearest to φ.
        l1, l2 = (np.linalg.norm(b[chain[i + 1]] - b[chain[i]]) for i in (0, 1))
        d = np.linalg.norm(b[chain[2]] - b[chain[0]])
        straight = d == pytest.approx(l1 + l2, rel=1e-9)
        assert straight or d == pytest.approx(abs(l1 - l2), rel=1e-6, abs=1e-12)
        # Fully folded, the ankle's angle is only near the reach's end (ankle below the paw).
        slack = 1e-9 if straight else 1e-2
        assert lo - slack <= got <= hi + slack
        if not lo < phi < hi:
            assert got == pytest.approx(min(max(phi, lo), hi), abs=1e-9)
    # Hip and paw (and toe) fixed, bone lengths kept, nothing else moves.
    np.testing.assert_array_equal(a[[chain[0], chain[3], chain[4]]], b[[chain[0], chain[3], chain[4]]])
    la = np.linalg.norm(np.diff(a[chain], axis=0), axis=1)
    lb = np.linalg.norm(np.diff(b[chain], axis=0), axis=1)
    np.testing.assert_allclose(la, lb, rtol=1e-9)
    others = [i for i in range(SK.num_joints) if i not in chain[1:3] and i not in [IX(f"knee_{o}") for o in "lr"]
              and i not in [IX(f"hock_{o}") for o in "lr"]]
    np.testing.assert_array_equal(a[others], b[others])


def test_unreachable_ankle_straightens_leg_at_nearest_angle():
    p = REST.replace(pelvis_height=REST.pelvis_height * 1.3, ankle_angle=0.0)
    lo, hi = MODEL.ankle_reach(p, "hip_l")
    assert lo > 0.0  # plantigrade is out of reach this tall
    P = apply_params(SK, p).world_positions()
    assert angle_to_floor(P, "hock_l", "hind_paw_l") == pytest.approx(lo, abs=1e-9)
    l1 = np.linalg.norm(P[IX("knee_l")] - P[IX("hip_l")])
    l2 = np.linalg.norm(P[IX("hock_l")] - P[IX("knee_l")])
    assert np.linalg.norm(P[IX("hock_l")] - P[IX("hip_l")]) == pytest.approx(l1 + l2, rel=1e-9)


def test_pelvis_height_moves_upper_body_by_delta():
    dh = 0.1
    P = apply_params(SK, REST.replace(pelvis_height=REST.pelvis_height + dh)).world_positions()
    upper = ["pelvis", "spine_1", "spine_3", "withers", "head", "nose", "tail_base", "tail_tip", "hip_l", "shoulder_r"]
    for n in upper:
        np.testing.assert_allclose(P[IX(n)] - P_REST[IX(n)], [0, dh, 0], atol=1e-12)
    np.testing.assert_array_equal(P[PAWS], P_REST[PAWS])


def test_pelvis_height_interpolates_leg_joints_before_ankle_solve():
    # With each ankle parameter set to the angle the stretched leg ends up at, the
    # knee/hock re-solve is a no-op and eqs. 1–3 are visible: a joint at fraction t of
    # the leg root's height moves by t·Δh (the paper's mid-leg α = 0.5).
    dh = 0.06
    t = P_REST[:, 1] / P_REST[IX("hip_l"), 1]
    stretched = P_REST.copy()
    stretched[:, 1] += t * dh
    phi = angle_to_floor(stretched, "hock_l", "hind_paw_l")
    ts = P_REST[:, 1] / P_REST[IX("shoulder_l"), 1]
    fs = P_REST.copy()
    fs[:, 1] += ts * dh
    phi_f = angle_to_floor(fs, "wrist_l", "front_paw_l")
    P = apply_params(SK, REST.replace(pelvis_height=REST.pelvis_height + dh, ankle_angle=phi, front_ankle_angle=phi_f,
                                      femur_ratio=upper_ratio(stretched, "hip_l", "knee_l", "hock_l"),
                                      metatarsus_ratio=lower_ratio(stretched, "hip_l", "knee_l", "hock_l", "hind_paw_l"),
                                      metacarpus_ratio=lower_ratio(fs, "shoulder_l", "elbow_l", "wrist_l", "front_paw_l"),
                                      humerus_ratio=upper_ratio(fs, "shoulder_l", "elbow_l", "wrist_l"))).world_positions()
    # (To a few 1e-8: the re-solve turns the knee towards the leg's rest bend plane,
    # which the interpolation tilts a little, the rest leg not being quite planar.)
    for n in ("knee_l", "hock_r"):
        np.testing.assert_allclose(P[IX(n), 1] - P_REST[IX(n), 1], t[IX(n)] * dh, atol=2e-7)
    for n in ("elbow_l", "wrist_r"):
        np.testing.assert_allclose(P[IX(n), 1] - P_REST[IX(n), 1], ts[IX(n)] * dh, atol=2e-7)


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_walk_of_1000_edits_is_drift_free(seed):
    rng = np.random.default_rng(seed)
    start = REST.replace(pelvis_height=0.5, ankle_angle=1.1, neck_bend=0.2)
    ref = apply_params(SK, start)
    p = start
    bounds = MODEL.bounds(1.0)
    for _ in range(999):
        name = PARAM_NAMES[1 + rng.integers(len(PARAM_NAMES) - 1)]
        lo, hi = bounds[name]
        p = p.replace(**{name: float(rng.uniform(lo, hi))})
        apply_params(SK, p)
    back = apply_params(SK, ControlParams(**start.to_dict()))
    assert back == ref
    np.testing.assert_array_equal(back.world_positions(), ref.world_positions())


def changed(a, b, atol=0.0):
    return {SK.names[i] for i in np.flatnonzero(np.any(np.abs(a - b) > atol, axis=1))}


def test_stance_width_changes_only_lateral_offsets_of_leg_chains():
    for name, prefix in (("front_stance_width", "front"), ("hind_stance_width", "hind")):
        w = getattr(REST, name) * 1.5
        P = apply_params(SK, REST.replace(**{name: w})).world_positions()
        moved = changed(P, P_REST)
        assert moved == set(LEGS[f"{prefix}_l"]) | set(LEGS[f"{prefix}_r"])
        np.testing.assert_array_equal(P[:, 1:], P_REST[:, 1:])  # only x changes
        paws = IX(f"{prefix}_paw_l"), IX(f"{prefix}_paw_r")
        assert P[paws[0], 0] - P[paws[1], 0] == pytest.approx(w)


def test_body_length_moves_front_body_forward_only():
    L = REST.body_length * 1.4
    P = apply_params(SK, REST.replace(body_length=L)).world_positions()
    assert P[IX("withers"), 2] - P[IX("pelvis"), 2] == pytest.approx(L)
    np.testing.assert_array_equal(P[:, :2], P_REST[:, :2])
    moved = changed(P, P_REST)
    assert "pelvis" not in moved and not moved & set(LEGS["hind_l"] + LEGS["hind_r"])
    assert {"withers", "head", "nose", "front_paw_l", "spine_2"} <= moved
    assert not any(n.startswith("tail") for n in moved)


def test_withers_rise_slopes_the_back_and_keeps_front_paws():
    r = 0.08
    P = apply_params(SK, REST.replace(withers_rise=r)).world_positions()
    assert P[IX("withers"), 1] - P[IX("pelvis"), 1] == pytest.approx(r)
    # Only heights change, except the elbows and wrists that the front ankle re-solve places.
    solved = [IX(n) for n in ("elbow_l", "wrist_l", "elbow_r", "wrist_r")]
    rest_of = [i for i in range(SK.num_joints) if i not in solved]
    np.testing.assert_array_equal(P[rest_of][:, [0, 2]], P_REST[rest_of][:, [0, 2]])
    assert angle_to_floor(P, "wrist_l", "front_paw_l") == pytest.approx(REST.front_ankle_angle, abs=1e-12)
    moved = changed(P, P_REST)
    assert not moved & set(LEGS["hind_l"] + LEGS["hind_r"] + ["pelvis", "tail_base", "tail_tip"])
    assert P[IX("front_paw_l"), 1] == 0.0 and "front_paw_l" not in moved


@pytest.mark.parametrize(
    "name, factor, measure, allowed",
    [
        ("neck_length", 1.6, lambda P: sum(np.linalg.norm(P[IX(b)] - P[IX(a)]) for a, b in
                                           (("neck_base", "neck_upper"), ("neck_upper", "head"))),
         {"neck_upper", "head", "jaw", "nose", "ear_l", "ear_r"}),
        ("head_length", 0.7, lambda P: np.linalg.norm(P[IX("nose")] - P[IX("head")]), {"jaw", "nose", "ear_l", "ear_r"}),
        ("tail_length", 2.0, lambda P: sum(np.linalg.norm(np.diff(P[SK.chain("tail_base", "tail_tip")], axis=0), axis=1)),
         {"tail_1", "tail_2", "tail_3", "tail_tip"}),
    ],
)
def test_length_params_change_what_they_name(name, factor, measure, allowed):
    v = getattr(REST, name) * factor
    P = apply_params(SK, REST.replace(**{name: v})).world_positions()
    assert measure(P) == pytest.approx(v, rel=1e-12)
    assert changed(P, P_REST) == allowed


def test_tail_curl_bends_only_the_tail_and_keeps_lengths():
    P = apply_params(SK, REST.replace(tail_curl=1.0)).world_positions()
    assert changed(P, P_REST, atol=1e-15) == {"tail_1", "tail_2", "tail_3", "tail_tip"}
    assert P[IX("tail_tip"), 1] > P_REST[IX("tail_tip"), 1]  # positive curls up
    chain = SK.chain("tail_base", "tail_tip")
    np.testing.assert_allclose(np.linalg.norm(np.diff(P[chain], axis=0), axis=1),
                               np.linalg.norm(np.diff(P_REST[chain], axis=0), axis=1), rtol=1e-12)


def test_front_ankle_angle_changes_only_front_legs():
    P = apply_params(SK, REST.replace(front_ankle_angle=1.5)).world_positions()
    assert changed(P, P_REST) == {"elbow_l", "wrist_l", "elbow_r", "wrist_r"}
    assert angle_to_floor(P, "wrist_r", "front_paw_r") == pytest.approx(1.5, abs=1e-12)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"pelvis_height": 5.0}, r"pelvis_height=5\.0 is out of range \[0\.341, 1\.1\] units"),
        ({"neck_bend": 1.0}, r"neck_bend=1\.0 is out of range \[-0\.7, 0\.7\] rad"),
        ({"ankle_angle": -0.1}, r"ankle_angle=-0\.1 is out of range"),
        ({"scale": 0.0}, r"scale=0\.0 is out of range"),
        ({"tail_length": 0.0}, r"tail_length=0\.0 is out of range"),
    ],
)
def test_out_of_range_values_are_named(change, match):
    with pytest.raises(ValueError, match=match):
        apply_params(SK, REST.replace(**change))


def test_bad_values_and_names():
    with pytest.raises(ValueError, match="ControlParams.neck_bend: expected a finite number, got nan"):
        REST.replace(neck_bend=float("nan"))
    with pytest.raises(TypeError, match="ControlParams.scale: expected a number"):
        REST.replace(scale="big")
    with pytest.raises(TypeError, match="unknown parameter"):
        REST.replace(pelvis_hieght=0.5)
    with pytest.raises(TypeError, match="expected ControlParams"):
        apply_params(SK, {"scale": 1.0})
    with pytest.raises(ValueError, match="unknown parameter"):
        ControlParams.from_dict({"bogus": 1.0}, base=REST)
    with pytest.raises(ValueError, match="missing parameter"):
        ControlParams.from_dict({"scale": 1.0})


def test_missing_joint_is_named():
    keep = [i for i, n in enumerate(SK.names) if not n.startswith("tail")]
    remap = {old: new for new, old in enumerate(keep)}
    sk = type(SK).from_world_positions([SK.names[i] for i in keep],
                                       [remap.get(SK.parents[i], -1) for i in keep], P_REST[keep])
    with pytest.raises(ValueError, match=r"missing joint\(s\) \['tail_base', 'tail_tip'\]"):
        rest_params(sk)



def test_rest_params_rejects_a_non_skeleton():
    with pytest.raises(TypeError, match="skeleton: expected Skeleton, got dict"):
        rest_params({})


@SETTINGS
@given(valid_params())
def test_vector_entry_point_matches_the_checked_one(p):
    v = np.array(p.to_vector())
    assert ControlParams.from_vector(v) == p
    assert np.array_equal(MODEL.positions_from_vector(v), MODEL.world_positions(p))
    names = ("pelvis_height", "neck_bend", "ankle_angle", "tail_curl", "femur_ratio")
    steps = np.full(len(names), -1e-7)
    P_a, D_a = MODEL.derivatives(p, names, steps)
    P_b, D_b = MODEL.derivatives(v, names, steps)
    assert np.array_equal(P_a, P_b) and np.array_equal(D_a, D_b)


def test_from_vector_checks_its_input():
    with pytest.raises(ValueError, match=f"values: expected {len(PARAM_NAMES)} numbers in PARAM_NAMES order, got 3"):
        ControlParams.from_vector([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="ControlParams.scale: expected a finite number, got nan"):
        ControlParams.from_vector([float("nan")] + REST.to_vector()[1:])

HIND = set(LEGS["hind_l"] + LEGS["hind_r"])
FRONT = set(LEGS["front_l"] + LEGS["front_r"])
TAIL = {"tail_base", "tail_1", "tail_2", "tail_3", "tail_tip"}
NECK_HEAD = {"neck_base", "neck_upper", "head", "jaw", "nose", "ear_l", "ear_r"}


def offset(P, a, b, axis):
    return P[IX(a), axis] - P[IX(b), axis]


def splay(P, root, paw):
    return (P[IX(f"{root}_l"), 0] - P[IX(f"{root}_r"), 0]) - (P[IX(f"{paw}_l"), 0] - P[IX(f"{paw}_r"), 0])


@pytest.mark.parametrize(
    "name, value, measure, allowed, rigid",
    [
        ("hip_drop", 0.12, lambda P: offset(P, "pelvis", "hip_l", 1), HIND - {"hind_paw_l", "hind_paw_r", "hind_toe_l", "hind_toe_r"}, False),
        ("hip_forward", 0.08, lambda P: offset(P, "hip_r", "pelvis", 2), HIND, True),
        ("hind_splay", 0.06, lambda P: splay(P, "hip", "hind_paw"), HIND - {"hind_paw_l", "hind_paw_r", "hind_toe_l", "hind_toe_r"}, False),
        ("shoulder_drop", 0.2, lambda P: offset(P, "withers", "shoulder_l", 1), FRONT - {"front_paw_l", "front_paw_r", "front_toe_l", "front_toe_r"}, False),
        ("shoulder_forward", -0.03, lambda P: offset(P, "shoulder_l", "withers", 2), FRONT, True),
        ("front_splay", -0.04, lambda P: splay(P, "shoulder", "front_paw"), FRONT - {"front_paw_l", "front_paw_r", "front_toe_l", "front_toe_r"}, False),
        ("tail_drop", 0.1, lambda P: offset(P, "pelvis", "tail_base", 1), TAIL, True),
        ("tail_back", 0.15, lambda P: offset(P, "pelvis", "tail_base", 2), TAIL, True),
        ("neck_base_offset", 0.2, lambda P: np.linalg.norm(P[IX("neck_base")] - P[IX("withers")]), NECK_HEAD, True),
        ("front_reach", 0.05, lambda P: offset(P, "front_paw_r", "shoulder_r", 2), FRONT - {"shoulder_l", "shoulder_r"}, False),
        ("hind_reach", -0.12, lambda P: offset(P, "hind_paw_l", "hip_l", 2), HIND - {"hip_l", "hip_r"}, False),
    ],
)
def test_placement_params_change_what_they_name(name, value, measure, allowed, rigid):
    P = apply_params(SK, REST.replace(**{name: value})).world_positions()
    assert measure(P) == pytest.approx(value, rel=1e-12, abs=1e-15)
    moved = changed(P, P_REST, atol=1e-15)
    assert moved <= allowed and moved, (moved, allowed)
    if rigid:  # moved as one block: every moved joint by the same displacement
        d = P[[IX(n) for n in moved]] - P_REST[[IX(n) for n in moved]]
        np.testing.assert_allclose(d, np.broadcast_to(d[0], d.shape), atol=1e-14)
    if name not in ("hip_forward", "shoulder_forward", "front_reach", "hind_reach"):
        np.testing.assert_array_equal(P[PAWS], P_REST[PAWS])


@pytest.mark.parametrize("name, chain", [("femur_ratio", ("hip_l", "knee_l", "hock_l")),
                                         ("humerus_ratio", ("shoulder_r", "elbow_r", "wrist_r"))])
def test_upper_bone_ratio_moves_only_the_mid_joint(name, chain):
    P = apply_params(SK, REST.replace(**{name: 0.62})).world_positions()
    assert upper_ratio(P, *chain) == pytest.approx(0.62, abs=1e-12)
    mids = {"knee_l", "knee_r"} if name == "femur_ratio" else {"elbow_l", "elbow_r"}
    assert changed(P, P_REST, atol=1e-15) == mids
    total = lambda Q: upper_ratio(Q, *chain) and (np.linalg.norm(Q[IX(chain[1])] - Q[IX(chain[0])])  # noqa: E731
                                                  + np.linalg.norm(Q[IX(chain[2])] - Q[IX(chain[1])]))
    assert total(P) == pytest.approx(total(P_REST), rel=1e-12)


def test_tail_pitch_turns_the_whole_tail_at_its_base():
    P = apply_params(SK, REST.replace(tail_pitch=0.9)).world_positions()
    assert changed(P, P_REST, atol=1e-15) == TAIL - {"tail_base"}
    v0 = P_REST[IX("tail_tip")] - P_REST[IX("tail_base")]
    v1 = P[IX("tail_tip")] - P[IX("tail_base")]
    cos = v0 @ v1 / np.linalg.norm(v0) / np.linalg.norm(v1)
    assert math.acos(min(cos, 1.0)) == pytest.approx(0.9, abs=1e-12)
    assert v1[1] > v0[1]


@SETTINGS
@given(valid_params())
def test_every_valid_params_keeps_the_body_above_the_floor(p):
    P = apply_params(SK, p).world_positions()
    for n in ("withers", "shoulder_l", "shoulder_r", "hip_l", "hip_r", "tail_base"):
        assert P[IX(n), 1] > 0, n
    assert np.isfinite(P).all()


@pytest.mark.parametrize("name, chain, phi", [
    ("metatarsus_ratio", ("hip_r", "knee_r", "hock_r", "hind_paw_r"), "ankle_angle"),
    ("metacarpus_ratio", ("shoulder_l", "elbow_l", "wrist_l", "front_paw_l"), "front_ankle_angle")])
def test_lower_leg_ratio_keeps_paw_ankle_angle_and_leg_length(name, chain, phi):
    v = getattr(REST, name) * 1.4
    P = apply_params(SK, REST.replace(**{name: v})).world_positions()
    assert lower_ratio(P, *chain) == pytest.approx(v, rel=1e-12)
    assert angle_to_floor(P, chain[2], chain[3]) == pytest.approx(getattr(REST, phi), abs=1e-12)
    length = lambda Q: sum(np.linalg.norm(Q[IX(b)] - Q[IX(a)]) for a, b in zip(chain, chain[1:]))  # noqa: E731
    assert length(P) == pytest.approx(length(P_REST), rel=1e-12)
    np.testing.assert_array_equal(P[PAWS], P_REST[PAWS])
    mids = {"knee_l", "knee_r", "hock_l", "hock_r"} if name == "metatarsus_ratio" else {"elbow_l", "elbow_r", "wrist_l", "wrist_r"}
    assert changed(P, P_REST, atol=1e-15) == mids


@pytest.mark.parametrize("pitch", [0.6, -0.45])
def test_neck_pitch_turns_neck_and_head_rigidly_at_the_withers(pitch):
    P = apply_params(SK, REST.replace(neck_pitch=pitch)).world_positions()
    assert changed(P, P_REST, atol=1e-15) == NECK_HEAD
    w = IX("withers")
    R = Rotation.from_rotvec([-pitch, 0.0, 0.0]).as_matrix()  # a lift turns about -X
    for n in NECK_HEAD:
        np.testing.assert_allclose(P[IX(n)] - P[w], R @ (P_REST[IX(n)] - P_REST[w]), atol=1e-14)
    assert (P[IX("nose")][1] > P_REST[IX("nose")][1]) == (pitch > 0)
    # With the bend, the pitch adds at the withers: the head turns by 3θ − pitch about +X.
    b = apply_params(SK, REST.replace(neck_pitch=pitch, neck_bend=0.2))
    R_rel = b.world_rotation_matrices()[IX("head")] @ SK.world_rotation_matrices()[IX("head")].T
    np.testing.assert_allclose(Rotation.from_matrix(R_rel).as_rotvec(), [0.6 - pitch, 0, 0], atol=1e-12)


@pytest.mark.parametrize("name, legs, factor", [("front_leg_stretch", ("front_l", "front_r"), 1.3),
                                                ("hind_leg_stretch", ("hind_l", "hind_r"), 1.15)])
def test_leg_stretch_lengthens_the_bones_and_keeps_paw_root_angle_and_shares(name, legs, factor):
    P = apply_params(SK, REST.replace(**{name: factor})).world_positions()
    chains = [LEGS[leg][:4] for leg in legs]
    length = lambda Q, c: sum(np.linalg.norm(Q[IX(b)] - Q[IX(a)]) for a, b in zip(c, c[1:]))  # noqa: E731
    phi = "front_ankle_angle" if name.startswith("front") else "ankle_angle"
    for c in chains:
        assert length(P, c) == pytest.approx(factor * length(P_REST, c), rel=1e-12)
        assert lower_ratio(P, *c) == pytest.approx(lower_ratio(P_REST, *c), rel=1e-12)
        assert upper_ratio(P, *c[:3]) == pytest.approx(upper_ratio(P_REST, *c[:3]), rel=1e-12)
        assert angle_to_floor(P, c[2], c[3]) == pytest.approx(getattr(REST, phi), abs=1e-12)
    # Only the mid joints (knee/elbow and hock/wrist) move; paws and roots stay.
    assert changed(P, P_REST, atol=1e-15) == {n for c in chains for n in c[1:3]}


@pytest.mark.parametrize("name, mid", [("front_leg_stretch", "elbow_l"), ("hind_leg_stretch", "knee_l")])
def test_a_nearly_straight_leg_keeps_bending_the_rest_way(name, mid):
    # Shortened towards straight, the leg's mid joint stays on the side its rest pose bends
    # to (the pole follows the rest bend), never flipping sideways or the other way.
    root = {"elbow_l": "shoulder_l", "knee_l": "hip_l"}[mid]
    end = {"elbow_l": "wrist_l", "knee_l": "hock_l"}[mid]
    def bend(P):  # the mid joint's offset from the root → end line
        u = P[IX(end)] - P[IX(root)]
        v = P[IX(mid)] - P[IX(root)]
        return v - (v @ u) / (u @ u) * u

    bend0 = bend(P_REST)
    for s in np.linspace(0.8, 1.0, 21):
        b = bend(apply_params(SK, REST.replace(**{name: float(s)})).world_positions())
        if np.linalg.norm(b) > 1e-6 * np.linalg.norm(bend0):  # (a leg too short is straight)
            cos = b @ bend0 / np.linalg.norm(b) / np.linalg.norm(bend0)
            assert cos > 0.99, s  # the same side as at rest, not flipped or turned sideways


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(valid_params())
def test_derivatives_match_finite_differences_of_full_evaluations(p):
    # The staged derivatives the fitter's Jacobian uses (exact linear and rotation
    # stages, differenced IK and angles) against central differences of whole evaluations.
    bounds = MODEL.bounds(p.scale)
    # Away from a straight leg, where a mid joint's offset from the line is √(rounding).
    for leg, phi in (("hip_l", p.ankle_angle), ("shoulder_l", p.front_ankle_angle)):
        lo, hi = MODEL.ankle_reach(p, leg)
        assume(lo + 0.05 < phi < hi - 0.05)
    Q = MODEL.world_positions(p)
    for root, mid, end in (("hip_l", "knee_l", "hock_l"), ("shoulder_l", "elbow_l", "wrist_l")):
        u, v = Q[IX(mid)] - Q[IX(root)], Q[IX(end)] - Q[IX(mid)]
        assume(np.linalg.norm(np.cross(u, v)) > 0.1 * np.linalg.norm(u) * np.linalg.norm(v))  # bent ≥ 6°
    names = [n for n in PARAM_NAMES if n != "scale"]
    steps = []
    for n in names:
        lo, hi = bounds[n]
        h = 1e-5 * (hi - lo)
        steps.append(h if getattr(p, n) + h <= hi else -h)
    P, dP = MODEL.derivatives(p, names, steps)
    np.testing.assert_array_equal(P, MODEL.world_positions(p))
    for n, h, d in zip(names, steps, dP):
        # The same forward difference, of whole evaluations: only rounding may differ
        # (a bent leg's IK amplifies it, hence the step of 1e-5 of the range).
        ref = (MODEL.world_positions(p.replace(**{n: getattr(p, n) + h})) - P) / h
        np.testing.assert_allclose(d, ref, atol=1e-4 * max(1.0, np.abs(ref).max()), err_msg=n)
    with pytest.raises(ValueError, match="names: 'scale'"):
        MODEL.derivatives(p, ["scale"], [1e-6])


def test_a_long_slanted_front_leg_does_not_flip_its_elbow():
    # A case where the old pole (the interpolated elbow itself) turned the elbow to the
    # opposite side (cos −0.95 to its rest bend): a long (1.4×), slanted, narrowed leg.
    p = REST.replace(pelvis_height=1.0803, body_length=1.0124, withers_rise=0.0995, front_stance_width=0.5796,
                     shoulder_drop=0.0727, shoulder_forward=0.0607, front_splay=-0.1245, humerus_ratio=0.5736,
                     front_reach=0.1396, metacarpus_ratio=0.3856, front_ankle_angle=0.6849, front_leg_stretch=1.3982)
    P = apply_params(SK, p).world_positions()
    for side in "lr":
        root, mid, end = (IX(f"{n}_{side}") for n in ("shoulder", "elbow", "wrist"))

        def bend(Q):
            u, v = Q[end] - Q[root], Q[mid] - Q[root]
            return v - (v @ u) / (u @ u) * u

        b, b0 = bend(P), bend(P_REST)
        assert b @ b0 / np.linalg.norm(b) / np.linalg.norm(b0) > 0.9


def test_derivatives_of_a_subset_match_those_of_all():
    # Any subset of names (none of them linear, or none at all) gives the same columns.
    p = REST.replace(neck_bend=0.2, tail_curl=0.4, ankle_angle=1.1, front_leg_stretch=1.1)
    names = [n for n in PARAM_NAMES if n != "scale"]
    steps = [1e-7] * len(names)
    _, every = MODEL.derivatives(p, names, steps)
    for subset in (["ankle_angle", "tail_curl"], ["metatarsus_ratio"], []):
        P, d = MODEL.derivatives(p, subset, [1e-7] * len(subset))
        assert d.shape == (len(subset), SK.num_joints, 3)
        np.testing.assert_array_equal(d, every[[names.index(n) for n in subset]])
