"""Confirm a detected orientation: the head end from the limbs, then by fits where still unsure.

`detect_orientation` decides up and the head end from the surface's structure and says
how sure it is (`Orientation.confidence`). `confirmed_fit` then

1. **asks the limbs** (`limb_head_votes`): `find_limbs` in the detected frame (the same
   analysis the estimate uses next, so it costs nothing when the frame stands) matches a
   head–neck branch at one end, a tail branch at the other and the legs; a neck is thick
   where it leaves the trunk, a tail root thin, and a planted foot extends forward of
   the leg above it. The head end is the sign of the mean of these votes and the
   detection's (`mean_vote`); its strength, |mean|, is the head vote's new confidence.
   Where the up is unsure, three or four legs standing on the floor in the detected
   frame, and fewer in the runner-up up's, confirm it (`_up_by_legs`).
2. **fits both head ends** when that mean is still a coin toss (below `CONFIRM_BELOW`),
   keeping the fit that scores better by

       score = (semantic joints inside the mesh) / (semantic joints)
               − (E of the fit to its own targets) / (body length)

   A skeleton fitted back to front puts joints outside the body and misses its targets
   more; an alternative under which the fit fails (no legs found on that floor) drops
   out. The measure is weak (fitting both ends of every shared file and posed variant, it
   prefers the reversed fit on about a third), so it only decides where the structure
   cannot. An up the legs do not confirm is warned about, not fitted.

The fits are a second vote on the head end, with s the structure's margin
(`Orientation.margin`) and m = (best − runner-up) / (|best| + |runner-up|) the fits'
margin: the surer of the two decides. Agreeing with the structure, the fits give
1 − (1 − s)(1 − m); disagreeing, the structure stands when m ≤ s, with s − m, and the
fits overrule it otherwise, with m − s; times the quadruped confidence (as the
detection's). On the unsure posed variants the fits' preference is no better than the
structure's (the structure's end was right on 17 of 18, the fits' on 13; a bowing
sheep's back-to-front fit has more joints inside and a smaller error), so a weak fit
margin does not overturn it. Below `WARN_BELOW` the CLI prints `orientation_warning`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry import Mesh, parse_axis
from ..skeleton import SEMANTIC_JOINTS
from .limbs import find_limbs
from .orient import (CONFIRM_BELOW, Orientation, axis_name, detect_orientation, direction_name, mean_vote,
                     vote_agreement)

__all__ = ["CONFIRM_BELOW", "WARN_BELOW", "QUADRUPED_WARN_BELOW", "confidence_json", "confirmed_fit", "fit_score",
           "limb_head_votes", "orientation_lines", "orientation_warning", "quadruped_warning"]

#: Orientation confidence below which the CLI warns (names --up / --forward, axes or directions).
WARN_BELOW = 0.25
#: Quadruped confidence below which the CLI says the shape does not look like a quadruped.
QUADRUPED_WARN_BELOW = 0.5
#: The share of a branch's free part, at its trunk end, whose ring radius is its root radius.
_ROOT = 0.3
#: The leg's column a foot is judged against, as fractions of the height above the sole:
#: the lower leg (metacarpus, metatarsus, pastern), below the carpus and hock of any
#: quadruped, above a paw's or a hoof's own height.
_COLUMN = (0.05, 0.15)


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
    fit_oriented : callable Orientation → FitResult, the fit in an orientation with both
        axes given (as ``detect_orientation(mesh, up, forward)`` gives it; the detected
        hypothesis' is the detection's own, `_as_given`, not detected again).
    up, forward : optional overrides; with both given there is nothing to confirm.
    score : callable (mesh, FitResult) → float, higher is better (`fit_score`).

    Returns
    -------
    FitResult whose ``orientation`` carries ``detected``, ``confidence``,
    ``quadruped_confidence`` and ``hypotheses`` of the detection (and the confirm).
    """
    o = _head_by_limbs(mesh, detect_orientation(mesh, up, forward))
    if len(o.hypotheses) < 2:
        return _with(fit_oriented(_as_given(o)), o, o.confidence)
    scored = []
    for k, (u, f) in enumerate(o.hypotheses):
        try:
            fit = fit_oriented(_as_given(o) if k == 0 else detect_orientation(mesh, u, f))
        except (ValueError, KeyError, IndexError):
            # No legs on that floor (or an estimator that cannot read the shape so turned):
            # this hypothesis is not the animal standing. The detected one's errors propagate.
            if k == 0:
                raise
            continue
        scored.append((score(mesh, fit), fit, k))
    if not scored:
        return _with(fit_oriented(_as_given(o)), o, o.confidence)
    detected = scored[0][1]  # the structure's hypothesis (its failure propagates above)
    scored.sort(key=lambda sf: -sf[0])
    best, fit, k = scored[0]
    runner = scored[1][0] if len(scored) > 1 else -1.0
    m = float(np.clip((best - runner) / max(abs(best) + abs(runner), 1e-300), 0.0, 1.0))
    s = o.margin
    if k == 0:
        conf = 1.0 - (1.0 - s) * (1.0 - m)
    elif m <= s:  # the fits are less sure than the structure: it stands
        fit, conf = detected, s - m
    else:
        conf = m - s
    return _with(fit, o, conf * o.quadruped_confidence)


