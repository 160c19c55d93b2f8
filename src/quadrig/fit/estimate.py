"""Joint targets from the mesh alone (the estimate `fit_auto` then solves eq. 12 against).

Everything is in quadrig's canonical frame (+Y up, +Z forward, floor y = 0), reached
through `detect_orientation`.

1. **Legs, from the structure.** `find_limbs` finds the four legs (whatever the
   pose: a leg raised, folded under a lying body, stretched in a play bow) as the
   lowest branches of a curve skeleton of the mesh. A paw whose sole is on the floor
   moves to the middle of its floor contact. Only when a structural leg ends off the
   floor while the floor shows four paw-sized contacts (or a pair does not mirror)
   does the floor slab decide: split into front and hind at its largest gap and
   into left and right at the midline. From each paw a column of horizontal
   cross-sections is followed upwards (each centred on the previous one) until the
   slab meets the midline: that is the belly, the top of the free leg. The column's
   centres give the paw, wrist/hock and elbow/knee at fractions of the leg height,
   so the joints sit centred in the limb. The paw joint lies on the leg's axis just
   above the sole.
2. **Torso.** Over each leg pair the back's top and the belly bound the body; the
   pelvis, withers and neck base are placed at fractions of that depth, the tail
   base at a fraction of the back's height, the hips and shoulders at a fraction of
   the body length above the belly.
3. **Head, neck and tail**, from geodesic distances on the surface graph. The nose
   is the most forward point above the front legs, the tail tip the rear vertex
   farthest from the torso and off the floor; rings of equal geodesic distance from
   each tip have centroids that trace the head–neck and tail centrelines. Head and
   neck base sit at arc lengths along it. Any target that falls outside the mesh
   slides towards its limb's axis.

Where joints sit relative to these measures is an `AutoConstants` (see its docstring
and `calibrate.py`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..geometry import Mesh
from .limbs import find_limbs, surface_graph
from .orient import Orientation, surface_samples

__all__ = ["estimate_targets", "AutoTargets", "AutoConstants", "DEFAULT_CONSTANTS", "TORSO_JOINTS", "LEG_JOINTS"]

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
#: The floor slab (fraction of the height) and the radius (fraction of the body length)
#: around a paw's tip in which its floor contact is looked for.
_SLAB, _CONTACT = 0.05, 0.06
#: The widest floor contact a paw makes (fraction of the body length; a hoof, a pad).
_PAW_PATCH = 0.2
#: A leg pair whose paws' x sum exceeds this fraction of the width does not mirror.
_PAIR_ASYMMETRY = 0.15
#: Height (fraction of the mesh height) at which the leg column's centre gives the
#: paw joint's forward position.
_PAW_AXIS = 0.08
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


def _paws(found: dict, slab: np.ndarray, L: float, H: float) -> dict:
    """The structure's paws (`_structure_paws`) refined by the floor contacts ``slab``
    (k, 3): a paw whose sole is on the floor moves to the middle of the contact within
    `_CONTACT` body lengths of it (the structure's tip is the toe's end), with that
    contact's radius; the front/hind split is then the largest gap between contacts."""
    out = dict(found)
    for k, v in found.items():
        if k == "z_split" or v[2] >= _SLAB * H:
            continue
        xz = v[0]
        near = slab[np.hypot(slab[:, 0] - xz[0], slab[:, 2] - xz[1]) < _CONTACT * L]
        if len(near) >= 3:
            c = np.median(near[:, [0, 2]], axis=0)
            out[k] = (c, float(np.sqrt(((near[:, [0, 2]] - c) ** 2).sum(axis=1).mean())), 0.0)
    if len(slab) >= 8:
        out["z_split"] = _split_gap(slab[:, 2], L)
    return out


