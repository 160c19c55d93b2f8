"""Limbs from the mesh's structure: a Reeb graph of geodesic distance from the torso.

The surface is sampled by area, and each sample gets the geodesic distance from the
torso's centre (Dijkstra on the welded edge graph, parts linked at their closest
vertices, interpolated inside each triangle). Cutting that distance into bands of
equal width and splitting each band into its connected pieces gives the nodes of a
curve skeleton (a Reeb graph): every piece is a ring around a limb or the trunk, its
centroid lies on the limb's axis. Pieces of neighbouring bands that share a mesh
vertex are linked. The leaves are the limbs' tips; the path from a tip down to the
torso, through the larger piece at each step, is that limb's centreline.

Matching to the template (`find_limbs`): the four legs are the four long branches
whose tips lie lowest, paired left/right by the side of their tip and front/hind by
where they leave the trunk; the head–neck is the long branch that leaves the trunk
forward of the front legs, the tail the one behind the hind legs. Every other branch
(ears, antlers, horns, a mane's strands, fur cards) is an extra and is ignored; so is
the snout's competition: among the branches that end on the head, the nose is the
thickest near its tip (antlers and ears are thin).

Frames: everything here is quadrig's canonical frame (+Y up, +Z forward, floor y = 0).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..geometry import merge_on_grid, subdivide_to_size, unique_rows
from .orient import surface_samples

__all__ = ["Limb", "Limbs", "find_limbs", "surface_graph", "LIMB_CONSTANTS", "TRACEABLE"]

#: Every constant of the structural analysis, in one place (fractions of the body
#: length L unless said otherwise; none is fitted to a particular model).
LIMB_CONSTANTS = {
    # Band width of the geodesic distance: fine enough to resolve a paw, coarse
    # enough that a band around a thin tail still holds a few samples.
    "band": 0.02,
    # Surface samples per band-width squared of area is what resolves thin limbs;
    # the count is clipped to this range.
    "samples_min": 12000, "samples_max": 30000,
    # Faces per sample beyond which splitting long edges buys nothing (most faces would get
    # no sample): the subdivision stops short of a band's edge length there.
    "faces_per_sample": 4,
    # A branch shorter than this (tip to junction) is a bump, not a limb.
    "min_branch": 0.06,
    # Legs: tips in the lowest part of the animal (fraction of the height H) come first.
    "leg_tip_height": 0.35,
    # A leg's tip lies farther than this from the midline (fraction of the width).
    "leg_off_midline": 0.08,
    # Leg tips closer than this are one foot's (a sole split in two by the bands).
    "same_leg": 0.03,
    # A mesh much finer than a band is first merged on a grid of this many band widths.
    "cluster": 0.5,
    # Pieces with fewer samples are noise and are dropped.
    "min_piece": 2,
}


@dataclass(frozen=True)
class Limb:
    """One branch of the curve skeleton, canonical frame, mesh units.

    Attributes
    ----------
    line : (K, 3) float64, ring centroids from the tip (row 0) to the torso centre.
    radius : (K,) float64, RMS distance of each ring's samples from its centroid.
    free : int, rows from the tip to the junction with another limb or the trunk
        (``line[:free]`` is the free part of the limb).
    tip : (3,) float64, the tip's surface point (the farthest samples' centroid).
    pieces : (K,) int, the Reeb graph pieces of ``line`` (None for a mirrored limb).
    axis : (J, 3) float64 or None, the limb's axis traced from its tip alone (`_trace`):
        centroids of the rings of equal geodesic distance from the tip, each ring the
        piece that continues the last, so it runs centred up the limb into the trunk,
        whatever branches (ears, antlers) leave it; ``axis_radius`` (J,) their radii.
    """

    line: np.ndarray
    radius: np.ndarray
    free: int
    tip: np.ndarray
    pieces: np.ndarray | None = None
    axis: np.ndarray | None = None
    axis_radius: np.ndarray | None = None

    @property
    def free_line(self) -> np.ndarray:
        """(free, 3) float64, the free part's centreline from the tip."""
        return self.line[:max(self.free, 1)]


