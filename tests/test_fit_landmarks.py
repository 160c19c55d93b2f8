"""Landmark fitting (paper eq. 12): synthetic recovery, subsets, placement, files, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.landmarks import FitResult, fit_landmarks, landmarks_from_json, load_landmarks
from quadrig.fit.orient import detect_orientation
from quadrig.geometry import mesh_from_arrays
from quadrig.io.mesh import load_mesh
from quadrig.skeleton import PARAM_NAMES, PARAMS_PAPER, SEMANTIC_JOINTS, param_model, reference_skeleton
from quadrig.skeleton.params import LENGTH_PARAMS

SK = reference_skeleton()
MODEL = param_model(SK)


def random_params(rng, scale=None):
    """Valid params well inside their bounds, with ankle angles the legs can reach."""
    s = float(scale if scale is not None else rng.uniform(0.3, 8.0))
    b = MODEL.bounds(s)
    vals = {n: rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)) for n, (lo, hi) in b.items() if n != "scale"}
    p = MODEL.rest_params(s).replace(**vals)
    for leg, name, ankle, paw, stretch in (("hip_l", "ankle_angle", "hock_l", "hind_paw_l", "hind_leg_stretch"),
                                           ("shoulder_l", "front_ankle_angle", "wrist_l", "front_paw_l",
                                            "front_leg_stretch")):
        # A leg too short to reach its paw is straight whatever its ankle angle (which
        # then cannot be recovered): lengthen it until a range of angles is reachable.
        lo, hi = MODEL.ankle_reach(p, leg)
        while hi - lo < 0.2 and getattr(p, stretch) < b[stretch][1] / 1.02:
            p = p.replace(**{stretch: getattr(p, stretch) * 1.02})
            lo, hi = MODEL.ankle_reach(p, leg)
        lo, hi = max(lo, b[name][0]), min(hi, b[name][1])
        for _ in range(50):  # also avoid the window where the ankle would come too close to the root
            p = p.replace(**{name: lo + rng.uniform(0.02, 0.98) * (hi - lo)})
            v = MODEL.world_positions(p)[SK.index(ankle)] - MODEL.world_positions(p)[SK.index(paw)]
            if abs(np.arctan2(v[1], np.hypot(v[0], v[2])) - getattr(p, name)) < 1e-9:
                break
    return p


def placed_targets(params, names, yaw, t):
    P = MODEL.world_positions(params)
    R = Rotation.from_euler("y", yaw).as_matrix()
    return {n: R @ P[SK.index(n)] + t for n in names}


# Seeds 59, 62, 92 and 285 stop in a local minimum without `fit_landmarks`' restarts:
# 62 curls the tail the wrong way (tail_curl 4.6 rad off), 59 and 92 leave an ankle
# angle beyond its leg's reach, where the cost is flat in it, and 285 a front leg too
# short to reach its paw at all.
@pytest.mark.parametrize("seed", [*range(6), 59, 62, 92, 285])
def test_synthetic_recovery_of_every_parameter(seed):
    rng = np.random.default_rng(seed)
    truth = random_params(rng)
    targets = placed_targets(truth, SK.names, rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5, 3))
    fit = fit_landmarks(SK, targets)
    assert isinstance(fit, FitResult)
    for n in PARAM_NAMES:
        tol = 1e-6 * (truth.scale if n in LENGTH_PARAMS or n == "scale" else 1.0)
        assert abs(getattr(fit.params, n) - getattr(truth, n)) < tol, n
    assert fit.total_rss < 1e-6 * truth.scale
    # Joints are reported in the targets' (file) frame.
    for n in ("pelvis", "nose", "hind_paw_l"):
        np.testing.assert_allclose(fit.skeleton.position(n), targets[n], atol=1e-6 * truth.scale)


def test_recovery_through_an_orientation(models_dir):
    """Targets in a file that is +Z up and faces -X: the same params come back."""
    rng = np.random.default_rng(11)
    truth = random_params(rng, scale=2.0)
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    R = np.round(Rotation.from_euler("xyz", (90, 0, 90), degrees=True).as_matrix())
    turned = mesh_from_arrays(m.vertices @ R.T, m.faces)
    orient = detect_orientation(turned)
    canon = placed_targets(truth, SK.names, 0.3, np.array([0.1, 0.0, -0.2]))
    targets = {n: orient.to_file(p) for n, p in canon.items()}
    fit = fit_landmarks(SK, targets, orientation=orient)
    assert abs(fit.params.pelvis_height - truth.pelvis_height) < 1e-6
    assert abs(fit.yaw - 0.3) < 1e-6
    np.testing.assert_allclose(fit.skeleton.position("nose"), targets["nose"], atol=1e-6)


def test_paper_params_only():
    """With the other parameters known, the paper's three (h, θ, φ) are recovered."""
    rng = np.random.default_rng(3)
    truth = random_params(rng, scale=1.5)
    reach = MODEL.ankle_reach(truth, "hip_l")
    init = truth.replace(pelvis_height=truth.pelvis_height * 0.9, neck_bend=0.0, ankle_angle=0.5 * (reach[0] + reach[1]))
    targets = placed_targets(truth, SEMANTIC_JOINTS, 0.0, np.zeros(3))
    fit = fit_landmarks(SK, targets, free=PARAMS_PAPER, init=init, root_free=(),
                        root_fixed={"x": 0.0, "y": 0.0, "z": 0.0, "yaw": 0.0})
    for n in PARAMS_PAPER:
        assert abs(getattr(fit.params, n) - getattr(truth, n)) < 1e-6, n
    for n in set(PARAM_NAMES) - set(PARAMS_PAPER):
        assert getattr(fit.params, n) == pytest.approx(getattr(init, n), rel=1e-12, abs=1e-12), n


