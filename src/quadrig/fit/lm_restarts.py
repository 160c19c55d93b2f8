"""Restarts of the landmark fit (`quadrig.fit.landmarks.fit_landmarks`) from the local
minima the skeleton model is known to have: a tail curled the wrong way, and an ankle
angle beyond its leg's reach (the cost is flat there, so the LM cannot bring it back).
"""

from __future__ import annotations

import numpy as np

from ..skeleton import ControlParams

__all__ = ["restart_starts", "TRIAL_NFEV", "RESTART_ROUNDS"]

#: Evaluations (a Jacobian counting one) a restart may take before it must have gone
#: below the cost already reached.
TRIAL_NFEV = 15
#: Rounds of restarts: after one gains, the known minima are looked for again from there
#: (but those a trial already left in vain: the tail's and the legs' barely interact).
RESTART_ROUNDS = 3
#: Tail curls (radians) `fit_landmarks` restarts from when the tail fits worse than the
#: rest (a raised tail can be reached curling either way: two basins).
_CURL_STARTS = (-1.5, 1.5)
#: The tail "fits worse" when its targets' mean squared residual exceeds this factor
#: times the other targets'.
_TAIL_WORSE = 4.0
#: Where a restart puts an ankle angle that lay beyond its leg's reach: this fraction
#: of the reachable range inside it.
_REACH_MARGIN = 0.05
#: Per leg pair: its ankle angle, the root joint `ParamModel.ankle_reach` takes, and the
#: parameters that shape the leg with it (upper-bone share, lower share, stretch).
_LEG_RESTARTS = (("ankle_angle", "hip_l", ("femur_ratio", "metatarsus_ratio", "hind_leg_stretch")),
                 ("front_ankle_angle", "shoulder_l", ("humerus_ratio", "metacarpus_ratio", "front_leg_stretch")))
#: A leg too short to reach restarts with its stretch raised until this range of
#: ankle angles (radians) is reachable.
_REACH_SPAN = 0.2
#: The tail's parameters: a tail-curl restart measures their Jacobian columns again.
_TAIL_PARAMS = ("tail_length", "tail_curl", "tail_pitch", "tail_drop", "tail_back")


def restart_starts(prob, x: np.ndarray, f: np.ndarray, tail_rows: np.ndarray,
                    yaw0: float, tr0: np.ndarray) -> list:
    """Starting points for restarts from the LM solution x with residuals f, out of the
    local minima the model is known to have: a list of (kind, x_start, related), ``kind``
    naming the minimum it leaves (``"tail_curl=-1.5"``, ``"legs"``), ``related`` the
    indices of the variables whose Jacobian columns the change affects most.
    ``prob`` is `fit_landmarks`' problem (its free names, model, bounds, encoding).

    - Tail curl: when the tail's targets (``tail_rows``, a mask over the targets) fit
      worse than the others by `_TAIL_WORSE`, the curl restarts from each of
      `_CURL_STARTS` (the LM curled the tail the wrong way).
    - Out-of-reach ankle angles: an ankle angle beyond its leg's reach leaves the leg
      straight at the nearest reachable angle, so the cost is flat in it and the LM
      cannot bring it back; it restarts `_REACH_MARGIN` inside the reach. A leg too
      short to reach at all restarts lengthened (its stretch) until `_REACH_SPAN` is,
      its angle in the middle of that reach (at its edge the leg is straight again).
    """
    starts = []
    e2 = (f[: 3 * len(tail_rows)].reshape(-1, 3) ** 2).sum(axis=1)
    if "tail_curl" in prob.free and tail_rows.any():
        tail, other = e2[tail_rows].mean(), e2[~tail_rows].mean() if (~tail_rows).any() else 0.0
        if tail > _TAIL_WORSE * other + (1e-8 * prob.s0) ** 2:
            related = {prob.free.index(n) for n in _TAIL_PARAMS if n in prob.free}
            starts += [(f"tail_curl={c:g}", prob.with_values(x, {"tail_curl": c, "tail_pitch": 0.0}), related)
                       for c in _CURL_STARTS]
    params = ControlParams.from_vector(prob.decode(x, yaw0, tr0)[0])
    moved = {}
    for name, leg, shape in _LEG_RESTARTS:
        if name not in prob.free:
            continue
        lo, hi = prob.model.ankle_reach(params, leg)
        stretch = shape[2]
        if hi <= lo and stretch in prob.free:
            # A leg too short to reach its paw at all (straight, flat in its angle and
            # shares): lengthen it until a range of angles is reachable.
            top = prob.b1[stretch][1]
            p = params
            while hi - lo < _REACH_SPAN and getattr(p, stretch) < top:
                p = p.replace(**{stretch: min(getattr(p, stretch) * 1.05, top)})
                lo, hi = prob.model.ankle_reach(p, leg)
            moved[stretch] = getattr(p, stretch)
            if hi > lo:
                moved[name] = 0.5 * (lo + hi)  # the middle of the reach it now has
                continue
        phi, m = getattr(params, name), _REACH_MARGIN * max(hi - lo, 0.0)
        if hi > lo and not lo - 1e-9 <= phi <= hi + 1e-9:
            moved[name] = min(max(phi, lo + m), hi - m)
    if moved:
        related = {prob.free.index(n) for name, _, shape in _LEG_RESTARTS if name in moved or shape[2] in moved
                   for n in (name,) + shape if n in prob.free}
        starts.append(("legs", prob.with_values(x, moved), related))
    return starts
