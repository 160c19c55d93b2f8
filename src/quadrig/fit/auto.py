"""Automatic fitting: estimate target joints from the mesh, then solve eq. 12 against them.

1. **Estimate** (`estimate_targets`): joint targets from the mesh alone, canonical frame.
2. **Landmarks add to the mesh**: given landmarks, they replace the estimate of the
   joints they name, and the joints placed relative to them follow (the withers on
   the spine from a given pelvis, the neck base from a given head, a leg sideways
   with its given paw). They also say which conventions the rig follows: the
   constants come from the artist rigs whose own conventions are nearest the
   landmarks' (`conditioned_constants`). Then they join the targets as heavy ones
   (`LANDMARK_WEIGHT`), so the solve pulls the estimated skeleton onto them while the
   mesh still places every other joint. (Moving the other estimates by the
   landmarks' offsets, blended by distance, made them worse: an offset is its rig's
   convention for that joint alone. Sideways a leg is one: every rig's leg joints
   share their paw's x.)
3. **Solve** `fit_landmarks` with per-joint weights, the root kept on the floor.
4. **Inside** (`inside.py`): joints that end outside the mesh get new targets inside,
   over up to four rules; the fit with the fewest joints outside is kept.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..geometry import Mesh
from ..skeleton import Skeleton, reference_skeleton
from .align import animal_axes, given_turn, turned_back, turned_mesh
from .calibrate import calibrate_constants, conditioned_constants, measure_constants, shared_rig_measures
from .estimate import DEFAULT_CONSTANTS, HEAD_TURNED, AutoConstants, AutoTargets, estimate_targets
from .estimate_neck import _yawed
from .inside import inside_posed, inside_refit
from .landmarks import SHAPE_PARAMS, FitResult, _check_names, fit_landmarks
from .orient import detect_orientation
from .orient_confirm import confirmed_fit
from .pose import pose_to_mesh

__all__ = ["fit_auto", "LANDMARK_WEIGHT", "estimate_targets", "AutoTargets", "AutoConstants", "DEFAULT_CONSTANTS",
           "measure_constants", "calibrate_constants"]

#: A landmark's default weight: the estimated targets weigh 0.3 to 1, so a landmark is
#: met almost exactly while the estimate still places every joint it does not name.
LANDMARK_WEIGHT = 10.0


def _check_landmarks(landmarks, landmark_weights, skeleton: Skeleton) -> tuple[dict, dict]:
    """Validated copies of ``landmarks`` (name → (3,) finite) and their weights (≥ 0)."""
    if not isinstance(landmarks, dict) or not landmarks:
        raise ValueError(f"landmarks: expected a non-empty dict of joint name → (3,) position, got {landmarks!r:.80}")
    _check_names(landmarks, skeleton, "landmarks")
    marks = {}
    for n, v in landmarks.items():
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"landmarks[{n!r}]: expected a finite (3,) position, got {v!r}")
        marks[n] = a
    lw = {} if landmark_weights is None else landmark_weights
    if not isinstance(lw, dict):
        raise TypeError(f"landmark_weights: expected a dict of name → weight, got {type(lw).__name__}")
    extra = [n for n in lw if n not in marks]
    if extra:
        raise ValueError(f"landmark_weights: name(s) {extra} are not among the landmarks {list(marks)}")
    weights = {}
    for n in marks:
        w = lw.get(n, LANDMARK_WEIGHT)
        if not (isinstance(w, (int, float)) and not isinstance(w, bool) and np.isfinite(w) and w >= 0):
            raise ValueError(f"landmark_weights[{n!r}]: expected a finite weight ≥ 0, got {w!r}")
        weights[n] = float(w)
    return marks, weights


def fit_auto(mesh: Mesh, skeleton: Skeleton | None = None, up=None, forward=None, *,
             samples: int = 8000, regularization: float = 0.02,
             constants: AutoConstants = DEFAULT_CONSTANTS, landmarks: dict | None = None,
             landmark_weights: dict | None = None, rigs=None) -> FitResult:
    """Fit the skeleton to ``mesh``: from the mesh alone, or with a few landmarks added.

    Parameters
    ----------
    mesh : Mesh (``load_mesh``), any orientation, watertight or not, one or several parts.
    skeleton : rest Skeleton (default `reference_skeleton()`).
    up, forward : optional axis overrides (``"+y"``, ``"-x"``, …, or as directions ``"X,Y,Z"``
        in the file frame for a file turned off the animal's axes: up alone, or both).
    samples : int, surface samples used by the estimation.
    regularization : float, pull of the parameters towards the rest proportions.
    constants : AutoConstants, where joints sit relative to the measured geometry
        (`calibrate_constants` makes others from artist rigs).
    landmarks : optional dict joint name → (3,) position in the file frame, mesh units.
        They join the estimate as targets (replacing its estimate of the joints they
        name); joints they do not name still come from the mesh.
    landmark_weights : optional dict landmark name → weight ≥ 0 (default
        `LANDMARK_WEIGHT` each).
    rigs : optional sequence of `measure_constants` dicts of artist rigs (default
        `shared_rig_measures()`'s values): with landmarks, the constants come from the rigs
        whose conventions are nearest theirs (`conditioned_constants`) instead of
        ``constants``; an empty sequence keeps ``constants``.

    Returns
    -------
    FitResult in the file frame; ``targets`` holds the estimated targets (file frame),
    those of a head turned aside where the mesh's head is (the shape fit held it
    straightened, `AutoTargets.head_yaw`).
    The scale is held at the size of the best similarity fit of the rest skeleton to
    the targets (see `SHAPE_PARAMS`).

    Raises
    ------
    TypeError for a non-Mesh; ValueError for a mesh flat along an axis, for unknown
    landmark names, non-finite landmarks or negative weights.
    """
    t_start = time.perf_counter()
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
    if not isinstance(constants, AutoConstants):
        raise TypeError(f"constants: expected AutoConstants, got {type(constants).__name__}")
    skeleton = skeleton or reference_skeleton()
    u_in, f_in = (up if up is not None else mesh.up), (forward if forward is not None else mesh.forward)
    # A file turned off the animal's axes (a scan) is fitted turned onto them: axes given as
    # directions, or else read from the mesh.
    turn = animal_axes(mesh) if u_in is None and f_in is None else given_turn(mesh, u_in, f_in)
    if turn is not None:
        if landmarks is not None:
            _check_landmarks(landmarks, landmark_weights, skeleton)
            landmarks = {n: turn.R @ np.asarray(p, dtype=np.float64) for n, p in landmarks.items()}
        turned = turned_mesh(mesh, turn.R)
        axes = ("+y" if u_in is not None else None, "+z" if f_in is not None else None)
        fit = fit_auto(turned, skeleton, *axes, samples=samples,
                       regularization=regularization, constants=constants, landmarks=landmarks,
                       landmark_weights=landmark_weights, rigs=rigs)
        return dataclasses.replace(turned_back(fit, turn, turned if u_in is None else None),
                                   seconds=time.perf_counter() - t_start)
    if (up if up is not None else mesh.up) is None or (forward if forward is not None else mesh.forward) is None:
        # Detected axes are confirmed by fits under each hypothesis when unsure (orient_confirm).
        fit = confirmed_fit(mesh, lambda o: _fit_oriented(mesh, skeleton, o, samples, regularization, constants,
                                                          landmarks, landmark_weights, rigs),
                            up, forward)
        return dataclasses.replace(fit, seconds=time.perf_counter() - t_start)
    if landmarks is not None:
        _check_landmarks(landmarks, landmark_weights, skeleton)  # before the axes, as ever
    fit = _fit_oriented(mesh, skeleton, detect_orientation(mesh, up, forward), samples, regularization, constants,
                        landmarks, landmark_weights, rigs)
    return dataclasses.replace(fit, seconds=time.perf_counter() - t_start)


def _fit_oriented(mesh: Mesh, skeleton: Skeleton, orient, samples, regularization, constants, landmarks,
                  landmark_weights, rigs) -> FitResult:
    """`fit_auto` of ``mesh`` in the `Orientation` ``orient`` (both axes given, as
    ``detect_orientation(mesh, up, forward)`` gives them), its other arguments as there."""
    marks, mark_w = _check_landmarks(landmarks, landmark_weights, skeleton) if landmarks is not None else ({}, {})
    # The landmarks join the estimate itself: joints placed relative to them follow them.
    given = {n: orient.to_canonical(p) for n, p in marks.items()}
    rigs = tuple(shared_rig_measures().values()) if rigs is None else tuple(rigs)
    if marks and rigs:
        # Where the landmarks sit relative to the mesh says which rigs' conventions they
        # follow; those rigs place the joints the landmarks do not name.
        est = estimate_targets(mesh, orient, samples,
                               lambda geo: conditioned_constants(measure_constants(geo, given), rigs), given)
    else:
        est = estimate_targets(mesh, orient, samples, constants, given)
    # Only the joints this skeleton has (a custom one may lack the mid-tail joint).
    targets = {n: orient.to_file(p) for n, p in est.targets.items() if skeleton.has(n)}
    weights = {n: est.weights[n] for n in targets}
    root_free = ("x", "z", "yaw")
    if marks:
        targets.update(marks)
        weights.update(mark_w)
        root_free = ("x", "y", "z", "yaw")  # the landmarks say where the paws are
    root_fixed = {} if "y" in root_free else {"y": constants.paw_lift * est.height}
    kw = dict(orientation=orient, root_free=root_free, root_fixed=root_fixed,
              regularization=regularization, tol=1e-9, free=SHAPE_PARAMS)
    # (The tail curl's two basins, a raised tail reached curling either way, are
    # fit_landmarks' own restarts.)
    fit = fit_landmarks(skeleton, targets, weights, **kw)
    # Joints that end outside the mesh get new targets inside (see `inside_refit`);
    # a landmarked joint stays where the user put it, inside or not.
    fit = inside_refit(mesh, skeleton, fit, targets, weights, est, orient, kw, keep=marks)
    if est.head_yaw:
        # The shape was solved for a turned head straightened into the midline plane; the
        # pose stage turns it back, so the result's targets (a report's "ideal") are the mesh's head.
        turned = {n: orient.to_file(_yawed(est.targets[n], est.head_pivot, est.head_yaw))
                  for n in HEAD_TURNED if n in fit.targets and n not in marks}
        fit = dataclasses.replace(fit, targets={**fit.targets, **turned})
    # The standing shape posed as the mesh is (a trunk that is not level: shape fitted again with it).
    fit = pose_to_mesh(mesh, fit, est, orient, keep=marks, trunk=None if marks else (
        skeleton, lambda o, given=None: estimate_targets(mesh, o, samples, constants, given), kw))
    return inside_posed(mesh, fit, est, orient, keep=marks)  # leg joints the pose leaves outside
