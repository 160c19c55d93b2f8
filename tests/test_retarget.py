"""Retargeting a clip between fitted skeletons of the same topology."""

from __future__ import annotations

import numpy as np
import pytest

from quadrig import apply_params, reference_skeleton, rest_params
from quadrig.anim.gait import generate_gait, hip_height
from quadrig.anim.metrics import motion_metrics
from quadrig.anim.pose import poses_world
from quadrig.anim.retarget import retarget
from quadrig.anim.terrain import Terrain
from quadrig.ik import LEGS
from quadrig.skeleton import Skeleton

REST = reference_skeleton()


def _fitted():
    p = rest_params(REST, scale=1.4).replace(neck_bend=0.2, tail_curl=0.6, ankle_angle=1.1,
                                                     body_length=0.5, hind_stance_width=0.22)
    return apply_params(REST, p)


def test_retarget_onto_itself_is_the_identity():
    res = generate_gait(REST, "trot", 2.0, 1.5)
    out = retarget(res.clip, REST, REST)
    assert out.scale == 1.0 and out.reached is True and out.residual < 1e-9
    a, b = res.clip.sample(REST), out.clip.sample(REST)
    np.testing.assert_allclose(a.translations, b.translations, atol=1e-9)
    assert np.abs(np.einsum("tji,tji->tj", a.rotations, b.rotations)).min() > 1 - 1e-9


@pytest.mark.parametrize("gait", ["walk", "rotary_gallop"])
def test_retarget_keeps_feet_planted_and_footfalls(gait):
    tgt = _fitted()
    v = 0.8 if gait == "walk" else 3.0
    terrain = Terrain(lambda x, z: 0.02 * np.sin(2.0 * z) * np.cos(1.5 * x), "bumps")
    res = generate_gait(REST, gait, v, 3.0, terrain=terrain)
    src_m = motion_metrics(res.clip, REST, terrain)
    out = retarget(res.clip, REST, tgt, terrain)
    assert out.scale > 1.3
    m = motion_metrics(out.clip, tgt, terrain, paw_targets=out.paw_targets)
    assert out.reached is True and m.reached is True and m.residual < 1e-9
    np.testing.assert_allclose(m.duty, src_m.duty, atol=0.01)
    np.testing.assert_allclose(m.phase_offset, src_m.phase_offset, atol=0.01)
    assert m.penetration_leg <= 0.005
    assert m.foot_skating <= 0.0005 * hip_height(tgt)
    # The target keeps its own neck bend and tail curl (rest rotations) under the clip's motion.
    neck = tgt.index("neck_base")
    q0 = out.clip.sample(tgt, [0.0]).rotations[0, neck]
    assert abs(q0 @ tgt.rotations[neck]) > 0.95
    # Root motion scales with the legs.
    P_src = poses_world(REST, res.clip.sample(REST))[1][:, 0]
    P_tgt = poses_world(tgt, out.clip.sample(tgt))[1][:, 0]
    np.testing.assert_allclose(P_tgt[-1, 2] - P_tgt[0, 2], out.scale * (P_src[-1, 2] - P_src[0, 2]), rtol=1e-9)
    paws = [tgt.index(v[3]) for v in LEGS.values()]
    assert paws  # (indices exist on the target)


def test_retarget_rejects_bad_input():
    res = generate_gait(REST, "trot", 2.0, 0.5)
    other = Skeleton(("a", "b"), (-1, 0), np.array([[0, 0, 0], [0, 1, 0.0]]), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(ValueError, match="topology"):
        retarget(res.clip, REST, other)
    with pytest.raises(TypeError, match="clip"):
        retarget(res, REST, REST)
    with pytest.raises(TypeError, match="terrain"):
        retarget(res.clip, REST, REST, terrain=0.0)
