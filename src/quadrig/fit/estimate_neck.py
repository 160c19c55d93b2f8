"""Head, neck and tail of the estimate (`estimate_targets`): centrelines from geodesic rings.

Canonical frame (+Y up, +Z forward), mesh units. Rings of equal geodesic distance
on the surface from a tip (the nose, the tail tip) have centroids that trace the
head–neck and tail centrelines; joints sit at arc lengths along them.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra
from scipy.spatial.transform import Rotation

from .estimate_torso import _mid_depth, _neck_anchor
from .limbs import surface_graph


def _centreline(d_samples: np.ndarray, S: np.ndarray, step: float, stop: float):
    """Centroids and radii of rings of equal geodesic distance, from 0 outwards to ``stop``."""
    pts, rad = [], []
    lv = 0.5 * step
    while lv < stop:
        ring = S[np.abs(d_samples - lv) < 0.5 * step]
        if len(ring) >= 4:
            c = ring.mean(axis=0)
            pts.append(c)
            rad.append(float(np.sqrt(((ring - c) ** 2).sum(axis=1).mean())))
        lv += step
    return np.array(pts).reshape(-1, 3), np.array(rad)


def _arc_lengths(line: np.ndarray) -> np.ndarray:
    """(K,) arc length from the first point of a (K, 3) polyline to each point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])


def _point_at_arc(line: np.ndarray, a: float) -> np.ndarray:
    """(3,) point of a (K, 3) polyline at arc length ``a`` from its first point (clamped to its ends)."""
    arc = _arc_lengths(line)
    return np.array([np.interp(a, arc, line[:, i]) for i in range(3)])


def _arc_at(line: np.ndarray, p: np.ndarray) -> float:
    """Arc length along a (K, 3) polyline (K ≥ 2) of its point nearest ``p``."""
    a, d = line[:-1], np.diff(line, axis=0)
    dd = np.maximum((d * d).sum(axis=1), 1e-300)
    u = np.clip(((p - a) * d).sum(axis=1) / dd, 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * d - p, axis=1)))
    return float(_arc_lengths(line)[k] + u[k] * np.sqrt(dd[k]))