@dataclass(frozen=True)
class Limbs:
    """The template's limbs found on a mesh (canonical frame, mesh units).

    Attributes
    ----------
    legs : dict "front_l", "front_r", "hind_l", "hind_r" → Limb (a leg whose pair was
        found is mirrored from it; a pair not found at all is absent).
    head : Limb or None, the head–neck branch from the nose.
    tail : Limb or None, from the tail tip.
    extras : tuple of Limb, branches matched to nothing (ears, antlers, horns, …).
    centre : (3,) float64, the torso point the geodesic distance starts from.
    samples : (n, 3) float64 surface samples; ``distance`` (n,) their geodesic distance
        from ``centre``; ``node`` (n,) the index of their ring (-1 for dropped noise).
    band : float, the band width (mesh units).
    """

    legs: dict
    head: Limb | None
    tail: Limb | None
    extras: tuple
    centre: np.ndarray
    samples: np.ndarray
    distance: np.ndarray
    node: np.ndarray
    band: float
    spine: np.ndarray | None = None
    spine_radius: np.ndarray | None = None


def surface_graph(V: np.ndarray, F: np.ndarray):
    """Sparse (n, n) CSR matrix of edge lengths of the triangle mesh (V, F), with every
    separate part linked to the rest at its closest vertex pair (eyes, horns, a
    separate tail or a multi-part scan become one graph)."""
    n = len(V)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = np.sort(e[:, 0] * n + e[:, 1])  # one int64 per undirected edge: fast to dedupe
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    e = np.column_stack([key // n, key % n])
    w = np.maximum(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1), 1e-12)
    G = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    ncomp, lab = connected_components(G, directed=False)
    if ncomp > 1:
        used = np.zeros(n, dtype=bool)
        used[F.ravel()] = True
        sizes = np.bincount(lab[used], minlength=ncomp)
        main = int(np.argmax(sizes))
        linked = (lab == main) & used
        ei, ej, ew = [], [], []
        for c in np.argsort(-sizes):
            if c == main or sizes[c] == 0:
                continue
            mine = np.flatnonzero((lab == c) & used)
            others = np.flatnonzero(linked)
            d, k = cKDTree(V[others]).query(V[mine])
            a = int(np.argmin(d))
            ei.append(mine[a])
            ej.append(others[k[a]])
            ew.append(max(float(d[a]), 1e-12))
            linked |= lab == c
        G = G + coo_matrix((ew, (ei, ej)), shape=(n, n)).tocsr()
    return G


def _subdivide(V: np.ndarray, F: np.ndarray, edge: float, max_faces: float = np.inf):
    """(V, F) split until no edge is longer than ``edge``, the split points merged by
    position (which also fixes the vertex order the analysis breaks ties on). A face split k
    times becomes 4**k, so long slivers (a low-poly cylinder's sides) can ask for
    millions: ``edge`` is then raised until the split gives at most ``max_faces``."""
    e = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2).max(axis=1)
    if e.max() <= edge:
        return V, F

    def faces(x):
        return float((4.0 ** np.ceil(np.log2(np.maximum(e / x, 1.0)))).sum())

    if faces(edge) > max_faces:
        lo, hi = edge, float(e.max())
        for _ in range(40):  # the count falls as the edge grows: bisect on a log scale
            mid = float(np.sqrt(lo * hi))
            lo, hi = (mid, hi) if faces(mid) > max_faces else (lo, mid)
        edge = hi
    Vs, Fs = subdivide_to_size(V, F, edge, max_iter=8)
    # Midpoints of one edge are computed from the same two ends: equal to rounding.
    q = np.round(Vs / (1e-9 * float(np.ptp(Vs, axis=0).max()) + 1e-300)).astype(np.int64)
    _, first, inv = unique_rows(q)
    return Vs[first], inv.reshape(-1)[Fs]


