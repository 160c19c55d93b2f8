"""A box-constrained Levenberg–Marquardt with Broyden Jacobian updates (`_lm_box`).

`fit_landmarks`' default optimiser: it stops on first-order optimality and relative
progress, not after a count of evaluations (see `_lm_box`).
"""

from __future__ import annotations

import math

import numpy as np


def _forward_differences(fun, x, f, hi, cols=None):
    """(m, n) Jacobian by forward differences, stepping inwards at an upper bound.

    Only the columns in ``cols`` (default all) are differenced; the others are left 0.
    """
    J = np.zeros((len(f), len(x)))
    for i in range(len(x)) if cols is None else cols:
        h = 1.49e-8 * max(1.0, abs(x[i]))
        if x[i] + h > hi[i]:
            h = -h
        xp = x.copy()
        xp[i] += h
        J[:, i] = (fun(xp) - f) / h
    return J


#: Rejected steps in a row after which `_lm_box` measures the Jacobian again.
_REJECTS = 2
#: Accepted steps in a row that gained less than a quarter of what the Broyden model
#: promised, after which `_lm_box` measures the Jacobian again (a stale model crawls).
_POOR_STEPS = 3
#: Relative progress: when the last `_STALL_STEPS` accepted steps together lowered the
#: cost by at most a fraction ``min(_STALL_DROP, _STALL_PER_TOL · tol)`` of it (a crawl
#: along a curved valley of nearly equal cost), `_lm_box` measures the Jacobian and
#: stops if the measured model promises no more than that fraction either.
_STALL_STEPS, _STALL_DROP, _STALL_PER_TOL = 5, 1e-3, 1e5
#: First-order optimality: the largest cosine between the residual and a free column
#: of a measured Jacobian (MINPACK's gtol measure) at which `_lm_box` may stop.
_GTOL = 1e-4


def stall_fraction(tol: float) -> float:
    """The fraction of the cost that `_lm_box` may leave ungained when it stops on a
    stall (see `_STALL_STEPS`): two runs into one minimum can end this far apart."""
    return min(_STALL_DROP, _STALL_PER_TOL * tol)


def _optimality(J: np.ndarray, f: np.ndarray) -> float:
    """Largest |cos| between the residual f (m,) and the columns of J (m, n): 0 at a
    stationary point, and scale-free (MINPACK's gtol measure)."""
    norms = np.sqrt(np.einsum("ij,ij->j", J, J)) * math.sqrt(float(f @ f))
    g = np.abs(J.T @ f)
    ok = norms > 0
    return float(np.max(g[ok] / norms[ok])) if ok.any() else 0.0


def _lm_box(fun, x0, lo, hi, tol: float, max_nfev: int, jac=None, J0=None, cost_floor: float = 0.0, f0=None):
    """Box-constrained Levenberg–Marquardt with Broyden Jacobian updates.

    The Jacobian comes from ``J0`` when given, else from ``jac(x, f) -> (J, nfev)``
    (default: forward differences, n evaluations), and is then updated by Broyden's
    rank-1 rule from every step taken, so an iteration costs one evaluation. It is
    measured again after `_REJECTS` rejected steps in a row, after `_POOR_STEPS` steps
    in a row that gained less than a quarter of the promised decrease, and when the
    relative progress stalls (see `_STALL_STEPS`). The damping follows Nielsen's rule.
    Variables on a bound whose gradient pushes outwards are held there (active set).

    Stopping, by first-order optimality and relative progress rather than by counting
    evaluations: an accepted step whose relative decrease is at most ``tol``; a
    negligible step or gradient; with a measured Jacobian, first-order optimality
    (`_optimality` ≤ `_GTOL`) or a predicted decrease of at most ``tol`` (after a
    stall: of at most the stall's fraction); a cost at most ``cost_floor`` (targets
    met to rounding); or ``max_nfev`` evaluations (the start's among them, also when
    ``f0``, the residuals ``fun(x0)`` of a start inside the box, is given).

    Returns
    -------
    (x, f, J): the solution, its residuals ``fun(x)`` and the last Jacobian (measured
    or updated), which a restart from a nearby point can reuse.
    """
    if jac is None:
        def jac(x, f):
            return _forward_differences(fun, x, f, hi), len(x)

    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    f = fun(x) if f0 is None else f0
    nfev = 1
    cost = float(f @ f)
    if J0 is None:
        J, k = jac(x, f)
        nfev += k
    else:
        J = np.array(J0, dtype=np.float64)
    measured = True  # J was measured at x (not Broyden-updated since)
    lam, nu = 1e-3, 2.0  # damping, and its growth on a rejected step (Nielsen's rule)
    rejects = poor = 0
    recent = [cost]
    stalled = False
    stall_drop = stall_fraction(tol)
    while nfev < max_nfev and cost > cost_floor:
        g = J.T @ f
        held = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
        if held.any():
            free = ~held
            if not free.any():
                break
            Jf, gf = J[:, free], g[free]
        else:
            free, Jf, gf = None, J, g
        if np.abs(gf).max() <= tol * max(cost, 1e-300) ** 0.5 * 1e-3:
            break
        if measured and _optimality(Jf, f) <= _GTOL:
            break
        if not measured:
            stalled = False
        A = Jf.T @ Jf
        diag = np.einsum("ii->i", A)
        diag += lam * np.maximum(diag, 1e-12)
        try:
            s = np.linalg.solve(A, -gf)
        except np.linalg.LinAlgError:
            lam *= 10
            continue
        if free is None:
            step = s
        else:
            step = np.zeros_like(x)
            step[free] = s
        x_try = x + step
        x_new = np.minimum(np.maximum(x_try, lo), hi)  # np.clip's values, without its dispatch
        dx = x_new - x
        if math.sqrt(dx @ dx) <= tol * (math.sqrt(x @ x) + tol):  # np.linalg.norm's arithmetic
            break
        Jdx = J @ dx
        r = f + Jdx
        predicted = cost - float(r @ r)  # the decrease the linear model promises
        if predicted < 0.0 and lam < 1e12:  # an ill-conditioned solve: a linear model cannot lose
            lam, nu = min(lam * nu, 1e12), nu * 2.0
            continue
        if (measured and predicted <= (stall_drop if stalled else tol) * cost
                and not (x_new != x_try).any()):
            break  # a measured model sees (almost) nothing left to gain (the box did not cut the step)
        f_new = fun(x_new)
        nfev += 1
        cost_new = float(f_new @ f_new)
        J += ((f_new - f - Jdx) / float(dx @ dx))[:, None] * dx  # the outer product
        measured = False
        if cost_new < cost:
            actual = cost - cost_new
            x, f, cost = x_new, f_new, cost_new
            rho = actual / predicted if predicted > 0 else 0.0
            lam, nu = max(lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 1e-12), 2.0
            rejects = 0
            if actual <= tol * cost:
                break
            recent.append(cost)
            poor = poor + 1 if actual < 0.25 * predicted else 0
            stalled = len(recent) > _STALL_STEPS and recent[-1 - _STALL_STEPS] - cost <= stall_drop * cost
            if stalled or poor >= _POOR_STEPS:
                J, k = jac(x, f)
                nfev += k
                measured, poor, recent = True, 0, [cost]
        else:
            lam, nu = min(lam * nu, 1e12), nu * 2.0
            rejects += 1
            if rejects >= _REJECTS:
                J, k = jac(x, f)
                nfev += k
                measured, rejects = True, 0
    return x, f, J
