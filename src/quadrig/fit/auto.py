"""Automatic fitting: estimate target joints from the mesh alone, then solve eq. 12.

Everything happens in quadrig's canonical frame (+Y up, +Z forward, floor y = 0),
reached through `detect_orientation`, and results are mapped back to the file frame.

1. **Legs, from the floor up.** The lowest slab of the surface holds the paws; it is
   split into front and hind at its largest gap along the body and into left and
   right at the midline. From each paw a column of horizontal cross-sections is
   followed upwards (each centred on the previous one) until the slab meets the
   midline: that is the belly, the top of the free leg. The column's centres give
   the paw, wrist/hock and elbow/knee at fixed fractions of the leg height, so the
   joints sit centred in the limb. The paw joint lies on the leg's axis just above
   the sole (the column's centre at 8 % of the mesh height), not at the middle of
   the contact patch, which the toes or hoof tip pull forward.
2. **Torso.** Over each leg pair the back's top and the belly bound the body; the
   pelvis, withers and neck base are placed at fractions of that depth, the tail
   base at a fraction of the back's height (it sits in the rump, whatever the belly
   does), the hips and shoulders at a fraction of the body length above the belly.
3. **Head, neck and tail**, from geodesic distances on the surface graph (parts
   are linked at their closest vertices). The nose is the most forward point above
   the front legs, the tail tip the rear vertex farthest from the torso and off the
   floor (a sitting animal's rump lies farther than its tail); rings of equal geodesic
   distance from each tip have centroids that trace the head–neck
   and tail centrelines (a curve skeleton, which follows a raised neck or a curled
   tail where slicing would not). Head and neck base sit at arc lengths along it.
   Nose and tail targets are projected onto the midline plane, the only plane the
   skeleton's head and tail bend in. Any target that falls outside the mesh slides
   towards its limb's axis.
4. **Solve** `fit_landmarks` with per-joint weights, the root kept on the floor
   (it restarts the tail curl from both directions when the tail fits badly). A semantic joint that still ends
   outside the mesh gets a new target inside, with a weight that triples every
   round (at most 5 rounds per rule). The first rule centres it in its limb: the
   middle of the chord from the joint through the limb's axis (leg column, head or
   tail centreline, torso midline), its mirror joint the mirrored target, and frees
   only the parameters local to that joint (ankle angle and bone shares for a
   wrist, the tail's for a tail tip) with the placement kept, so the rest of the
   skeleton stays where it was. The second rule is the same with every parameter
   free; the third targets the centroid of the surface around the joint. Each rule
   starts from the best fit so far, and the fit with the fewest joints outside is
   kept.

Where joints sit relative to these measures is an `AutoConstants`: the medians of
the same measures on the artist rigs of ``../shared/models`` (`measure_constants`,
`calibrate_constants`). `benchmarks/bench_fit.py` reports the fit with them and
leave-one-out (constants from 11 rigs, error on the 12th). Of what the rigs
disagree on, see the per-joint table there: most of the remaining error is rig
convention (where a withers or neck-base joint sits differs by more than 10 % of
the body length between rig families, a paw joint sits at the sole or at the
fetlock). The solve itself now adds almost nothing to the estimates' error: an
upright neck is ``neck_pitch``, and legs longer or shorter than the rest dog's
(whose forelimb bones, longer than a straight leg, laid the metacarpus flat) are
``front_leg_stretch`` / ``hind_leg_stretch``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..geometry import Mesh
from ..skeleton import SEMANTIC_JOINTS, Skeleton, mirror_name, reference_skeleton
from .landmarks import SHAPE_PARAMS, FitResult, fit_landmarks
from .orient import Orientation, detect_orientation, surface_samples

__all__ = ["fit_auto", "estimate_targets", "AutoTargets", "AutoConstants", "DEFAULT_CONSTANTS",
           "measure_constants", "calibrate_constants"]

#: Torso joints, in order of the constants: (height, forward offset from the leg
#: pair's top as a fraction of the trunk length, the distance between the leg pairs).
#: Heights (see `_torso_frame`): the pelvis's, withers' and neck base's a fraction of
#: the body depth between the belly (0) and the back (1); the tail base's a fraction
#: of the back's height above the floor (it sits in the rump, whatever the belly
#: does); the leg roots' (hip, shoulder) their height above the belly in body
#: lengths: a femur or humerus head sits just above the leg's top however deep the
#: body is. Forward offsets scale with the trunk rather than the whole body, whose
#: length a long neck, head or tail adds to.
TORSO_JOINTS = ("pelvis", "hip", "withers", "shoulder", "neck_base", "tail_base")
_LEG_ROOTS = ("hip", "shoulder")
#: Leg joints: (fraction of the leg root's height, forward offset from the leg
#: column's centre at that height, fraction of the body length).
LEG_JOINTS = ("knee", "hock", "elbow", "wrist")
#: `AutoConstants`' fields of (height, forward) pairs, with their joints; and its single numbers.
_PAIR_FIELDS = (("torso", TORSO_JOINTS), ("leg", LEG_JOINTS))
_NUMBER_FIELDS = ("head_arc", "neck_arc", "paw_lift")


@dataclass(frozen=True)
class AutoConstants:
    """Where `fit_auto` places joints relative to what it measures on the mesh.

    The defaults are the medians (rounded) of the same measures on the twelve artist
    rigs of ``../shared/models`` (Quaternius CC0, Fox): `measure_constants` measures
    them on one rig and `calibrate_constants` takes their medians, so
    `benchmarks/bench_fit.py` reports a leave-one-out figure too (calibrated on 11
    rigs, tested on the 12th). A constant fewer than `MIN_RIGS` rigs measure keeps
    its default: the wrist (only the Fox maps one) sits at the reference dog's own
    ratio, 0.2 of the shoulder's height (its knee 0.64, hock 0.26, elbow 0.64).

    Attributes
    ----------
    torso : dict name (`TORSO_JOINTS`) → (height, forward offset / trunk length); the
        height as `TORSO_JOINTS` says (a fraction of the body depth above the belly,
        of the back's height for the tail base, of the body length above the belly for
        the hip and shoulder).
    leg : dict name (`LEG_JOINTS`) → (fraction of the leg root's height, forward offset
        from the leg column / body length).
    head_arc : float, the head joint's arc length behind the nose along the head–neck
        centreline, fraction of the body length.
    neck_arc : float, the neck base's place on that centreline between the head joint
        (0) and the point nearest the body's mid-depth above the front legs (1).
    paw_lift : float, height of the paw joints above the floor, fraction of the mesh
        height (inside the paw rather than on its sole).
    """

    torso: dict = dataclasses.field(default_factory=lambda: {
        "pelvis": (0.56, 0.146), "hip": (0.073, 0.099), "withers": (0.42, -0.056),
        "shoulder": (0.069, 0.0), "neck_base": (0.63, 0.139), "tail_base": (0.91, 0.013)})
    leg: dict = dataclasses.field(default_factory=lambda: {
        "knee": (0.73, 0.107), "hock": (0.43, -0.027), "elbow": (0.53, 0.018), "wrist": (0.2, 0.0)})
    head_arc: float = 0.21
    neck_arc: float = 0.6
    paw_lift: float = 0.024

    def __post_init__(self):
        for field, names in _PAIR_FIELDS:
            d = getattr(self, field)
            if not isinstance(d, dict) or set(d) != set(names):
                raise ValueError(f"{field}: expected a dict with keys {list(names)}, got {d!r:.120}")
            for k, v in d.items():
                try:
                    ok = len(v) == 2 and all(np.isfinite(float(x)) for x in v)
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    raise ValueError(f"{field}[{k!r}]: expected two finite numbers, got {v!r}")
        for field in _NUMBER_FIELDS:
            v = getattr(self, field)
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                raise ValueError(f"{field}: expected a finite number, got {v!r}")


DEFAULT_CONSTANTS = AutoConstants()
#: A constant is calibrated only when at least this many rigs measure it.
MIN_RIGS = 2
#: Height (fraction of the mesh height) at which the leg column's centre gives the
#: paw joint's forward position.
_PAW_AXIS = 0.08
#: Refits that pull joints found outside the mesh back in: at most this many rounds
#: per rule, the new targets with this weight factor; the second rule targets the
#: centroid of the surface within this fraction of the body length.
_INSIDE_ROUNDS, _INSIDE_WEIGHT, _CENTRE_RADIUS = 5, 3.0, 0.06
#: Points tested along each chord of the first rule.
_CHORD_SAMPLES = 21
#: Parameters that move a joint without moving the joints around it much (the paw
#: and the leg root stay when an ankle angle or a bone share changes): the first
#: inside rule frees only these. Spine joints have none (every parameter is free).
_FRONT_LOWER = ("front_ankle_angle", "metacarpus_ratio", "humerus_ratio")
_HIND_LOWER = ("ankle_angle", "metatarsus_ratio", "femur_ratio")
_TAIL = ("tail_length", "tail_curl", "tail_pitch")
_LOCAL = {
    "elbow": _FRONT_LOWER, "wrist": _FRONT_LOWER, "knee": _HIND_LOWER, "hock": _HIND_LOWER,
    "front_paw": _FRONT_LOWER + ("front_reach", "front_stance_width", "front_splay"),
    "hind_paw": _HIND_LOWER + ("hind_reach", "hind_stance_width", "hind_splay"),
    "shoulder": ("shoulder_drop", "shoulder_forward", "front_splay"),
    "hip": ("hip_drop", "hip_forward", "hind_splay"),
    "nose": ("head_length", "neck_bend", "neck_pitch"), "head": ("neck_length", "head_length", "neck_bend", "neck_pitch"),
    "tail_base": _TAIL + ("tail_drop", "tail_back"), "tail_2": _TAIL, "tail_tip": _TAIL,
}
#: Semantic joints on a centreline (see `_joint_line`), and which one.
_ON_CENTRELINE = {"nose": "head", "head": "head", "neck_base": "head", "tail_base": "tail", "tail_tip": "tail"}
_WEIGHTS = {
    "pelvis": 1.0, "withers": 1.0, "head": 1.0, "neck_base": 0.5, "nose": 0.5,
    "tail_base": 0.5, "tail_2": 0.3, "tail_tip": 0.3,
    "shoulder": 1.0, "elbow": 0.5, "wrist": 0.5, "front_paw": 1.0,
    "hip": 1.0, "knee": 0.5, "hock": 0.5, "hind_paw": 1.0,
}
_LEGS = (  # name suffix, front?, left?
    ("front", True, True), ("front", True, False), ("hind", False, True), ("hind", False, False),
)


@dataclass(frozen=True)
class AutoTargets:
    """Targets estimated from the mesh, in the canonical frame (+Y up, +Z forward, floor 0).

    Attributes
    ----------
    targets : dict semantic name → (3,) float64, mesh units.
    weights : dict semantic name → float.
    leg_tops : dict leg ("front_l", …) → float, belly height above each paw.
    body_length : float, extent along the forward axis (mesh units).
    height : float, extent along the up axis.
    head_line, tail_line : (K, 3) float64 centrelines from the nose / tail tip inwards.
    samples : (n, 3) float64 surface samples, canonical frame.
    body : dict of the torso measurements: "belly_hind", "back_hind", "z_hind",
        "belly_front", "back_front", "z_front" (canonical heights and z, mesh units).
    leg_columns : dict leg ("front_l", …) → (K, 4) float64 rows (height, x, z, radius)
        of the leg's traced cross-sections, from the paw up to the belly.
    """

    targets: dict
    weights: dict
    leg_tops: dict
    body_length: float
    height: float
    head_line: np.ndarray
    tail_line: np.ndarray
    body: dict
    samples: np.ndarray
    leg_columns: dict


# -- legs -------------------------------------------------------------------------------
def _split_gap(z: np.ndarray, L: float) -> float:
    """Front/hind split: the middle of the largest gap between paw contacts along z."""
    zs = np.sort(z)
    gaps = np.diff(zs)
    # Ignore gaps at the far ends (a toe that reaches out alone).
    k = int(np.argmax(gaps))
    if gaps[k] < 0.03 * L:
        return float(np.median(zs))
    return float((zs[k] + zs[k + 1]) / 2)


def _trace_leg(S, H, W, paw_xz, r0, front, left, z_split):
    """Follow one leg up from its paw; returns (K, 4) rows (y, x, z, radius) and the top height."""
    side = S[:, 0] > 0 if left else S[:, 0] < 0
    half = S[:, 2] > z_split if front else S[:, 2] <= z_split
    Q = S[side & half]
    mid = np.abs(S[:, 0]) < 0.08 * W
    c = np.array(paw_xz, dtype=np.float64)
    r = max(r0, 0.02 * H)
    dy = 0.02 * H
    rows = []
    top = None
    y = 0.02 * H
    while y < 0.95 * H:
        slab = Q[np.abs(Q[:, 1] - y) < dy]
        near = slab[np.hypot(slab[:, 0] - c[0], slab[:, 2] - c[1]) < 2.0 * r]
        if len(near) < 3:
            y += dy
            continue
        # The belly: surface near the midline, over this leg, at this height.
        m = mid & (np.abs(S[:, 1] - y) < dy) & (np.abs(S[:, 2] - c[1]) < 2.0 * r)
        if rows and m.sum() >= 3:
            top = y
            break
        c = 0.5 * (near[:, [0, 2]].min(axis=0) + near[:, [0, 2]].max(axis=0))
        rad = 0.5 * max(np.ptp(near[:, 0]), np.ptp(near[:, 2]))
        if len(rows) >= 3:
            r = min(max(r, 0.5 * rad), 1.5 * np.median([q[3] for q in rows]))
        else:
            r = max(r, 0.5 * rad)
        rows.append((y, c[0], c[1], rad))
        y += dy
    if top is None:
        top = rows[-1][0] if rows else 0.5 * H
    if not rows:
        rows.append((0.0, paw_xz[0], paw_xz[1], r0))
    return np.array(rows), float(top)


def _at_height(rows: np.ndarray, y: float) -> np.ndarray:
    """Leg column centre (x, z) at height y (clamped to the traced range)."""
    return np.array([np.interp(y, rows[:, 0], rows[:, 1]), np.interp(y, rows[:, 0], rows[:, 2])])


# -- surface graph ------------------------------------------------------------------------
def _graph(V: np.ndarray, F: np.ndarray):
    n = len(V)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = np.unique(e[:, 0] * n + e[:, 1])  # one int64 per undirected edge: fast to dedupe
    e = np.column_stack([key // n, key % n])
    w = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    G = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    ncomp, lab = connected_components(G, directed=False)
    if ncomp > 1:
        # Link every part to the rest at its closest vertex pair (multi-part meshes:
        # eyes, horns, a separate tail).
        extra_i, extra_j, extra_w = [], [], []
        sizes = np.bincount(lab)
        main = int(np.argmax(sizes))
        rest_mask = lab == main
        for c in range(ncomp):
            if c == main:
                continue
            mine = np.flatnonzero(lab == c)
            others = np.flatnonzero(rest_mask)
            tree = cKDTree(V[others])
            d, k = tree.query(V[mine])
            a = int(np.argmin(d))
            extra_i.append(mine[a])
            extra_j.append(others[k[a]])
            extra_w.append(max(float(d[a]), 1e-12))
            rest_mask = rest_mask | (lab == c)
        G = G + coo_matrix((extra_w, (extra_i, extra_j)), shape=(n, n)).tocsr()
    return G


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


def _arc_at(line: np.ndarray, p: np.ndarray) -> float:
    """Arc length along a (K, 3) polyline (K ≥ 2) of its point nearest ``p``."""
    a, d = line[:-1], np.diff(line, axis=0)
    dd = np.maximum((d * d).sum(axis=1), 1e-300)
    u = np.clip(((p - a) * d).sum(axis=1) / dd, 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * d - p, axis=1)))
    return float(_arc_lengths(line)[k] + u[k] * np.sqrt(dd[k]))


#: Torso joints measured over the front leg pair (the others over the hind pair).
_FRONT_TORSO = ("withers", "shoulder", "neck_base")
#: Leg joints below the root, which sit in their leg's column of cross-sections.
_FRONT_LEG, _HIND_LEG = ("elbow", "wrist", "front_paw"), ("knee", "hock", "hind_paw")


def _side(name: str) -> tuple[str, str]:
    """(base name, side ``"l"``/``"r"``, or ``""`` for a midline joint) of a joint name."""
    return (name[:-2], name[-1]) if name.endswith(("_l", "_r")) else (name, "")


def _leg_column(est: "AutoTargets", base: str, side: str):
    """The leg column (rows of height, x, z, radius; canonical) that leg joint ``base``
    on ``side`` sits in, or None for a joint that is not below a leg root."""
    if base in _FRONT_LEG:
        return est.leg_columns[f"front_{side}"]
    if base in _HIND_LEG:
        return est.leg_columns[f"hind_{side}"]
    return None


def _trunk(body: dict, L: float) -> float:
    """The trunk length: from the hind legs' top to the front legs' (mesh units; the
    body length ``L`` should the legs' order be reversed)."""
    span = body["z_front"] - body["z_hind"]
    return span if span > 0 else L


def _torso_frame(body: dict, name: str, L: float) -> tuple[float, float, float, float]:
    """Where torso joint ``name``'s constants are measured from (`AutoConstants.torso`).

    Returns (height the constant starts from, its unit, z of the leg pair's top, the
    forward unit `_trunk`), mesh units: the belly and the body depth for the pelvis,
    withers and neck base, the floor (0) and the back's height for the tail base, the
    belly and the body length ``L`` for the leg roots.
    """
    side = "front" if name in _FRONT_TORSO else "hind"
    belly, back = body[f"belly_{side}"], body[f"back_{side}"]
    if name == "tail_base":
        base, unit = 0.0, back
    elif name in _LEG_ROOTS:
        base, unit = belly, L
    else:
        base, unit = belly, back - belly
    return base, unit, body[f"z_{side}"], _trunk(body, L)


def _neck_anchor(body: dict) -> np.ndarray:
    """The point at the body's mid-depth above the front legs (canonical): where the
    head–neck centreline's arc for the neck base ends."""
    return np.array([0.0, 0.5 * (body["belly_front"] + body["back_front"]), body["z_front"]])


def _mid_depth(body: dict) -> float:
    """Height of the torso's midline: the mean of both leg pairs' belly and back."""
    return 0.25 * (body["belly_hind"] + body["back_hind"] + body["belly_front"] + body["back_front"])


def _pull_inside(mesh: Mesh, orientation: Orientation, targets: dict, anchors: dict) -> None:
    """Move each target that lies outside the mesh towards its anchor until it is inside (in place)."""
    names = list(targets)
    P = np.array([targets[n] for n in names])
    inside = mesh.contains(orientation.to_file(P))
    if inside.all():
        return
    fr = np.linspace(0.1, 1.0, 10)
    bad = [n for n, ok in zip(names, inside) if not ok]
    path = np.concatenate([targets[n] + fr[:, None] * (anchors[n] - targets[n]) for n in bad])
    ok = mesh.contains(orientation.to_file(path)).reshape(len(bad), len(fr))
    for k, n in enumerate(bad):
        hit = np.flatnonzero(ok[k])
        if len(hit):  # a little past the surface, so the joint is not on the skin
            f = min(1.0, fr[hit[0]] + 0.1)
            targets[n] = targets[n] + f * (anchors[n] - targets[n])


# -- estimation -------------------------------------------------------------------------
def estimate_targets(mesh: Mesh, orientation: Orientation, samples: int = 8000,
                     constants: AutoConstants = DEFAULT_CONSTANTS) -> AutoTargets:
    """Estimate semantic joint targets from the geometry (see the module docstring).

    Parameters
    ----------
    mesh : Mesh, file frame. orientation : Orientation of that mesh.
    samples : int, surface samples used for slicing.
    constants : AutoConstants, where joints sit relative to the measured geometry.

    Returns
    -------
    AutoTargets in the canonical frame.

    Raises
    ------
    ValueError when no paws are found on the floor.
    """
    w = mesh.welded()
    V = orientation.to_canonical(w.vertices)
    F = w.faces
    S, fi, bary = surface_samples(V, F, samples, with_faces=True)
    H = float(S[:, 1].max())
    L = float(np.ptp(S[:, 2]))
    W = float(np.ptp(S[:, 0]))
    label = f"mesh {mesh.path or '(arrays)'!r}"
    if not (H > 0 and L > 0 and W > 0):
        raise ValueError(f"{label}: flat along an axis (extents {W:g}, {H:g}, {L:g}); expected a 3D body")

    # 1. Legs.
    slab = S[S[:, 1] < 0.05 * H]
    if len(slab) < 8:
        raise ValueError(f"{label}: found no paws on the floor (is the up axis right? try --up)")
    z_split = _split_gap(slab[:, 2], L)
    legs = {}
    for part, front, left in _LEGS:
        key = f"{part}_{'l' if left else 'r'}"
        end = (slab[:, 2] > z_split) if front else (slab[:, 2] <= z_split)
        pts = slab[end & ((slab[:, 0] > 0) if left else (slab[:, 0] < 0))]
        if len(pts) < 3:  # one paw missing or on the midline: mirror the other side
            mirror = slab[end & ((slab[:, 0] < 0) if left else (slab[:, 0] > 0))]
            if len(mirror) < 3:
                raise ValueError(f"{label}: found no {part} paws on the floor")
            pts = mirror * np.array([-1.0, 1.0, 1.0])
        paw = np.array([np.median(pts[:, 0]), np.median(pts[:, 2])])
        r0 = float(np.sqrt(((pts[:, [0, 2]] - paw) ** 2).sum(axis=1).mean()))
        legs[key] = (paw,) + _trace_leg(S, H, W, paw, r0, front, left, z_split)

    def pair_top(part):
        return float(np.mean([legs[f"{part}_{s}"][2] for s in "lr"]))

    B_h, B_f = pair_top("hind"), pair_top("front")
    z_h = float(np.mean([_at_height(legs[f"hind_{s}"][1], B_h)[1] for s in "lr"]))
    z_f = float(np.mean([_at_height(legs[f"front_{s}"][1], B_f)[1] for s in "lr"]))

    def back_top(z0):
        band = S[(np.abs(S[:, 2] - z0) < 0.04 * L) & (np.abs(S[:, 0]) < 0.2 * W)]
        return float(np.percentile(band[:, 1], 98)) if len(band) else H

    T_h, T_f = back_top(z_h), back_top(z_f)
    body = {"belly_hind": B_h, "back_hind": T_h, "z_hind": z_h,
            "belly_front": B_f, "back_front": T_f, "z_front": z_f}
    t = {}

    def torso(name):
        base, unit, z, trunk = _torso_frame(body, name, L)
        fy, fz = constants.torso[name]
        return base + fy * unit, z + fz * trunk

    for name in ("pelvis", "withers", "neck_base", "tail_base"):
        y, z = torso(name)
        t[name] = np.array([0.0, y, z])
    for part, front, left in _LEGS:
        s = "l" if left else "r"
        paw, rows, top = legs[f"{part}_{s}"]
        names = ("shoulder", "elbow", "wrist", "front_paw") if front else ("hip", "knee", "hock", "hind_paw")
        root_y, root_z = torso(names[0])
        xz_top = _at_height(rows, top)
        t[f"{names[0]}_{s}"] = np.array([xz_top[0], root_y, root_z])
        for name in names[1:3]:
            f, fz = constants.leg[name]
            xz = _at_height(rows, f * root_y)
            t[f"{name}_{s}"] = np.array([xz[0], f * root_y, xz[1] + fz * L])
        pz = _at_height(rows, _PAW_AXIS * H)[1]
        t[f"{names[3]}_{s}"] = np.array([paw[0], constants.paw_lift * H, pz])

    # 3. Head, neck and tail along geodesic centrelines.
    G = _graph(V, F)
    centre = np.array([0.0, _mid_depth(body), 0.5 * (z_h + z_f)])
    in_leg = np.zeros(len(V), dtype=bool)
    for part, front, left in _LEGS:
        _, rows, top = legs[f"{part}_{'l' if left else 'r'}"]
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

    # The nose is the most forward point above the front legs (the geodesically
    # farthest one could be an ear, a horn or an antler tip).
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
        return _centreline(ds, S, step, float(d_c[v0]) + step if d_c[v0] > 0 else L)

    head_line, head_rad = line_from(nose_v)
    tail_line, tail_rad = line_from(tail_v)

    # Along the head–neck centreline (arc length from the nose): the skull/atlas joint
    # `head_arc` body lengths in, the neck base `neck_arc` of the way on to the point
    # nearest the body's mid-depth above the front legs. The nose joint sits inside
    # the snout, one ring behind its tip.
    t["nose"] = head_line[min(1, len(head_line) - 1)] if len(head_line) else V[nose_v]
    if len(head_line) >= 3:
        arc = _arc_lengths(head_line)

        def at_arc(a):
            return np.array([np.interp(a, arc, head_line[:, i]) for i in range(3)]) * [0.0, 1.0, 1.0]

        a_head = min(constants.head_arc * L, arc[-1])
        a_back = _arc_at(head_line, _neck_anchor(body))
        t["head"] = at_arc(a_head)
        if a_back > a_head:
            t["neck_base"] = at_arc(a_head + constants.neck_arc * (a_back - a_head))
    else:
        t["head"] = 0.5 * (t["nose"] + t["withers"])
    t["tail_tip"] = tail_line[0] if len(tail_line) else V[tail_v]
    # Mid-tail: halfway (by arc length) from the tip to where the line passes the base.
    kb = int(np.argmin(np.linalg.norm(tail_line - t["tail_base"], axis=1))) if len(tail_line) else 0
    if kb >= 2:
        arc = _arc_lengths(tail_line[:kb + 1])
        t["tail_2"] = tail_line[int(np.searchsorted(arc, 0.5 * arc[-1]))]
    # The skeleton's head and tail bend only in the midline plane: targets off it (a
    # tail tip found on a haunch, a snout turned aside) would shift the whole fit.
    for n in ("nose", "tail_2", "tail_tip"):
        if n in t:
            t[n] = t[n] * [0.0, 1.0, 1.0]

    # Every target inside the mesh: one that is not slides towards an anchor that is
    # (its leg column's centre at the same height, or the torso's midline).
    anchors = {}
    for part, front, left in _LEGS:
        sfx = "l" if left else "r"
        _, rows, _top = legs[f"{part}_{sfx}"]
        for n in (_FRONT_LEG if front else _HIND_LEG):
            xz = _at_height(rows, t[f"{n}_{sfx}"][1])
            anchors[f"{n}_{sfx}"] = np.array([xz[0], t[f"{n}_{sfx}"][1], xz[1]])
    mid_y = _mid_depth(body)
    for n, q in t.items():
        anchors.setdefault(n, np.array([0.0, mid_y, float(np.clip(q[2], min(z_h, z_f), max(z_h, z_f)))]))
    _pull_inside(mesh, orientation, t, anchors)

    weights = {}
    for n in t:
        weights[n] = _WEIGHTS[_side(n)[0]]
    tops = {k: v[2] for k, v in legs.items()}
    columns = {k: v[1] for k, v in legs.items()}
    return AutoTargets(t, weights, tops, L, H, head_line, tail_line, body, S, columns)


# -- calibration ----------------------------------------------------------------------------
def measure_constants(est: AutoTargets, truth: dict) -> dict:
    """The constants one artist rig implies, measured as `estimate_targets` applies them.

    Parameters
    ----------
    est : AutoTargets of the rig's mesh (its geometric measures are used, not its targets).
    truth : dict semantic name → (3,) artist joint position in the canonical frame
        (``orientation.to_canonical`` of the landmarks), mesh units. Left/right pairs
        count by their mean; joints the rig does not map are skipped.

    Returns
    -------
    dict key → float, keys ``"torso.<name>.0"`` / ``".1"``, ``"leg.<name>.0"`` / ``".1"``,
    ``"head_arc"``, ``"neck_arc"``, ``"paw_lift"`` (the fields of `AutoConstants`).
    """
    L, H, b = est.body_length, est.height, est.body
    T = {n: np.asarray(v, dtype=np.float64) for n, v in truth.items()}
    for n in ("hip", "shoulder", "knee", "hock", "elbow", "wrist", "front_paw", "hind_paw"):
        if f"{n}_l" in T and f"{n}_r" in T:
            T[n] = 0.5 * (T[f"{n}_l"] + T[f"{n}_r"])
    out = {}
    for n in TORSO_JOINTS:
        if n in T:
            base, unit, z, trunk = _torso_frame(b, n, L)
            out[f"torso.{n}.0"] = (T[n][1] - base) / unit
            out[f"torso.{n}.1"] = (T[n][2] - z) / trunk
    for n in LEG_JOINTS:
        root = "shoulder" if n in _FRONT_LEG else "hip"
        if n in T and root in T and T[root][1] > 0:
            out[f"leg.{n}.0"] = T[n][1] / T[root][1]
            zs = [_at_height(_leg_column(est, n, s), T[n][1])[1] for s in "lr"]
            out[f"leg.{n}.1"] = (T[n][2] - float(np.mean(zs))) / L
    paws = [T[n][1] for n in ("front_paw", "hind_paw") if n in T]
    if paws:
        out["paw_lift"] = float(np.mean(paws)) / H
    line = est.head_line
    if len(line) >= 3:
        if "head" in T:
            a_head = _arc_at(line, T["head"])
            out["head_arc"] = a_head / L
        if "neck_base" in T and "head" in T:
            a_back = _arc_at(line, _neck_anchor(b))
            if a_back > a_head:
                out["neck_arc"] = (_arc_at(line, T["neck_base"]) - a_head) / (a_back - a_head)
    return out


def calibrate_constants(measurements, base: AutoConstants = DEFAULT_CONSTANTS) -> AutoConstants:
    """AutoConstants from the medians of `measure_constants` over several rigs.

    Parameters
    ----------
    measurements : iterable of dicts returned by `measure_constants`.
    base : AutoConstants whose values stay where fewer than `MIN_RIGS` rigs measure a
        constant.

    Returns
    -------
    AutoConstants.

    Raises
    ------
    ValueError for an empty ``measurements`` or a key `measure_constants` never makes.
    """
    measurements = list(measurements)
    if not measurements:
        raise ValueError("measurements: expected at least one dict from measure_constants, got none")
    values: dict[str, list] = {}
    for m in measurements:
        for k, v in m.items():
            values.setdefault(k, []).append(float(v))
    known = {f"{g}.{n}.{i}" for g, names in _PAIR_FIELDS for n in names for i in (0, 1)} | set(_NUMBER_FIELDS)
    bad = sorted(set(values) - known)
    if bad:
        raise ValueError(f"measurements: unknown key(s) {bad}; expected keys made by measure_constants")
    med = {k: float(np.median(v)) for k, v in values.items() if len(v) >= MIN_RIGS}

    def pairs(group, names):
        old = getattr(base, group)
        return {n: tuple(med.get(f"{group}.{n}.{i}", old[n][i]) for i in (0, 1)) for n in names}

    return AutoConstants(**{g: pairs(g, names) for g, names in _PAIR_FIELDS},
                         **{f: med.get(f, getattr(base, f)) for f in _NUMBER_FIELDS})


def _joint_line(est: AutoTargets, base: str) -> np.ndarray | None:
    """The centreline (K, 3) that joint ``base`` (unsided name) sits on: the head–neck
    line for the nose, head and neck base, the tail line for the tail base and tip;
    None for the other joints."""
    part = _ON_CENTRELINE.get(base)
    return None if part is None else est.head_line if part == "head" else est.tail_line


def _limb_axis_point(est: AutoTargets, name: str, p: np.ndarray) -> tuple[np.ndarray, bool]:
    """A point on the axis of the limb that joint ``name`` belongs to, near ``p`` (canonical).

    Leg joints: the leg column's centre at p's height. Head, neck and tail joints: the
    nearest point of their centreline. Leg roots and the torso: the midline (x = 0)
    at p's height and z. The flag says whether the axis runs through the limb's
    middle (a chord through it is centred there) or is the torso's midline.
    """
    base, side = _side(name)
    rows = _leg_column(est, base, side)
    if rows is not None:
        xz = _at_height(rows, p[1])
        return np.array([xz[0], p[1], xz[1]]), True
    line = _joint_line(est, base)
    if line is not None and len(line):
        return line[int(np.argmin(np.linalg.norm(line - p, axis=1)))], True
    return np.array([0.0, p[1], p[2]]), False


def _nearest_axis_inside(mesh: Mesh, orientation: Orientation, est: AutoTargets, joints: dict) -> dict:
    """For each joint (name → canonical p), the nearest point of its limb's axis that is inside.

    The axis: the leg column's centres (leg joints), the head–neck or tail centreline
    (on the midline), or for the spine the midline points at the torso's mid-depth.
    Used when a chord through p never enters the mesh (a nose fitted above a lowered
    head). Joints whose axis has no point inside are left out.
    """
    names, cands = list(joints), []
    b = est.body
    mid_y = _mid_depth(b)
    spine = np.column_stack([np.zeros(9), np.full(9, mid_y), np.linspace(b["z_hind"], b["z_front"], 9)])
    for n in names:
        base, side = _side(n)
        rows = _leg_column(est, base, side)
        line = _joint_line(est, base)
        if rows is not None:
            c = rows[:, [1, 0, 2]]
        elif line is not None:
            c = line * [0.0, 1.0, 1.0]
        else:
            c = spine
        cands.append(c if len(c) else spine)
    if not names:
        return {}
    ok = mesh.contains(orientation.to_file(np.concatenate(cands)))
    out, k = {}, 0
    for n, c in zip(names, cands):
        inside = c[ok[k:k + len(c)]]
        k += len(c)
        if len(inside):
            out[n] = inside[int(np.argmin(np.linalg.norm(inside - joints[n], axis=1)))]
    return out


def _centred_inside(mesh: Mesh, orientation: Orientation, est: AutoTargets, joints: dict) -> dict:
    """Targets for joints found outside the mesh, ``joints`` name → canonical position p.

    For each: the middle of the first inside stretch of the line from p through its
    limb's axis and as far again beyond (a chord across the limb, so the point is
    centred in it); for the torso, of the line from p to the midline (halfway
    between skin and midline). Joints whose line never enters the mesh are left out.
    One containment query for all of them (the winding number costs points × faces).
    """
    names, lines = list(joints), []
    f = np.linspace(0.0, 1.0, _CHORD_SAMPLES)
    for n in names:
        axis, through = _limb_axis_point(est, n, joints[n])
        p = joints[n]
        lines.append(p + (2.0 if through else 1.0) * f[:, None] * (axis - p))
    if not names:
        return {}
    ok = mesh.contains(orientation.to_file(np.concatenate(lines))).reshape(len(names), -1)
    out = {}
    for n, line, row in zip(names, lines, ok):
        hit = np.flatnonzero(row)
        if len(hit):
            k0 = k1 = hit[0]
            while k1 + 1 < len(row) and row[k1 + 1]:
                k1 += 1
            out[n] = line[(k0 + k1) // 2]
    return out


def _local_refit(kw: dict, fit: FitResult, joints) -> dict:
    """Solver options that move only the parameters local to ``joints`` (see `_LOCAL`).

    The placement stays where ``fit`` put it and only the union of the joints' local
    parameters is free, so pulling a wrist or a tail tip back inside does not shift
    the rest of the skeleton. A joint without a local set (the spine) frees them all.
    """
    free = set()
    for n in joints:
        local = _LOCAL.get(_side(n)[0])
        if local is None:
            return kw
        free.update(local)
    tr = fit.translation
    return dict(kw, free=tuple(sorted(free)), root_free=(),
                root_fixed={"x": float(tr[0]), "y": float(tr[1]), "z": float(tr[2]), "yaw": float(fit.yaw)})


def _inside_rounds(fit, fit_out, outside, propose, mirror, skeleton, targets, weights, est, orient, kw,
                   local=False):
    """Refit so that fewer joints end outside the mesh; returns (fit, joints outside).

    ``fit_out`` is ``outside(fit)``, which the caller has already (a containment query).

    Each round gives every joint still outside the target ``propose({name: p})[name]``
    (p its canonical position; a missing name leaves it) and multiplies its weight by
    `_INSIDE_WEIGHT`;
    with ``mirror`` its mirror joint gets the mirrored target, so the fit stays
    symmetric. With ``local`` only the parameters local to the joints outside move
    (`_local_refit`). Targets and weights accumulate over at most `_INSIDE_ROUNDS`
    rounds (a target proposed again gets a heavier weight); the fit with the fewest
    joints outside wins.
    """
    best, best_out = fit, fit_out
    trial, out = fit, best_out
    targets_0 = targets
    for _ in range(_INSIDE_ROUNDS):
        if not out:
            break
        t2, w2 = dict(targets), dict(weights)
        P = orient.to_canonical(np.array([trial.skeleton.position(n) for n in out]))
        proposed = propose(dict(zip(out, P)))
        if not proposed:
            break
        for n, q in proposed.items():
            sided = bool(_side(n)[1])
            if not sided:  # the spine, head and tail bend in the midline plane only
                q = q * [0.0, 1.0, 1.0]
            pairs = [(n, q)]
            if mirror and sided:
                pairs.append((mirror_name(n), q * [-1.0, 1.0, 1.0]))
            for m, qm in pairs:
                if skeleton.has(m):
                    t2[m] = orient.to_file(qm)
                    w2[m] = max(w2.get(m, 0.0), 1.0) * _INSIDE_WEIGHT
        targets, weights = t2, w2
        moved = [n for n in t2 if n not in targets_0 or not np.array_equal(t2[n], targets_0[n])]
        trial = fit_landmarks(skeleton, targets, weights, init=trial.params,
                              **(_local_refit(kw, trial, moved) if local else kw))
        out = outside(trial)
        if len(out) < len(best_out):
            best, best_out = trial, out
    return best, best_out


def fit_auto(mesh: Mesh, skeleton: Skeleton | None = None, up=None, forward=None, *,
             samples: int = 8000, regularization: float = 0.02,
             constants: AutoConstants = DEFAULT_CONSTANTS) -> FitResult:
    """Fit the skeleton to ``mesh`` with no landmarks.

    Parameters
    ----------
    mesh : Mesh (``load_mesh``), any orientation, watertight or not, one or several parts.
    skeleton : rest Skeleton (default `reference_skeleton()`).
    up, forward : optional axis overrides (``"+y"``, ``"-x"``, …).
    samples : int, surface samples used by the estimation.
    regularization : float, pull of the parameters towards the rest proportions.
    constants : AutoConstants, where joints sit relative to the measured geometry
        (`calibrate_constants` makes others from artist rigs).

    Returns
    -------
    FitResult in the file frame; ``targets`` holds the estimated targets (file frame).
    The scale is held at the size of the best similarity fit of the rest skeleton to
    the targets (see `SHAPE_PARAMS`).

    Raises
    ------
    TypeError for a non-Mesh; ValueError when the geometry has no recognisable legs.
    """
    t_start = time.perf_counter()
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
    if not isinstance(constants, AutoConstants):
        raise TypeError(f"constants: expected AutoConstants, got {type(constants).__name__}")
    skeleton = skeleton or reference_skeleton()
    orient = detect_orientation(mesh, up, forward)
    est = estimate_targets(mesh, orient, samples, constants)
    # Only the joints this skeleton has (a custom one may lack the mid-tail joint).
    targets = {n: orient.to_file(p) for n, p in est.targets.items() if skeleton.has(n)}
    weights = {n: est.weights[n] for n in targets}
    kw = dict(orientation=orient, root_free=("x", "z", "yaw"), root_fixed={"y": constants.paw_lift * est.height},
              regularization=regularization, tol=1e-9, free=SHAPE_PARAMS)
    # (The tail curl's two basins, a raised tail reached curling either way, are
    # fit_landmarks' own restarts.)
    fit = fit_landmarks(skeleton, targets, weights, **kw)
    # Joints that end outside the mesh get new targets inside (see `_inside_rounds`),
    # by two rules; the fit with the fewest joints outside is kept (ties: the first).
    names = [n for n in SEMANTIC_JOINTS if skeleton.has(n)]

    def outside(f):
        P = np.array([f.skeleton.position(n) for n in names])
        return [n for n, ok in zip(names, mesh.contains(P)) if not ok]

    best, best_out = fit, outside(fit)
    tree = cKDTree(est.samples)

    def centroid(joints):
        # The centroid of the surface around each joint, when it is inside.
        q = {}
        for n, p in joints.items():
            near = tree.query_ball_point(p, _CENTRE_RADIUS * est.body_length)
            if len(near) >= 8:
                q[n] = est.samples[near].mean(axis=0)
        ok = mesh.contains(orient.to_file(np.array(list(q.values())))) if q else []
        return {n: v for (n, v), inside in zip(q.items(), ok) if inside}

    def centred(joints):
        return _centred_inside(mesh, orient, est, joints)

    def on_axis(joints):
        return _nearest_axis_inside(mesh, orient, est, joints)

    rules = ((centred, True, True), (centred, True, False), (centroid, False, False), (on_axis, True, False))
    for propose, mirror, local in rules:
        if not best_out:
            break
        f, out = _inside_rounds(best, best_out, outside, propose, mirror, skeleton, targets, weights, est, orient,
                                kw, local)
        if len(out) < len(best_out):
            best, best_out = f, out
    fit = best
    return dataclasses.replace(fit, seconds=time.perf_counter() - t_start)
