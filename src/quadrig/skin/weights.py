"""Automatic skin weights by bone heat (Baran & Popović 2007, "Pinocchio"), made robust.

For every bone i the weights w_i solve the heat equilibrium

    (L + M H) w_i = M H p_i

on the welded mesh, where L is the cotangent Laplacian (positive semi-definite for
any triangle soup: non-manifold edges, duplicated faces and islands only add
terms; degenerate triangles are mollified as in robust-laplacian, Sharp & Crane
2020), M the mixed Voronoi vertex area of the mesh's triangles and
H_jj = c k_j / d_j². ``laplacian="intrinsic"`` uses robust-laplacian's intrinsic
Delaunay Laplacian of the tufted cover instead (non-negative edge weights, so a
discrete maximum principle, at 6–7× the Laplacian's cost). On the 12 artist models
of ../shared/models the cotangent one deforms as well (fox: 2 % more error) or
better (up to 28 % less).
d_j is the distance from vertex j to its nearest bone, made normal-aware as in
Blender (divided by ½(cos θ + 1.001), θ between the vertex normal and the direction
from the bone), k_j the number of bones tied at that distance, and p_i(j) = 1 / k_j
for each tied bone that vertex j *sees* (the segment to the bone's closest point
enters no front face); a vertex that sees none of them is no source (H_jj = 0).

Blender's "Bone Heat Weighting" is the same method; it fails ("failed to find
solution") when one island sees no bone, because it solves the whole mesh as one
system, and it clamps distances in absolute units. Here:

- the mesh is welded by position first, so unwelded UV/normal seams do not split it;
- each connected component gets its own heat sources: visibility is tested against
  the component's own triangles only, so an eye inside the head or a fur shell over
  the body still sees the bones it belongs to;
- a component in which no vertex sees any bone takes its nearest bones regardless of
  visibility, so the system is never singular;
- a vertex left with no weight (unreferenced, degenerate or non-finite) gets its
  nearest bone, so every vertex ends with 1 to 4 weights that sum to 1.

Weights below 0.025 are dropped and those up to 0.05 faded (as Blender does), then
the 4 largest are kept and normalised. The equation is scale invariant (H scales as
1/length², M as length²), so tiny or huge coordinates behave alike. The components
are decoupled, so the block-diagonal system is factorised once and all bones are
solved together: by a banded Cholesky (LAPACK, vertices numbered breadth-first) for
small single-part meshes where a cost model says it beats SuperLU's sparse LU (the
farm animals: 0.2–0.3 ms less), by SuperLU up to 20k vertices, by CHOLMOD (cholespy)
above. BLAS runs on one thread for the small systems (threadpoolctl): OpenBLAS's
threads only fight each other there, and on a busy 2-core machine they doubled the
husky's time.

Speed (benchmarks/bench_skin.py, one thread): 2–9 ms on the 1–5k-vertex artist
models, 0.7 s for 50k vertices and 40 bones, 3.5–3.7 s for 200k; the sparse
factorisation is the one part that grows faster than the vertex count. On small
meshes the time is fixed per-call cost, in about 250 numpy calls of 2–10 µs, the
linear solve (0.3–0.5 ms for 300–400 welded vertices) and embree (its scene
build, which embreex fills one Python-level element at a time and commits on the
first ray, and the ray casts: 0.5–0.6 ms of the farm animals' 2–2.5 ms). So the
code avoids what is slow in numpy at these sizes: reductions along short axes
(coordinates are kept as (3, n) rows, row sums are matrix products), argsort where
a sort of packed integers does, and full (vertex, bone) matrices where a bound
leaves two candidates per vertex.

With numba installed (``pip install 'quadrig[fast]'``), ``accelerate=True`` runs those
per-mesh stages as compiled loops instead (`quadrig.skin._fast`), and replaces the
two parts that are fixed costs in Python:

- the rays go through the kernels' own bounding-volume hierarchy (float64, one
  subtree per component, built in one call: 40–70 µs on a farm animal where embree's
  scene takes 0.3 ms);
- the direct solve of meshes up to 2,000 vertices, one part or several, is a Cholesky
  factorisation of each column's envelope, numbered breadth-first from the end of the
  longest axis that gives the smaller envelope, with all bones solved per row of the
  factor (1.7× faster than LAPACK's band routines, which take one bone at a time).

Same weights as the numpy path to 1e-12 for the same visibility; embree's float32
casts and the float64 hierarchy disagree on 0–3 rays in 10⁴ (rays within round-off
of an edge or grazing a face at their start). The farm animals take 0.9–1.3 ms
instead of 2.0–2.8, the 12 artist models 27 ms together instead of 48 (Blender's
automatic weights: 129 ms), the 50k koala 0.54 s instead of 0.73. Loading the
kernels costs 0.4 s once per process, so they are used only when asked for (or
once loaded).
"""

from __future__ import annotations

import contextlib
import functools
import sys
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spl

__all__ = ["BoneHeatSolver", "SkinWeights", "joint_bones", "skin_weights", "MAX_INFLUENCES"]

#: Influences kept per vertex (what glTF's JOINTS_0 / WEIGHTS_0 hold).
MAX_INFLUENCES = 4

# Components with fewer faces than this skip the occlusion test: a few triangles
# (an eye, a tooth, a fur card) cannot hide a bone from themselves in any useful way.
_MIN_FACES_FOR_OCCLUSION = 32
# Strength of the heat sources against diffusion, c in H = c·area/d². With mixed
# Voronoi areas A, c = 4 is the balance of Blender's implementation of the method
# (its L/(4A) + H system), which artists' weights are often made with.
_HEAT_C = 4.0
# Systems at least this large are factorised by CHOLMOD (cholespy) rather than SuperLU.
_CHOLMOD_MIN_SIZE = 20_000
# Bones whose (normal-aware) distance is within this factor of the nearest share it.
_TIE = 1e-4
# Small heat weights are faded out as in Blender: w < 0.025 → 0, 0.025..0.05 ramps to 0.05.
_FADE_END, _FADE_START = 0.025, 0.05
# In mesh diagonals (both the numpy and the numba path use these): vertices closer than
# _WELD_TOL merge, and distances to bones below _DIST_FLOOR count as _DIST_FLOOR in H.
_WELD_TOL = 1e-7
_DIST_FLOOR = 1e-4
# The cotangent Laplacian's triangle-inequality margin, in mean edge lengths.
_MOLLIFY = 1e-5
# Triangles per leaf of the numba path's ray-cast hierarchy (`_fast.bvh_build`).
_LEAF_FACES = 4
# The visibility rays (both paths): they leave their start and stop short of their target
# by _RAY_STEP mesh diagonals and go on _RAY_STEP past a back face they hit (at most
# _RAY_PASSES times); segments shorter than _RAY_MIN diagonals are visible; a face blocks
# a ray when the cosine between its normal and the ray is below -_FRONT_COS.
_RAY_STEP = 1e-5
_RAY_PASSES = 8
_RAY_MIN = 1e-9
_FRONT_COS = 1e-5


@dataclass(frozen=True, eq=False)
class SkinWeights:
    """Sparse skin weights: at most 4 influences per vertex.

    Attributes
    ----------
    indices : (V, 4) int64
        Influence indices (bones for `skin_weights`, joints after `to_joints`).
        Unused slots repeat the first index with weight 0.
    weights : (V, 4) float64
        Influence weights in [0, 1], sorted largest first; each row sums to 1.
    num_influences : int
        Number of columns of the dense matrix (B bones or J joints).
    fallback_vertices : int
        Vertices that got their nearest bone because heat gave them nothing
        (unreferenced vertices, components that see no bone, numerical zeros).
    components : int
        Connected components of the welded mesh.
    blind_components : int
        Components in which no vertex could see a bone; they used nearest bones.
    seconds : float
        Wall time of the solver's setup plus this solve.
    """

    indices: np.ndarray
    weights: np.ndarray
    num_influences: int
    fallback_vertices: int = 0
    components: int = 1
    blind_components: int = 0
    seconds: float = 0.0

    @property
    def num_vertices(self) -> int:
        return int(self.indices.shape[0])

    def dense(self) -> np.ndarray:
        """The (V, num_influences) float64 weight matrix; rows sum to 1."""
        W = np.zeros((self.num_vertices, self.num_influences))
        rows = np.repeat(np.arange(self.num_vertices), self.indices.shape[1])
        np.add.at(W, (rows, self.indices.ravel()), self.weights.ravel())
        return W

    def to_joints(self, joint_index, num_joints: int) -> "SkinWeights":
        """Re-index bone influences to joints.

        Parameters
        ----------
        joint_index : (B,) int array, the joint of each bone (``Skeleton.bone_segments()[0]``).
        num_joints : int, J, the number of joints (columns of the result).
        """
        ji = np.asarray(joint_index, dtype=np.int64)
        if ji.shape != (self.num_influences,):
            raise ValueError(f"joint_index: expected shape ({self.num_influences},) (one joint per bone), got {ji.shape}")
        if ji.size and (ji.min() < 0 or ji.max() >= num_joints):
            raise ValueError(f"joint_index: expected values in [0, {num_joints - 1}], got [{ji.min()}, {ji.max()}]")
        return SkinWeights(ji[self.indices], self.weights, int(num_joints), self.fallback_vertices,
                           self.components, self.blind_components, self.seconds)


