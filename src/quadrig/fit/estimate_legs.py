"""The legs of the estimate (`estimate_targets`): paws and each leg's column of cross-sections.

Canonical frame (+Y up, +Z forward, +X the animal's left, floor y = 0), mesh units.
The structure (`find_limbs`) gives the four legs whatever the pose; a paw whose sole
is on the floor moves to the middle of its floor contact; only when a structural leg
ends off the floor while the floor shows four paw-sized contacts (or a pair does not
mirror) does the floor slab decide. From each paw a column of horizontal
cross-sections is followed upwards until it meets the belly (`_trace_leg`): the leg
joints below the root sit on that column's centres, the hock at the height where the
hind leg's back contour bends (`_rear_bend`).
"""

from __future__ import annotations

import numpy as np

from .limbs import find_limbs

#: The floor slab (fraction of the height) and the radius (fraction of the body length)
#: around a paw's tip in which its floor contact is looked for.
_SLAB, _CONTACT = 0.05, 0.06
#: The widest floor contact a paw makes (fraction of the body length; a hoof, a pad).
_PAW_PATCH = 0.2
#: The leg column's slice spacing (fraction of the height).
_STEP = 0.02
#: A leg pair whose paws' x sum exceeds this fraction of the width does not mirror.
_PAIR_ASYMMETRY = 0.15
_LEGS = (  # name suffix, front?, left?
    ("front", True, True), ("front", True, False), ("hind", False, True), ("hind", False, False),
)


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
    """Follow one leg up from its paw; returns (K, 5) rows (y, x, z, radius, rear z: the
    cross-section's hindmost z, the leg's back contour) and the top height."""
    side = S[:, 0] > 0 if left else S[:, 0] < 0
    half = S[:, 2] > z_split if front else S[:, 2] <= z_split
    Q = S[side & half]
    mid = np.abs(S[:, 0]) < 0.08 * W
    c = np.array(paw_xz, dtype=np.float64)
    r = max(r0, 0.02 * H)
    dy = _STEP * H
    rows = []
    top = None
    y = _STEP * H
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
        rows.append((y, c[0], c[1], rad, float(near[:, 2].min())))
        y += dy
    if top is None:
        top = rows[-1][0] if rows else 0.5 * H
    if not rows:
        rows.append((0.0, paw_xz[0], paw_xz[1], r0, paw_xz[1] - r0))
    return np.array(rows), float(top)


def _rear_bend(rows: np.ndarray, above: float) -> float | None:
    """Height of the leg's bend back (the hock's point, the calcaneus): the point of its
    back contour (``rows``' rear z, `_trace_leg`) farthest behind the chord between the
    contour's ends, over the rows above height ``above`` (the foot's own contour is
    left out); None for fewer than three such rows or a contour less than `_BEND` of
    the leg's median radius behind its chord (a straight leg: no bend to find). Rows
    (K, 5), canonical, mesh units."""
    r = rows[rows[:, 0] > above]
    if len(r) < 3:
        return None
    y, z = r[:, 0], r[:, 4]
    behind = z - (z[0] + (z[-1] - z[0]) * (y - y[0]) / (y[-1] - y[0]))
    k = int(np.argmin(behind))
    return float(y[k]) if -behind[k] > _BEND * np.median(r[:, 3]) and 0 < k < len(r) - 1 else None


def _at_height(rows: np.ndarray, y: float) -> np.ndarray:
    """Leg column centre (x, z) at height y (clamped to the traced range)."""
    return np.array([np.interp(y, rows[:, 0], rows[:, 1]), np.interp(y, rows[:, 0], rows[:, 2])])




#: A leg stands upright when its column holds it in this share of the slices from its
#: sole to its top at least; a folded (lying, sitting) or raised leg leaves slices empty.
_UPRIGHT = 0.9
#: A leg's back contour bends at the hock when it lies this fraction of the leg's
#: radius behind the chord of its ends: a straight leg's facets stay well within it.
_BEND = 0.4
#: Height (fraction of the mesh height) at which the leg column's centre gives the
#: paw joint's forward position.
_PAW_AXIS = 0.08


def _trace_legs(V: np.ndarray, F: np.ndarray, S: np.ndarray, W: float, L: float, H: float) -> dict:
    """The four legs: leg key ("front_l", …) → (paw (x, z), column rows (K, 5) of (y, x, z,
    radius, rear z) from the paw up to the belly, the belly's height, the sole's height (0 on
    the floor, more for a raised paw)). V (n, 3), F (m, 3) the welded mesh and S (k, 3)
    its surface samples, canonical; W, L, H the width, body length and height."""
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
    legs = {}
    for part, front, left in _LEGS:
        key = f"{part}_{'l' if left else 'r'}"
        paw, r0, sole = paws[key]
        rows, top = _trace_leg(S, H, W, paw, r0, front, left, z_split)
        legs[key] = (paw, rows, top, sole)
    return legs


def _leg_joints(leg: tuple, names: tuple, root: tuple, leg_constants: dict, paw_lift: float, knee_top: float,
                L: float, H: float) -> dict:
    """One leg's joints (canonical (3,) each) on its column ``leg`` (`_trace_legs`' value):
    ``names`` (root, mid, lower, paw) such as ("hip", "knee", "hock", "hind_paw") without
    their side, ``root`` the root's (height, z); the mid and lower joints at
    `AutoConstants.leg` fractions of the root's height, the paw `paw_lift` of the height
    ``H`` above its sole. On a hind leg standing upright on the floor (`_UPRIGHT`) the
    hock sits where the leg bends back (`_rear_bend`, the anatomy's hock) and the knee ``knee_top`` of the
    leg's top (the belly over it) when that lies between the hock and the hip; a raised,
    folded or straight leg keeps their fractions of the root's height."""
    paw, rows, top, y0 = leg
    root_y, root_z = root
    out = {names[0]: np.array([_at_height(rows, top)[0], root_y, root_z])}
    heights = {n: leg_constants[n][0] * root_y for n in names[1:3]}
    if names[2] == "hock" and y0 < _SLAB * H and len(rows) * _STEP * H >= _UPRIGHT * (top - y0):
        bend = _rear_bend(rows, _PAW_AXIS * H)
        if bend is not None and bend < root_y:
            heights["hock"] = bend
        # The stifle sits just below where a standing leg leaves the trunk (the flank's
        # fold), however high the hip: its height is a fraction of the leg's top.
        if heights["hock"] < knee_top * top < root_y:
            heights["knee"] = knee_top * top
    for name in names[1:3]:
        y = heights[name]
        xz = _at_height(rows, y)
        out[name] = np.array([xz[0], y, xz[1] + leg_constants[name][1] * L])
    pz = _at_height(rows, y0 + _PAW_AXIS * H)[1]
    out[names[3]] = np.array([paw[0], y0 + paw_lift * H, pz])
    return out
