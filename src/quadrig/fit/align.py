"""The animal's own axes in a file whose axes are not them (a scan or a sculpture turned any way).

Orientation detection (`quadrig.fit.orient`) chooses up and forward among the six signed
file axes, as game assets are modelled. A scan comes turned any way, so before that the
file is turned onto the animal's axes, both read from structure that holds in any pose:

- **the mid-plane**: a quadruped mirrors onto itself across it. Its normal is the
  direction whose mirror maps the surface samples closest onto themselves (the closest
  `PAIRED` of them (orient's), since a turned head or a raised leg has no mirror image), refined
  continuously from the file axes and the samples' principal axes (`mirror_normal`);
- **the floor**: an animal at rest, standing, sitting or lying, rests on the floor, so
  seen from the side the floor is an edge of the outline's convex hull. The edges with
  the best floor contacts are candidates, and the one under which the mesh stands best
  by orient's own up score is the floor (`animal_axes`). An animal at rest has its centre
  of mass over its floor contacts, so how far a tilt would topple it on that floor bounds
  how sure the floor is (`support_margin`).

`animal_axes` returns the rotation onto those axes, or None when the mid-plane already
lies on a file axis within `AXIS_TOLERANCE`, so files modelled on their axes are fitted
exactly as before. A file turned only about the mid-plane's normal (pitched) is left to
the file-axis detection: judging the candidate floors costs a side view each, and by
contact alone a posed animal's other hull edges beat its floor (tried: 74 of 184 posed
axis-aligned files were turned off their floors). `turned_mesh` and `turned_back` carry a mesh into the turned
frame and a fit back out of it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..geometry import Mesh, parse_axis
from .orient import (MIRROR_UNSURE, PAIRED, SLAB, UP_FULL, contact_score, given_axes, sagittal, surface_samples,
                     up_score)

__all__ = ["Turn", "animal_axes", "given_turn", "support_margin", "stands_on_paws", "mirror_normal", "turned_mesh",
           "turned_back", "AXIS_TOLERANCE"]

#: A mid-plane or floor within this angle (degrees) of a file axis is that axis: the
#: axis-aligned detection reads heights and side views that a few degrees do not change.
AXIS_TOLERANCE = 5.0
#: Mirrored samples (of the surface samples) per evaluation of the mirror measure.
_QUERIES = 400
#: Hull edges, best by contact, whose frames are judged by orient's up score, and the
#: angle (degrees) between any two of them: floors this far apart are different
#: hypotheses (a sitting animal tilted onto its haunches), whose scores' gap is the margin.
_CANDIDATES = 4
_APART = 20.0


def _mirror_cost(S: np.ndarray, tree: cKDTree, n: np.ndarray, c: float) -> float:
    """Mean distance of the closest `PAIRED` of ``S`` mirrored across {p·n = c} to the surface."""
    Q = S - 2.0 * (S @ n - c)[:, None] * n
    d = np.sort(tree.query(Q)[0])
    return float(d[: max(1, int(PAIRED * len(d)))].mean())


def _plane_cost(S: np.ndarray, P: np.ndarray, tree: cKDTree, n: np.ndarray) -> tuple[float, float]:
    """(`_mirror_cost`, offset) of the plane ⟂ ``n`` through the samples' median, moved once
    by half the mirrored samples' median offset to their nearest samples (as `_mirror` does)."""
    c = float(np.median(S @ n))
    Q = S - 2.0 * (S @ n - c)[:, None] * n
    c += 0.5 * float(np.median((P[tree.query(Q)[1]] - Q) @ n))
    return _mirror_cost(S, tree, n, c), c


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def mirror_normal(P: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The unit normal (3,) of the plane that mirrors surface samples ``P`` (N, 3) best onto
    themselves, its measure (mean distance over the samples' diagonal) and the plane's
    offset along it (mesh units).

    Each file axis and principal axis of ``P`` is tried; the two best are refined by
    Nelder–Mead over the normal's tilt and the plane's offset, unless a file axis that
    mirrors about as well as the best start does better than its tilts by `AXIS_TOLERANCE`
    every way. A file axis that mirrors within orient's margin (`MIRROR_UNSURE`) of the
    refined plane is returned instead of it.
    """
    P = np.asarray(P, dtype=np.float64)
    S = P[:: max(1, len(P) // _QUERIES)]
    tree = cKDTree(P)
    diag = max(float(np.linalg.norm(np.ptp(P, axis=0))), 1e-300)
    _, E = np.linalg.eigh(np.cov((P - P.mean(axis=0)).T))
    normals = np.concatenate([np.eye(3), E.T])  # the file axes first
    planes = [_plane_cost(S, P, tree, n) for n in normals]  # (cost, offset) of each start
    order = sorted(range(len(normals)), key=lambda i: (planes[i][0], tuple(normals[i])))
    for i in order:
        if planes[i][0] > planes[order[0]][0] / (1.0 - MIRROR_UNSURE):
            break
        if _off_axis(normals[i]) > AXIS_TOLERANCE:
            continue
        # A file axis that mirrors about as well as the best start, and better than every
        # tilt by the tolerance, has the mid-plane's normal within it: no refinement needed
        # (the modelled case; a turned head can make another plane mirror as well).
        k = int(np.argmax(np.abs(normals[i])))
        n0, (c0, plane) = normals[k], planes[k]
        u, v = _tangents(n0)
        t = np.tan(np.radians(AXIS_TOLERANCE))
        if all(_plane_cost(S, P, tree, (n0 + t * d) / np.linalg.norm(n0 + t * d))[0] > c0 for d in (u, -u, v, -v)):
            return n0, c0 / diag, plane
    best = None
    for i in order[:2]:
        n0, c0 = normals[i], planes[i][1]
        u, v = _tangents(n0)

        def cost(x, n0=n0, u=u, v=v, c0=c0):
            n = n0 + x[0] * u + x[1] * v
            return _mirror_cost(S, tree, n / np.linalg.norm(n), c0 + x[2] * diag)

        simplex = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.02]], dtype=np.float64)
        r = minimize(cost, np.zeros(3), method="Nelder-Mead",
                     options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-6 * diag, "maxfev": 300})
        n = n0 + r.x[0] * u + r.x[1] * v
        if best is None or r.fun < best[1]:
            best = (n / np.linalg.norm(n), float(r.fun), c0 + r.x[2] * diag)
    k = min(range(3), key=lambda k: (planes[k][0], k))
    if planes[k][0] * (1.0 - MIRROR_UNSURE) <= best[1]:
        # A file axis within orient's margin of the best plane is as sure a mid-plane.
        return normals[k], planes[k][0] / diag, planes[k][1]
    return best[0], best[1] / diag, best[2]


def _off_axis(v: np.ndarray) -> float:
    """Degrees between unit vector ``v`` and its nearest file axis."""
    return float(np.degrees(np.arccos(np.clip(np.abs(v).max(), -1.0, 1.0))))


def _frame(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) whose rows are ``lateral``, ``up`` (made ⟂) and their cross: file → turned."""
    x = lateral / np.linalg.norm(lateral)
    y = up - (up @ x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)])


