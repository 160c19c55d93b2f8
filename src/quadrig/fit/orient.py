"""Orientation detection: which file axis is up (the side the animal rests on) and which is forward.

quadrig's canonical frame is glTF's: +Y up, +Z forward (the head end), +X the
animal's left, floor y = 0. Files come in any axis-aligned orientation (the cat and
koala files run along X or sit below y = 0), and the animal in any pose (standing,
sitting, lying, a play bow), so `detect_orientation` decides from structure that holds
in every pose, not from where a standing animal's surface lies:

- **lateral**: a quadruped is mirror-symmetric about its mid-plane; the lateral axis is
  the file axis whose mirror maps the surface closest onto itself (`_mirror`).
- **up**: the mid-plane cut (`sagittal`) separates the midline body (trunk, neck, head,
  tail: inside the mesh on the mid-plane) from the paired limbs (legs, ears: seen from
  the side, off the mid-plane). Among the four signed axes of that plane, up is the one
  under which the midline body lies above the limbs, the limbs hang from it, and it
  rests on separate floor contacts (`up_score`). A sitting animal's legs are still
  below its body, a lying one's still folded under it.
- **forward**: the third axis. Which end is the head is voted on (`head_evidence`): the
  mean of a thin raised tube at one end's top (a tail), the end whose surface sits
  higher and the end the body's surface leans towards over the floor contacts;
  `quadrig.fit.orient_confirm` adds the limbs' votes (the neck's root against the
  tail's, the feet that point forward) to that mean.

``Orientation.confidence`` is the lowest of the lateral margin (1 − runner-up/best), the
up margin (the best's lead over the runner-up over max(best, `UP_FULL`)) and the head
vote's strength (|mean vote|, `_forward_vote`), times the quadruped
confidence. `quadrig.fit.orient_confirm` fits the skeleton with the head at either end
(``Orientation.hypotheses``), keeps the better fit by its documented measure, and
updates the confidence; the CLI prints one stderr line naming ``--up``/``--forward``
below its threshold. ``quadruped_confidence`` says how much the shape looks like a
standing quadruped at all (`quadruped_confidence`).

Both axes can be overridden (``up=``, ``forward=``, as ``"+y"``, ``"-x"``, …, or together as
directions ``"X,Y,Z"`` for a file turned off the animal's axes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..geometry import Mesh, parse_axis

__all__ = ["CONFIRM_BELOW", "Orientation", "detect_orientation", "given_axes", "surface_samples", "axis_name",
           "direction_name",
           "head_evidence",
           "mean_vote", "quadruped_confidence", "vote_agreement", "contact_score", "up_score", "sagittal",
           "UP_FULL", "MIRROR_UNSURE", "PAIRED", "SLAB"]

_AXES = np.eye(3)
#: The contact slab: the surface within this fraction of the up extent of the floor touches it.
SLAB = 0.04
_GRID = 64  # side-view grid cells along its longer side
_LOW = 0.3  # "near the floor" band, fraction of the up extent
_END = 0.25  # end regions, fraction of the body length
_THIN_TOP = 0.12  # a top narrower than this fraction of the height is a tail
_BODY = 0.35  # the surface above this fraction of the height is the body (not the legs)
#: Below this strength of the head vote the reversed head end joins `Orientation.hypotheses`
#: (the votes cancel out; fitting both ends is then no worse than the vote).
CONFIRM_BELOW = 0.1
#: Every axis within this mirror margin of the most symmetric one is tried as the lateral axis.
MIRROR_UNSURE = 0.3
#: `up_score` of the dorsal and hanging principles both at full strength: the up margin is
#: the best's lead over the runner-up over the larger of the best and this (a ratio of two
#: weak scores, as an inflated or folded body gives, is no certainty).
UP_FULL = 2.0
#: The share of the mirrored samples, the closest, that `midline` asks to land on the surface.
PAIRED = 0.8


def axis_name(v) -> str:
    """``"+y"`` for (0, 1, 0) and so on (the nearest signed axis)."""
    v = np.asarray(v, dtype=np.float64)
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + "xyz"[i]


def _on_axis(v) -> bool:
    return bool(np.abs(np.asarray(v, dtype=np.float64)).max() > 1.0 - 1e-9)


def direction_name(v) -> str:
    """`axis_name` of a direction (3,) on a file axis, else its unit vector as ``"0.1234,0.9876,0.0988"``: text
    that `quadrig.geometry.parse_axis` (and so ``--up``/``--forward``) reads back."""
    v = np.asarray(v, dtype=np.float64)
    v = v / np.linalg.norm(v)
    return axis_name(v) if _on_axis(v) else ",".join(f"{c + 0.0:.4f}" for c in np.round(v, 4))


@dataclass(frozen=True)
class Orientation:
    """A rigid map between the file frame and quadrig's canonical frame.

    ``p_canonical = R_canon_file @ p_file + t_canon_file``; canonical is +Y up, +Z
    forward, +X the animal's left, floor at y = 0, the mirror plane (the midline) at x = 0,
    the bounding box centred on z = 0.

    Attributes
    ----------
    up, forward : (3,) float64 unit vectors in the file frame.
    R_canon_file : (3, 3) float64 rotation (det +1), rows = file vectors of canonical X, Y, Z.
    t_canon_file : (3,) float64, mesh units.
    floor : float, the floor level along ``up`` in the file frame (mesh units).
    detected : tuple of str, which of "up", "forward" were detected (not overridden).
    confidence : float in [0, 1], how sure the detection is of the detected axes (1 when
        both were given): ``margin × quadruped_confidence``, since a shape that does not
        stand like a quadruped in the chosen frame may be in the wrong one (lying,
        sitting); `quadrig.fit.orient_confirm` raises or lowers it by fitting the
        reversed head end.
    margin : float in [0, 1], the structure's certainty: the lowest of the lateral axis'
        mirror margin, the best up's lead over the runner-up ((best − second) /
        max(best, `UP_FULL`) of `up_score`) and the head vote's strength ``head_vote``.
    quadruped_confidence : float in [0, 1], how much the shape looks like a standing
        quadruped (`quadruped_confidence`).
    up_margin : float in [0, 1], the lower of the lateral and the up margins (1 when up was given).
    head_vote : float in [0, 1], the strength of the vote for the head at +``forward``: |the
        mean of the votes that vote| (`mean_vote`; 1 when forward was given); it decides
        the end and whether to fit both; ``margin`` = min(up_margin, head_vote).
    head_agreement : float in [0, 1], how far those votes agree (`vote_agreement`; 1 when
        forward was given).
    head_cues : tuple of float in [−1, 1], the votes for the head at +``forward`` (the
        detection's: the thin tail and the mean of height and weight of `head_evidence`;
        the confirm appends the limbs'); empty when forward was given.
    lateral_margin : float in [0, 1], the lateral axis' mirror margin alone (1 − best/runner-up
        of `_mirror`; 1 when both axes were given).
    up_rival : tuple of (up, forward) axis names, the frame of the runner-up up candidate
        (its forward the lateral axis × up, either end), empty when up was given or there
        was none; `quadrig.fit.orient_confirm` stands the legs in it to confirm an unsure up.
    hypotheses : tuple of (up, forward) axis-name pairs worth fitting to confirm the
        choice, the chosen one first, then the head end reversed when the head vote is
        below `CONFIRM_BELOW`. A doubt about up lowers ``confidence`` (the CLI warns)
        unless the standing legs confirm it (`quadrig.fit.orient_confirm`); it is not
        fitted: the fit's measure does not tell a sitting animal from one lying on its
        chest, nor the shared cat's stretch from a begging pose.
    """

    up: np.ndarray
    forward: np.ndarray
    R_canon_file: np.ndarray
    t_canon_file: np.ndarray
    floor: float
    detected: tuple = ("up", "forward")
    confidence: float = 1.0
    quadruped_confidence: float = 1.0
    hypotheses: tuple = ()
    margin: float = 1.0
    up_margin: float = 1.0
    head_vote: float = 1.0
    head_agreement: float = 1.0
    head_cues: tuple = ()
    lateral_margin: float = 1.0
    up_rival: tuple = ()

    @property
    def R_file_canon(self) -> np.ndarray:
        return self.R_canon_file.T

    @property
    def t_file_canon(self) -> np.ndarray:
        return -self.R_canon_file.T @ self.t_canon_file

    def to_canonical(self, points) -> np.ndarray:
        """(N, 3) or (3,) file-frame points → canonical frame."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.R_canon_file.T + self.t_canon_file

    def to_file(self, points) -> np.ndarray:
        """(N, 3) or (3,) canonical points → file frame."""
        p = np.asarray(points, dtype=np.float64)
        return (p - self.t_canon_file) @ self.R_canon_file

    def describe(self) -> str:
        """``"up +y, forward -x"``; axes off the file's (a turned scan) as vectors (`direction_name`)."""
        return f"up {direction_name(self.up)}, forward {direction_name(self.forward)}"