def limb_head_votes(mesh: Mesh, orientation: Orientation) -> tuple:
    """(root, feet): two votes in [−1, 1] for the head at the canonical +Z end of
    ``orientation``, from the limbs `find_limbs` matches in that frame (the analysis the
    estimate asks for next); 0 where a vote has nothing to go on.

    - **root** (`_root_vote`): a neck is thick where it leaves the trunk, a tail root thin.
    - **feet** (`_feet_vote`): a planted foot extends forward of the leg above it.
    """
    limbs = _limbs(mesh, orientation)
    return _root_vote(limbs), _feet_vote(limbs)


def _limbs(mesh: Mesh, orientation: Orientation):
    """`find_limbs` of ``mesh`` in the canonical frame of ``orientation``."""
    w = mesh.welded()
    return find_limbs(orientation.to_canonical(w.vertices), w.faces, trace=False)


def _root_vote(limbs) -> float:
    """The head–neck branch against the tail branch by their ring radius where they leave
    the trunk (the mean over the last `_ROOT` of each free part), however bushy the tail
    further out or wherever the head is carried: tanh of the log ratio; 0 unless both
    branches are found."""
    if limbs.head is None or limbs.tail is None:
        return 0.0

    def root(lb):
        r = lb.radius[:max(lb.free, 1)]
        return float(np.mean(r[-max(1, int(np.ceil(_ROOT * len(r)))):]))

    rh, rt = root(limbs.head), root(limbs.tail)
    return float(np.tanh(np.log(max(rh, 1e-300) / max(rt, 1e-300)))) if rh > 0 and rt > 0 else 0.0


def _standing_legs(limbs) -> list:
    """The legs found (not mirrored) that stand, as (lowest height, (n, 3) samples of the
    free part), canonical frame: on the floor (the lowest sample within a foot's height,
    `_COLUMN`'s lower bound, of the lowest foot's; a raised foot or a stub taken for a leg
    is not) and upright (the free part rises more than it runs, within 45° of upright on
    the whole; a leg folded under a lying or sitting body, or raised, is not)."""
    S = limbs.samples
    H = float(S[:, 1].max())
    legs = []
    for lb in limbs.legs.values():
        P = S[np.isin(limbs.node, lb.pieces[:lb.free])] if lb.pieces is not None else S[:0]
        if len(P):
            legs.append((float(P[:, 1].min()), P, lb.free_line))
    floor = min((y0 for y0, _, _ in legs), default=0.0)
    return [(y0, P) for y0, P, line in legs if y0 <= floor + _COLUMN[0] * H and
            (line[-1, 1] - line[0, 1]) * np.sqrt(2.0) >= np.linalg.norm(np.diff(line, axis=0), axis=1).sum()]


def _feet_vote(limbs) -> float:
    """Toes point forward. For each of the `_standing_legs` whose foot is under it (the
    column `_COLUMN` of the height above the sole is steeper than 45° from it), the offset
    along +Z of the sole's centroid (its samples within a band of its lowest) from the
    column's, in band widths. The vote is the mean of tanh of those offsets, 0 when no leg
    qualifies. Paws, hooves and a hind foot's metatarsus all run forward-down to the
    ground, whether the animal stands, sits or bows."""
    H = float(limbs.samples[:, 1].max())
    votes = []
    for y0, P in _standing_legs(limbs):
        sole = P[P[:, 1] < y0 + limbs.band]
        col = P[(P[:, 1] > y0 + _COLUMN[0] * H) & (P[:, 1] < y0 + _COLUMN[1] * H)]
        if len(sole) < 3 or len(col) < 3:
            continue
        dz = float(sole[:, 2].mean() - col[:, 2].mean())
        if abs(dz) < float(col[:, 1].mean() - sole[:, 1].mean()):
            votes.append(np.tanh(dz / limbs.band))
    return float(np.mean(votes)) if votes else 0.0