def support_margin(P: np.ndarray, up: np.ndarray, forward: np.ndarray) -> float:
    """How firmly surface samples ``P`` (N, 3) rest on the floor below ``up``: the tangent
    of the tilt about the lateral axis that would topple them, i.e. the distance along
    ``forward`` from the area centroid to the nearer end of the floor contacts (orient's
    `SLAB`), over the centroid's height; negative when the centroid overhangs the contacts
    (a body that does not rest so). Scale-free and pose-free: a body at rest has its
    centre of mass over its support."""
    h = P @ up
    floor = float(h.min())
    s = P[h < floor + SLAB * (float(h.max()) - floor)] @ forward
    c = P.mean(axis=0)
    d = min(float(c @ forward - s.min()), float(s.max() - c @ forward))
    return d / max(float(c @ up) - floor, 1e-300)


def _hull_edges(Q: np.ndarray):
    """(outward unit normals (E, 2), lengths (E,)) of the 2-D convex hull of ``Q``'s edges,
    or None when the points span no area."""
    try:
        hull = ConvexHull(Q)
    except QhullError:
        return None
    ends = Q[hull.simplices]
    return hull.equations[:, :2], np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)


def _floor_candidates(P: np.ndarray, lateral: np.ndarray) -> list:
    """Up to `_CANDIDATES` outward normals (3,) of side-view hull edges the mesh could rest
    on, best first by orient's contact measure (a wide footprint of separate patches),
    each at least `_APART` from the ones before it."""
    u, v = _tangents(lateral)
    edges = _hull_edges(np.column_stack([P @ u, P @ v]))
    if edges is None:
        return []
    scored = []
    for a, b in edges[0]:
        out = a * u + b * v
        scored.append((contact_score(P, -out, np.stack([lateral, np.cross(lateral, out)])), out))
    scored.sort(key=lambda t: -t[0])
    picks = []
    for _, out in scored:
        if all(out @ q < np.cos(np.radians(_APART)) for q in picks):
            picks.append(out)
        if len(picks) == _CANDIDATES:
            break
    return picks