def surface_samples(vertices: np.ndarray, faces: np.ndarray, n: int = 6000, seed: int = 0,
                    with_faces: bool = False):
    """Points spread uniformly by area over the triangles (deterministic for a seed).

    Returns
    -------
    (n, 3) float64 points; with ``with_faces``, also the (n,) face index and the (n, 3)
    barycentric coordinates of each point.
    """
    T = vertices[faces]
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise ValueError("mesh: every triangle has zero area; cannot sample its surface")
    rng = np.random.default_rng(seed)
    fi = rng.choice(len(faces), n, p=area / total)
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    bary = np.column_stack([1 - u.sum(axis=1), u])
    P = np.einsum("nk,nkd->nd", bary, T[fi])
    return (P, fi, bary) if with_faces else P


def _hull(Q: np.ndarray):
    """Convex hull of 2-D points, or None when they are fewer than 3 or collinear."""
    if len(Q) < 3:
        return None
    try:
        return ConvexHull(Q)
    except QhullError:  # collinear contact points
        return None


def _hull_area(Q: np.ndarray) -> float:
    h = _hull(Q)
    return 0.0 if h is None else float(h.volume)


def _grid(Q: np.ndarray, cell: float):
    """Cells of side ``cell`` centred on the middle of the 2-D points ``Q`` (N, 2), so that a
    turn or a mirror of the points turns or mirrors the grid with them: (N, 2) int cell of
    each point, the grid's (2,) shape, and the (2,) lists of cell centres."""
    mid = 0.5 * (Q.min(axis=0) + Q.max(axis=0))
    half = np.ceil(np.abs(Q - mid).max(axis=0) / cell).astype(int) + 1
    ij = np.rint((Q - mid) / cell).astype(int) + half
    return ij, 2 * half + 1, [mid[d] + (np.arange(2 * half[d] + 1) - half[d]) * cell for d in range(2)]