@dataclass(frozen=True, eq=False)
class Bones:
    """Bone segments for skinning.

    Attributes
    ----------
    joint_index : (B,) int64, the joint each bone moves with.
    heads, tails : (B, 3) float64, segment end points, same frame as the mesh.
    """

    joint_index: np.ndarray
    heads: np.ndarray
    tails: np.ndarray


def joint_bones(positions, parents, joints=None, axes=None) -> Bones:
    """One bone per chosen joint, for rigs whose leaves carry weight (artist rigs).

    Without ``axes``, a joint with chosen children runs to the mean of their
    positions, and a leaf (a head, an ear tip) continues its parent's direction for
    half the parent bone's length.

    With ``axes`` (each joint's bone direction, e.g. the local +Y axis of its bind
    transform, which is where Blender-made rigs keep the bone), every bone runs along
    its axis, as long as the distance to its nearest child joint, or for a leaf as
    long as its parent's bone. That is Blender's glTF importer's default bone
    heuristic, so both tools then weight the very same segments.

    Parameters
    ----------
    positions : (J, 3) float64, world joint positions (same frame as the mesh).
    parents : (J,) int, parent index per joint, -1 for roots.
    joints : (K,) int or bool mask, the joints that get a bone (default all).
    axes : (J, 3) float64 or None, bone direction of each joint (need not be unit).

    Returns
    -------
    Bones with B = K segments.
    """
    P = np.asarray(positions, dtype=np.float64)
    par = np.asarray(parents, dtype=np.int64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"positions: expected shape (J, 3), got {P.shape}")
    if par.shape != (len(P),):
        raise ValueError(f"parents: expected shape ({len(P)},), got {par.shape}")
    if joints is None:
        chosen = np.arange(len(P))
    else:
        j = np.asarray(joints)
        chosen = np.flatnonzero(j) if j.dtype == bool else j.astype(np.int64)
    if chosen.size == 0:
        raise ValueError("joints: expected at least one joint to make a bone from, got none")
    span = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) or 1.0
    tiny = 1e-6 * span
    if axes is not None:
        A = np.asarray(axes, dtype=np.float64)
        if A.shape != P.shape:
            raise ValueError(f"axes: expected shape {P.shape} (one direction per joint), got {A.shape}")
        n = np.linalg.norm(A, axis=1)
        if not (np.isfinite(n).all() and (n > 0).all()):
            raise ValueError("axes: expected finite non-zero directions for every joint")
        A = A / n[:, None]
        length = np.zeros(len(P))
        for i in range(len(P)):  # parents first, so a leaf can take its parent's length
            d = [np.linalg.norm(P[c] - P[i]) for c in np.flatnonzero(par == i)]
            d = [x for x in d if x > tiny]
            if d:
                length[i] = min(d)
            elif par[i] >= 0 and length[par[i]] > 0:
                length[i] = length[par[i]]
            else:
                length[i] = np.linalg.norm(P[i] - P[par[i]]) if par[i] >= 0 else 0.0
        length = np.where(length > tiny, length, 0.05 * span)
        heads = P[chosen].copy()
        return Bones(chosen.astype(np.int64), heads, heads + A[chosen] * length[chosen, None])
    is_chosen = np.zeros(len(P), dtype=bool)
    is_chosen[chosen] = True
    heads, tails = P[chosen].copy(), P[chosen].copy()
    for k, j in enumerate(chosen):
        kids = [c for c in np.flatnonzero(par == j) if is_chosen[c]]
        if kids:
            tails[k] = P[kids].mean(axis=0)
        if not kids or np.linalg.norm(tails[k] - heads[k]) < tiny:
            p = par[j]
            d = P[j] - P[p] if p >= 0 else np.zeros(3)
            tails[k] = P[j] + 0.5 * d if np.linalg.norm(d) > tiny else P[j]
    return Bones(chosen.astype(np.int64), heads, tails)


# -- geometry helpers ----------------------------------------------------------------------
# numpy reduces short axes slowly (a (n, 3) row sum costs ~10× a matrix-vector
# product), so the helpers below take row sums and dot products of (n, 3) arrays as
# products with a vector of ones, and coordinates' extremes over the (3, n) transpose.
_ONES3 = np.ones(3)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of two (k, 3) arrays, (k,)."""
    return (a * b) @ _ONES3


def _bounds(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate minimum and maximum of (n, 3) points, each (3,)."""
    XT = np.ascontiguousarray(X.T)
    return XT.min(axis=1), XT.max(axis=1)


@dataclass(frozen=True, eq=False)
class _PointTerms:
    """The bone-independent parts of the point–segment distances of a set of points.

    Attributes
    ----------
    centre : (3,) float64, the points' mean (coordinates are centred on it).
    X5 : (n, 5) float64, per point: the centred point x, |x|² and 1.
    normals : (n, 3) float64 unit normals ν, or None.
    nx : (n,) float64, ν·x, or None.
    """

    centre: np.ndarray
    X5: np.ndarray
    normals: np.ndarray | None = None
    nx: np.ndarray | None = None


def _centroid(X: np.ndarray) -> np.ndarray:
    """(3,) mean of (n, 3) points (the origin for none), as a matrix product."""
    return (np.ones(len(X)) @ X) / len(X) if len(X) else np.zeros(3)


def _point_terms(X: np.ndarray, normals=None) -> _PointTerms:
    centre = _centroid(X)
    Xc = X - centre
    X5 = np.concatenate([Xc, _dot3(Xc, Xc)[:, None], np.ones((len(X), 1))], axis=1)
    return _PointTerms(centre, X5, normals, None if normals is None else _dot3(normals, Xc))


def _segment_terms(heads: np.ndarray, tails: np.ndarray, centre: np.ndarray):
    """Per-bone coefficients of the distance expansion.

    |x − h − t d|² = |x − h|² − 2t (x − h)·d + t²|d|², and both 2 (x − h)·d and
    |x − h|² are linear in [x, |x|², 1], so one matrix product gives them for every
    point and bone. Coordinates are centred first, so the expansion loses no accuracy
    that matters (relative 1e-12 of the mesh size).

    Returns
    -------
    M : (5, 2B), the coefficients of 2 (x − h)·d, then of |x − h|².
    dd : (B,), |d|² (1 for zero-length bones, which are points).
    h, d : (B, 3), centred heads and head → tail vectors.
    """
    h = heads - centre
    d = tails - heads
    B = len(h)
    dd = _dot3(d, d)
    dd = np.where(dd > 0, dd, 1.0)
    M = np.zeros((5, 2 * B))
    M[:3, :B], M[4, :B] = 2 * d.T, -2 * _dot3(h, d)
    M[:3, B:], M[3, B:], M[4, B:] = -2 * h.T, 1.0, _dot3(h, h)
    return M, dd, h, d


def _plain_block(X5: np.ndarray, M: np.ndarray, dd: np.ndarray):
    """Plain squared distances and segment parameters of a block of points.

    Returns
    -------
    prod : (k, 2B), the product X5 @ M, whose second half has become the squared
        distances (it may hold round-off negatives).
    q : (k, B) view into ``prod``, the squared distances.
    t : (k, B), the parameter of each closest point, in [0, 1].
    """
    prod = X5 @ M
    B = len(dd)
    g, q = prod[:, :B], prod[:, B:]
    t = np.multiply(g, 0.5 / dd)
    np.clip(t, 0.0, 1.0, out=t)
    tmp = np.multiply(t, dd)
    tmp -= g
    tmp *= t
    q += tmp  # |x − h − t d|² = |x − h|² + t (t |d|² − 2 (x − h)·d)
    return prod, q, t


_STEP = 512  # points per block: the (step, B) temporaries stay in cache
_FAST_BLOCK = 4096  # points per call of the numba nearest-bone kernel (it holds (block, B) pairs)


def _closest_on_segments(X: np.ndarray, heads: np.ndarray, tails: np.ndarray):
    """Distances (N, B) from points (N, 3) to segments, and the (N, B) segment parameters t."""
    P = _point_terms(X)
    M, dd, _, _ = _segment_terms(heads, tails, P.centre)
    dist, t = np.empty((len(X), len(dd))), np.empty((len(X), len(dd)))
    for a in range(0, len(X), _STEP):
        _, q, tb = _plain_block(P.X5[a:a + _STEP], M, dd)
        dist[a:a + _STEP] = np.sqrt(np.maximum(q, 0.0))
        t[a:a + _STEP] = tb
    return dist, t


