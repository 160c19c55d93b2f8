"""Automatic skin weights by bone heat (Baran & Popović 2007, "Pinocchio"), made robust.

For every bone i the weights w_i solve the heat equilibrium

    (L + M H) w_i = M H p_i

on the welded mesh, where L is the (positive semi-definite) Laplacian of
robust-laplacian's intrinsic tufted cover (it tolerates non-manifold edges,
degenerate and duplicated faces), M the mixed Voronoi vertex area of the mesh's
triangles and H_jj = c k_j / d_j².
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
are decoupled, so the block-diagonal system is factorised once (sparse Cholesky or
LU) and all bones are solved together.
"""

from __future__ import annotations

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
def _closest_on_segments(X: np.ndarray, heads: np.ndarray, tails: np.ndarray, normals=None):
    """Distances (N, B) from points to segments and the (N, B) segment parameters t.

    With ``normals`` (N, 3 unit vertex normals), the distance is divided by
    ½(cos θ + 1.001), θ between the normal and the direction bone → vertex, so a bone
    behind the surface (one the vertex faces away from) counts as farther.
    """
    d = tails - heads  # (B, 3)
    dd = np.einsum("bi,bi->b", d, d)
    dd = np.where(dd > 0, dd, 1.0)
    hd = np.einsum("bi,bi->b", heads, d)
    dist = np.empty((len(X), len(heads)))
    t = np.empty_like(dist)
    step = 8192  # rows per block: the temporaries stay in cache on big meshes
    for a in range(0, len(X), step):
        x = X[a:a + step]
        # Written out rather than x @ d.T: a (n, 3) @ (3, B) product is too small for
        # BLAS threads, which only cost time on a busy machine.
        proj = x[:, 0:1] * d[:, 0] + x[:, 1:2] * d[:, 1] + x[:, 2:3] * d[:, 2]
        tb = np.clip((proj - hd) / dd, 0.0, 1.0)  # (n, B)
        dist2 = np.zeros(tb.shape)
        along = np.zeros(tb.shape) if normals is not None else None
        for k in range(3):
            diff = x[:, k:k + 1] - (heads[:, k] + tb * d[:, k])
            dist2 += diff * diff
            if along is not None:
                along += diff * normals[a:a + step, k:k + 1]
        db = np.sqrt(dist2)
        if along is not None:
            cos = np.where(db > 0, along / np.where(db > 0, db, 1.0), 1.0)
            db /= 0.5 * (cos + 1.001)
        dist[a:a + step] = db
        t[a:a + step] = tb
    return dist, t


def _weld(V: np.ndarray, F: np.ndarray, tol: float):
    """Merge vertices that round to the same point of a grid of step ``tol`` (exact
    duplicates, as at UV and normal seams, always merge); returns (welded V, faces
    without collapsed ones, index per input vertex)."""
    key = np.floor((V - V.min(axis=0)) / tol + 0.5).astype(np.int64)
    order = np.lexsort(key.T[::-1])
    k = key[order]
    new = np.ones(len(V), dtype=bool)
    new[1:] = (k[1:] != k[:-1]).any(axis=1)
    index = np.empty(len(V), dtype=np.int64)
    index[order] = np.cumsum(new) - 1
    WF = index[F]
    ok = (WF[:, 0] != WF[:, 1]) & (WF[:, 1] != WF[:, 2]) & (WF[:, 0] != WF[:, 2])
    return V[order[new]], WF[ok], index