def _patches(Q: np.ndarray, sel: np.ndarray, g: int = 40) -> int:
    """Separate patches of the points ``Q[sel]`` on a coarse occupancy grid over all of ``Q`` (2-D)."""
    ij, shape, _ = _grid(Q, max(float(np.ptp(Q, axis=0).max()) / g, 1e-300))
    grid = np.zeros(shape, dtype=bool)
    grid[ij[sel, 0], ij[sel, 1]] = True
    return int(ndimage.label(ndimage.binary_dilation(grid))[1])


def _mirror(P: np.ndarray, n: int = 1000):
    """Bilateral symmetry of surface samples ``P`` (N, 3) about each file axis.

    Returns (scores (3,), planes (3,)): for axis k, the mean distance from the samples
    mirrored across the plane ⟂ k (at ``planes[k]``, refined once so that the mirror
    maps the samples onto themselves) to their nearest sample, over the diagonal. The
    lateral axis is the one the body is mirrored about; head, tail, legs and back break
    the other two.
    """
    tree = cKDTree(P)
    scores, planes = np.zeros(3), np.zeros(3)
    for k in range(3):
        scores[k], planes[k] = _mirror_plane(P, k, n, tree)
    return scores, planes


def _mirror_plane(P: np.ndarray, k: int, n: int = 1000, tree=None):
    """(score, plane) of `_mirror` for file axis ``k`` alone: the plane ⟂ k (file coordinate,
    mesh units) the surface samples ``P`` (N, 3) mirror best onto, from their median
    refined once by half the mirrored samples' median offset to their nearest samples,
    and the mean distance so left over the diagonal."""
    S = P[:n]
    tree = cKDTree(P) if tree is None else tree
    diag = max(float(np.linalg.norm(np.ptp(P, axis=0))), 1e-300)
    c = float(np.median(S[:, k]))
    Q = S.copy()
    Q[:, k] = 2 * c - S[:, k]
    _, i = tree.query(Q)
    c += 0.5 * float(np.median(P[i, k] - Q[:, k]))
    Q[:, k] = 2 * c - S[:, k]
    d, _ = tree.query(Q)
    return float(d.mean()) / diag, c