def _refined_floor(V: np.ndarray, lateral: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out`` moved onto the longest vertex-hull edge within `AXIS_TOLERANCE` of it: a
    sample rarely lies on a sole's lowest corner, and the line from the front paws to the
    hind ones is the longest edge there (not a toe's bevel). ``V`` (N, 3) vertices."""
    u, v = _tangents(lateral)
    fine = _hull_edges(np.column_stack([V @ u, V @ v]))
    if fine is None:
        return out
    d2 = np.array([out @ u, out @ v])
    near = fine[0] @ d2 >= np.cos(np.radians(AXIS_TOLERANCE))
    if not near.any():
        return out
    a, b = fine[0][near][int(np.argmax(fine[1][near]))]
    best = a * u + b * v
    return best / np.linalg.norm(best)


@dataclass(frozen=True)
class Turn:
    """The rotation onto the animal's axes found by `animal_axes`.

    Attributes
    ----------
    R : (3, 3) float64 rotation, file frame → turned frame (``p ↦ R @ p``); rows are the
        mid-plane's normal, up and their cross, in the file frame.
    margin : float in [0, 1], how sure the floor is: the lower of the best candidate's lead
        over the runner-up in orient's up score, over max(best, orient's `UP_FULL`) (orient's
        own up margin), and how firmly the body rests on that floor (`support_margin`, the
        tangent of the tilt that topples it); `turned_back` lowers the fit's orientation
        confidence to it.
    """

    R: np.ndarray
    margin: float


def animal_axes(mesh: Mesh, samples: int = 6000) -> Turn | None:
    """The `Turn` of ``mesh``'s file frame onto the animal's axes, or None when the
    mid-plane already lies on a file axis within `AXIS_TOLERANCE`.

    Up is the reverse of the floor's normal: of the hull edges the mesh could rest on
    (`_floor_candidates`), the one under which it stands best by orient's structural
    up score (`up_score`: the midline body above the limbs, the limbs hanging from it,
    separate floor contacts). Which end is the head is left to `detect_orientation`.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
    w = mesh.welded()
    P = surface_samples(w.vertices, w.faces, samples)
    n, _, plane = mirror_normal(P)
    if _off_axis(n) <= AXIS_TOLERANCE:
        return None
    scored = []
    for out in _floor_candidates(P, n):
        R = _frame(n, -out)
        Pt = P @ R.T
        scored.append((up_score(Pt, sagittal(turned_mesh(mesh, R), Pt, 0, plane), 0, 1.0), out))  # dim 0: +Y
    if not scored:  # no outline (a flat mesh): the mid-plane alone
        return Turn(_frame(n, _tangents(n)[0]), 0.0)
    scored.sort(key=lambda t: -t[0])
    best = scored[0][0]
    lead = best - scored[1][0] if len(scored) > 1 else best
    margin = float(np.clip(lead / max(best, UP_FULL), 0.0, 1.0)) if best > 0 else 0.0
    R = _frame(n, -_refined_floor(w.vertices, n, scored[0][1]))
    # A floor the body would topple off (a sitting animal tilted onto its front paws) is no rest.
    return Turn(R, min(margin, float(np.clip(support_margin(P, R[1], R[2]), 0.0, 1.0))))


def _mid_plane_about(P: np.ndarray, u: np.ndarray) -> np.ndarray | None:
    """The unit normal (3,) ⟂ ``u`` of the plane that mirrors surface samples ``P`` (N, 3)
    best onto themselves (every `AXIS_TOLERANCE`, then refined), or None when ``u`` is a
    file axis and so is that normal, by `mirror_normal`'s rules: a file axis ⟂ ``u`` that
    mirrors better than its yaws by `AXIS_TOLERANCE`, or within orient's `MIRROR_UNSURE`
    of the best, or within `AXIS_TOLERANCE` of the best normal (as `animal_axes`)."""
    S = P[:: max(1, len(P) // _QUERIES)]
    tree = cKDTree(P)
    step = np.radians(AXIS_TOLERANCE)
    on_axis = _off_axis(u) < 1e-6
    axes = [e for e in np.eye(3) if abs(e @ u) < 0.5] if on_axis else []
    costs = [_plane_cost(S, P, tree, n0)[0] for n0 in axes]
    for n0, c0 in zip(axes, costs):
        d = np.tan(step) * np.cross(u, n0)
        if all(_plane_cost(S, P, tree, (n0 + s * d) / np.linalg.norm(n0 + s * d))[0] > c0 for s in (1, -1)):
            return None  # the modelled case, without the search
    a, b = _tangents(u)

    def cost(phi):
        return _plane_cost(S, P, tree, np.cos(phi) * a + np.sin(phi) * b)[0]

    phis = np.arange(0.0, np.pi, step)
    p0 = phis[int(np.argmin([cost(p) for p in phis]))]
    r = minimize_scalar(cost, bounds=(p0 - step, p0 + step), method="bounded", options={"xatol": 1e-4})
    n = np.cos(r.x) * a + np.sin(r.x) * b
    if on_axis and (_off_axis(n) <= AXIS_TOLERANCE or min(costs) * (1.0 - MIRROR_UNSURE) <= r.fun):
        return None
    return n


def given_turn(mesh: Mesh, up, forward, samples: int = 6000) -> Turn | None:
    """The `Turn` onto the animal's axes given (margin 1), or None when the file-axis
    detection takes them as they are.

    - both given (``"+y"`` or directions ``"X,Y,Z"``, file frame; orient's `given_axes`):
      their frame, None when both are file axes;
    - ``up`` alone (a scan whose up is known, yawed any way about it): the mid-plane ⟂ up
      that mirrors the surface best (`_mid_plane_about`), the head end left to the
      detection; None when that is a file axis and up is one too;
    - neither, or ``forward`` alone: None (``forward`` alone must be a file axis, `given_axes`).
    """
    u, f = parse_axis(up, "up"), parse_axis(forward, "forward")
    if u is not None and f is None:
        w = mesh.welded()
        n = _mid_plane_about(surface_samples(w.vertices, w.faces, samples), u)
        return None if n is None else Turn(_frame(n, u), 1.0)
    u, f = given_axes(up, forward)
    if u is None or f is None or (_off_axis(u) < 1e-6 and _off_axis(f) < 1e-6):
        return None
    return Turn(_frame(np.cross(u, f), u), 1.0)


def turned_mesh(mesh: Mesh, R: np.ndarray) -> Mesh:
    """``mesh`` with its vertices turned by rotation ``R`` (p ↦ R @ p), no axes given."""
    V = np.ascontiguousarray(np.asarray(mesh.vertices, dtype=np.float64) @ R.T)
    return dataclasses.replace(mesh, vertices=V, up=None, forward=None)


def stands_on_paws(mesh: Mesh, fit) -> bool:
    """Whether the animal of ``fit`` (a `FitResult` of ``mesh``) stands on its paws: no two
    legs folded and the trunk level (`quadrig.fit.trunk`). A sitting or lying animal rests
    on more than its paws, so the floor `animal_axes` reads from its contacts is a guess."""
    from .limbs import find_limbs
    from .trunk import folded_legs, trunk_pitch

    w = mesh.welded()
    limbs = find_limbs(fit.orientation.to_canonical(w.vertices), w.faces, trace=False)
    return folded_legs(limbs) < 2 and trunk_pitch(limbs).pitch == 0.0


def turned_back(fit, turn: Turn, mesh: Mesh | None = None):
    """A `FitResult` made in the frame a mesh was turned into by ``turn`` (`turned_mesh`
    with ``turn.R``; ``mesh`` is that turned mesh), in the file's own frame: every
    file-frame position and axis turned by ``R.T``, and the orientation's confidence no
    higher than the floor's margin allows, none when the animal does not stand on its
    paws there (`stands_on_paws`); 1 as given when no axis was detected (`given_turn`)."""
    from .landmarks import place_skeleton

    R = turn.R
    T = np.eye(4)
    T[:3, :3] = R.T
    o = fit.orientation
    floor = turn.margin if mesh is None or stands_on_paws(mesh, fit) else 0.0
    margin, up_margin = min(o.margin, floor), min(o.up_margin, floor)
    # Axes all given (directions) stay certain, as `detect_orientation` has them.
    confidence = min(o.confidence, margin * o.quadruped_confidence) if o.detected else o.confidence
    orientation = dataclasses.replace(o, up=R.T @ o.up, forward=R.T @ o.forward, R_canon_file=o.R_canon_file @ R,
                                      margin=margin, up_margin=up_margin, confidence=confidence)
    return dataclasses.replace(
        fit, skeleton=place_skeleton(fit.skeleton, T), T_file_skel=T @ fit.T_file_skel, orientation=orientation,
        targets={k: R.T @ np.asarray(p) for k, p in fit.targets.items()},
        standing=None if fit.standing is None else place_skeleton(fit.standing, T))
