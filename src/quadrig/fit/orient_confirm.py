"""Confirm a detected orientation by fitting the skeleton with the head at either end.

`detect_orientation` decides up and the head end from structure and says how sure it
is (`Orientation.confidence`). When the head vote is a coin toss (below
`CONFIRM_BELOW`) the skeleton is fitted under each of its `Orientation.hypotheses`
(the chosen one and the head end reversed), and the fit that scores best is kept. The
measure, higher is better:

    score = (semantic joints inside the mesh) / (semantic joints)
            − (E of the fit to its own targets) / (body length)

A skeleton fitted back to front puts joints outside the body (a head chain in a thin
tail) and misses its targets more. An alternative hypothesis under which the fit fails
(no legs found on that floor) drops out. The measure is weak (on the posed variants it
prefers the reversed fit about a third of the time), so it only decides where the
structure cannot; an unsure up is warned about, not fitted.

The confidence then reported combines both: with s the structure's margin
(`Orientation.margin`) and m = (best − runner-up) / (|best| + |runner-up|) the fits'
margin, it is 1 − (1 − s)(1 − m) when the fits agree with the structure and
m · (1 − s) when they overrule it, times the quadruped confidence (as the detection's).
Below `WARN_BELOW` the CLI prints `orientation_warning`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry import Mesh
from ..skeleton import SEMANTIC_JOINTS
from .orient import CONFIRM_BELOW, Orientation, detect_orientation

__all__ = ["CONFIRM_BELOW", "WARN_BELOW", "QUADRUPED_WARN_BELOW", "confidence_json", "confirmed_fit", "fit_score",
           "orientation_lines", "orientation_warning", "quadruped_warning"]

#: Orientation confidence below which the CLI warns (names --up / --forward).
WARN_BELOW = 0.25
#: Quadruped confidence below which the CLI says the shape does not look like a quadruped.
QUADRUPED_WARN_BELOW = 0.5


def fit_score(mesh: Mesh, fit) -> float:
    """The confirm measure of a `FitResult` on ``mesh`` (see the module docstring)."""
    names = [n for n in SEMANTIC_JOINTS if fit.skeleton.has(n)]
    inside = mesh.contains(np.array([fit.skeleton.position(n) for n in names]))
    length = float(np.ptp(fit.orientation.to_canonical(mesh.welded().vertices)[:, 2]))
    return float(np.mean(inside)) - float(fit.total_rss) / max(length, 1e-300)


def confirmed_fit(mesh: Mesh, fit_oriented, up=None, forward=None, score=fit_score):
    """Detect the orientation of ``mesh`` and fit under it, confirming by fits when unsure.

    Parameters
    ----------
    mesh : Mesh, file frame.
    fit_oriented : callable (up, forward) → FitResult, the fit with both axes given
        (``"+y"``, ``"-z"``, …), e.g. ``fit_auto`` with its other arguments bound.
    up, forward : optional overrides; with both given there is nothing to confirm.
    score : callable (mesh, FitResult) → float, higher is better (`fit_score`).

    Returns
    -------
    FitResult whose ``orientation`` carries ``detected``, ``confidence``,
    ``quadruped_confidence`` and ``hypotheses`` of the detection (and the confirm).
    """
    o = detect_orientation(mesh, up, forward)
    if len(o.hypotheses) < 2:
        return _with(fit_oriented(*o.hypotheses[0]), o, o.confidence)
    scored = []
    for k, (u, f) in enumerate(o.hypotheses):
        try:
            fit = fit_oriented(u, f)
        except (ValueError, KeyError, IndexError):
            # No legs on that floor (or an estimator that cannot read the shape so turned):
            # this hypothesis is not the animal standing. The detected one's errors propagate.
            if k == 0:
                raise
            continue
        scored.append((score(mesh, fit), fit))
    if not scored:
        return _with(fit_oriented(*o.hypotheses[0]), o, o.confidence)
    scored.sort(key=lambda sf: -sf[0])
    best, fit = scored[0]
    runner = scored[1][0] if len(scored) > 1 else -1.0
    m = float(np.clip((best - runner) / max(abs(best) + abs(runner), 1e-300), 0.0, 1.0))
    same = np.allclose(fit.orientation.up, o.up) and np.allclose(fit.orientation.forward, o.forward)
    s = o.margin
    conf = (1.0 - (1.0 - s) * (1.0 - m) if same else m * (1.0 - s)) * o.quadruped_confidence
    return _with(fit, o, conf)


def _with(fit, detected: Orientation, confidence: float):
    o = dataclasses.replace(fit.orientation, detected=detected.detected, confidence=float(confidence),
                            quadruped_confidence=detected.quadruped_confidence, hypotheses=detected.hypotheses)
    return dataclasses.replace(fit, orientation=o)


def orientation_warning(orientation: Orientation, path: str = "mesh") -> str | None:
    """The one stderr line for an unsure orientation, or None when it is sure enough."""
    if not orientation.detected or orientation.confidence >= WARN_BELOW:
        return None
    return (f"{path}: orientation unsure (confidence {orientation.confidence:.2f}, took {orientation.describe()}); "
            "if the rig faces the wrong way or lies on its side, give --up and --forward")


def quadruped_warning(orientation: Orientation, path: str = "mesh") -> str | None:
    """The one stderr line for a shape that does not look like a quadruped, or None."""
    if orientation.quadruped_confidence >= QUADRUPED_WARN_BELOW:
        return None
    return (f"{path}: does not look like a quadruped (quadruped confidence {orientation.quadruped_confidence:.2f}: "
            "no four separate legs under an elongated body); rigged anyway")


def orientation_lines(orientation: Orientation, path: str = "mesh") -> list:
    """The stderr lines for ``orientation`` (`orientation_warning`, `quadruped_warning`), possibly none."""
    return [w for w in (orientation_warning(orientation, path), quadruped_warning(orientation, path)) if w]


def confidence_json(orientation: Orientation) -> dict:
    """``orientation``, ``orientation_confidence`` and ``quadruped_confidence`` for a ``--json`` summary."""
    return {"orientation": orientation.describe(),
            "orientation_confidence": round(float(orientation.confidence), 3),
            "quadruped_confidence": round(float(orientation.quadruped_confidence), 3)}