def _pieces(bands: np.ndarray, corners: np.ndarray, nv: int):
    """Connected pieces of each band: samples sharing a mesh vertex (a triangle corner)
    in the same band are connected. Returns (piece index per sample, links between
    pieces of neighbouring bands as (P, 2) int array)."""
    m = len(bands)
    keys = (bands[:, None].astype(np.int64) * nv + corners).ravel()
    uk, inv = np.unique(keys, return_inverse=True)
    rows = np.repeat(np.arange(m), corners.shape[1])
    A = coo_matrix((np.ones(len(rows)), (rows, m + inv)), shape=(m + len(uk), m + len(uk)))
    _, lab = connected_components(A, directed=False)
    piece_of_key = lab[m:]
    links = []
    for step in (1, 2):  # a band a big triangle skips is bridged by the next one
        nxt = np.searchsorted(uk, uk + step * nv)
        ok = nxt < len(uk)
        ok[ok] = uk[nxt[ok]] == uk[ok] + step * nv
        links.append(np.column_stack([piece_of_key[ok], piece_of_key[nxt[ok]]]))
    _, piece = np.unique(lab[:m], return_inverse=True)
    remap = np.full(lab.max() + 1, -1)
    remap[lab[:m]] = piece
    L = np.concatenate(links)
    L = remap[L]
    L = L[(L >= 0).all(axis=1) & (L[:, 0] != L[:, 1])]
    return piece, unique_rows(L)[0]


#: Analyses of the last meshes asked for, by content (the estimate and the pose stage
#: ask for the same mesh's limbs, with and without traced axes): key → {"plain", "tracer", "traced"}.
_ANALYSES: dict = {}
_CACHED = 2


#: The limbs `find_limbs` can trace, for its ``trace`` argument.
TRACEABLE = ("front_l", "front_r", "hind_l", "hind_r", "head", "tail", "spine")