def test_bounds_are_respected():
    """Targets of a skeleton stretched beyond the ranges give a fit on the bounds."""
    targets = placed_targets(MODEL.rest_params(1.0), SEMANTIC_JOINTS, 0.0, np.zeros(3))
    targets["nose"] = targets["nose"] + np.array([0.0, 0.0, 50.0])
    fit = fit_landmarks(SK, targets)
    MODEL.validate(fit.params)  # raises if outside


def test_zero_weight_ignores_a_target():
    truth = MODEL.rest_params(1.0).replace(neck_bend=0.2)
    targets = placed_targets(truth, SK.names, 0.0, np.zeros(3))
    targets["tail_tip"] = targets["tail_tip"] + 10.0  # an outlier
    fit = fit_landmarks(SK, targets, weights={"tail_tip": 0.0})
    assert abs(fit.params.neck_bend - 0.2) < 1e-6
    assert fit.errors.per_joint[fit.errors.names.index("tail_tip")] > 9.0


def test_real_landmarks_give_a_table(models_dir):
    marks = load_landmarks(models_dir / "quaternius-husky" / "Husky.landmarks.json")
    fit = fit_landmarks(SK, marks, regularization=1e-3)
    assert set(fit.errors.names) == set(marks)
    P = {n: fit.skeleton.position(n) for n in marks}
    e = np.array([np.linalg.norm(P[n] - marks[n]) for n in fit.errors.names])
    np.testing.assert_allclose(fit.errors.per_joint, e)
    assert fit.total_sum == pytest.approx(e.sum()) and fit.total_rss == pytest.approx(np.sqrt((e * e).sum()))
    doc = fit.to_json()
    assert set(doc) == {"params", "joints", "seconds", "orientation", "orientation_confidence",
                        "quadruped_confidence"} and len(doc["joints"]) == SK.num_joints