def _clean_contacts(slab: np.ndarray, L: float) -> bool:
    """Whether the floor contacts ``slab`` (k, 3) are separate paw-sized patches: at least
    four, none wider than `_PAW_PATCH` body lengths (on a grid of a hundredth of L)."""
    from scipy import ndimage

    cell = 0.01 * L
    ij = np.floor((slab[:, [0, 2]] - slab[:, [0, 2]].min(axis=0)) / cell).astype(int) + 1
    grid = np.zeros(ij.max(axis=0) + 2, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, n = ndimage.label(ndimage.binary_dilation(grid, iterations=2))
    if n < 4:
        return False
    ext = [max(np.ptp(np.flatnonzero(np.any(lab == k, axis=1))), np.ptp(np.flatnonzero(np.any(lab == k, axis=0))))
           for k in range(1, n + 1)]
    return max(ext) * cell <= _PAW_PATCH * L


def _slab_paws(slab: np.ndarray, L: float) -> dict | None:
    """Paws from the floor contacts ``slab`` (k, 3): leg key → ((x, z), radius, sole height 0), and
    "z_split" (front/hind); None when a paw has no contact (a leg raised or off the floor)."""
    z_split = _split_gap(slab[:, 2], L)
    out = {"z_split": z_split}
    for part, front, left in _LEGS:
        end = (slab[:, 2] > z_split) if front else (slab[:, 2] <= z_split)
        pts = slab[end & ((slab[:, 0] > 0) if left else (slab[:, 0] < 0))]
        if len(pts) < 3:  # a paw off the floor (a raised leg): the structure knows where it is
            return None
        paw = np.array([np.median(pts[:, 0]), np.median(pts[:, 2])])
        r0 = float(np.sqrt(((pts[:, [0, 2]] - paw) ** 2).sum(axis=1).mean()))
        out[f"{part}_{'l' if left else 'r'}"] = (paw, r0, 0.0)
    return out


def _structure_paws(V: np.ndarray, F: np.ndarray, W: float, L: float, H: float) -> dict:
    """Paws from the legs `find_limbs` matches (leg key → ((x, z), radius, sole height), "z_split",
    and "missing": the leg keys it did not match, neither found nor mirrored); a missing leg
    gets the template's footprint (the quarter points of the bounding box) unless the floor
    contacts give it (`estimate_targets`), so every mesh that loads gets a fit."""
    limbs = find_limbs(V, F, trace=False)
    out = {}
    for part, front, left in _LEGS:
        key = f"{part}_{'l' if left else 'r'}"
        lb = limbs.legs.get(key)
        if lb is not None:
            out[key] = (lb.line[0, [0, 2]].copy(), float(lb.radius[min(1, len(lb.radius) - 1)]),
                        max(float(lb.tip[1]), 0.0))
        else:
            out[key] = (np.array([(0.25 if left else -0.25) * W, (0.3 if front else -0.3) * L]), 0.02 * H, 0.0)
    out["missing"] = tuple(k for k in out if k not in limbs.legs)
    zf = np.mean([out[k][0][1] for k in ("front_l", "front_r")])
    zh = np.mean([out[k][0][1] for k in ("hind_l", "hind_r")])
    out["z_split"] = float(0.5 * (zf + zh))
    return out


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
    ValueError for a mesh flat along an axis (no paws on the floor is not an error:
    the paws then come from the structure, see `_structure_paws`).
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

    # 1. Legs: found from the mesh's structure (`find_limbs`), whatever their pose;
    # a paw on the floor is then the middle of its floor contact (`_paws`).
    slab = S[S[:, 1] < _SLAB * H]
    found = _structure_paws(V, F, W, L, H)
    missing = found.pop("missing")
    paws = None
    if missing or any(found[k][2] >= _SLAB * H for k in found if k != "z_split"):
        # A leg of the structure ends off the floor: a raised paw, or a leg the
        # structure missed; four or more small separate floor contacts (a lying or
        # sitting body's contact is one large patch), or a pair far from mirroring each
        # other across the midline, say it missed one.
        lopsided = any(abs(found[f"{e}_l"][0][0] + found[f"{e}_r"][0][0]) > _PAIR_ASYMMETRY * W for e in ("front", "hind"))
        # A leg pair the structure did not find at all: the floor contacts, when they show four.
        if len(slab) >= 8 and (missing or lopsided or _clean_contacts(slab, L)):
            paws = _slab_paws(slab, L)
    if paws is None:
        paws = _paws(found, slab, L, H)
    z_split = paws.pop("z_split")
    legs, paw_y = {}, {}  # paw_y: the sole's height (0 on the floor, more for a raised paw)
    for part, front, left in _LEGS:
        key = f"{part}_{'l' if left else 'r'}"
        paw, r0, paw_y[key] = paws[key]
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
        y0 = paw_y[f"{part}_{s}"]
        pz = _at_height(rows, y0 + _PAW_AXIS * H)[1]
        t[f"{names[3]}_{s}"] = np.array([paw[0], y0 + constants.paw_lift * H, pz])

    # 3. Head, neck and tail along geodesic centrelines.
    G = surface_graph(V, F)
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