def find_limbs(V: np.ndarray, F: np.ndarray, constants: dict = LIMB_CONSTANTS, trace=True) -> Limbs:
    """Find the legs, head–neck and tail of a quadruped mesh (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float64 vertices in the canonical frame; F : (m, 3) int faces.
    constants : dict like `LIMB_CONSTANTS`.
    trace : bool or collection of `TRACEABLE` names: also trace those main limbs' axes
        from their tips (`Limb.axis`; one geodesic distance each; True: all six, a leg
        whose pair was mirrored takes its pair's axis mirrored): without it the limbs
        carry their Reeb graph lines only.

    Returns
    -------
    Limbs (shared with later calls for the same arrays: do not modify its arrays).
    """
    names = TRACEABLE[:6] if trace is True else () if trace is False else tuple(trace)
    bad = [n for n in names if n not in TRACEABLE]
    if bad or isinstance(trace, str):
        raise ValueError(f"trace: expected True, False or names among {TRACEABLE}, got {trace!r}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    key = _key(V, F, constants)
    entry = _ANALYSES.pop(key, None) or {}
    if "plain" not in entry:
        entry["plain"], entry["tracer"] = _analyse(V, F, constants)
    axes = entry.setdefault("axes", {})
    for n in names:
        if n not in axes:
            ar = entry["tracer"](entry["plain"], n)
            if ar is not None:
                for a in ar:
                    a.flags.writeable = False
            axes[n] = ar
    _ANALYSES[key] = entry
    while len(_ANALYSES) > _CACHED:
        _ANALYSES.pop(next(iter(_ANALYSES)))
    return _with_axes(entry["plain"], {n: axes[n] for n in names})


def _key(V: np.ndarray, F: np.ndarray, constants: dict) -> tuple:
    """The memo key of an analysis: the arrays' contents and the constants."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    return (hashlib.blake2b(V.tobytes(), digest_size=16).digest(), V.shape,
            hashlib.blake2b(F.tobytes(), digest_size=16).digest(), F.shape, repr(sorted(constants.items())))


def _moved(limbs: Limbs, R: np.ndarray, t: np.ndarray) -> Limbs:
    """``limbs`` with every point mapped by p → R p + t (a rigid change of frame)."""
    def mv(a):
        return None if a is None else np.asarray(a) @ R.T + t

    def limb(lb):
        return None if lb is None else dataclasses.replace(lb, line=mv(lb.line), tip=mv(lb.tip), axis=mv(lb.axis))

    return _frozen(dataclasses.replace(limbs, legs={k: limb(v) for k, v in limbs.legs.items()}, head=limb(limbs.head),
                                       tail=limb(limbs.tail), extras=tuple(limb(e) for e in limbs.extras),
                                       centre=mv(limbs.centre), samples=mv(limbs.samples), spine=mv(limbs.spine)))


def match_limbs_as(V: np.ndarray, F: np.ndarray, V_from: np.ndarray, R: np.ndarray, t: np.ndarray,
                   constants: dict = LIMB_CONSTANTS) -> None:
    """Make `find_limbs` of (V, F) the analysis of (V_from, F) moved by p → R p + t
    (V = V_from @ R.T + t): the limbs matched in the frame where the animal stands, seen
    in another (a sitting trunk's levelled frame, where its folded legs no longer hang
    lowest). The analysis of (V_from, F) is made first if it is not known."""
    find_limbs(V_from, F, constants, trace=False)
    src = _ANALYSES[_key(V_from, F, constants)]
    tracer = src["tracer"]

    def moved_tracer(limbs, name):
        ar = tracer(src["plain"], name)
        return None if ar is None else (ar[0] @ R.T + t, ar[1])

    axes = {n: None if a is None else (a[0] @ R.T + t, a[1]) for n, a in src.get("axes", {}).items()}
    _ANALYSES[_key(V, F, constants)] = {"plain": _moved(src["plain"], R, t), "tracer": moved_tracer, "axes": axes}
    while len(_ANALYSES) > _CACHED:
        _ANALYSES.pop(next(iter(_ANALYSES)))


def forget_limbs(V: np.ndarray, F: np.ndarray, constants: dict = LIMB_CONSTANTS) -> None:
    """Drop the analysis of (V, F) from the memo (`find_limbs` makes it again)."""
    _ANALYSES.pop(_key(V, F, constants), None)


def _frozen(limbs: Limbs) -> Limbs:
    """``limbs`` with every array read-only (the analysis is shared between callers)."""
    def lock(a):
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
        return a

    for lb in [*limbs.legs.values(), limbs.head, limbs.tail, *limbs.extras]:
        if lb is not None:
            for f in dataclasses.fields(lb):
                lock(getattr(lb, f.name))
    for f in dataclasses.fields(limbs):
        lock(getattr(limbs, f.name))
    return limbs


def _with_axes(limbs: Limbs, axes: dict) -> Limbs:
    """``limbs`` with the traced ``axes`` (name → (axis, radius) or None) on their limbs;
    a mirrored leg takes its pair's axis mirrored when it has none of its own."""
    def put(lb, ar):
        return lb if lb is None or ar is None else dataclasses.replace(lb, axis=ar[0], axis_radius=ar[1])

    legs = {k: put(v, axes.get(k)) for k, v in limbs.legs.items()}
    for key, pair in (("front_l", "front_r"), ("front_r", "front_l"), ("hind_l", "hind_r"), ("hind_r", "hind_l")):
        if key in legs and key in axes and pair in legs and legs[key].axis is None and legs[pair].axis is not None:
            o = legs[pair]
            # The mirrored leg's tip is its pair's mirrored across the midline: halfway between them.
            x_mid = float(legs[key].tip[0] + o.tip[0]) / 2
            legs[key] = dataclasses.replace(legs[key], axis=_mirror(o.axis, x_mid), axis_radius=o.axis_radius)
    sp = axes.get("spine")
    return dataclasses.replace(limbs, legs=legs, head=put(limbs.head, axes.get("head")),
                               tail=put(limbs.tail, axes.get("tail")),
                               spine=None if sp is None else sp[0], spine_radius=None if sp is None else sp[1])


def _analyse(V: np.ndarray, F: np.ndarray, constants: dict):
    """`find_limbs` without the traces: (Limbs, a function (Limbs, name) → that limb's traced
    (axis, radius) or None)."""
    c = constants
    L = float(np.ptp(V[:, 2]))
    H = float(V[:, 1].max())
    h = c["band"] * L
    # Edges no longer than a band: samples that share a vertex are then near each other,
    # so a band's pieces follow the surface (a low-poly chest triangle would join two legs).
    V, F = _subdivide(*merge_on_grid(V, F, c["cluster"] * h), h, c["faces_per_sample"] * c["samples_max"])
    area = float(np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()) / 2
    n_s = int(np.clip(40 * area / (h * h), c["samples_min"], c["samples_max"]))
    S, fi, bary = surface_samples(V, F, n_s, seed=1, with_faces=True)
    G = surface_graph(V, F)
    # The distance starts from a belt around the trunk: the vertices in a thin slice
    # across the body at the samples' median z (the trunk carries most of the surface).
    # A wavefront that starts as a ring reaches every limb as a ring; from a single
    # point it would wrap round the trunk and leave false tips where it closes.
    zm = float(np.median(S[:, 2]))
    used = np.unique(F)
    belt = used[np.abs(V[used, 2] - zm) < 0.5 * h]
    if len(belt) == 0:
        belt = used[[int(np.argmin(np.abs(V[used, 2] - zm)))]]
    d = dijkstra(G, directed=False, indices=belt, min_only=True)
    d[~np.isfinite(d)] = 0.0
    root = int(belt[np.argmin(np.abs(V[belt, 1] - np.median(V[belt, 1])))])
    ds = (bary * d[F[fi]]).sum(axis=1)
    bands = np.floor(ds / h).astype(np.int64)
    piece, links = _pieces(bands, F[fi], len(V))
    npc = int(piece.max()) + 1
    count = np.bincount(piece, minlength=npc)
    cent = np.stack([np.bincount(piece, S[:, k], minlength=npc) for k in range(3)], axis=1) / count[:, None]
    pband = np.zeros(npc, dtype=np.int64)
    pband[piece] = bands
    r2 = np.bincount(piece, ((S - cent[piece]) ** 2).sum(axis=1), minlength=npc) / count
    rad = np.sqrt(r2)
    keep = count >= c["min_piece"]
    # Links oriented outwards (lower band → higher band).
    a, b = links[:, 0], links[:, 1]
    swap = pband[a] > pband[b]
    a, b = np.where(swap, b, a), np.where(swap, a, b)
    ok = keep[a] & keep[b] & (pband[a] != pband[b])
    a, b = a[ok], b[ok]
    down = {}  # piece → its inner neighbours
    up_count = np.zeros(npc, dtype=np.int64)
    for i, j in zip(a.tolist(), b.tolist()):
        down.setdefault(j, []).append(i)
        up_count[i] += 1
    leaves = np.flatnonzero(keep & (up_count == 0) & (pband > 0))

    def path(p):
        out = [p]
        seen = {p}
        while p in down:
            nxt = max(down[p], key=lambda q: count[q])
            if nxt in seen:
                break
            seen.add(nxt)
            out.append(nxt)
            p = nxt
        return out

    # Farthest tips first, each claiming its path down to the centre; a branch's free
    # part runs from its tip to the first piece a farther branch claimed. A branch
    # shorter than `min_branch` is a bump and claims nothing (so the snout, cut short
    # by its ears' paths, is not lost with them).
    claimed = np.zeros(npc, dtype=bool)
    kept = []
    for leaf in sorted(leaves.tolist(), key=lambda q: (-pband[q], q)):
        p = path(leaf)
        free = next((k for k, q in enumerate(p) if claimed[q]), len(p))
        length = (pband[leaf] - pband[p[min(free, len(p) - 1)]]) * h
        if length >= c["min_branch"] * L:
            claimed[p] = True
            kept.append(p)

    def limb(p, others):
        use = np.zeros(npc, dtype=bool)
        for o in others:
            if o[0] != p[0]:  # another branch (a branch is named by its tip piece)
                use[o] = True
        free = next((k for k, q in enumerate(p) if use[q]), len(p))
        return Limb(cent[p], rad[p], max(free, 1), S[piece == p[0]].mean(axis=0), np.array(p))

    cands = [limb(p, kept) for p in kept]
    legs, head, tail, extras = _match(cands, S, H, L, c)
    # The main limbs' free parts again, among themselves only: the head–neck runs down
    # to where it meets the legs' paths, whatever ears or antlers join it on the way.
    main = [lb for lb in [*legs.values(), head, tail] if lb is not None and lb.pieces is not None]
    paths_main = [list(lb.pieces) for lb in main]
    redo = {id(lb): limb(list(lb.pieces), paths_main) for lb in main}
    legs = {k: redo.get(id(v), v) for k, v in legs.items()}
    head = redo[id(head)] if head is not None else None
    tail = redo[id(tail)] if tail is not None else None
    node = np.where(keep[piece], piece, -1)
    plain = _frozen(Limbs(legs, head, tail, tuple(extras), V[root].copy(), S, ds, node, h))

    def tracer(limbs: Limbs, name: str):
        # One main limb's axis (axis, radius) traced from its own tip (None for a limb not
        # found or mirrored), out to twice its free length from the tip: past its root
        # joint into the trunk (a leg's root sits within its own length of the junction).
        if name == "spine":
            return _spine(limbs)
        lb = limbs.legs.get(name) if name in limbs.legs else getattr(limbs, name, None) if name in ("head", "tail") \
            else None
        if lb is None or lb.pieces is None:
            return None
        tip_ds = float(ds[piece == lb.pieces[0]].max())
        free_len = tip_ds - float(ds[piece == lb.pieces[lb.free - 1]].min())
        tv = _tip_vertex(lb, S, F, fi, piece, ds, V)
        return _trace(G, F, S, fi, bary, tv, h, min(tip_ds, 2.0 * free_len) + 2 * h, c)

    def _spine(limbs: Limbs):
        # Rings of geodesic distance from the nose through the whole body: past the neck
        # they slice the trunk across, whatever its pitch; their centroids are the spine.
        lb = limbs.head
        if lb is None or lb.pieces is None:
            return None
        tv = _tip_vertex(lb, S, F, fi, piece, ds, V)
        return _trace(G, F, S, fi, bary, tv, h, np.inf, c)

    return plain, tracer


def _mirror(P: np.ndarray, x_mid: float) -> np.ndarray:
    """Points (..., 3) mirrored across the midline plane x = ``x_mid`` (canonical frame)."""
    P = np.asarray(P, dtype=np.float64) * [-1.0, 1.0, 1.0]
    P[..., 0] += 2.0 * x_mid
    return P


def _tip_vertex(lb: Limb, S, F, fi, piece, ds, V) -> int:
    """The mesh vertex at a limb's tip: the corner nearest the tip piece's farthest sample."""
    sel = np.flatnonzero(piece == lb.pieces[0])
    s = sel[int(np.argmax(ds[sel]))]
    corners = F[fi[s]]
    return int(corners[np.argmin(np.linalg.norm(V[corners] - S[s], axis=1))])


def _trace(G, F, S, fi, bary, tip: int, h: float, stop: float, c: dict):
    """Centroids (J, 3) and radii (J,) of the rings of geodesic distance from ``tip``,
    out to ``stop``: at each band the piece linked to the last one with the most
    samples (the limb's continuation, not an ear or an antler leaving it)."""
    d = dijkstra(G, directed=False, indices=tip, limit=stop)
    dS = (bary * d[F[fi]]).sum(axis=1)
    sel = np.flatnonzero(np.isfinite(dS))
    if len(sel) < 4:
        return S[[0]].copy(), np.zeros(1)
    bands = np.floor(dS[sel] / h).astype(np.int64)
    piece, links = _pieces(bands, F[fi[sel]], int(F.max()) + 1)
    npc = int(piece.max()) + 1
    count = np.bincount(piece, minlength=npc)
    P = S[sel]
    cent = np.stack([np.bincount(piece, P[:, k], minlength=npc) for k in range(3)], axis=1) / count[:, None]
    rad = np.sqrt(np.bincount(piece, ((P - cent[piece]) ** 2).sum(axis=1), minlength=npc) / count)
    pb = np.zeros(npc, dtype=np.int64)
    pb[piece] = bands
    upn = {}
    for a, b in links.tolist():
        if pb[a] > pb[b]:
            a, b = b, a
        if pb[a] < pb[b] and count[b] >= c["min_piece"]:
            upn.setdefault(a, []).append(b)
    p = int(piece[int(np.argmin(dS[sel]))])
    out = [p]
    while p in upn:
        p = max(upn[p], key=lambda q: (count[q], -q))
        out.append(p)
    return cent[out], rad[out]


def _junction(limb: Limb) -> np.ndarray:
    """(3,) the free part's last centroid, where the limb meets the trunk or another limb."""
    return limb.line[limb.free - 1]


def _match(cands, S, H, L, c):
    """Assign candidate branches to legs, head, tail and extras (see the module docstring)."""
    low = []
    W = float(np.ptp(S[:, 0]))
    # The midline plane is the surface's median x, not the box's centre: a head turned
    # to one side widens the box on that side only.
    x_mid = float(np.median(S[:, 0]))
    # A paw is off the midline (a tail hanging low, or lying on the floor, is on it).
    feet = (lb for lb in cands
            if lb.tip[1] < c["leg_tip_height"] * H and abs(lb.tip[0] - x_mid) > c["leg_off_midline"] * W)
    feet = sorted(feet, key=lambda lb: lb.tip[1])
    for lb in feet:
        # Two tips in one foot (a split sole) are one leg.
        if all(np.linalg.norm(lb.tip - o.tip) > c["same_leg"] * L for o in low):
            low.append(lb)
    # Four legs stand two on each side. When the four lowest tips do not, legs are taken by
    # left–right pairs (two tips that are each other's nearest mirror image across the
    # midline), lowest pair first: a low branch with no such partner (a bushy tail's fork
    # lying on the floor beside a lying animal's folded legs) only makes up the four.
    left = [lb for lb in low if lb.tip[0] > x_mid]
    right = [lb for lb in low if lb.tip[0] <= x_mid]
    pairs = []
    if sum(lb.tip[0] > x_mid for lb in low[:4]) != 2 and left and right:
        def nearest(lb, among):
            m = _mirror(lb.tip, x_mid)
            return min(among, key=lambda o: float(np.linalg.norm(o.tip - m)))

        pairs = [(a, b) for a in left for b in right if nearest(a, right) is b and nearest(b, left) is a]
        pairs = sorted(pairs, key=lambda ab: max(ab[0].tip[1], ab[1].tip[1]))[:2]
    chosen = [lb for ab in pairs for lb in ab]
    low = (chosen + [lb for lb in low if all(lb is not o for o in chosen)])[:4]
    # Front and hind by the mean z of each leg's free part (of each pair's two legs when both
    # pairs are found), left and right within a pair by the side of the tip (a leg crossing
    # under the body keeps its pair).
    if len(pairs) == 2:
        pairs.sort(key=lambda ab: -float(np.mean([np.mean(lb.free_line[:, 2]) for lb in ab])))
        low = [lb for ab in pairs for lb in ab]
    else:
        low.sort(key=lambda lb: -float(np.mean(lb.free_line[:, 2])))
    legs = {}
    for end, pair in (("front", low[:2]), ("hind", low[2:4])):
        pair = sorted(pair, key=lambda lb: -lb.tip[0])
        if len(pair) == 2:
            legs[f"{end}_l"], legs[f"{end}_r"] = pair
        elif len(pair) == 1:
            legs[f"{end}_{'l' if pair[0].tip[0] > x_mid else 'r'}"] = pair[0]
    z_mid = float(np.median(S[:, 2]))
    rest = [lb for lb in cands if all(lb is not v for v in legs.values())]
    zf = [legs[k].line[legs[k].free - 1][2] for k in ("front_l", "front_r") if k in legs]
    zh = [legs[k].line[legs[k].free - 1][2] for k in ("hind_l", "hind_r") if k in legs]
    z_front = float(np.mean(zf)) if zf else z_mid
    z_hind = float(np.mean(zh)) if zh else z_mid
    front = [lb for lb in rest if lb.tip[2] > z_front]
    back = [lb for lb in rest if lb.tip[2] < z_hind]
    head = None
    if front:
        # The snout leads: it is the most forward tip; ears, antlers and horns rise from
        # the skull behind it.
        head = max(front, key=lambda lb: (lb.tip[2], -abs(lb.tip[0] - x_mid)))
    tail = None
    if back:
        tail = max(back, key=lambda lb: (z_hind - lb.tip[2]) + 0.5 * np.linalg.norm(lb.tip - _junction(lb)))
    extras = [lb for lb in rest if lb is not head and lb is not tail]
    for key, pair in (("front_l", "front_r"), ("front_r", "front_l"), ("hind_l", "hind_r"), ("hind_r", "hind_l")):
        if key not in legs and pair in legs:
            o = legs[pair]
            legs[key] = Limb(_mirror(o.line, x_mid), o.radius, o.free, _mirror(o.tip, x_mid), None)
    return legs, head, tail, extras
