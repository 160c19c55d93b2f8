"""Confirm a detected orientation: the head end from the limbs, then by fits where still unsure.

`detect_orientation` decides up and the head end from the surface's structure and says
how sure it is (`Orientation.confidence`). `confirmed_fit` then

1. **asks the limbs** (`limb_head_vote`): `find_limbs` in the detected frame (the same
   analysis the estimate uses next, so it costs nothing when the frame stands) matches a
   head–neck branch at one end and a tail branch at the other; a neck is thick where it
   leaves the trunk, a tail root thin. The head end is the sign of the mean of this vote
   and the detection's; its strength is the head vote's new confidence.
2. **fits both head ends** when that mean is still a coin toss (below `CONFIRM_BELOW`),
   keeping the fit that scores better by

       score = (semantic joints inside the mesh) / (semantic joints)
               − (E of the fit to its own targets) / (body length)

   A skeleton fitted back to front puts joints outside the body and misses its targets
   more; an alternative under which the fit fails (no legs found on that floor) drops
   out. The measure is weak (fitting both ends of every shared file and posed variant, it
   prefers the reversed fit on about a third), so it only decides where the structure
   cannot. An unsure up is warned about, not fitted.

The confidence then reported: with s the structure's margin (`Orientation.margin`) and
m = (best − runner-up) / (|best| + |runner-up|) the fits' margin, 1 − (1 − s)(1 − m)
when the fits agree with the structure and m · (1 − s) when they overrule it, times the
quadruped confidence (as the detection's). Below `WARN_BELOW` the CLI prints
`orientation_warning`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry import Mesh, parse_axis
from ..skeleton import SEMANTIC_JOINTS
from .limbs import find_limbs
from .orient import CONFIRM_BELOW, Orientation, axis_name, detect_orientation

__all__ = ["CONFIRM_BELOW", "WARN_BELOW", "QUADRUPED_WARN_BELOW", "confidence_json", "confirmed_fit", "fit_score",
           "limb_head_vote", "orientation_lines", "orientation_warning", "quadruped_warning"]

#: Orientation confidence below which the CLI warns (names --up / --forward).
WARN_BELOW = 0.25
#: Quadruped confidence below which the CLI says the shape does not look like a quadruped.
QUADRUPED_WARN_BELOW = 0.5
#: The share of a branch's free part, at its trunk end, whose ring radius is its root radius.
_ROOT = 0.3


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
    o = _head_by_limbs(mesh, detect_orientation(mesh, up, forward))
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


def limb_head_vote(mesh: Mesh, orientation: Orientation) -> float:
    """Vote in [−1, 1] for the head at the canonical +Z end of ``orientation``, from the
    limbs `find_limbs` matches there: its head–neck branch against its tail branch, by their
    ring radius where they leave the trunk (the mean over the last `_ROOT` of each free
    part): a neck is thick where it joins the body, a tail root thin, however bushy the
    tail further out or wherever the head is carried. tanh of the log ratio; 0 unless both
    branches are found. (The limbs are those the estimate asks for in the same frame.)"""
    w = mesh.welded()
    limbs = find_limbs(orientation.to_canonical(w.vertices), w.faces, trace=False)
    if limbs.head is None or limbs.tail is None:
        return 0.0

    def root(lb):
        r = lb.radius[:max(lb.free, 1)]
        return float(np.mean(r[-max(1, int(np.ceil(_ROOT * len(r)))):]))

    rh, rt = root(limbs.head), root(limbs.tail)
    return float(np.tanh(np.log(max(rh, 1e-300) / max(rt, 1e-300)))) if rh > 0 and rt > 0 else 0.0


def _head_by_limbs(mesh: Mesh, o: Orientation) -> Orientation:
    """``o`` with its head end decided by the mean of its own vote and `limb_head_vote`
    (reversed when that mean is negative), its head vote, margin (its strength times the
    detection's ``head_agreement``), confidence and hypotheses updated; unchanged when
    forward was given."""
    if "forward" not in o.detected:
        return o
    c = 0.5 * o.head_vote + 0.5 * limb_head_vote(mesh, o)
    u, f = axis_name(o.up), axis_name(o.forward if c >= 0 else -o.forward)
    if c < 0:
        given = detect_orientation(mesh, u, f)  # the same frame as the fit's (and its limbs)
        o = dataclasses.replace(given, detected=o.detected, quadruped_confidence=o.quadruped_confidence,
                                up_margin=o.up_margin, head_agreement=o.head_agreement)
    head = abs(c)
    margin = min(o.up_margin, head * o.head_agreement)
    hyp = ((u, f),) + (((u, axis_name(-parse_axis(f, "forward"))),) if head < CONFIRM_BELOW else ())
    return dataclasses.replace(o, head_vote=head, margin=margin, confidence=margin * o.quadruped_confidence,
                               hypotheses=hyp)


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
