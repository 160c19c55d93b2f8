"""`BoneHeatSolver`: the mesh-only setup of bone-heat weights, then one solve per bone set."""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from ..geometry.cotangent_laplacian import cotangent_laplacian
from ..geometry.face_normals import face_normals
from ..geometry.point_segment_distance import point_segment_distance
from ..geometry.vertex_normals import vertex_normals
from ..geometry.weld import weld
from .nearest import NearestBones, nearest_bones
from .sparse_solve import solve_spd
from .top_weights import top_weights
from .visibility import Occluder
from .weights import MAX_INFLUENCES, SkinWeights

__all__ = ["BoneHeatSolver", "skin_weights"]

# Components with fewer faces than this skip the occlusion test: a few triangles
# (an eye, a tooth, a fur card) cannot hide a bone from themselves in any useful way.
_MIN_FACES_FOR_OCCLUSION = 32
# Strength of the heat sources against diffusion, c in H = c·area/d²: with mixed
# Voronoi areas, c = 4 balances them as Blender's L/(4A) + H system does.
_HEAT_C = 4.0
# In mesh diagonals: distances to bones below this count as this in H.
_DIST_FLOOR = 1e-4


def check_points(name: str, a, width: int) -> np.ndarray:
    """``a`` as a finite (N, width) float64 array, or TypeError/ValueError naming ``name``."""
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