def _mixed_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Mixed Voronoi area of each vertex (Meyer et al. 2002, "Discrete
    differential-geometry operators"), (n,) float64, mesh units squared.

    A non-obtuse triangle gives each corner its Voronoi region, ⅛ Σ |e|² cot; an
    obtuse one gives half its area to the obtuse corner and a quarter to the others.
    """
    P = [V[F[:, k]] for k in range(3)]
    area = 0.5 * np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0]), axis=1)
    cot = []
    for k in range(3):
        a, b = P[(k + 1) % 3] - P[k], P[(k + 2) % 3] - P[k]
        cot.append(np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1), 1e-300))
    obtuse = (cot[0] < 0) | (cot[1] < 0) | (cot[2] < 0)
    out = np.zeros(len(V))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        voronoi = (np.sum((P[i] - P[k]) ** 2, axis=1) * cot[j] + np.sum((P[j] - P[k]) ** 2, axis=1) * cot[i]) / 8
        np.add.at(out, F[:, k], np.where(obtuse, np.where(cot[k] < 0, area / 2, area / 4), voronoi))
    return out


def _solve_spd(A, rhs: np.ndarray, bar=None) -> np.ndarray:
    """X with A X = rhs, for a sparse symmetric positive definite (n, n) A and dense (n, k) rhs.

    One factorisation for all k columns: CHOLMOD's supernodal Cholesky (cholespy) for
    large systems, whose fill grows more slowly; SuperLU with a symmetric ordering and
    no pivoting for small ones (equally fast there) or when cholespy is missing.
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
    lu = spl.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True, DiagPivotThresh=0.0))
    if bar is not None:
        bar.step("factorise")
    return lu.solve(rhs)


def _check_points(name: str, a, width: int) -> np.ndarray:
    try:
        x = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a ({'N'}, {width}) array of numbers, got {type(a).__name__}") from None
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


