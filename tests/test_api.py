"""quadrig's public surface: what `import quadrig` gives, and the results' conventions."""

import dataclasses
import subprocess
import sys

import numpy as np

import quadrig
from quadrig.batch import BatchItem, BatchResult
from quadrig.pipeline import PlacedParams, RigResult


def test_everything_in_all_is_there():
    missing = [n for n in quadrig.__all__ if not hasattr(quadrig, n)]
    assert missing == []


def test_writers_and_ik_are_exported():
    from quadrig import ik
    from quadrig.io import bvh, gltf, gltf_anim

    assert quadrig.write_rigged_glb is gltf.write_rigged_glb
    assert quadrig.add_clips_to_glb is gltf_anim.add_clips_to_glb
    assert quadrig.write_bvh is bvh.write_bvh
    for name in ("solve_two_bone", "two_bone_batch", "solve_leg", "leg_chain", "leg_chains", "fabrik", "look_at",
                 "IKResult", "TwoBoneResult"):
        assert getattr(quadrig, name) is getattr(ik, name)


def test_timings_are_left_out_of_result_equality():
    timed = {quadrig.FitResult: ("seconds",), quadrig.SkinWeights: ("seconds",), BatchItem: ("seconds",),
             BatchResult: ("seconds",), RigResult: ("fit_seconds", "weight_seconds")}
    for cls, names in timed.items():
        compare = {f.name: f.compare for f in dataclasses.fields(cls)}
        assert all(compare[n] is False for n in names), cls
        assert sum(compare.values()) == len(compare) - len(names), cls
    assert BatchItem("a.glb", "out", "ok", seconds=1.0) == BatchItem("a.glb", "out", "ok", seconds=2.5)
    assert BatchItem("a.glb", "out", "ok") != BatchItem("a.glb", "out", "failed")


def test_results_are_dataclasses_not_tuples():
    sk = quadrig.reference_skeleton()
    bones = sk.bone_segments()
    assert isinstance(bones, quadrig.BoneSegments)
    assert bones.heads.shape == bones.tails.shape == (len(bones.joint_index), 3)
    assert bones == sk.bone_segments()
    r = quadrig.two_bone_batch(np.zeros((3, 3)), [[0, 0, 1.0], [0, 0, 5.0], [0, 0, 0.1]], 0.6, 0.6, [0, 1, 0])
    assert isinstance(r, quadrig.TwoBoneResult)
    np.testing.assert_array_equal(r.reached, [True, False, True])
    # One convention: reached is a bool per chain, residual the end's distance to its target.
    np.testing.assert_allclose(r.residual, [0.0, 3.8, 0.0], atol=1e-12)
    assert {f.name for f in dataclasses.fields(PlacedParams)} == {"skeleton", "params"}


def test_subpackages_are_attributes_of_a_bare_import():
    # A fresh interpreter: `import quadrig` alone, then each stage reached as an attribute.
    code = ("import sys, quadrig; assert 'quadrig.anim' not in sys.modules; "
            "print(quadrig.anim.generate_gait.__name__, quadrig.fit.fit_auto.__name__, quadrig.skin.__name__, "
            "quadrig.pipeline.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["generate_gait", "fit_auto", "quadrig.skin", "quadrig.pipeline"]