def _up_by_legs(mesh: Mesh, o: Orientation, limbs) -> Orientation:
    """``o`` with its up margin raised where the legs confirm its up: at least three of the
    four `_standing_legs` in its frame (one may be raised) stand on the floor itself (their
    soles within a band of it: the animal rests on its feet), and more than in the frame
    of the runner-up up (``o.up_rival``), under which a standing animal's legs lie along
    the floor or point away from it. The legs' margin is their lead over four; the up margin
    becomes min(lateral margin, max(up margin, legs' margin)) (the legs say nothing of
    which horizontal axis is lateral). Only where the up doubt alone would warn (up margin
    × quadruped confidence below `WARN_BELOW`): elsewhere there is nothing to gain."""
    if "up" not in o.detected or not o.up_rival or o.up_margin * o.quadruped_confidence >= WARN_BELOW:
        return o
    def planted(lb) -> int:  # standing legs whose soles touch the floor itself
        return sum(y0 <= lb.band for y0, _ in _standing_legs(lb))

    n = planted(limbs)
    if n < 3:
        return o
    u, f = (parse_axis(a, "up_rival") for a in o.up_rival)
    R = np.stack([np.cross(u, f), u, f])
    w = mesh.welded()
    V = w.vertices @ R.T
    V[:, 1] -= V[:, 1].min()
    lead = (n - planted(find_limbs(V, w.faces, trace=False))) / 4.0
    return dataclasses.replace(o, up_margin=max(o.up_margin, min(o.lateral_margin, lead)))


def _head_by_limbs(mesh: Mesh, o: Orientation) -> Orientation:
    """``o`` with its up confirmed by the legs (`_up_by_legs`) and its head end decided by
    the mean of its own votes (``head_cues``) and the limbs' (`limb_head_votes`;
    `mean_vote`; reversed when that mean is negative), its head vote (|mean|), agreement,
    margin, confidence and hypotheses updated; unchanged when forward was given."""
    if "forward" not in o.detected:
        return o
    limbs = _limbs(mesh, o)
    o = _up_by_legs(mesh, o, limbs)
    cues = tuple(o.head_cues) + (_root_vote(limbs), _feet_vote(limbs))
    c = mean_vote(cues)
    u, f = axis_name(o.up), axis_name(o.forward if c >= 0 else -o.forward)
    if c < 0:
        given = detect_orientation(mesh, u, f)  # the same frame as the fit's (and its limbs)
        o = dataclasses.replace(given, detected=o.detected, quadruped_confidence=o.quadruped_confidence,
                                up_margin=o.up_margin, lateral_margin=o.lateral_margin, up_rival=o.up_rival)
        cues = tuple(-v for v in cues)
    head = abs(c)
    margin = min(o.up_margin, head)
    hyp = ((u, f),) + (((u, axis_name(-parse_axis(f, "forward"))),) if head < CONFIRM_BELOW else ())
    return dataclasses.replace(o, head_vote=head, head_agreement=vote_agreement(cues), head_cues=cues, margin=margin,
                               confidence=margin * o.quadruped_confidence, hypotheses=hyp)


def _as_given(o: Orientation) -> Orientation:
    """The detected ``o`` as ``detect_orientation(mesh, up, forward)`` gives it with its axes
    given: the same map and floor (the detection computes them just so), nothing detected,
    every margin 1. (Its quadruped confidence stays the detection's, which `_with` puts on
    the result anyway.)"""
    if not o.detected:
        return o
    return dataclasses.replace(o, detected=(), confidence=1.0, hypotheses=((direction_name(o.up),
                                                                            direction_name(o.forward)),),
                               margin=1.0, up_margin=1.0, head_vote=1.0, head_agreement=1.0, head_cues=(),
                               lateral_margin=1.0, up_rival=())


def _with(fit, detected: Orientation, confidence: float):
    o = dataclasses.replace(fit.orientation, detected=detected.detected, confidence=float(confidence),
                            quadruped_confidence=detected.quadruped_confidence, hypotheses=detected.hypotheses)
    return dataclasses.replace(fit, orientation=o)


def orientation_warning(orientation: Orientation, path: str = "mesh") -> str | None:
    """The one stderr line for an unsure orientation, or None when it is sure enough."""
    if not orientation.detected or orientation.confidence >= WARN_BELOW:
        return None
    return (f"{path}: orientation unsure (confidence {orientation.confidence:.2f}, took {orientation.describe()}); "
            "if the rig faces the wrong way or lies on its side, give --up and/or --forward "
            "(file axes like --up=+y, or for a turned file directions like --up=0,0.8,0.6)")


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