class BoneHeatSolver:
    """Precomputes everything that depends on the mesh only; `solve` takes the bones.

    Parameters
    ----------
    vertices : (V, 3) float array, any units and frame (bones must share them).
    faces : (F, 3) int array, triangles into ``vertices``. Non-manifold, duplicated,
        degenerate or unwelded faces are all accepted.
    progress : bool or None, show a tqdm bar on stderr (None: only for ≥ 100k
        vertices on an interactive terminal).

    Examples
    --------
    >>> solver = BoneHeatSolver(V, F)
    >>> w = solver.solve(heads, tails)     # SkinWeights over the B bones
    """

    def __init__(self, vertices, faces, progress=None) -> None:
        import robust_laplacian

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
        self._progress_opt = progress
        bar = _Progress(progress, len(V), 3)
        self.vertices = V
        self.num_input_vertices = len(V)
        span = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        self.span = span if span > 0 else 1.0

        Vw, Fw, index = _weld(V, F.astype(np.int64), 1e-7 * self.span)
        # Compact to vertices that are in a face; the rest are weighted by nearest bone.
        used = np.zeros(len(Vw), dtype=bool)
        used[Fw.ravel()] = True
        compact = -np.ones(len(Vw), dtype=np.int64)
        compact[used] = np.arange(int(used.sum()))
        self.index = compact[index]  # (V,) welded vertex of each input vertex, -1 if faceless
        self.V = Vw[used]
        self.F = compact[Fw]
        bar.step("weld")

        n = len(self.V)
        if n:
            L, M = robust_laplacian.mesh_laplacian(np.ascontiguousarray(self.V), np.ascontiguousarray(self.F))
            self.L = L.tocsc()
            # Heat sources are weighted by the mixed Voronoi areas of the mesh's own
            # triangles (Meyer et al. 2002); robust-laplacian's lumped masses belong to
            # its intrinsic triangulation and spread sliver triangles' area differently.
            self.mass = _mixed_areas(self.V, self.F)
            adj = sp.coo_matrix((np.ones(3 * len(self.F)),
                                 (self.F.ravel(), np.roll(self.F, 1, axis=1).ravel())), shape=(n, n))
            self.num_components, self.component = csgraph.connected_components(adj, directed=False)
        else:
            self.L, self.mass = sp.csc_matrix((0, 0)), np.zeros(0)
            self.num_components, self.component = 0, np.zeros(0, dtype=np.int64)
        bar.step("laplacian")
        self.normals = self._vertex_normals() if n else np.zeros((0, 3))
        self._intersectors = self._build_intersectors()
        bar.step("ray scenes")
        bar.close()
        self.setup_seconds = time.perf_counter() - t0

    def _build_intersectors(self) -> dict:
        """One ray intersector (and its unit face normals) per component big enough to
        occlude itself."""
        import trimesh

        out = {}
        if not len(self.F):
            return out
        face_comp = self.component[self.F[:, 0]]
        counts = np.bincount(face_comp, minlength=self.num_components)
        for c in np.flatnonzero(counts >= _MIN_FACES_FOR_OCCLUSION):
            F = self.F[face_comp == c]
            tri = trimesh.Trimesh(self.V, F, process=False, validate=False)
            n = np.cross(self.V[F[:, 1]] - self.V[F[:, 0]], self.V[F[:, 2]] - self.V[F[:, 0]])
            out[int(c)] = (tri.ray, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300))
        return out

    def _vertex_normals(self) -> np.ndarray:
        """(n, 3) unit vertex normals: the sum of the unit normals of the faces around."""
        n = np.cross(self.V[self.F[:, 1]] - self.V[self.F[:, 0]], self.V[self.F[:, 2]] - self.V[self.F[:, 0]])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        acc = np.zeros_like(self.V)
        for k in range(3):
            np.add.at(acc, self.F[:, k], n)
        return acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-300)

    # -- visibility --------------------------------------------------------------------
    def _visible(self, verts: np.ndarray, targets: np.ndarray, comp: int) -> np.ndarray:
        """True where the segment vertex → target enters no surface of component ``comp``.

        Only front faces block (the ray passing into the surface from outside); leaving
        through a back face, as a ray from a thin part to a bone just outside it does,
        is allowed. This is Blender's test too.
        """
        entry = self._intersectors.get(comp)
        vis = np.ones(len(verts), dtype=bool)
        if entry is None or len(verts) == 0:
            return vis
        ray, face_normals = entry
        d = targets - self.V[verts]
        dist = np.linalg.norm(d, axis=1)
        ok = np.flatnonzero(dist > 1e-9 * self.span)
        if not len(ok):
            return vis
        eps = 1e-5 * self.span
        dirs = d[ok] / dist[ok, None]
        origins = self.V[verts[ok]] + eps * dirs  # step off the surface the ray starts on
        left = dist[ok] - 2 * eps  # distance still to travel
        live = np.arange(len(ok))
        # First hits only; a ray whose first hit is a back face goes on from just past
        # it (rare, so this costs far less than asking embree for every hit).
        for _ in range(8):
            if not len(live):
                break
            tri, ray_i, loc = ray.intersects_id(origins[live], dirs[live], multiple_hits=False, return_locations=True)
            if not len(ray_i):
                break
            r = live[ray_i]
            hit = np.einsum("ij,ij->i", loc - origins[r], dirs[r])
            inside = hit < left[r]
            front = np.einsum("ij,ij->i", face_normals[tri], dirs[r]) < -1e-5
            vis[ok[r[inside & front]]] = False
            again = r[inside & ~front]
            step = hit[inside & ~front] + eps
            origins[again] += step[:, None] * dirs[again]
            left[again] -= step
            live = again
        return vis

    def _heat_sources(self, dist: np.ndarray, tpar: np.ndarray, heads, tails):
        """Heat sources (Pinocchio): each vertex's nearest bones (ties share), kept when visible.

        Returns
        -------
        share : (n, B) float, p_i(j), the source share of bone i at vertex j (rows sum
            to 1 where the vertex is a source, 0 elsewhere).
        d_near : (n,) float, the nearest (normal-aware) distance.
        closest : (n,) int, the nearest bone regardless of visibility.
        """
        n, B = dist.shape
        closest = np.argmin(dist, axis=1)
        d_near = dist[np.arange(n), closest]
        tie = dist <= (d_near * (1 + _TIE))[:, None]
        share = np.zeros((n, B))
        rows, bones = np.nonzero(tie)
        comp = self.component[rows]
        for c in np.unique(comp):
            m = comp == c
            r, b = rows[m], bones[m]
            target = heads[b] + tpar[r, b][:, None] * (tails[b] - heads[b])
            vis = self._visible(r, target, int(c))
            share[r[vis], b[vis]] = 1.0
        k = share.sum(axis=1)
        share[k > 0] /= k[k > 0, None]
        return share, d_near, closest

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
        if n:
            dist, tpar = _closest_on_segments(self.V, heads, tails, self.normals)
            share, d_near, closest = self._heat_sources(dist, tpar, heads, tails)
            src = share.sum(axis=1) > 0
            # A component where no vertex sees a bone would make the system singular:
            # its vertices take their nearest bone regardless of visibility.
            seen = np.bincount(self.component[src], minlength=self.num_components) > 0
            blind = int((~seen).sum())
            if blind:
                m = np.flatnonzero(~seen[self.component])
                share[m, closest[m]] = 1.0
                src[m] = True
            bar.step("visibility")
            k = np.count_nonzero(share, axis=1)  # Pinocchio: H grows with the number of tied bones
            d2 = np.maximum(d_near, 1e-4 * self.span) ** 2
            h = np.where(src, _HEAT_C * k * self.mass / d2, 0.0)
            # Vertices of zero lumped area would leave rows empty; give them a tiny source.
            h = np.where(src & (h <= 0), 1e-12 * h.max(initial=1.0), h)
            Wc = _solve_spd(self.L + sp.diags(h), share * h[:, None], bar)
            bar.step("solve")
        out = self._finish(Wc, heads, tails, blind, t0)
        bar.step("finish")
        bar.close()
        return out

    def _finish(self, Wc: np.ndarray, heads, tails, blind: int, t0: float) -> SkinWeights:
        """Fade small weights, keep the top 4 per input vertex, normalise; nearest bone
        for vertices left with nothing."""
        B = len(heads)
        N = self.num_input_vertices
        K = min(MAX_INFLUENCES, B)
        idx = np.zeros((N, MAX_INFLUENCES), dtype=np.int64)
        w = np.zeros((N, MAX_INFLUENCES))
        has = self.index >= 0
        fallback = ~has
        if len(Wc):
            Wc = np.where(np.isfinite(Wc), np.clip(Wc, 0.0, None), 0.0)
            ramp = (Wc - _FADE_END) / (_FADE_START - _FADE_END) * _FADE_START
            Wc = np.where(Wc < _FADE_END, 0.0, np.where(Wc < _FADE_START, ramp, Wc))
            top = np.argpartition(-Wc, K - 1, axis=1)[:, :K] if K < B else np.tile(np.arange(B), (len(Wc), 1))
            tw = np.take_along_axis(Wc, top, axis=1)
            order = np.argsort(-tw, axis=1, kind="stable")
            top = np.take_along_axis(top, order, axis=1)
            tw = np.take_along_axis(tw, order, axis=1)
            s = tw.sum(axis=1)
            good = s > 1e-12
            tw[good] /= s[good, None]
            rows = self.index[has]
            idx[has, :K] = top[rows]
            w[has, :K] = tw[rows]
            fallback[has] = ~good[rows]
        if fallback.any():
            d, _ = _closest_on_segments(self.vertices[fallback], heads, tails)
            idx[fallback] = np.argmin(d, axis=1)[:, None]
            w[fallback] = 0.0
            w[fallback, 0] = 1.0
        # Unused slots point at the vertex's main influence, with weight 0.
        empty = w <= 0
        idx[empty] = np.broadcast_to(idx[:, :1], idx.shape)[empty]
        return SkinWeights(idx, w, B, int(fallback.sum()), int(self.num_components), blind,
                           float(time.perf_counter() - t0 + self.setup_seconds))


def skin_weights(vertices, faces, bone_heads, bone_tails, progress=None) -> SkinWeights:
    """Automatic bone-heat skin weights for any bones on any triangle mesh.

    One-shot wrapper of `BoneHeatSolver` (use the class to weight one mesh for
    several bone sets).

    Parameters
    ----------
    vertices : (V, 3) float array, mesh units, any frame.
    faces : (F, 3) int array. Non-manifold meshes, islands and unwelded seams are fine.
    bone_heads, bone_tails : (B, 3) float arrays, bone segments in the same frame.
    progress : bool or None, tqdm bar on stderr (None: only for long interactive runs).

    Returns
    -------
    SkinWeights with (V, 4) ``indices`` into the B bones and (V, 4) ``weights``
    (rows sum to 1, largest first); ``.dense()`` gives the (V, B) matrix.
    """
    return BoneHeatSolver(vertices, faces, progress=progress).solve(bone_heads, bone_tails)