def midline(P: np.ndarray, k: int, n: int = 1000) -> float:
    """The file coordinate along axis ``k`` (mesh units) of the plane that mirrors the
    surface samples ``P`` (N, 3) best onto themselves: the minimum, within a quarter of the
    extent of `_mirror_plane`'s estimate, of the mirrored samples' mean distance to their
    nearest samples over the closest `PAIRED` of them (an unpaired part, a turned head or
    a raised leg, has no mirror image and would pull a plain mean)."""
    from scipy.optimize import minimize_scalar

    S = P[:n]
    tree = cKDTree(P)
    c0 = _mirror_plane(P, k, n, tree)[1]
    half = 0.25 * float(np.ptp(P[:, k]))
    if not half > 0:  # flat along k: its plane is the one the samples lie in
        return c0
    Q = S.copy()

    def cost(c):
        Q[:, k] = 2 * c - S[:, k]
        d = np.sort(tree.query(Q)[0])
        return float(d[:max(1, int(PAIRED * len(d)))].mean())

    return float(minimize_scalar(cost, bounds=(c0 - half, c0 + half), method="bounded",
                                 options={"xatol": 1e-4 * half}).x)


@dataclass(frozen=True)
class Sagittal:
    """The body cut by its plane of symmetry, on a grid over the two other file axes.

    Attributes
    ----------
    axes : (2,) int, the file axis of each grid dimension (the lateral axis is the third).
    axial : (na, nb) bool, cells inside the mesh on the mid-plane: trunk, neck, head, tail.
    limb : (na, nb) bool, cells of the side view (surface samples projected, holes filled)
        that are not on the mid-plane: the paired limbs (legs, ears, horns).
    """

    axes: tuple
    axial: np.ndarray
    limb: np.ndarray

    def heights(self, dim: int, sign: float):
        """(axial heights, limb heights, all heights) of the cells along grid dimension
        ``dim`` signed by ``sign``, each in [0, 1] over the side view's extent."""
        sil = self.axial | self.limb
        ij = np.nonzero(sil)
        h = sign * ij[dim].astype(np.float64)
        h = (h - h.min()) / max(float(np.ptp(h)), 1.0)
        return h[self.axial[ij]], h[self.limb[ij]], h


def sagittal(mesh: Mesh, P: np.ndarray, lateral: int, plane: float) -> Sagittal:
    """The side view of ``mesh`` about its mid-plane (file axis ``lateral`` = ``plane``);
    ``P`` (N, 3) surface samples, file frame (see `Sagittal`)."""
    axes = tuple(k for k in range(3) if k != lateral)
    Q = P[:, axes]
    ij, shape, g = _grid(Q, max(float(np.ptp(Q, axis=0).max()) / _GRID, 1e-300))
    sil = np.zeros(shape, dtype=bool)
    sil[ij[:, 0], ij[:, 1]] = True
    sil = ndimage.binary_fill_holes(ndimage.binary_closing(sil))
    A, B = np.meshgrid(g[0], g[1], indexing="ij")
    pts = np.empty((A.size, 3))
    pts[:, axes[0]], pts[:, axes[1]], pts[:, lateral] = A.ravel(), B.ravel(), plane
    axial = np.zeros(shape, dtype=bool)
    axial[sil] = mesh.contains(pts[sil.ravel()])
    # The side view's rim is a cell wider than the mid-plane's: not a limb.
    return Sagittal(axes, axial, sil & ~ndimage.binary_dilation(axial))