def _on_line(line: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The point of polyline ``line`` (K, 3) nearest ``p``, on the midline (x = 0); ``p`` itself
    for a line of fewer than two points."""
    if len(line) < 2:
        return np.asarray(p, dtype=np.float64)
    a, arc = _arc_at(line, p), _arc_lengths(line)
    return np.array([0.0, np.interp(a, arc, line[:, 1]), np.interp(a, arc, line[:, 2])])


def _head_yaw(head_line: np.ndarray, near: np.ndarray) -> tuple:
    """The head's turn aside: (pivot (3,), angle radians about +Y, canonical), the pivot
    the point of ``head_line`` (K, 3, from the nose) nearest ``near`` (the neck base)
    and the angle the snout (the line's first point) lies off the midline plane seen
    from it; (``near``, 0.0) for a line of fewer than two points."""
    if len(head_line) < 2:
        return np.asarray(near, dtype=np.float64), 0.0
    pivot = _point_at_arc(head_line, _arc_at(head_line, near))
    d = head_line[0] - pivot
    return pivot, float(np.arctan2(d[0], d[2])) if d[2] > 0 else 0.0


def _yawed(P: np.ndarray, pivot: np.ndarray, angle: float) -> np.ndarray:
    """Points ``P`` (..., 3) turned by ``angle`` radians about the vertical (+Y) axis
    through ``pivot`` (3,); canonical frame."""
    return Rotation.from_rotvec([0.0, angle, 0.0]).apply(np.reshape(P, (-1, 3)) - pivot).reshape(np.shape(P)) + pivot


def _straightened(head_line: np.ndarray, pivot: np.ndarray, angle: float) -> np.ndarray:
    """``head_line`` (K, 3) with its part from the nose to ``pivot`` turned by ``-angle``
    about the vertical axis through ``pivot`` (`_head_yaw`): the head as the standing
    shape holds it, in the midline plane, with the line's arc lengths kept."""
    if len(head_line) < 2 or angle == 0.0:
        return head_line
    out = head_line.copy()
    front = _arc_lengths(head_line) <= _arc_at(head_line, pivot)
    out[front] = _yawed(head_line[front], pivot, -angle)
    return out


def _head_tail_lines(V: np.ndarray, F: np.ndarray, S: np.ndarray, fi: np.ndarray, bary: np.ndarray, legs: dict,
                     body: dict, L: float, H: float) -> tuple:
    """The head–neck and tail centrelines, (K, 3) each from the nose / the tail tip inwards,
    and the nose and tail-tip vertices: (head_line, tail_line, nose_v, tail_v).

    V (n, 3), F (m, 3) the welded mesh; S (k, 3) its surface samples on faces ``fi``
    (k,) at barycentric ``bary`` (k, 3); ``legs`` (`_trace_legs`) and ``body``
    (`_measure_body`), canonical, mesh units. The nose is the most forward point above
    the front legs (the geodesically farthest one could be an ear, a horn or an antler
    tip); the tail tip the rear vertex geodesically farthest from the torso's centre,
    off the floor and outside the legs.
    """
    G = surface_graph(V, F)
    B_h, B_f, T_f = body["belly_hind"], body["belly_front"], body["back_front"]
    z_h, z_f = body["z_hind"], body["z_front"]
    centre = np.array([0.0, _mid_depth(body), 0.5 * (z_h + z_f)])
    in_leg = np.zeros(len(V), dtype=bool)
    for _paw, rows, top, _sole in legs.values():
        cx, cz, rad = (np.interp(V[:, 1], rows[:, 0], rows[:, k]) for k in (1, 2, 3))
        in_leg |= (V[:, 1] < top) & (np.hypot(V[:, 0] - cx, V[:, 2] - cz) < 1.5 * rad + 0.01 * H)
    vc = int(np.argmin(np.linalg.norm(V - centre, axis=1)))
    d_c = dijkstra(G, directed=False, indices=vc)
    d_c[~np.isfinite(d_c)] = -1.0

    def tip(mask):
        cand = np.flatnonzero(mask & ~in_leg & (d_c >= 0))
        if len(cand) == 0:
            cand = np.flatnonzero(mask & (d_c >= 0))
        return int(cand[np.argmax(d_c[cand])]) if len(cand) else vc

    front = np.flatnonzero((V[:, 2] > z_f) & (V[:, 1] > B_f + 0.25 * (T_f - B_f)) & ~in_leg)
    if len(front):
        # Among the vertices within 1 % of the most forward one, the one nearest the
        # midline, then the highest: a choice that does not depend on vertex order.
        cand = front[V[front, 2] >= V[front, 2].max() - 0.01 * L]
        nose_v = int(cand[np.lexsort((-V[cand, 1], np.abs(V[cand, 0])))[0]])
    else:
        nose_v = tip((V[:, 2] > z_f) & (V[:, 1] > 0.5 * B_f))
    tail_v = tip((V[:, 2] < z_h) & (V[:, 1] > max(0.3 * B_h, 0.05 * H)))
    step = 0.025 * L

    def line_from(v0):
        d = dijkstra(G, directed=False, indices=v0)
        d[~np.isfinite(d)] = np.inf
        ds = (bary * d[F[fi]]).sum(axis=1)
        return _centreline(ds, S, step, float(d_c[v0]) + step if d_c[v0] > 0 else L)[0]

    return line_from(nose_v), line_from(tail_v), nose_v, tail_v


def _head_neck_joints(head_line: np.ndarray, nose_tip: np.ndarray, neck_base: np.ndarray, body: dict,
                      head_arc: float, neck_arc: float, L: float, head: np.ndarray | None = None) -> dict:
    """"nose", "head" and (when the line reaches the trunk) "neck_base" (canonical (3,))
    along the head–neck centreline (arc length from the nose): the skull/atlas joint
    ``head_arc`` body lengths in, the neck base ``neck_arc`` of the way on to the point
    nearest the body's mid-depth above the front legs (`_neck_anchor`). The nose joint
    sits inside the snout, one ring behind its tip (``nose_tip`` when there is no line);
    without a line the head is halfway from the nose to ``neck_base``. A known ``head``
    (a landmark) gives the head joint's arc instead (its nearest point on the line)."""
    t = {"nose": head_line[min(1, len(head_line) - 1)] if len(head_line) else nose_tip}
    if len(head_line) < 3:
        t["head"] = 0.5 * (t["nose"] + neck_base)
        return t
    arc = _arc_lengths(head_line)

    def at_arc(a):
        return _point_at_arc(head_line, a) * [0.0, 1.0, 1.0]

    a_head = min(head_arc * L, arc[-1]) if head is None else _arc_at(head_line, head)
    a_back = _arc_at(head_line, _neck_anchor(body))
    t["head"] = at_arc(a_head)
    if a_back > a_head:
        t["neck_base"] = at_arc(a_head + neck_arc * (a_back - a_head))
    return t


def _tail_joints(tail_line: np.ndarray, tail_tip: np.ndarray, tail_base: np.ndarray) -> dict:
    """"tail_tip" (the line's first point, ``tail_tip`` when there is no line) and, when the
    line passes the base, "tail_2" halfway (by arc length) from the tip to the point
    nearest ``tail_base``; canonical (3,) each."""
    t = {"tail_tip": tail_line[0] if len(tail_line) else tail_tip}
    kb = int(np.argmin(np.linalg.norm(tail_line - tail_base, axis=1))) if len(tail_line) else 0
    if kb >= 2:
        arc = _arc_lengths(tail_line[:kb + 1])
        t["tail_2"] = tail_line[int(np.searchsorted(arc, 0.5 * arc[-1]))]
    return t