@dataclass(frozen=True, eq=False)
class _Nearest:
    """Each point's nearest bones by normal-aware distance (see `_nearest_bones`).

    Attributes
    ----------
    rows, bones : (c,) int64, the (point, bone) pairs within a factor 1 + 1e-4 of the
        point's nearest distance (ties), sorted by point, then bone.
    t : (c,) float64, the segment parameter of each pair's closest point.
    d_near : (n,) float64, the nearest distance (mesh units).
    closest : (n,) int64, the nearest bone (the first of a tie).
    """

    rows: np.ndarray
    bones: np.ndarray
    t: np.ndarray
    d_near: np.ndarray
    closest: np.ndarray


def _nearest_bones(P: _PointTerms, heads: np.ndarray, tails: np.ndarray) -> _Nearest:
    """Nearest bones of every point by normal-aware distance (P must have normals).

    As in Blender, the distance is made normal-aware: divided by ½(cos θ + 1.001),
    θ between the point's normal and the direction from the bone's closest point, so
    a bone behind the surface (one the point faces away from) counts as farther.

    That factor is at most 1.0005, so the normal-aware distance is never below the
    plain one / 1.0005. The plain squared distance is computed for every (point, bone)
    pair, then the normal-aware one only for the pairs that this bound cannot rule out
    against the normal-aware distance to the plainly nearest bone (about two bones
    per point on animal meshes). The pairs it rules out could be neither nearest nor
    tied, so the result is the one of the full matrix, value for value.
    """
    M, dd, h, d = _segment_terms(heads, tails, P.centre)
    B = len(dd)
    # (pairs with q ≤ bound · u² are kept; u is a normal-aware distance, q a plain one)
    bound = 1.0005 ** 2 * (1 + _TIE) ** 2 * (1 + 1e-9)
    parts = []
    for a in range(0, len(P.X5), _STEP):
        prod, q, tb = _plain_block(P.X5[a:a + _STEP], M, dd)
        k = len(prod)
        plain = q.argmin(axis=1)
        local = np.arange(k)
        u = _aware(P, h, d, local + a, plain, prod.ravel()[local * (2 * B) + B + plain], tb.ravel()[local * B + plain])
        cand = np.flatnonzero(q <= (bound * u * u)[:, None])  # row-major over (k, B)
        r, b = np.divmod(cand, B)
        t = tb.ravel()[cand]
        parts.append((r + a, b, _aware(P, h, d, r + a, b, prod.ravel()[r * (2 * B) + B + b], t), t))
    r, b, da, t = (np.concatenate(x) for x in zip(*parts)) if len(parts) > 1 else parts[0]
    starts = np.flatnonzero(np.concatenate([[True], r[1:] != r[:-1]]))  # every point has a candidate
    d_near = np.minimum.reduceat(da, starts)
    near_r = np.take(d_near, r)
    first = np.flatnonzero(da == near_r)
    first = first[np.concatenate([[True], r[first[1:]] != r[first[:-1]]])]  # first nearest bone per point
    tie = np.flatnonzero(da <= near_r * (1 + _TIE))
    return _Nearest(r[tie], b[tie], t[tie], d_near, b[first])