def contact_score(P: np.ndarray, up: np.ndarray, floor_axes: np.ndarray | None = None) -> float:
    """How well the mesh stands on the side opposite ``up`` (0 = not at all): the contact
    slab's hull over the footprint's × its separate patches (min(n, 4)/4, four paws) ×
    (1 − ½ · the share of the surface near that floor: legs are thin, a back is not).
    ``floor_axes`` (2, 3): the floor's axes, ⟂ ``up`` (default: the file axes ⟂ an axis ``up``)."""
    h = P @ up
    h = h - h.min()
    ext = h.max()
    others = [a for a in _AXES if abs(a @ up) < 0.5] if floor_axes is None else floor_axes
    Q = P @ np.array(others).T
    full = _hull_area(Q)
    sel = h < SLAB * ext
    hull = _hull(Q[sel])
    support = float(hull.volume) / full if hull is not None and full > 0 else 0.0
    low = float((h < _LOW * ext).mean())
    return support * min(_patches(Q, sel), 4) / 4.0 * (1.0 - 0.5 * low)


def up_score(P: np.ndarray, sag: Sagittal, dim: int, sign: float) -> float:
    """How well the body stands on the floor below grid dimension ``dim`` × ``sign`` of the
    side view ``sag`` (higher is better), the sum of three principles that hold in any pose:

    1. **dorsal**: the mid-plane body (trunk, neck, head, tail) lies above the paired limbs
       (legs): its cells' mean height minus the limb cells' mean height, in [−1, 1];
    2. **hanging**: column by column, limb cells with mid-plane body only above them minus
       those with it only below them (ears, horns), over the limb cells, in [−1, 1];
    3. **contact**: it stands on separate floor contacts (`contact_score`, in [0, 1]).
    """
    ha, hl, _ = sag.heights(dim, sign)
    A, L = (sag.axial, sag.limb) if dim == 0 else (sag.axial.T, sag.limb.T)
    if sign < 0:
        A, L = A[::-1], L[::-1]
    above = np.flip(np.cumsum(np.flip(A, 0), 0), 0) > 0  # some mid-plane body at or above the cell
    below = np.cumsum(A, 0) > 0
    n = max(int(L.sum()), 1)
    dorsal = float(ha.mean() - hl.mean()) if len(ha) and len(hl) else 0.0
    hanging = float((L & above & ~below).sum() - (L & below & ~above).sum()) / n
    u = np.zeros(3)
    u[sag.axes[dim]] = sign
    return dorsal + hanging + contact_score(P, u)


def _thin_top(P: np.ndarray, sel: np.ndarray, y: np.ndarray, H: float, lat: np.ndarray, ax: np.ndarray) -> bool:
    """Is the top of this end region a thin tube (a tail), judged on its 3 highest slabs?"""
    widths = []
    for b in range(10):
        s = sel & (y > (0.5 + 0.05 * b) * H) & (y <= (0.55 + 0.05 * b) * H)
        if s.sum() >= 5:
            widths.append(max(np.ptp(P[s] @ lat), np.ptp(P[s] @ ax)) / H)
    return len(widths) >= 3 and float(np.mean(widths[-3:])) < _THIN_TOP