class BoneHeatSolver:
    """Bone-heat weights (Baran & Popović 2007) on one mesh: precomputes what depends on
    the mesh only; `solve` takes the bones.

    For every bone i the weights solve (L + M H) w_i = M H p_i on the welded mesh, one
    system per connected component: L the cotangent Laplacian, M the mixed Voronoi
    areas, H_jj = c k_j / d_j² with d_j the normal-aware distance from vertex j to its
    nearest bone and k_j the number of bones tied there, and p_i(j) = 1 / k_j for each
    tied bone that vertex j sees (the segment to it enters no front face of j's own
    component). A component that sees no bone takes its nearest bones regardless.

    Parameters
    ----------
    vertices : (V, 3) float array, any units and frame (bones must share them).
    faces : (F, 3) int array, triangles into ``vertices``. Non-manifold, duplicated,
        degenerate or unwelded faces are all accepted.
    progress : bool or None, show a tqdm bar on stderr (None: only for ≥ 100k
        vertices on an interactive terminal).
    laplacian : {"cotan", "intrinsic"}, the mesh's cotangent Laplacian (default) or
        robust-laplacian's intrinsic Delaunay one (non-negative edge weights, slower).

    Examples
    --------
    >>> solver = BoneHeatSolver(V, F)
    >>> w = solver.solve(heads, tails)     # SkinWeights over the B bones
    """

    def __init__(self, vertices, faces, progress=None, laplacian: str = "cotan") -> None:
        t0 = time.perf_counter()
        V = check_points("vertices", vertices, 3)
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
        self._progress_opt = progress
        bar = _Progress(progress, len(V), 3)
        self.vertices = V
        self.num_input_vertices = len(V)
        span = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        self.span = span if span > 0 else 1.0

        w = weld(V, F.astype(np.int64, copy=False))
        used = np.bincount(w.faces.ravel(), minlength=len(w.vertices)) > 0
        # Compact to vertices that are in a face; the rest are weighted by nearest bone.
        if used.all():
            self.index, self.V, self.F = w.index, np.asarray(w.vertices), np.asarray(w.faces)
        else:
            compact = -np.ones(len(w.vertices), dtype=np.int64)
            compact[used] = np.arange(int(used.sum()))
            self.index = compact[w.index]  # -1 for vertices in no face
            self.V = w.vertices[used]
            self.F = compact[w.faces]
        bar.step("weld")

        n = len(self.V)
        lap = cotangent_laplacian(self.V, self.F)
        self.mass, L = lap.area, lap.L
        if laplacian == "intrinsic" and n:
            import robust_laplacian

            L, _ = robust_laplacian.mesh_laplacian(np.ascontiguousarray(self.V), np.ascontiguousarray(self.F))
            L = L.tocsc()
        self.L = L
        self._face_normals = face_normals(self.V, self.F)
        self.normals = vertex_normals(self.V, self.F)
        # The pattern is symmetric, so its strongly connected components are the mesh's parts.
        self.num_components, self.component = csgraph.connected_components(L, connection="strong")
        bar.step("laplacian")
        self._occluders = self._build_occluders()
        bar.step("ray scenes")
        bar.close()
        self.setup_seconds = time.perf_counter() - t0

    def _build_occluders(self) -> dict[int, Occluder]:
        """One ray occluder per component big enough to occlude itself, each holding
        only its own vertices and faces."""
        if not len(self.F):
            return {}
        face_comp = self.component[self.F[:, 0]]
        counts = np.bincount(face_comp, minlength=self.num_components)
        out = {}
        for c in np.flatnonzero(counts >= _MIN_FACES_FOR_OCCLUSION):
            faces = self.F[face_comp == c]
            verts, local = np.unique(faces, return_inverse=True)
            out[int(c)] = Occluder(self.V[verts], local.reshape(-1, 3), self._face_normals[face_comp == c], self.span)
        return out

    def _visibility(self, near: NearestBones, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
        """(c,) bool, whether the vertex of each pair of ``near`` sees the closest point
        of its bone, tested against the vertex's own component."""
        target = heads[near.bones] + near.t[:, None] * (tails - heads)[near.bones]
        vis = np.ones(len(near.rows), dtype=bool)
        comp = self.component[near.rows]
        for c, occ in self._occluders.items():
            m = np.flatnonzero(comp == c)
            if len(m):
                vis[m] = occ.visible(self.V[near.rows[m]], target[m])
        return vis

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
        heads = check_points("bone_heads", bone_heads, 3)
        tails = check_points("bone_tails", bone_tails, 3)
        if heads.shape != tails.shape:
            raise ValueError(f"bone_tails: expected shape {heads.shape} (same as bone_heads), got {tails.shape}")
        B = len(heads)
        if B == 0:
            raise ValueError("bone_heads: expected at least one bone, got 0")
        bar = _Progress(self._progress_opt, self.num_input_vertices, 4)
        n_in = self.num_input_vertices
        idx, w = np.zeros((n_in, MAX_INFLUENCES), dtype=np.int64), np.zeros((n_in, MAX_INFLUENCES))
        fallback = np.ones(n_in, dtype=bool)
        blind = 0
        if len(self.V):
            Wc, blind = self._heat(heads, tails, bar)
            top = top_weights(Wc, min(MAX_INFLUENCES, B))
            has = np.flatnonzero(self.index >= 0)  # (-1: a vertex in no face)
            rows = self.index[has]
            idx[has], w[has] = top.indices[rows], top.weights[rows]
            fallback[has] = ~top.good[rows]
        if fallback.any():  # nearest bone for vertices heat gave nothing
            d = point_segment_distance(self.vertices[fallback], heads, tails).distance
            idx[fallback] = d.argmin(axis=1)[:, None]
            w[fallback] = 0.0
            w[fallback, 0] = 1.0
        bar.step("finish")
        bar.close()
        return SkinWeights(idx, w, B, int(np.count_nonzero(fallback)), int(self.num_components), blind,
                           float(time.perf_counter() - t0 + self.setup_seconds))

    def _heat(self, heads: np.ndarray, tails: np.ndarray, bar) -> tuple[np.ndarray, int]:
        """The (n, B) heat weights of the welded vertices and the number of blind components."""
        n, B = len(self.V), len(heads)
        near = nearest_bones(self.V, self.normals, heads, tails)
        vis = self._visibility(near, heads, tails)
        rows, bones = near.rows[vis], near.bones[vis]
        k = np.bincount(rows, minlength=n)
        src = k > 0
        seen = np.bincount(self.component, weights=src, minlength=self.num_components) > 0
        blind = int(np.count_nonzero(~seen))
        if blind:  # a component that sees no bone takes its nearest bones, so it is not singular
            m = np.flatnonzero(~seen[self.component])
            rows, bones = np.concatenate([rows, m]), np.concatenate([bones, near.closest[m]])
            src[m] = True
            k[m] = 1
        bar.step("visibility")
        d2 = np.maximum(near.d_near, _DIST_FLOOR * self.span) ** 2
        h = _HEAT_C * k * self.mass / d2  # Pinocchio: H grows with the number of tied bones
        low = src & (h <= 0)  # a vertex of zero area would leave its row empty
        if low.any():
            h[low] = 1e-12 * h.max(initial=1.0)
        rhs = np.zeros((n, B))
        rhs[rows, bones] = (h / np.maximum(k, 1))[rows]
        W = solve_spd(self.L + sp.diags(h, format="csc"), rhs)
        bar.step("solve")
        return W, blind


def skin_weights(vertices, faces, bone_heads, bone_tails, progress=None, laplacian: str = "cotan") -> SkinWeights:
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

    Returns
    -------
    SkinWeights with (V, 4) ``indices`` into the B bones and (V, 4) ``weights``
    (rows sum to 1, largest first); ``.dense()`` gives the (V, B) matrix.
    """
    return BoneHeatSolver(vertices, faces, progress=progress, laplacian=laplacian).solve(bone_heads, bone_tails)