# -- landmark files -------------------------------------------------------------------------
def test_landmark_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{oops")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_landmarks(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_landmarks(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="expected a 'landmarks' object"):
        landmarks_from_json({"pelvis": [0, 0, 0]})
    with pytest.raises(ValueError, match="'landmarks' is empty"):
        landmarks_from_json({"landmarks": {}})
    with pytest.raises(ValueError, match="landmark 'pelvis' must be"):
        landmarks_from_json({"landmarks": {"pelvis": [0, 1]}})
    with pytest.raises(ValueError, match="landmark 'head' must be"):
        landmarks_from_json(json.loads('{"landmarks": {"head": [0, NaN, 1]}}'))
    with pytest.raises(ValueError, match="expected a JSON object"):
        landmarks_from_json([1, 2])


# -- argument errors --------------------------------------------------------------------------
TARGETS = placed_targets(MODEL.rest_params(1.0), SEMANTIC_JOINTS, 0.0, np.zeros(3))


@pytest.mark.parametrize("kwargs,exc,match", [
    (dict(targets={}), ValueError, "targets: expected a non-empty dict"),
    (dict(targets={"paw": [0, 0, 0]}), ValueError, r"targets: unknown joint name\(s\) \['paw'\]"),
    (dict(targets={"pelvis": [0, 0]}), ValueError, "must be \\(3,\\)"),
    (dict(targets={"pelvis": [0, np.nan, 0]}), ValueError, "must be finite"),
    (dict(weights={"pelvis": -1.0}), ValueError, "weights: 'pelvis' must be a finite number ≥ 0"),
    (dict(weights={"jaw": 1.0}), ValueError, "not in targets"),
    (dict(weights=[1.0]), TypeError, "weights: expected a dict"),
    (dict(weights={n: 0.0 for n in SEMANTIC_JOINTS}), ValueError, "at least one target"),
    (dict(free=["scale", "leg_length"]), ValueError, r"free: unknown parameter\(s\) \['leg_length'\]"),
    (dict(root_free=["roll"]), ValueError, "root_free: unknown placement dof"),
    (dict(root_free=["x"], root_fixed={"x": 0.0}), ValueError, "root_fixed"),
    (dict(regularization=-1), ValueError, "regularization: expected a number ≥ 0"),
    (dict(init={"scale": 1.0}), TypeError, "init: expected ControlParams"),
    (dict(orientation="up"), TypeError, "orientation: expected Orientation"),
])
def test_argument_errors(kwargs, exc, match):
    args = dict(targets=TARGETS)
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        fit_landmarks(SK, **args)


def test_skeleton_type_error():
    with pytest.raises(TypeError, match="skeleton: expected Skeleton"):
        fit_landmarks("dog", TARGETS)


def test_fast_solver_agrees_with_scipy_trf():
    """The Broyden Levenberg–Marquardt solver reaches scipy's trf optimum (or a better
    one: trf runs once from the start, without restarts) on noisy targets."""
    rng = np.random.default_rng(5)
    truth = random_params(rng, scale=2.5)
    targets = placed_targets(truth, SEMANTIC_JOINTS[:20], 0.4, np.array([1.0, 0.0, -1.0]))
    targets = {n: p + rng.normal(0.0, 0.02, 3) for n, p in targets.items()}
    fast = fit_landmarks(SK, targets)
    ref = fit_landmarks(SK, targets, method="trf")
    assert fast.total_rss <= ref.total_rss * (1 + 1e-3)
    with pytest.raises(ValueError, match="method: expected 'lm' or 'trf'"):
        fit_landmarks(SK, targets, method="bfgs")


def test_cached_rest_jacobian_matches_finite_differences():
    """A cold start (the cached rest Jacobian) and a start from the same rest params passed
    as ``init`` (finite differences) solve to the same parameters."""
    rng = np.random.default_rng(9)
    truth = random_params(rng, scale=1.7)
    targets = placed_targets(truth, SK.names, -0.7, np.array([0.5, 0.0, 2.0]))
    cold = fit_landmarks(SK, targets)
    warm = fit_landmarks(SK, targets, init=MODEL.rest_params(cold.params.scale))
    for n in PARAM_NAMES:
        assert getattr(cold.params, n) == pytest.approx(getattr(warm.params, n), rel=1e-5, abs=1e-6), n
    # Only the free parameters are differenced; the rest keep their rest values.
    sub = fit_landmarks(SK, targets, free=("scale", "pelvis_height", "body_length"))
    assert sub.params.neck_bend == MODEL.rest_params(sub.params.scale).neck_bend


def test_staged_jacobian_equals_plain_differences():
    """The Jacobian that skips model stages is the plain forward-difference one."""
    from quadrig.fit import landmarks as lm

    rng = np.random.default_rng(3)
    init = random_params(rng, scale=1.3)
    idx = np.array([SK.index(n) for n in SK.names])
    Q = MODEL.world_positions(random_params(rng, scale=1.3))
    prob = lm._Problem(MODEL, init, tuple(PARAM_NAMES), lm.ROOT_DOFS, idx, Q, np.ones((len(idx), 1)), 0.01)
    lo, hi = prob.bounds_box()
    x = prob.x0(0.3, np.array([0.1, 0.0, -0.2]))

    def fun(v):
        return prob.residuals(v, 0.3, np.zeros(3))

    f = fun(x)
    J, _ = prob.jacobian(x, f, 0.3, np.zeros(3), hi)
    np.testing.assert_allclose(J, lm._forward_differences(fun, x, f, hi), rtol=1e-6, atol=1e-6)


# -- landmarks added to the automatic estimate -------------------------------------------------
SIX = ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r", "head", "pelvis")
RIGGED = ("fox/Fox", "quaternius-cow/Cow", "quaternius-deer/Deer", "quaternius-farm-cow/Cow",
          "quaternius-farm-horse/Horse", "quaternius-farm-llama/Llama", "quaternius-farm-pig/Pig",
          "quaternius-farm-pug/Pug", "quaternius-farm-sheep/Sheep", "quaternius-farm-zebra/Zebra",
          "quaternius-horse/Horse", "quaternius-husky/Husky")


@pytest.mark.parametrize("rel", RIGGED)
def test_six_landmarks_add_to_the_mesh_estimate(models_dir, rel):
    from quadrig.fit.auto import calibrate_constants, fit_auto
    from quadrig.fit.calibrate import shared_rig_measures

    mesh = load_mesh(models_dir / f"{rel}.glb")
    truth = load_landmarks(models_dir / f"{rel}.landmarks.json")
    orient = detect_orientation(mesh)
    body = float(np.ptp(mesh.vertices @ orient.forward))
    six = {n: truth[n] for n in SIX if n in truth}
    others = [n for n in truth if SK.has(n) and n not in six]
    # The rigs that condition the constants are the others (leave-one-out, as bench_fit's section 2).
    rigs = [m for name, m in shared_rig_measures().items() if name != rel.split("/")[0]]
    assert len(rigs) == 11
    fit = fit_auto(mesh, SK, landmarks=six, rigs=rigs)

    def err(f, names):
        return np.array([np.linalg.norm(f.skeleton.position(n) - truth[n]) for n in names]) / body

    # The landmarks are met as closely as the parameters can meet this rig at all: within
    # half a percent of the largest miss of a fit to every one of its landmarks (the llama's
    # long neck leaves that at 2.8 %, the others 0.3-1.3 %).
    names = [n for n in truth if SK.has(n)]
    floor = fit_landmarks(SK, {n: truth[n] for n in names}, orientation=orient, regularization=1e-2)
    assert err(fit, list(six)).max() <= err(floor, names).max() + 0.005
    # The joints they do not name are placed no worse than the mesh alone places them (the
    # automatic fit with the same rigs' constants), but for what the parameters cannot
    # express with the landmarks held (the floor's largest miss) and the same half percent.
    alone = fit_auto(mesh, SK, constants=calibrate_constants(rigs))
    assert err(fit, others).mean() <= err(alone, others).mean() + err(floor, names).max() + 0.005


def test_a_landmark_weight_says_how_closely_it_is_met(models_dir):
    from quadrig.fit.auto import fit_auto

    mesh = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    base = fit_auto(mesh, SK)
    target = base.skeleton.position("head") + [0.0, 0.0, 0.15]
    miss = {w: np.linalg.norm(fit_auto(mesh, SK, landmarks={"head": target}, landmark_weights={"head": w})
                              .skeleton.position("head") - target) for w in (0.0, 1.0, 100.0)}
    assert miss[100.0] < miss[1.0] < miss[0.0]
    assert miss[100.0] < 0.01 * 0.15 * 10


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(landmarks={"tail_99": [0, 0, 0]}), ValueError, r"landmarks: unknown joint name\(s\) \['tail_99'\]"),
    (dict(landmarks={"head": [0, np.nan, 0]}), ValueError, r"landmarks\['head'\]: expected a finite \(3,\)"),
    (dict(landmarks={"head": [0, 1]}), ValueError, r"landmarks\['head'\]: expected a finite \(3,\)"),
    (dict(landmarks={}), ValueError, "landmarks: expected a non-empty dict"),
    (dict(landmarks={"head": [0, 1, 2]}, landmark_weights={"head": -1.0}), ValueError,
     r"landmark_weights\['head'\]: expected a finite weight ≥ 0, got -1.0"),
    (dict(landmarks={"head": [0, 1, 2]}, landmark_weights={"nose": 1.0}), ValueError,
     r"landmark_weights: name\(s\) \['nose'\] are not among the landmarks \['head'\]"),
    (dict(landmarks={"head": [0, 1, 2]}, landmark_weights=[1.0]), TypeError, "landmark_weights: expected a dict"),
])
def test_landmark_argument_errors(models_dir, kwargs, exc, match):
    from quadrig.fit.auto import fit_auto

    mesh = load_mesh(models_dir / "quaternius-farm-pig" / "Pig.glb")
    with pytest.raises(exc, match=match):
        fit_auto(mesh, SK, **kwargs)


def test_landmark_weights_in_a_file(tmp_path):
    from quadrig.fit.landmarks import landmark_weights_from_json, load_landmark_weights

    p = tmp_path / "l.json"
    p.write_text(json.dumps({"landmarks": {"head": [0, 1, 2], "nose": [0, 1, 3]}, "weights": {"head": 4}}))
    assert load_landmark_weights(p) == {"head": 4.0}
    assert landmark_weights_from_json({"landmarks": {"head": [0, 1, 2]}}) == {}
    with pytest.raises(ValueError, match="weight of 'head' must be a finite number ≥ 0, got -2"):
        landmark_weights_from_json({"landmarks": {"head": [0, 1, 2]}, "weights": {"head": -2}})
    with pytest.raises(ValueError, match="weight for 'tail_tip', which is not among the landmarks"):
        landmark_weights_from_json({"landmarks": {"head": [0, 1, 2]}, "weights": {"tail_tip": 1}})
    with pytest.raises(ValueError, match="expected 'weights' to be an object"):
        landmark_weights_from_json({"landmarks": {"head": [0, 1, 2]}, "weights": [1]})