def head_evidence(P: np.ndarray, up: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Three votes in [−1, 1] that the head is at the +``axis`` end (negative: at the −axis end).

    1. **a thin raised tube** at one end's top is a tail (±1 when exactly one end has it);
    2. **height**: the end whose surface sits higher carries the head and neck
       (tanh of the difference of the end regions' mean heights over 15 % of the height);
    3. **weight on the forelegs**: the surface above the legs is centred ahead of the
       middle of the floor contacts, as the head and neck put more weight on the front
       legs than a tail on the hind ones (tanh of the offset over 5 % of the length).
    """
    y = P @ up
    y = y - y.min()
    H = max(float(y.max()), 1e-300)
    s = P @ axis
    t = (s - s.min()) / max(np.ptp(s), 1e-300)
    lat = np.cross(up, axis)
    back, front = t < _END, t > 1 - _END
    thin_b, thin_f = _thin_top(P, back, y, H, lat, axis), _thin_top(P, front, y, H, lat, axis)
    thin = 0.0 if thin_b == thin_f else (1.0 if thin_b else -1.0)
    height = float(np.tanh((y[front].mean() - y[back].mean()) / (0.15 * H)))
    contact = t[y < SLAB * H]
    mid = 0.5 * (np.percentile(contact, 5) + np.percentile(contact, 95)) if len(contact) else 0.5
    weight = float(np.tanh((t[y > _BODY * H].mean() - mid) / 0.05))
    return np.array([thin, height, weight])


def _forward_vote(P: np.ndarray, up: np.ndarray, axis: np.ndarray):
    """(signed vote in [−1, 1] for the head at +axis, the votes as a tuple): the mean of the
    votes of `head_evidence` that vote (the thin tail only where exactly one end has one;
    height and weight as one, their mean).
    No cue decides alone: a head raised on a vertical neck is a thin raised tube too, a
    play bow lowers the head end, a swept tail shifts the weight; where one breaks, the
    others outvote it or the mean falls towards 0 (and the CLI warns)."""
    thin, height, weight = (float(v) for v in head_evidence(P, up, axis))
    # Height and weight both read a standing posture and fail together (a play bow, a
    # stretch): one vote between them, beside the structural cues.
    cues = (thin, 0.5 * (height + weight))
    return mean_vote(cues), cues


def mean_vote(votes) -> float:
    """The mean of the votes in [−1, 1] that vote (a thin-tail cue of 0 and a missing vote
    abstain); 0 when none does."""
    v = [x for x in votes if x]
    return float(np.mean(v)) if v else 0.0


def vote_agreement(votes) -> float:
    """How far the votes agree, in [0, 1]: |Σ v| / Σ |v| (1 when all lean one way, 0 when they cancel)."""
    total = sum(abs(x) for x in votes)
    return abs(sum(votes)) / total if total > 0 else 0.0


def quadruped_confidence(P: np.ndarray, up: np.ndarray, forward: np.ndarray) -> float:
    """How much surface samples ``P`` (N, 3) look like a quadruped standing on the floor below ``up``, in [0, 1].

    Structure, not size: the product of
    - **legs**: the most separate ground-connected columns in any of the horizontal bands
      at 4, 10, 20 and 30 % of the height (patches on an occupancy grid), as min(n, 4)/4,
      so four legs give 1 and a sphere, a box or a biped at most ½;
    - **elongation**: the body's length along ``forward`` over its width, mapped from 1
      (round: 0) to 1.6 (1); a quadruped's trunk is longer than wide.

    A lying animal, legs folded under it, scores low too (it shows no leg columns).
    """
    y = P @ up
    y = y - y.min()
    H = max(float(y.max()), 1e-300)
    Q = P @ np.stack([np.cross(up, forward), forward]).T
    legs = max(_patches(Q, (y >= (b - 0.02) * H) & (y < (b + 0.02) * H)) for b in (0.04, 0.10, 0.20, 0.30))
    length = float(np.ptp(P @ forward))
    width = float(np.ptp(P @ np.cross(up, forward)))
    elong = np.clip((length / max(width, 1e-300) - 1.0) / 0.6, 0.0, 1.0)
    return float(min(legs, 4) / 4.0 * elong)


def given_axes(up, forward) -> tuple:
    """(up, forward) as (3,) unit vectors, None where not given; ``up``, ``forward`` as
    `quadrig.geometry.parse_axis` reads them. Forward is made ⟂ up.

    Raises
    ------
    ValueError when both are given within 60° of each other, or one alone as a direction
    off the file axes (the other is detected among the file axes, none ⟂ it).
    """
    u, f = parse_axis(up, "up"), parse_axis(forward, "forward")
    if u is not None and f is not None and abs(u @ f) > 0.5:
        raise ValueError(f"up, forward: expected two different axes, got up={direction_name(u)} and "
                         f"forward={direction_name(f)}")
    for name, a, other in (("up", u, f), ("forward", f, u)):
        if a is not None and other is None and not _on_axis(a):
            raise ValueError(f"{name}: a direction off the file axes ({direction_name(a)}) needs "
                             f"{'forward' if name == 'up' else 'up'} given too")
    if u is not None and f is not None:
        f = f - (f @ u) * u
        f = f / np.linalg.norm(f)
    return u, f


def detect_orientation(mesh: Mesh, up=None, forward=None, samples: int = 6000) -> Orientation:
    """Detect (or take) the up and forward axes of ``mesh`` and the floor level.

    Parameters
    ----------
    mesh : Mesh in its file frame.
    up, forward : optional overrides (``"+y"``, ``"-x"``, …, or directions ``"X,Y,Z"`` off
        the file axes, both then given; forward is made ⟂ up); default to ``mesh.up`` /
        ``mesh.forward`` and else are detected among the six signed file axes.
    samples : int, surface samples used by the detection.

    Returns
    -------
    Orientation mapping the file frame to the canonical frame (+Y up, +Z forward, floor y = 0).

    Raises
    ------
    ValueError when ``up`` and ``forward`` are given along the same axis (within 60°), or
    one alone as a direction off the file axes.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
    u, f = given_axes(up if up is not None else mesh.up, forward if forward is not None else mesh.forward)
    w = mesh.welded()
    P = surface_samples(w.vertices, w.faces, samples)
    detected = tuple(n for n, a in (("up", u), ("forward", f)) if a is None)
    conf_lat = conf_up = conf_fwd = agree = 1.0
    cues, up_rival = (), ()
    hypotheses = []
    if detected:
        mirror, planes = _mirror(P)
        fixed = [int(np.argmax(np.abs(a))) for a in (u, f) if a is not None]
        lats = sorted((k for k in range(3) if k not in fixed), key=lambda k: mirror[k])
        if len(lats) > 1:
            conf_lat = 1.0 - float(mirror[lats[0]]) / float(mirror[lats[1]]) if mirror[lats[1]] > 0 else 0.0
        cands = []  # (score, up, lateral axis)
        for k in [a for a in lats if (1.0 - MIRROR_UNSURE) * mirror[a] <= mirror[lats[0]]]:
            sag = sagittal(mesh, P, k, planes[k]) if u is None else None
            for dim in (0, 1):
                for s in (1.0, -1.0):
                    up_k = _AXES[(sag.axes if sag is not None else [a for a in range(3) if a != k])[dim]] * s
                    if (u is not None and not np.allclose(up_k, u)) or (f is not None and abs(up_k @ f) > 0.5):
                        continue
                    cands.append((up_score(P, sag, dim, s) if sag is not None else 1.0, up_k, k))
        cands.sort(key=lambda c: -c[0])
        best = cands[0]
        rival = next((c for c in cands[1:] if not (np.allclose(c[1], best[1]) and c[2] == best[2])), None)
        if u is None:
            conf_up = (float(np.clip((best[0] - rival[0]) / max(best[0], UP_FULL), 0.0, 1.0))
                       if best[0] > 0 and rival is not None else float(best[0] > 0))
            if rival is not None:
                up_rival = (axis_name(rival[1]), axis_name(np.cross(_AXES[rival[2]], rival[1])))
        elif rival is not None:
            conf_up = conf_lat  # up given: which horizontal axis is lateral is the only doubt
        _, u_best, k = best
        if f is None:
            axis = np.cross(_AXES[k], u_best)
            vote, cues = _forward_vote(P, u_best, axis)
            f_best = (1.0 if vote >= 0 else -1.0) * axis
            cues = tuple(c if vote >= 0 else -c for c in cues)
            conf_fwd, agree = abs(vote), vote_agreement(cues)
        else:
            f_best = f
        hypotheses.append((axis_name(u_best), axis_name(f_best)))
        if f is None and conf_fwd < CONFIRM_BELOW:
            hypotheses.append((axis_name(u_best), axis_name(-f_best)))
        u, f = best[1], parse_axis(hypotheses[0][1], "forward")
    else:
        hypotheses.append((direction_name(u), direction_name(f)))
    u = np.asarray(u, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    left = np.cross(u, f)
    R = np.stack([left, u, f])
    V = w.vertices @ R.T
    lo, hi = V.min(axis=0), V.max(axis=0)
    # x = 0 on the mirror plane (the midline), which a turned head or a raised leg does not
    # pull aside as it does the bounding box's centre.
    if _on_axis(left):
        k = int(np.argmax(np.abs(left)))
        mid = left[k] * midline(P, k)
    else:  # given directions off the file axes: the midline along the canonical X
        mid = midline(P @ R.T, 0)
    t = np.array([-mid, -lo[1], -(lo[2] + hi[2]) / 2])
    floor = float((w.vertices @ u).min())
    q = quadruped_confidence(P, u, f)
    margin = min(conf_lat, conf_up, conf_fwd)
    confidence = margin * q if detected else 1.0
    return Orientation(u.copy(), f.copy(), R, t, floor, detected, confidence, q, tuple(hypotheses), margin,
                       min(conf_lat, conf_up), conf_fwd, agree, cues, conf_lat, up_rival)