def _aware(P: _PointTerms, h, d, r: np.ndarray, b: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normal-aware distances of the (c,) pairs (point r, bone b) from their plain
    squared distances ``q`` and segment parameters ``t``: √q / (½(cos θ + 1.001)),
    cos θ = ν·(x − h − t d) / √q."""
    db = np.sqrt(np.maximum(q, 0.0))
    foot = np.take(h, b, axis=0) + t[:, None] * np.take(d, b, axis=0)  # closest points, centred
    cos = np.take(P.nx, r) - _dot3(np.take(P.normals, r, axis=0), foot)  # ν·(x − foot)
    cos /= np.maximum(db, 1e-300)  # where db = 0 the factor does not matter
    np.clip(cos, -1.0, 1.0, out=cos)
    cos += 1.001
    cos *= 0.5
    return db / cos


def _sort_keys(key: np.ndarray, key_bits: int):
    """Stable sort of non-negative int64 keys below 2**key_bits: (sorted keys, order).

    When key and position fit in 63 bits together they are sorted as one packed
    integer (numpy sorts values twice as fast as it argsorts them); else argsort.
    """
    index_bits = max(int(len(key)).bit_length(), 1)
    if key_bits + index_bits <= 62:
        packed = np.sort((key << index_bits) | np.arange(len(key)))
        return packed >> index_bits, packed & ((1 << index_bits) - 1)
    order = np.argsort(key, kind="stable")
    return key[order], order


# Multipliers of the weld's cell hash (wrapping products of large odd numbers; the top
# 40 bits of the 64-bit result are used, so every coordinate needs a multiplier that
# carries it into those bits: with 1 for z, cells sharing x and y always collided).
_HASH = np.array([0x9E3779B97F4A7C15 - (1 << 64), 0x632BE59BD9B4E019, 0xC2B2AE3D27D4EB4F - (1 << 64)],
                 dtype=np.int64)


def _weld_cells(V: np.ndarray, tol: float, lo=None):
    """The grid cells of `_weld`: (3, N) int64 integer coordinates, their (N,) int64
    40-bit hash and the (N,) stable order of that hash (both paths sort here: numpy
    sorts 5–10× faster than numba)."""
    VT = np.ascontiguousarray(V.T)
    if lo is None:
        lo = VT.min(axis=1)
    key = ((VT - lo[:, None]) * (1.0 / tol) + 0.5).astype(np.int64)  # (3, N), ≥ 0: truncation is floor
    h = ((_HASH @ key) >> 24) + (1 << 39)  # 40 bits, ≥ 0 (array products wrap silently)
    return key, h, _sort_keys(h, 40)[1]


def _weld(V: np.ndarray, F: np.ndarray, tol: float, lo=None):
    """Merge vertices that round to the same point of a grid of step ``tol`` (exact
    duplicates, as at UV and normal seams, always merge); returns (welded V, faces
    without collapsed ones, index per input vertex).

    Each merged vertex sits where the lowest-numbered of its input vertices is. The
    cells are grouped by sorting a 40-bit hash of their integer coordinates; equal
    neighbours are then checked on the coordinates themselves, and a hash collision
    (never seen, but possible) falls back to sorting the coordinates.
    """
    key, h, order = _weld_cells(V, tol, lo)
    hs = np.take(h, order)
    same = hs[1:] == hs[:-1]
    ks = np.take(key, order, axis=1)
    pair = np.flatnonzero(same)
    if not np.array_equal(np.take(ks, pair, axis=1), np.take(ks, pair + 1, axis=1)):
        order = np.lexsort(key[::-1])
        ks = np.take(key, order, axis=1)
        same = (ks[:, 1:] == ks[:, :-1]).all(axis=0)
    new = np.empty(len(order), dtype=bool)
    new[:1] = True
    np.logical_not(same, out=new[1:])
    starts = np.flatnonzero(new)
    index = np.empty(len(order), dtype=np.int64)
    index[order] = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(order))))
    first = np.minimum.reduceat(order, starts) if len(order) else order
    WF = np.take(index, F)
    a, b, c = WF.T
    ok = (a != b) & (b != c) & (a != c)
    return np.take(V, first, axis=0), (WF if ok.all() else WF[ok]), index


@dataclass(frozen=True, eq=False)
class _Stiffness:
    """A symmetric sparse matrix in canonical compressed form (CSR = CSC).

    Attributes
    ----------
    data : (nnz,) float64; indices : (nnz,) int32 column (= row) indices;
    indptr : (n + 1,) int32; diag : (n,) int64, where each diagonal entry sits in data.
    """

    data: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray
    diag: np.ndarray

    @property
    def n(self) -> int:
        return len(self.indptr) - 1

    def plus_diagonal(self, h: np.ndarray) -> np.ndarray:
        """(nnz,) the values of this matrix + diag(h), for (n,) ``h``, in this structure."""
        data = self.data.copy()
        data[self.diag] += h
        return data

    def matrix(self, data=None):
        """The (n, n) scipy.sparse CSC matrix, with ``data`` in place of the stored values."""
        return sp.csc_matrix((self.data if data is None else data, self.indices, self.indptr), shape=(self.n, self.n))


def _assemble(n: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, diag: np.ndarray) -> _Stiffness:
    """Symmetric matrix of n × n from entries (rows, cols, vals) given once per direction
    (duplicates add up) and its diagonal ``diag``: one sort of the entry keys."""
    key = np.concatenate([rows * n + cols, np.arange(n, dtype=np.int64) * (n + 1)])
    ks, order = _sort_keys(key, max(n * n - 1, 1).bit_length())
    first = np.empty(len(ks), dtype=bool)
    first[:1] = True
    np.not_equal(ks[1:], ks[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    uk = np.take(ks, starts)
    data = np.add.reduceat(np.take(np.concatenate([vals, np.zeros(n)]), order), starts)
    r = uk // n
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
    pos = np.searchsorted(uk, np.arange(n, dtype=np.int64) * (n + 1))
    data[pos] = diag
    return _Stiffness(data, (uk - r * n).astype(np.int32), indptr, pos)


def _cotan_parts(V: np.ndarray, F: np.ndarray, mollify: float = _MOLLIFY):
    """The cotangent Laplacian as a `_Stiffness`, the (n,) mixed Voronoi areas (see
    `_cotan_laplacian`) and the (m, 3) unit face normals (zero for degenerate faces,
    right-handed corner order); coordinates are handled as (3, m) rows."""
    n = len(V)
    f0, f1, f2 = np.ascontiguousarray(F.T)
    VT = np.ascontiguousarray(V.T)
    p0, p1, p2 = np.take(VT, f0, axis=1), np.take(VT, f1, axis=1), np.take(VT, f2, axis=1)
    # Corner k faces edge k, which joins corners k+1 and k+2.
    e0, e1, e2 = p2 - p1, p0 - p2, p1 - p0
    l2 = np.stack([_ONES3 @ (e0 * e0), _ONES3 @ (e1 * e1), _ONES3 @ (e2 * e2)])  # (3, m)
    length = np.sqrt(l2)
    if F.size:
        margin = mollify * float(length.mean())
        slack = length.sum(axis=0) - 2 * length  # l_j + l_k - l_i
        grow = max(0.0, float((margin - slack).max()))
        if grow > 0:
            length += grow
            l2 = length * length
    s = 0.5 * length.sum(axis=0)
    heron = s * (s - length[0]) * (s - length[1]) * (s - length[2])
    tri_area = np.sqrt(np.maximum(heron, 0.0))
    # cot of the angle at corner k = (l_{k+1}² + l_{k+2}² - l_k²) / (4 area)
    l2_sum = l2.sum(axis=0)
    cot = (l2_sum - 2 * l2) / (4 * np.maximum(tri_area, 1e-300))
    w = (0.5 * cot).ravel()
    a = np.concatenate([f1, f2, f0])  # edge k joins a_k = f_{k+1} and b_k = f_{k+2}
    b = np.concatenate([f2, f0, f1])
    diag = np.bincount(a, weights=w, minlength=n) + np.bincount(b, weights=w, minlength=n)
    K = _assemble(n, np.concatenate([a, b]), np.concatenate([b, a]), -np.concatenate([w, w]), diag)
    c = l2 * cot
    voronoi = (c.sum(axis=0) - c) / 8
    neg = cot < 0
    obtuse = neg[0] | neg[1] | neg[2]
    corner = np.where(obtuse, np.where(neg, 0.5, 0.25) * tri_area, voronoi)  # (3, m), corner k at f_k
    area = np.bincount(np.concatenate([f0, f1, f2]), weights=corner.ravel(), minlength=n)
    # (p1 − p0) × (p2 − p0) = e2 × (−e1) = e1 × e2
    fn = np.stack([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]])
    fn /= np.maximum(np.sqrt(_ONES3 @ (fn * fn)), 1e-300)
    return K, area, np.ascontiguousarray(fn.T)


def _cotan_laplacian(V: np.ndarray, F: np.ndarray, mollify: float = _MOLLIFY):
    """Cotangent Laplacian and mixed Voronoi vertex areas of a triangle soup.

    The Laplacian is the sum of each triangle's own P1 stiffness matrix, so it is
    symmetric positive semi-definite for any set of triangles: non-manifold edges
    (shared by three or more faces), duplicated faces and islands only add terms.
    Degenerate triangles are handled by intrinsic mollification (Sharp & Crane 2020,
    as in robust-laplacian): every edge length grows by the one ε that makes each
    triangle satisfy the triangle inequality with a margin of ``mollify`` times the
    mean edge length, so no cotangent is infinite.

    The areas are those of Meyer et al. 2002 ("Discrete differential-geometry
    operators"): a non-obtuse triangle gives each corner its Voronoi region,
    ⅛ Σ |e|² cot; an obtuse one gives half its area to the obtuse corner and a
    quarter to the others.

    Parameters
    ----------
    V : (n, 3) float64, vertex positions, mesh units.
    F : (m, 3) int64, triangles into V.
    mollify : float, the margin of the triangle inequality, in mean edge lengths.

    Returns
    -------
    L : (n, n) scipy.sparse CSC float64, L_ij = -½ Σ cot of the angles facing edge
        ij, L_ii = -Σ_j L_ij (unitless).
    area : (n,) float64, mixed Voronoi area of each vertex, mesh units squared.
    """
    K, area, _ = _cotan_parts(V, F, mollify)
    return K.matrix(), area


def _solve_spd(A, rhs: np.ndarray, bar=None) -> np.ndarray:
    """X with A X = rhs, for a sparse symmetric positive definite (n, n) A and dense (n, k) rhs.

    One factorisation for all k columns: CHOLMOD's supernodal Cholesky (cholespy) for
    large systems, whose fill grows more slowly; SuperLU with a symmetric ordering and
    no pivoting for small ones (equally fast there) or when cholespy is missing.
    (`BoneHeatSolver` solves small single-part meshes with `_Band` instead.)
    """
    rhs = np.ascontiguousarray(rhs, dtype=np.float64)
    CholeskySolverD = None
    if A.shape[0] >= _CHOLMOD_MIN_SIZE:
        try:
            from cholespy import CholeskySolverD, MatrixType
        except ImportError:
            pass
    if CholeskySolverD is not None:
        C = A.tocoo()
        solver = CholeskySolverD(A.shape[0], C.row.astype(np.int32), C.col.astype(np.int32),
                                 C.data.astype(np.float64), MatrixType.COO)
        if bar is not None:
            bar.step("factorise")
        out = np.zeros_like(rhs)
        solver.solve(rhs, out)
        return out
    # panel_size=1: SuperLU's panels of several columns only add overhead at these
    # sizes (15 % of the time on 300–1,200-vertex systems).
    lu = spl.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", panel_size=1, relax=1,
                  options=dict(SymmetricMode=True, DiagPivotThresh=0.0))
    if bar is not None:
        bar.step("factorise")
    return lu.solve(rhs)


# Rough costs (µs) of the two small-system solvers on one core, fitted on the 12 artist
# models: SuperLU ≈ 170 + 0.045·n·k; banded ≈ 40 + 1.2e-4·n·w² + 5.6e-4·n·w·k for
# bandwidth w. Their ratio is what matters, not the machine.
_SUPERLU_COST = (170.0, 0.045)
_BAND_COST = (40.0, 1.2e-4, 5.6e-4)
# Meshes up to this many (welded) vertices are tried with the banded (numpy path) or
# envelope (numba path) solver; above, SuperLU's fill-reducing order wins.
_BAND_MAX_SIZE = 2_000


def _superlu_cost(n: int, k: int) -> float:
    return _SUPERLU_COST[0] + _SUPERLU_COST[1] * n * k


def _band_cost(n: int, w: int, k: int) -> float:
    return _BAND_COST[0] + _BAND_COST[1] * n * w * w + _BAND_COST[2] * n * w * k


@dataclass(frozen=True, eq=False)
class _Band:
    """A banded Cholesky solver for one connected system (LAPACK dpbtrf / dtbtrs).

    The vertices are numbered in breadth-first order from an end of the mesh's longest
    axis (a nose or a tail tip), which keeps every edge's two ends close in number:
    the bandwidth ``w`` is 26–48 on the 300–700-vertex farm animals. Factorising the
    (w + 1, n) band costs n·w² and each triangular solve n·w·k, all inside LAPACK;
    for small meshes that is 2× less than SuperLU's general sparse LU.

    Attributes
    ----------
    order, inv : (n,) int64, the new numbering (order[new] = old) and its inverse.
    src, dst : (e,) int64, positions in the matrix's data of its lower-triangle entries
        and their flat positions in the (n, w + 1) row-major transpose of the band.
    w : int, the bandwidth.
    """

    order: np.ndarray
    inv: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    w: int

    @classmethod
    def build(cls, K: "_Stiffness", graph, start: int) -> "_Band":
        n = K.n
        # (directed: the pattern is symmetric, and scipy then skips making it so)
        order = csgraph.breadth_first_order(graph, start, directed=True, return_predecessors=False)
        inv = np.empty(n, dtype=np.int64)
        inv[order] = np.arange(n)
        r = np.take(inv, K.indices)
        c = np.repeat(inv, np.diff(K.indptr))
        src = np.flatnonzero(r >= c)
        off = r[src] - c[src]
        w = int(off.max())
        return cls(order, inv, src, c[src] * (w + 1) + off, w)  # lower band ab[r − c, c], transposed

    def solve(self, data: np.ndarray, rhs: np.ndarray):
        """X with A X = rhs for A with the structure's values ``data``; None when the
        band factorisation finds A not positive definite."""
        n, w = len(self.order), self.w
        # The band's transpose (n, w + 1), row-major, after w (w + 1) zeros: dpbtrf
        # factorises it in place (as the Fortran-order (w + 1, n) lower band), and
        # the zeros let the upper band of Lᵀ be a strided view of the same memory.
        pad = w * (w + 1)
        buf = np.zeros(pad + n * (w + 1))
        buf[pad:][self.dst] = data[self.src]
        return self._factor_solve(buf, np.take(rhs.T, self.order, axis=1).T)  # (n, k), Fortran order

    def _factor_solve(self, buf: np.ndarray, b: np.ndarray):
        """Factorise the padded band ``buf`` in place and solve for the permuted (n, k)
        Fortran-ordered ``b``; the solution in the original numbering, or None."""
        from scipy.linalg import lapack

        n, w = len(self.order), self.w
        abT = buf[w * (w + 1):].reshape(n, w + 1)
        _, info = lapack.dpbtrf(abT.T, lower=1, overwrite_ab=1)
        if info != 0:
            return None
        y, _ = lapack.dtbtrs(abT.T, b, uplo="L", overwrite_b=1)
        # LAPACK's transposed band solve is 3× slower than the plain one, so Lᵀ x = y
        # runs as an upper-triangular solve: the upper band of U = Lᵀ holds
        # U[j − δ, j] = L[j, j − δ] at row w − δ, column j, which in the factor's
        # memory sits (w + 1)(j − δ) + δ after the pad, i.e. at w + (w + 1) j + w (w − δ):
        # strides (w + 1, w) from w; where j < δ that lands in the pad's zeros.
        uT = np.lib.stride_tricks.as_strided(buf[w:], shape=(n, w + 1), strides=(8 * (w + 1), 8 * w), writeable=False)
        x, _ = lapack.dtbtrs(uT.T, y, uplo="U", overwrite_b=1)
        return np.take(x, self.inv, axis=0)


# Rough cost (µs) of the numba path's envelope Cholesky: a + b · (its multiply-adds:
# ½ Σ e² to factorise, 2 k Σ e to solve, for column envelopes e and k right-hand sides).
_ENVELOPE_COST = (20.0, 4.5e-4)


@dataclass(frozen=True, eq=False)
class _Envelope:
    """The numba path's direct solver for small systems (up to 2,000 vertices), any number of
    parts (`quadrig.skin._fast.envelope_order` and ``band_solve``): a Cholesky
    factorisation of each column's envelope in a breadth-first numbering.

    Attributes
    ----------
    order, inv : (n,) int64, the numbering (order[new] = old) and its inverse.
    ext : (n,) int64, each column's envelope below the diagonal; w : int, its largest.
    work : float, the multiply-adds of a factorisation, ½ Σ ext².
    profile : float, Σ ext (a solve for k right-hand sides takes 2 k Σ ext).
    """

    order: np.ndarray
    inv: np.ndarray
    ext: np.ndarray
    w: int
    work: float
    profile: float

    @classmethod
    def build(cls, fast, K: "_Stiffness", seeds: np.ndarray) -> "_Envelope":
        """The envelope of K numbered breadth-first from each part's first vertex in the
        (n,) int64 permutation ``seeds``."""
        order, inv, ext, w = fast.envelope_order(K.indices, K.indptr, seeds)
        e = ext.astype(np.float64)
        return cls(order, inv, ext, int(w), 0.5 * float(e @ e), float(e.sum()))

    def cost(self, k: int) -> float:
        """Rough µs of a solve for k right-hand sides (compare `_superlu_cost`)."""
        return _ENVELOPE_COST[0] + _ENVELOPE_COST[1] * (self.work + 2 * k * self.profile)

    def solve(self, fast, K: "_Stiffness", h: np.ndarray, rhs: np.ndarray):
        """X with (K + diag(h)) X = rhs ((n, k) float64), or None when that matrix is
        not positive definite."""
        X, ok = fast.band_solve(K.data, K.indices, K.indptr, h, self.order, self.inv, self.ext, self.w, rhs)
        return X if ok else None


def _check_points(name: str, a, width: int) -> np.ndarray:
    try:
        x = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a (N, {width}) array of numbers, got {type(a).__name__}") from None
    if x.ndim != 2 or x.shape[1] != width:
        raise ValueError(f"{name}: expected shape (N, {width}), got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name}: expected finite values, got {int((~np.isfinite(x)).any(axis=1).sum())} row(s) with NaN/Inf")
    return x


class _Progress:
    """tqdm bar on stderr for long interactive runs; silent otherwise."""

    def __init__(self, enabled, n_vertices: int, total: int) -> None:
        if enabled is None:
            enabled = n_vertices >= 100_000 and sys.stderr.isatty()
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc="skin weights", unit="step", file=sys.stderr, leave=False)

    def step(self, label: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(label)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@functools.lru_cache(maxsize=1)
def _blas_libraries():
    """threadpoolctl's handle on the loaded BLAS libraries (made once, ~2 ms), or None
    without threadpoolctl."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return None
    return ThreadpoolController().select(user_api="blas")


def _blas_controller():
    """`_blas_libraries`, or None when every BLAS runs one thread at the moment (as with
    OPENBLAS_NUM_THREADS=1, or inside a caller's ``threadpool_limits``): asked on each
    call (< 1 µs), since the caller's limits may change between solves."""
    c = _blas_libraries()
    return c if c is not None and any(lib.num_threads > 1 for lib in c.lib_controllers) else None


def _one_blas_thread():
    """Context in which BLAS runs on one thread (~40 µs once the controller exists)."""
    c = _blas_controller()
    return contextlib.nullcontext() if c is None else c.limit(limits=1)


def _kernels(accelerate):
    """The numba kernels module (`quadrig.skin._fast`) to use, or None for numpy.

    accelerate : True (load them; numba required), False (numpy), or None: the
    kernels if a solver in this process has loaded them already, else numpy.
    """
    global _LOADED_KERNELS
    if accelerate and _LOADED_KERNELS is None:
        try:
            from . import _fast
        except ImportError:
            raise ImportError("accelerate=True needs numba: pip install 'quadrig[fast]'") from None
        _LOADED_KERNELS = _fast
    return None if accelerate is False else _LOADED_KERNELS


_LOADED_KERNELS = None  # the kernels module once a solver has loaded it


@functools.lru_cache(maxsize=1)
def _embree_device():
    """One embree device for every scene (making one costs about 60 µs)."""
    from embreex import rtcore

    return rtcore.EmbreeDevice()


class _Occluder:
    """First ray hits against a set of triangles: embree (embreex) directly when it is
    installed, trimesh's ray queries otherwise.

    Parameters
    ----------
    V : (n, 3) float64 vertices; F : (m, 3) int64 triangles; normals : (m, 3) unit
    face normals; span : float, the mesh's diagonal (embree works in float32, so the
    triangles are moved to the origin and scaled to unit size first).
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, normals: np.ndarray, span: float) -> None:
        self.normals = normals
        self.origin = _bounds(V)[0]
        self.scale = 1.0 / span
        try:
            from embreex import mesh_construction, rtcore_scene
        except ImportError:
            import trimesh

            self.scene = None
            self.ray = trimesh.Trimesh(V, F, process=False, validate=False).ray
            return
        self.scene = rtcore_scene.EmbreeScene(_embree_device())
        V32 = ((V - self.origin) * self.scale).astype(np.float32)
        # embreex copies the buffers into embree one element at a time through
        # Python-level indexing (``vertices[i, 0]``, ``indices[i][0]``), which costs a
        # numpy scalar per number. Handing it Python objects instead (floats in an
        # object array, one list per triangle) is the same copy at half the cost; any
        # embreex that refuses them gets the numeric arrays.
        try:
            mesh_construction.TriangleMesh(self.scene, V32.astype(np.float64).astype(object),
                                           np.fromiter(F.tolist(), dtype=object, count=len(F)))
        except (TypeError, ValueError):
            self.scene = rtcore_scene.EmbreeScene(_embree_device())
            mesh_construction.TriangleMesh(self.scene, V32, F.astype(np.int32))

    def visible(self, start: np.ndarray, targets: np.ndarray, span: float) -> np.ndarray:
        """(k,) bool, True where the segment start → target ((k, 3) each, mesh units)
        enters no surface: only front faces block (the ray passing into the surface
        from outside); leaving through a back face, as a ray from a thin part to a bone
        just outside it does, is allowed. This is Blender's test too. ``span`` is the
        mesh's diagonal (the rays step `_RAY_STEP` of it off the surfaces they start on or
        pass).
        """
        vis = np.ones(len(start), dtype=bool)
        d = targets - start
        dist = np.sqrt(_dot3(d, d))
        far = dist > _RAY_MIN * span
        ok = None if far.all() else np.flatnonzero(far)
        if ok is not None:
            if not len(ok):
                return vis
            d, dist, start = d[ok], dist[ok], start[ok]
        eps = _RAY_STEP * span
        dirs = d / dist[:, None]
        origins = start + eps * dirs  # step off the surface the ray starts on
        left = dist - 2 * eps  # distance still to travel
        live = np.flatnonzero(left > 0)
        # First hits only; a ray whose first hit is a back face goes on from just past
        # it (rare, so this costs far less than asking for every hit).
        for _ in range(_RAY_PASSES):
            if not len(live):
                break
            ray_i, front, hit = self.first_hits(np.take(origins, live, axis=0), np.take(dirs, live, axis=0), left[live])
            r = live[ray_i]
            vis[r[front] if ok is None else ok[r[front]]] = False
            back = ~front
            again = r[back]
            step = hit[back] + eps
            origins[again] += step[:, None] * dirs[again]
            left[again] -= step
            live = again[left[again] > 0]
        return vis

    def first_hits(self, origins: np.ndarray, dirs: np.ndarray, limit: np.ndarray):
        """The first triangle each ray meets within ``limit``.

        Parameters
        ----------
        origins, dirs : (k, 3) float64, ray starts and unit directions.
        limit : (k,) float64, how far each ray goes, mesh units.

        Returns
        -------
        rays : (h,) int, the rays that hit; front : (h,) bool, whether the hit triangle
        faces the ray (its normal against the direction); dist : (h,) float64, the
        distance to the hit, mesh units.
        """
        if self.scene is not None:
            r = self.scene.run(((origins - self.origin) * self.scale).astype(np.float32), dirs.astype(np.float32),
                               dists=(limit * self.scale).astype(np.float32), output=1)
            rays = np.flatnonzero(r["primID"] >= 0)
            tri = r["primID"][rays]
            dist = r["tfar"][rays].astype(np.float64) / self.scale
        else:
            tri, rays, loc = self.ray.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)
            dist = np.einsum("ij,ij->i", loc - origins[rays], dirs[rays])
            inside = dist < limit[rays]
            tri, rays, dist = tri[inside], rays[inside], dist[inside]
        front = _dot3(np.take(self.normals, tri, axis=0), np.take(dirs, rays, axis=0)) < -_FRONT_COS
        return rays, front, dist


class _TreeOccluder:
    """`_Occluder.visible` with the numba kernels: one bounding-volume hierarchy
    (`quadrig.skin._fast.bvh_build`) over the triangles of every component that
    occludes itself, each component its own subtree, walked in float64.

    Parameters
    ----------
    fast : the kernels module; tree : the tuple `bvh_build` returns; normals : (m, 3)
    unit face normals of the mesh's faces; root : int, the component's subtree.
    """

    def __init__(self, fast, tree: tuple, normals: np.ndarray, root: int) -> None:
        self.fast, self.tree, self.normals, self.root = fast, tree, normals, root

    def visible(self, start: np.ndarray, targets: np.ndarray, span: float) -> np.ndarray:
        box, child, first, count, tri, face, _ = self.tree
        return self.fast.segments_visible(box, child, first, count, tri, face, self.root, self.normals, start,
                                          np.ascontiguousarray(targets), _RAY_STEP * span, _RAY_MIN * span,
                                          _FRONT_COS, _RAY_PASSES)


class BoneHeatSolver:
    """Precomputes everything that depends on the mesh only; `solve` takes the bones.

    Parameters
    ----------
    vertices : (V, 3) float array, any units and frame (bones must share them).
    faces : (F, 3) int array, triangles into ``vertices``. Non-manifold, duplicated,
        degenerate or unwelded faces are all accepted.
    progress : bool or None, show a tqdm bar on stderr (None: only for ≥ 100k
        vertices on an interactive terminal).
    laplacian : {"cotan", "intrinsic"}, the mesh's cotangent Laplacian (default) or
        robust-laplacian's intrinsic Delaunay one (see the module docstring).
    accelerate : bool or None, run the per-mesh stages as numba kernels
        (`quadrig.skin._fast`, ``pip install 'quadrig[fast]'``; same weights to 1e-12
        but for a few rays in 10⁴, see the module docstring). True loads them (numba
        required), False never uses them, None (default) uses them only once a solver
        in this process has loaded them. Loading costs about 0.4 s once per process
        (9–10 s the first time, when numba compiles them), while they save 1–2 ms on a
        1–5k-vertex mesh: worth it for many meshes in one process (batch runs, an
        interactive session), not for one.

    Examples
    --------
    >>> solver = BoneHeatSolver(V, F)
    >>> w = solver.solve(heads, tails)     # SkinWeights over the B bones
    """

    def __init__(self, vertices, faces, progress=None, laplacian: str = "cotan",
                 accelerate: bool | None = None) -> None:
        t0 = time.perf_counter()
        V = _check_points("vertices", vertices, 3)
        try:
            F = np.asarray(faces)
        except (TypeError, ValueError):
            raise TypeError(f"faces: expected an (F, 3) integer array, got {type(faces).__name__}") from None
        if F.size == 0:
            F = F.reshape(0, 3).astype(np.int64)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValueError(f"faces: expected shape (F, 3), got {F.shape}")
        if not np.issubdtype(F.dtype, np.integer):
            raise TypeError(f"faces: expected integer indices, got dtype {F.dtype}")
        if len(V) == 0:
            raise ValueError("vertices: expected at least one vertex, got 0")
        if F.size and (F.min() < 0 or F.max() >= len(V)):
            raise ValueError(f"faces: expected indices in [0, {len(V) - 1}], got [{F.min()}, {F.max()}]")
        if laplacian not in ("cotan", "intrinsic"):
            raise ValueError(f"laplacian: expected 'cotan' or 'intrinsic', got {laplacian!r}")
        if accelerate not in (None, True, False):
            raise TypeError(f"accelerate: expected True, False or None, got {accelerate!r}")
        accelerate = None if accelerate is None else bool(accelerate)
        self._progress_opt = progress
        bar = _Progress(progress, len(V), 3)
        self.vertices = V
        self.num_input_vertices = len(V)
        lo, hi = _bounds(V)
        span = float(np.sqrt(_dot3(hi - lo, hi - lo)))
        self.span = span if span > 0 else 1.0

        fast = self._fast = _kernels(accelerate)
        if fast is not None:
            index, first, Fw, used = fast.weld(*_weld_cells(V, _WELD_TOL * self.span, lo), F.astype(np.int64, copy=False))
            Vw = np.take(V, first, axis=0)
        else:
            Vw, Fw, index = _weld(V, F.astype(np.int64, copy=False), _WELD_TOL * self.span, lo)
            used = np.bincount(Fw.ravel(), minlength=len(Vw)) > 0
        # Compact to vertices that are in a face; the rest are weighted by nearest bone.
        if used.all():
            self.index, self.V, self.F = index, Vw, Fw  # (V,) welded vertex of each input vertex
        else:
            compact = -np.ones(len(Vw), dtype=np.int64)
            compact[used] = np.arange(int(used.sum()))
            self.index = compact[index]  # -1 for vertices in no face
            self.V = Vw[used]
            self.F = compact[Fw]
        bar.step("weld")

        n = len(self.V)
        if n:
            normals = None
            if fast is not None:
                data, indices, indptr, diag, self.mass, self._face_normals, normals = fast.cotan_parts(
                    self.V, self.F, _MOLLIFY)
                self._K = _Stiffness(data, indices, indptr, diag)
            else:
                self._K, self.mass, self._face_normals = _cotan_parts(self.V, self.F)
            if laplacian == "intrinsic":
                import robust_laplacian

                L, _ = robust_laplacian.mesh_laplacian(np.ascontiguousarray(self.V), np.ascontiguousarray(self.F))
                L = L.tocsc()
                L.sum_duplicates()
                L.sort_indices()
                diag = np.flatnonzero(L.indices == np.repeat(np.arange(n), np.diff(L.indptr)))
                self._K = _Stiffness(L.data, L.indices, L.indptr, diag)
            # The Laplacian's pattern is the edge graph (a cotangent may be exactly 0).
            if fast is not None:
                self.num_components, self.component = fast.components(self._K.indices, self._K.indptr)
                self._graph = None
            else:
                graph = sp.csr_matrix((np.ones(len(self._K.indices)), self._K.indices, self._K.indptr),
                                      shape=(n, n))
                # The pattern is symmetric, so its strongly connected components are the
                # mesh's parts (and scipy finds those 3× faster than undirected ones).
                self.num_components, self.component = csgraph.connected_components(graph, connection="strong")
                self._graph = graph
        else:
            self._K = _Stiffness(np.zeros(0), np.zeros(0, np.int32), np.zeros(1, np.int32), np.zeros(0, np.int64))
            self.mass, self._face_normals = np.zeros(0), np.zeros((0, 3))
            self.num_components, self.component = 0, np.zeros(0, dtype=np.int64)
            self._graph = None
        # The small-system solvers' numberings, built on the first solve that wants them:
        # the numpy path's band, the numba path's envelopes from both ends of the long axis.
        self._band: _Band | None = None
        self._envelopes: tuple[_Envelope, ...] | None = None
        bar.step("laplacian")
        if not n:
            self.normals, self._points = np.zeros((0, 3)), None
        elif fast is not None:
            self.normals, self._points = normals, None
            self._centre = _centroid(self.V)  # as `_point_terms`, so both centre alike
        else:
            self.normals = self._vertex_normals()
            self._points = _point_terms(self.V, self.normals)
        self._intersectors = self._build_intersectors()
        bar.step("ray scenes")
        bar.close()
        self.setup_seconds = time.perf_counter() - t0

    @property
    def L(self):
        """(n, n) scipy.sparse CSC float64, the welded mesh's Laplacian."""
        return self._K.matrix()

    def _build_intersectors(self) -> dict:
        """One ray occluder per component big enough to occlude itself, each holding
        only its own vertices and faces."""
        out = {}
        if not len(self.F):
            return out
        if self._fast is not None:
            # One hierarchy for all of them, built in one call (a scene per component
            # would cost a kernel call each).
            face_comp = (np.zeros(len(self.F), dtype=np.int64) if self.num_components == 1
                         else np.take(self.component, self.F[:, 0]))
            counts = np.bincount(face_comp, minlength=self.num_components)
            group = np.where(np.take(counts, face_comp) >= _MIN_FACES_FOR_OCCLUSION, face_comp, -1)
            key, face = self._fast.bvh_keys(self.V, self.F, group)
            key, order = _sort_keys(key, 30 + self.num_components.bit_length())
            tree = self._fast.bvh_build(self.V, self.F, key, face[order], self.num_components, _LEAF_FACES)
            return {c: _TreeOccluder(self._fast, tree, self._face_normals, int(r))
                    for c, r in enumerate(tree[-1]) if r >= 0}
        if self.num_components == 1:
            if len(self.F) >= _MIN_FACES_FOR_OCCLUSION:
                out[0] = _Occluder(self.V, self.F, self._face_normals, self.span)
            return out
        face_comp = np.take(self.component, self.F[:, 0])
        counts = np.bincount(face_comp, minlength=self.num_components)
        big = np.flatnonzero(counts >= _MIN_FACES_FOR_OCCLUSION)
        # Vertices grouped by component; `local` numbers them within their component.
        sizes = np.bincount(self.component, minlength=self.num_components)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        order = np.argsort(self.component, kind="stable")
        local = np.empty(len(self.V), dtype=np.int64)
        local[order] = np.arange(len(self.V)) - np.repeat(starts, sizes)
        for c in big:
            faces = np.flatnonzero(face_comp == c)
            verts = order[starts[c]:starts[c] + sizes[c]]
            out[int(c)] = _Occluder(self.V[verts], local[self.F[faces]], self._face_normals[faces], self.span)
        return out

    def _vertex_normals(self) -> np.ndarray:
        """(n, 3) unit vertex normals: the sum of the unit normals of the faces around."""
        corners = self.F.T.ravel()  # corner k of every face, then k + 1, ...
        fn = np.ascontiguousarray(self._face_normals.T)
        acc = np.stack([np.bincount(corners, weights=np.tile(fn[c], 3), minlength=len(self.V)) for c in range(3)])
        norm = np.sqrt(_ONES3 @ (acc * acc))
        return np.ascontiguousarray((acc / np.maximum(norm, 1e-300)).T)

    # -- visibility --------------------------------------------------------------------
    def _visible(self, verts: np.ndarray, targets: np.ndarray, comp: int) -> np.ndarray:
        """True where the segment vertex → target enters no surface of component ``comp``
        (see `_Occluder.visible`)."""
        entry = self._intersectors.get(comp)
        if entry is None or len(verts) == 0:
            return np.ones(len(verts), dtype=bool)
        return entry.visible(np.take(self.V, verts, axis=0), targets, self.span)

    def _heat_sources(self, near: _Nearest, heads, tails):
        """Heat sources (Pinocchio): each vertex's nearest bones (ties share), kept when visible.

        Returns
        -------
        rows, bones : (s,) int64, the (vertex, bone) pairs where bone i is a source at
            vertex j (p_i(j) = 1 / k_j there, 0 elsewhere).
        k : (n,) int, the number of bones vertex j is a source for (tied and visible).
        """
        vis = self._visibility(near, heads, tails)
        rows, bones = near.rows[vis], near.bones[vis]
        return rows, bones, np.bincount(rows, minlength=len(self.V))

    def _visibility(self, near: _Nearest, heads, tails) -> np.ndarray:
        """(c,) bool, whether the vertex of each pair of ``near`` sees its bone."""
        rows, bones = near.rows, near.bones
        target = np.take(heads, bones, axis=0) + near.t[:, None] * np.take(tails - heads, bones, axis=0)
        if self.num_components == 1:
            return self._visible(rows, target, 0)
        vis = np.ones(len(rows), dtype=bool)
        # The pairs grouped by component with one sort (a mask per component is a pass over
        # every pair each: 9 ms of a 12k-vertex mesh with 600 fur cards).
        comp, order = _sort_keys(np.take(self.component, rows), int(self.num_components - 1).bit_length())
        cuts = np.concatenate([[0], np.flatnonzero(comp[1:] != comp[:-1]) + 1, [len(comp)]])
        for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
            if b > a:
                m = order[a:b]
                vis[m] = self._visible(rows[m], target[m], int(comp[a]))
        return vis

    # -- solve -------------------------------------------------------------------------
    def solve(self, bone_heads, bone_tails) -> SkinWeights:
        """Bone-heat weights for the given bones.

        Parameters
        ----------
        bone_heads, bone_tails : (B, 3) float arrays, segment end points in the mesh's
            frame and units. A zero-length bone is a point.

        Returns
        -------
        SkinWeights over the B bones, one row per *input* vertex.
        """
        t0 = time.perf_counter()
        heads = _check_points("bone_heads", bone_heads, 3)
        tails = _check_points("bone_tails", bone_tails, 3)
        if heads.shape != tails.shape:
            raise ValueError(f"bone_tails: expected shape {heads.shape} (same as bone_heads), got {tails.shape}")
        B = len(heads)
        if B == 0:
            raise ValueError("bone_heads: expected at least one bone, got 0")
        bar = _Progress(self._progress_opt, self.num_input_vertices, 4)
        n = len(self.V)
        Wc = np.zeros((n, B))
        blind = 0
        # Small systems run their BLAS calls on one thread: with OpenBLAS's default
        # threads on a busy 2-core machine the husky's solve took 21 ms instead of 7.5.
        with _one_blas_thread() if n < _CHOLMOD_MIN_SIZE else contextlib.nullcontext():
            if n:
                Wc, blind = self._solve_heat(heads, tails, bar)
        out = self._finish(Wc, heads, tails, blind, t0)
        bar.step("finish")
        bar.close()
        return out

    def _solve_heat(self, heads: np.ndarray, tails: np.ndarray, bar) -> tuple[np.ndarray, int]:
        """The (n, B) heat weights of the welded vertices and the number of blind components."""
        if self._fast is not None:
            return self._solve_heat_fast(heads, tails, bar)
        B = len(heads)
        near = _nearest_bones(self._points, heads, tails)
        rows, bones, k = self._heat_sources(near, heads, tails)
        src = k > 0
        blind, m = self._blind_vertices(src)
        if blind:  # (their vertices had no source pair)
            rows, bones = np.concatenate([rows, m]), np.concatenate([bones, np.take(near.closest, m)])
            src[m] = True
            k[m] = 1
        bar.step("visibility")
        d2 = np.maximum(near.d_near, _DIST_FLOOR * self.span) ** 2
        h = _HEAT_C * k * self.mass / d2  # Pinocchio: H grows with the number of tied bones
        # Vertices of zero lumped area would leave rows empty; give them a tiny source.
        low = src & (h <= 0)
        if low.any():
            h[low] = 1e-12 * h.max(initial=1.0)
        # M H p_i: each source pair's share h_j / k_j, written once (as `_fast.heat_terms`).
        rhs = np.zeros((len(self.V), B))
        rhs.ravel()[rows * B + bones] = np.take(h / np.maximum(k, 1), rows)
        data = self._K.plus_diagonal(h)
        band = self._banded(B)
        Wc = band.solve(data, rhs) if band is not None else None
        if Wc is None:
            Wc = _solve_spd(self._K.matrix(data), rhs, bar)
        bar.step("solve")
        return Wc, blind

    def _solve_heat_fast(self, heads: np.ndarray, tails: np.ndarray, bar) -> tuple[np.ndarray, int]:
        """`_solve_heat` with the numba kernels (same steps, same results)."""
        fast = self._fast
        B, n = len(heads), len(self.V)
        blocks = [fast.nearest(self.V[a:a + _FAST_BLOCK], self.normals[a:a + _FAST_BLOCK], heads, tails, _TIE,
                               self._centre) for a in range(0, n, _FAST_BLOCK)]
        rows, bones, t, d_near, closest = (np.concatenate(x) for x in zip(*blocks)) if len(blocks) > 1 else blocks[0]
        if len(blocks) > 1:
            rows = rows + np.repeat(np.arange(0, n, _FAST_BLOCK), [len(b[0]) for b in blocks])
        near = _Nearest(rows, bones, t, d_near, closest)
        vis = self._visibility(near, heads, tails)
        src = np.zeros(n, dtype=bool)
        src[rows[vis]] = True
        blind, blind_rows = self._blind_vertices(src)
        rhs, h = fast.heat_terms(n, B, rows, bones, vis, d_near, self.mass, _DIST_FLOOR * self.span, _HEAT_C,
                                 blind_rows, closest)
        bar.step("visibility")
        env = self._envelope(B)
        Wc = env.solve(fast, self._K, h, rhs) if env is not None else None
        if Wc is None:
            Wc = _solve_spd(self._K.matrix(self._K.plus_diagonal(h)), rhs, bar)
        bar.step("solve")
        return Wc, blind

    def _blind_vertices(self, src: np.ndarray) -> tuple[int, np.ndarray]:
        """The number of components in which no vertex is a source (``src``, (n,) bool)
        and the (r,) int64 vertices of those components.

        Such a component would make the system singular, so its vertices take their
        nearest bone regardless of visibility.
        """
        if self.num_components == 1:
            seen = np.array([src.any()])
        else:
            seen = np.bincount(self.component, weights=src, minlength=self.num_components) > 0
        blind = int(len(seen) - np.count_nonzero(seen))
        return blind, (np.flatnonzero(~seen[self.component]) if blind else np.zeros(0, dtype=np.int64))

    def _banded(self, k: int) -> _Band | None:
        """The banded solver for k right-hand sides when it should beat SuperLU (small
        single-part meshes), else None."""
        n = len(self.V)
        if self.num_components != 1 or n > _BAND_MAX_SIZE:
            return None
        if self._band is None:
            if _band_cost(n, int(2.2 * np.sqrt(n)), k) > _superlu_cost(n, k):  # a typical bandwidth
                return None
            # (Starting from the other end, or from the end with the narrower band, as the
            # numba path's envelope does, measured the same here: ± 0.1 ms.)
            self._band = _Band.build(self._K, self._graph, int(np.argmin(self.V[:, self._long_axis()])))
        if _band_cost(n, self._band.w, k) > _superlu_cost(n, k):
            return None
        return self._band

    def _envelope(self, k: int) -> _Envelope | None:
        """The numba path's envelope solver for k right-hand sides when it should beat
        SuperLU (farm animals and the 1–5k-vertex models, one part or several), else None."""
        n = len(self.V)
        if n > _BAND_MAX_SIZE:
            return None
        if self._envelopes is None:
            x = self.V[:, self._long_axis()]
            self._envelopes = tuple(_Envelope.build(self._fast, self._K, np.argsort(sign * x, kind="stable"))
                                    for sign in (1.0, -1.0))
        # From either end of the longest axis, whichever costs less for these k bones
        # (on the artist models the head end: 10–35 % less work than from the tail).
        env = min(self._envelopes, key=lambda e: e.cost(k))
        return env if env.cost(k) <= _superlu_cost(n, k) else None

    def _long_axis(self) -> int:
        """The coordinate (0, 1, 2) along which the welded mesh is longest."""
        lo, hi = _bounds(self.V)
        return int(np.argmax(hi - lo))

    def _finish(self, Wc: np.ndarray, heads, tails, blind: int, t0: float) -> SkinWeights:
        """Fade small weights, keep the top 4 per input vertex, normalise; nearest bone
        for vertices left with nothing."""
        B = len(heads)
        K = min(MAX_INFLUENCES, B)
        n = len(Wc)
        if self._fast is not None:
            idx, w, fallback = self._fast.top_weights(Wc, K, MAX_INFLUENCES, self.index, _FADE_END, _FADE_START)
            return self._with_fallback(idx, w, fallback, heads, tails, blind, t0)
        # Per welded vertex first, then one gather to the input vertices.
        top = np.zeros((n, MAX_INFLUENCES), dtype=np.int64)
        tw = np.zeros((n, MAX_INFLUENCES))
        good = np.zeros(n, dtype=bool)
        if n:
            # Only weights ≥ 0.025 survive the fade (NaN does not either), a few per
            # vertex: they are taken as a list, faded (monotonic, so the largest stay
            # the largest), sorted within each vertex, and the first K kept.
            cells = np.flatnonzero(Wc >= _FADE_END)
            v = Wc.ravel()[cells]
            if not np.isfinite(v).all():  # an infinite weight says nothing either
                cells = cells[np.isfinite(v)]
                v = Wc.ravel()[cells]
            r, b = np.divmod(cells, B)
            v = np.where(v < _FADE_START, (v - _FADE_END) * (_FADE_START / (_FADE_START - _FADE_END)), v)
            # By vertex, then largest weight first: one sort of vertex − weight / (max + 1)
            # (9× faster than lexsort; weights closer than ~1e-16 × vertex count may swap).
            # Stable, so equal weights (left and right bones of a symmetric rig) keep the
            # lower bone first, as the numba kernel does.
            order = np.argsort(r - v / (v.max(initial=0.0) + 1.0), kind="stable")
            r, b, v = r[order], b[order], v[order]
            new = np.empty(len(r), dtype=bool)
            new[:1] = True
            np.not_equal(r[1:], r[:-1], out=new[1:])
            starts = np.flatnonzero(new)
            rank = np.arange(len(r)) - np.repeat(starts, np.diff(np.append(starts, len(r))))
            keep = np.flatnonzero(rank < K)
            r, b, v, rank = r[keep], b[keep], v[keep], rank[keep]
            s = np.bincount(r, weights=v, minlength=n)
            good = s > 1e-12
            main = np.zeros(n, dtype=np.int64)
            main[r[rank == 0]] = b[rank == 0]
            top[:] = main[:, None]
            slot = r * MAX_INFLUENCES + rank
            top.ravel()[slot] = b
            tw.ravel()[slot] = v / np.take(np.where(good, s, 1.0), r)
            # Unused slots point at the vertex's main influence, with weight 0.
            top = np.where(tw > 0, top, top[:, :1])
        has = self.index >= 0
        if has.all():
            idx, w = np.take(top, self.index, axis=0), np.take(tw, self.index, axis=0)
            fallback = ~np.take(good, self.index)
        else:
            rows = self.index[has]
            idx = np.zeros((self.num_input_vertices, MAX_INFLUENCES), dtype=np.int64)
            w = np.zeros((self.num_input_vertices, MAX_INFLUENCES))
            idx[has], w[has] = np.take(top, rows, axis=0), np.take(tw, rows, axis=0)
            fallback = ~has
            fallback[has] = ~np.take(good, rows)
        return self._with_fallback(idx, w, fallback, heads, tails, blind, t0)

    def _with_fallback(self, idx, w, fallback, heads, tails, blind: int, t0: float) -> SkinWeights:
        """The result, after the vertices flagged in ``fallback`` take their nearest bone."""
        B = len(heads)
        if fallback.any():
            d, _ = _closest_on_segments(self.vertices[fallback], heads, tails)
            idx[fallback] = d.argmin(axis=1)[:, None]
            w[fallback] = 0.0
            w[fallback, 0] = 1.0
        return SkinWeights(idx, w, B, int(np.count_nonzero(fallback)), int(self.num_components), blind,
                           float(time.perf_counter() - t0 + self.setup_seconds))


def skin_weights(vertices, faces, bone_heads, bone_tails, progress=None, laplacian: str = "cotan",
                 accelerate: bool | None = None) -> SkinWeights:
    """Automatic bone-heat skin weights for any bones on any triangle mesh.

    One-shot wrapper of `BoneHeatSolver` (use the class to weight one mesh for
    several bone sets).

    Parameters
    ----------
    vertices : (V, 3) float array, mesh units, any frame.
    faces : (F, 3) int array. Non-manifold meshes, islands and unwelded seams are fine.
    bone_heads, bone_tails : (B, 3) float arrays, bone segments in the same frame.
    progress : bool or None, tqdm bar on stderr (None: only for long interactive runs).
    laplacian : {"cotan", "intrinsic"}, see `BoneHeatSolver`.
    accelerate : bool or None, numba kernels or not, see `BoneHeatSolver`.

    Returns
    -------
    SkinWeights with (V, 4) ``indices`` into the B bones and (V, 4) ``weights``
    (rows sum to 1, largest first); ``.dense()`` gives the (V, B) matrix.
    """
    return BoneHeatSolver(vertices, faces, progress=progress, laplacian=laplacian,
                          accelerate=accelerate).solve(bone_heads, bone_tails)
