"""Optional numba kernels for `BoneHeatSolver` (installed with ``pip install quadrig[fast]``).

Why: on the 1–5k-vertex artist models the pure-numpy solver spends most of its time
in about 250 numpy calls of 2–10 µs each (weld, Laplacian assembly, normals, nearest
bones, heat sources, top 4), in embree's scene (filled one Python-level element at a
time, committed on the first ray) and in LAPACK's band solves, which take one bone at
a time. Each kernel here does one of those stages in a single compiled loop, the ray
casts through a bounding-volume hierarchy of its own (`bvh_build`,
`segments_visible`) and the small direct solves by an envelope Cholesky
(`envelope_order`, `band_solve`); SuperLU and CHOLMOD stay for the larger systems.
The same weights as the numpy path (to ~1e-13: only summation orders differ) for the
same visibility, the same numbering of the welded vertices. numba's own sorts are
5–10× slower than numpy's, so the kernels take sorted orders from numpy instead.

Speed (benchmarks/bench_skin.py, both paths in the same run, best of 15): the farm
animals 0.9–1.3 ms instead of 2.0–2.8, the 12 artist models together 27 ms instead of
48 (4.8× Blender's automatic weights instead of 2.7×), the 50k koala 0.54 s instead of
0.73, 200k vertices 3.2 s instead of 3.5 (there CHOLMOD dominates).

Cost: importing numba and loading these kernels from numba's on-disk cache takes
0.35–0.45 s once per process, and the very first run after installing (or after numba
or this file changes) compiles them, 9–10 s. That is more than they save on one
mesh, so `BoneHeatSolver` uses them only when asked (``accelerate=True``) or once
they are loaded.

All functions are ``nopython`` with ``cache=True``; arrays are float64 / int64 unless
said otherwise, coordinates in mesh units.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def weld(key, h, order, F):
    """Merge the vertices that fall in the same grid cell (the rest of `weights._weld`).

    numba's sorts are 5–10× slower than numpy's, so the cells come sorted: ``order``
    is the stable order of their 40-bit hash (`weights._weld_cells`); when two cells
    share a hash they are sorted lexicographically here, as the numpy code does, so
    both number the welded vertices alike.

    Parameters
    ----------
    key : (3, N) int64, each input vertex's cell; h : (N,) int64, the cells' hash;
    order : (N,) int64, the stable order of h; F : (M, 3) int64.

    Returns
    -------
    index : (N,) int64, the cell of every input vertex.
    first : (C,) int64, the lowest-numbered input vertex of each cell (its position).
    faces : (M', 3) int64, faces over the cells, collapsed ones dropped.
    used : (C,) bool, whether a face uses the cell.
    """
    N = key.shape[1]
    for p in range(N - 1):  # a collision: sort by the cells themselves
        u, v = order[p], order[p + 1]
        if h[u] == h[v] and (key[0, u] != key[0, v] or key[1, u] != key[1, v] or key[2, u] != key[2, v]):
            order = np.arange(N)
            for c in range(2, -1, -1):  # stable sorts, last key first: lexicographic
                order = order[np.argsort(key[c][order], kind="mergesort")]
            break
    # Equal cells are now adjacent, their lowest-numbered vertex first (stable sorts).
    index = np.empty(N, np.int64)
    first = np.empty(N, np.int64)
    cells = 0
    for p in range(N):
        v = order[p]
        if p == 0:
            new = True
        else:
            u = order[p - 1]
            new = key[0, u] != key[0, v] or key[1, u] != key[1, v] or key[2, u] != key[2, v]
        if new:
            first[cells] = v
            cells += 1
        index[v] = cells - 1
    M = F.shape[0]
    faces = np.empty((M, 3), np.int64)
    used = np.zeros(cells, np.bool_)
    m = 0
    for f in range(M):
        x, y, z = index[F[f, 0]], index[F[f, 1]], index[F[f, 2]]
        if x != y and y != z and x != z:
            faces[m, 0], faces[m, 1], faces[m, 2] = x, y, z
            used[x] = used[y] = used[z] = True
            m += 1
    return index, first[:cells].copy(), faces[:m].copy(), used


@nb.njit(cache=True)
def cotan_parts(V, F, mollify):
    """Everything `weights._cotan_parts` and `BoneHeatSolver._vertex_normals` give, in two
    passes over the faces.

    Parameters
    ----------
    V : (n, 3) float64; F : (m, 3) int64 (no collapsed faces); mollify : float, the
    triangle-inequality margin in mean edge lengths.

    Returns
    -------
    data, indices, indptr, diag : the Laplacian as `weights._Stiffness` holds it
        (canonical CSC, int32 indices, diag positions int64).
    area : (n,) mixed Voronoi areas; face_normals : (m, 3); normals : (n, 3) unit
        vertex normals (sum of the unit normals of the faces around).
    """
    n, m = V.shape[0], F.shape[0]
    length = np.empty((m, 3))
    total = 0.0
    for f in range(m):
        for k in range(3):  # edge k joins corners k + 1 and k + 2
            a, b = F[f, (k + 1) % 3], F[f, (k + 2) % 3]
            s = 0.0
            for c in range(3):
                e = V[b, c] - V[a, c]
                s += e * e
            length[f, k] = np.sqrt(s)
            total += length[f, k]
    grow = 0.0
    if m:
        margin = mollify * total / (3 * m)
        for f in range(m):
            perimeter = length[f, 0] + length[f, 1] + length[f, 2]
            for k in range(3):
                grow = max(grow, margin - (perimeter - 2 * length[f, k]))
    area = np.zeros(n)
    diag = np.zeros(n)
    face_normals = np.zeros((m, 3))
    normals = np.zeros((n, 3))
    weight = np.empty((m, 3))  # ½ cot of the angle at corner k
    degree = np.zeros(n, np.int64)
    for f in range(m):
        l0, l1, l2 = length[f, 0] + grow, length[f, 1] + grow, length[f, 2] + grow
        q0, q1, q2 = l0 * l0, l1 * l1, l2 * l2
        s = 0.5 * (l0 + l1 + l2)
        heron = s * (s - l0) * (s - l1) * (s - l2)
        tri = np.sqrt(heron) if heron > 0 else 0.0
        den = 4 * max(tri, 1e-300)
        qs = q0 + q1 + q2
        c0, c1, c2 = (qs - 2 * q0) / den, (qs - 2 * q1) / den, (qs - 2 * q2) / den
        weight[f, 0], weight[f, 1], weight[f, 2] = 0.5 * c0, 0.5 * c1, 0.5 * c2
        i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
        diag[i1] += weight[f, 0]
        diag[i2] += weight[f, 0]
        diag[i2] += weight[f, 1]
        diag[i0] += weight[f, 1]
        diag[i0] += weight[f, 2]
        diag[i1] += weight[f, 2]
        if c0 < 0 or c1 < 0 or c2 < 0:  # obtuse: half the area to the obtuse corner
            area[i0] += (0.5 if c0 < 0 else 0.25) * tri
            area[i1] += (0.5 if c1 < 0 else 0.25) * tri
            area[i2] += (0.5 if c2 < 0 else 0.25) * tri
        else:
            v0, v1, v2 = q0 * c0, q1 * c1, q2 * c2
            area[i0] += (v1 + v2) / 8
            area[i1] += (v0 + v2) / 8
            area[i2] += (v0 + v1) / 8
        # (p0 − p2) × (p1 − p0), as in the numpy code
        ax, ay, az = V[i0, 0] - V[i2, 0], V[i0, 1] - V[i2, 1], V[i0, 2] - V[i2, 2]
        bx, by, bz = V[i1, 0] - V[i0, 0], V[i1, 1] - V[i0, 1], V[i1, 2] - V[i0, 2]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
        face_normals[f, 0], face_normals[f, 1], face_normals[f, 2] = nx / norm, ny / norm, nz / norm
        for c in range(3):
            normals[i0, c] += face_normals[f, c]
            normals[i1, c] += face_normals[f, c]
            normals[i2, c] += face_normals[f, c]
        degree[i0] += 4  # each corner adds its two edges, once per direction
        degree[i1] += 4
        degree[i2] += 4
    for i in range(n):
        norm = max(np.sqrt(normals[i, 0] ** 2 + normals[i, 1] ** 2 + normals[i, 2] ** 2), 1e-300)
        for c in range(3):
            normals[i, c] /= norm
    # Raw entries row by row (the diagonal first), then each row summed and sorted.
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        start[i + 1] = start[i] + degree[i] + 1
    fill = start[:-1].copy()
    col = np.empty(start[n], np.int64)
    val = np.empty(start[n])
    for i in range(n):
        col[fill[i]] = i
        val[fill[i]] = 0.0
        fill[i] += 1
    for f in range(m):
        for k in range(3):
            a, b = F[f, (k + 1) % 3], F[f, (k + 2) % 3]
            col[fill[a]], val[fill[a]] = b, -weight[f, k]
            fill[a] += 1
            col[fill[b]], val[fill[b]] = a, -weight[f, k]
            fill[b] += 1
    indptr = np.zeros(n + 1, np.int32)
    indices = np.empty(start[n], np.int32)
    data = np.empty(start[n])
    diag_pos = np.empty(n, np.int64)
    slot = -np.ones(n, np.int64)  # where column c sits in the row being summed
    o = 0
    for i in range(n):
        a = o
        for p in range(start[i], fill[i]):  # sum duplicates (in the raw order, as numpy does)
            c = col[p]
            if slot[c] < 0:
                slot[c] = o
                indices[o], data[o] = c, val[p]
                o += 1
            else:
                data[slot[c]] += val[p]
        for p in range(a, o):
            slot[indices[p]] = -1
        for p in range(a + 1, o):  # insertion sort by column (7 or so per row)
            c, v = indices[p], data[p]
            q = p - 1
            while q >= a and indices[q] > c:
                indices[q + 1], data[q + 1] = indices[q], data[q]
                q -= 1
            indices[q + 1], data[q + 1] = c, v
        for p in range(a, o):
            if indices[p] == i:
                diag_pos[i] = p
                data[p] = diag[i]
        indptr[i + 1] = o
    return data[:o].copy(), indices[:o].copy(), indptr, diag_pos, area, face_normals, normals


@nb.njit(cache=True)
def components(indices, indptr):
    """Connected components of a symmetric sparsity pattern (CSR): (count, (n,) int64 label)."""
    n = indptr.shape[0] - 1
    label = -np.ones(n, np.int64)
    stack = np.empty(n, np.int64)
    count = 0
    for s in range(n):
        if label[s] >= 0:
            continue
        label[s] = count
        stack[0] = s
        top = 1
        while top:
            top -= 1
            v = stack[top]
            for p in range(indptr[v], indptr[v + 1]):
                u = indices[p]
                if label[u] < 0:
                    label[u] = count
                    stack[top] = u
                    top += 1
        count += 1
    return count, label


@nb.njit(cache=True)
def _aware(q, t, nx, n0, n1, n2, h0, h1, h2, d0, d1, d2):
    """Normal-aware distance from the plain squared distance q (see `weights._aware`)."""
    db = np.sqrt(max(q, 0.0))
    cos = (nx - (n0 * (h0 + t * d0) + n1 * (h1 + t * d1) + n2 * (h2 + t * d2))) / max(db, 1e-300)
    cos = min(max(cos, -1.0), 1.0)
    return db / ((cos + 1.001) * 0.5)


@nb.njit(cache=True)
def nearest(X, N, heads, tails, tie, centre):
    """`weights._nearest_bones` for a block of points: the same bound (normal-aware
    distances only where the plain one cannot rule a bone out) and the same formulas.

    Parameters
    ----------
    X, N : (k, 3) points and unit normals; heads, tails : (B, 3); tie : float, the
    relative tolerance of ties; centre : (3,), the mesh's mean (coordinates are centred).

    Returns
    -------
    rows, bones, t, d_near, closest : as the fields of `weights._Nearest` (rows local to the block).
    """
    n, B = X.shape[0], heads.shape[0]
    h, d = np.empty((3, B)), np.empty((3, B))
    dd, half_inv, hd, hh = np.empty(B), np.empty(B), np.empty(B), np.empty(B)
    for j in range(B):
        for c in range(3):
            h[c, j] = heads[j, c] - centre[c]
            d[c, j] = tails[j, c] - heads[j, c]
        s = d[0, j] ** 2 + d[1, j] ** 2 + d[2, j] ** 2
        dd[j] = s if s > 0 else 1.0  # a zero-length bone is a point
        half_inv[j] = 0.5 / dd[j]
        hd[j] = h[0, j] * d[0, j] + h[1, j] * d[1, j] + h[2, j] * d[2, j]
        hh[j] = h[0, j] ** 2 + h[1, j] ** 2 + h[2, j] ** 2
    bound = 1.0005 ** 2 * (1 + tie) ** 2 * (1 + 1e-9)
    q, t, u = np.empty(B), np.empty(B), np.empty(B)
    d_near, closest = np.empty(n), np.empty(n, np.int64)
    # Preallocated for every pair: growing arrays inside the loop makes numba count
    # references on every access (7× slower). The caller passes blocks of ≤ 4096 points.
    rows, bones, tt = np.empty(n * B, np.int64), np.empty(n * B, np.int64), np.empty(n * B)
    o = 0
    for i in range(n):
        x0, x1, x2 = X[i, 0] - centre[0], X[i, 1] - centre[1], X[i, 2] - centre[2]
        xx = x0 * x0 + x1 * x1 + x2 * x2
        n0, n1, n2 = N[i, 0], N[i, 1], N[i, 2]
        nx = n0 * x0 + n1 * x1 + n2 * x2
        plain = 0
        for j in range(B):  # |x − h − t d|² = |x − h|² + t (t |d|² − 2 (x − h)·d)
            g = 2 * (x0 * d[0, j] + x1 * d[1, j] + x2 * d[2, j] - hd[j])
            t[j] = min(max(g * half_inv[j], 0.0), 1.0)
            q[j] = xx - 2 * (x0 * h[0, j] + x1 * h[1, j] + x2 * h[2, j]) + hh[j] + t[j] * (t[j] * dd[j] - g)
            if q[j] < q[plain]:
                plain = j
        j = plain
        u[j] = _aware(q[j], t[j], nx, n0, n1, n2, h[0, j], h[1, j], h[2, j], d[0, j], d[1, j], d[2, j])
        lim = bound * u[j] * u[j]
        best, bj = np.inf, 0
        for j in range(B):
            if j != plain:
                u[j] = (_aware(q[j], t[j], nx, n0, n1, n2, h[0, j], h[1, j], h[2, j], d[0, j], d[1, j], d[2, j])
                        if q[j] <= lim else np.inf)
            if u[j] < best:
                best, bj = u[j], j
        d_near[i], closest[i] = best, bj
        lim = best * (1 + tie)
        for j in range(B):
            if u[j] <= lim:
                rows[o], bones[o], tt[o] = i, j, t[j]
                o += 1
    return rows[:o], bones[:o], tt[:o], d_near, closest


@nb.njit(cache=True)
def heat_terms(n, B, rows, bones, visible, d_near, mass, floor, heat_c, blind_rows, closest):
    """The heat system's diagonal H and right-hand side M H p (see `_solve_heat`).

    Parameters
    ----------
    n, B : vertices and bones; rows, bones : (c,) the nearest (vertex, bone) pairs;
    visible : (c,) bool; d_near, mass : (n,); floor : float, the smallest distance
    used (mesh units); heat_c : float, c; blind_rows : (r,) int64, vertices of blind
    components (they take their nearest bone ``closest``).

    Returns
    -------
    rhs : (n, B) float64; h : (n,) float64, the diagonal H_jj (times the mass).
    """
    k = np.zeros(n, np.int64)
    rhs = np.zeros((n, B))
    for p in range(rows.shape[0]):
        if visible[p]:
            k[rows[p]] += 1
            rhs[rows[p], bones[p]] = 1.0
    for r in blind_rows:
        rhs[r, closest[r]] = 1.0
        k[r] = 1
    h = np.empty(n)
    largest = 1.0  # as numpy's h.max(initial=1.0)
    for i in range(n):
        dist = max(d_near[i], floor)
        h[i] = heat_c * k[i] * mass[i] / (dist * dist)
        largest = max(largest, h[i])
    tied = rows.shape[0] > n
    for i in range(n):
        if k[i] > 0:
            if h[i] <= 0:  # a source of zero lumped area still gets a tiny source
                h[i] = 1e-12 * largest
            s = h[i] / k[i] if tied else h[i]
            for j in range(B):
                rhs[i, j] *= s
    return rhs, h


@nb.njit(cache=True)
def envelope_order(indices, indptr, seeds):
    """Breadth-first numbering of every component of a symmetric pattern, each from its
    first vertex in ``seeds`` (vertices sorted along the mesh's longest axis, so from
    an end of it: a nose, a tail tip), and the envelope `band_solve` works on in that
    numbering.

    Parameters
    ----------
    indices, indptr : the pattern (CSR = CSC); seeds : (n,) int64, a permutation.

    Returns
    -------
    order, inv : (n,) int64, the numbering (order[new] = old) and its inverse.
    ext : (n,) int64, column c's envelope in the new numbering: rows c .. c + ext[c]
        (up to the last row that has an entry in or left of column c; a Cholesky
        factor fills nothing outside it).
    w : int, the bandwidth (the largest ext).
    """
    n = indptr.shape[0] - 1
    order = np.empty(n, np.int64)
    inv = -np.ones(n, np.int64)
    head, tail = 0, 0
    for s in seeds:
        if inv[s] >= 0:
            continue
        inv[s], order[tail] = tail, s
        tail += 1
        while head < tail:
            v = order[head]
            head += 1
            for p in range(indptr[v], indptr[v + 1]):
                u = indices[p]
                if inv[u] < 0:
                    inv[u], order[tail] = tail, u
                    tail += 1
    last = np.arange(n)  # the last row whose first entry is in column c
    for v in range(n):
        c = first = inv[v]
        for p in range(indptr[v], indptr[v + 1]):
            first = min(first, inv[indices[p]])
        last[first] = max(last[first], c)
    ext = np.empty(n, np.int64)
    reach, w = 0, 0
    for c in range(n):
        reach = max(reach, last[c])
        ext[c] = reach - c
        w = max(w, ext[c])
    return order, inv, ext, w


@nb.njit(cache=True)
def band_solve(data, indices, indptr, h, order, inv, ext, w, rhs):
    """Solve (K + diag(h)) X = rhs by a Cholesky factorisation of the envelope of
    `envelope_order` (what `weights._Band.solve` does with LAPACK's band routines).

    Only each column's envelope is worked on, which in the breadth-first numbering is
    50–70 % of the band (and 30–50 % of its factorisation's work), and every step of
    the triangular solves updates a row of all k right-hand sides at once (LAPACK's
    band solves take them one column at a time, a pass over the factor each).

    Parameters
    ----------
    data, indices, indptr : K in canonical compressed form; h : (n,) added to its
    diagonal; order, inv, ext, w : from `envelope_order`; rhs : (n, k) in the original
    numbering.

    Returns
    -------
    X : (n, k) float64 in the original numbering; ok : bool, False when the matrix is
    not positive definite (X is then meaningless).
    """
    n, k = rhs.shape
    L = np.zeros((n, w + 1))  # L[c, r] = factor entry (c + r, c): column c's envelope
    for v in range(n):
        c = inv[v]
        for p in range(indptr[v], indptr[v + 1]):
            r = inv[indices[p]]
            if r >= c:
                L[c, r - c] = data[p] + (h[v] if indices[p] == v else 0.0)
    for j in range(n):  # right-looking: column j scales, then updates the trailing band
        d = L[j, 0]
        if not d > 0:
            return np.zeros((n, k)), False
        d = np.sqrt(d)
        L[j, 0] = d
        m = ext[j]
        for r in range(1, m + 1):
            L[j, r] /= d
        for r in range(1, m + 1):
            a = L[j, r]
            if a != 0.0:
                for c in range(r, m + 1):
                    L[j + r, c - r] -= a * L[j, c]
    # The right-hand sides padded to a multiple of 8 columns (the row updates then need
    # no scalar remainder loop: 10–15 % faster), and the updates go two rows at a time
    # (each element still takes its updates in the same order).
    kp = -(-k // 8) * 8
    Y = np.zeros((n, kp))
    for i in range(n):
        for c in range(k):
            Y[i, c] = rhs[order[i], c]
    for j in range(n):  # L y = b, column by column
        d = L[j, 0]
        for c in range(kp):
            Y[j, c] /= d
        m, r = ext[j], 1
        while r < m:
            a, b = L[j, r], L[j, r + 1]
            for c in range(kp):
                y = Y[j, c]
                Y[j + r, c] -= a * y
                Y[j + r + 1, c] -= b * y
            r += 2
        if r == m:
            a = L[j, r]
            for c in range(kp):
                Y[j + r, c] -= a * Y[j, c]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y, row by row
        m, r = ext[i], 1
        while r < m:
            a, b = L[i, r], L[i, r + 1]
            for c in range(kp):
                Y[i, c] = (Y[i, c] - a * Y[i + r, c]) - b * Y[i + r + 1, c]
            r += 2
        if r == m:
            a = L[i, r]
            for c in range(kp):
                Y[i, c] -= a * Y[i + r, c]
        d = L[i, 0]
        for c in range(kp):
            Y[i, c] /= d
    X = np.empty((n, k))
    for i in range(n):
        for c in range(k):
            X[order[i], c] = Y[i, c]
    return X, True


@nb.njit(cache=True)
def top_weights(W, K, slots, index, fade_end, fade_start):
    """Fade, keep the K largest (earlier bone first on equal weights), normalise, and
    gather to the input vertices (as `BoneHeatSolver._finish`).

    Parameters
    ----------
    W : (n, B) heat weights; K : int ≤ slots; slots : int, columns of the result;
    index : (V,) int64, the welded vertex of each input vertex, -1 for none.
    fade_end, fade_start : float, weights below ``fade_end`` are dropped and those up
        to ``fade_start`` ramp from 0 (the solver's constants, passed rather than
        copied: numba freezes globals into its cached machine code).

    Returns
    -------
    idx : (V, slots) int64; w : (V, slots) float64; fallback : (V,) bool, rows that
    got nothing (their idx / w are to be replaced).
    """
    n, B = W.shape
    top, tw = np.zeros((n, slots), np.int64), np.zeros((n, slots))
    good = np.zeros(n, np.bool_)
    vals, ids = np.empty(slots), np.empty(slots, np.int64)
    ramp = fade_start / (fade_start - fade_end)
    for i in range(n):
        c = 0
        for j in range(B):
            v = W[i, j]
            if not (v >= fade_end and np.isfinite(v)):
                continue
            if v < fade_start:
                v = (v - fade_end) * ramp
            if c < K or v > vals[c - 1]:  # insert into the sorted list of the K largest
                p = c if c < K else K - 1
                while p > 0 and vals[p - 1] < v:
                    vals[p], ids[p] = vals[p - 1], ids[p - 1]
                    p -= 1
                vals[p], ids[p] = v, j
                c = min(c + 1, K)
        s = 0.0
        for p in range(c):
            s += vals[p]
        if s > 1e-12:
            good[i] = True
            for p in range(slots):  # unused slots: the main influence, weight 0
                tw[i, p] = vals[p] / s if p < c else 0.0
                top[i, p] = ids[p] if tw[i, p] > 0 else ids[0]
    V = index.shape[0]
    idx, w = np.zeros((V, slots), np.int64), np.zeros((V, slots))
    fallback = np.zeros(V, np.bool_)
    for v in range(V):
        i = index[v]
        if i < 0 or not good[i]:
            fallback[v] = True
            continue
        for p in range(slots):
            idx[v, p], w[v, p] = top[i, p], tw[i, p]
    return idx, w, fallback


# -- ray casts: a bounding-volume hierarchy instead of embree's scene ------------------------
# Building an embree scene through embreex copies the mesh one Python-level element at
# a time and commits it on the first ray: 0.3–0.4 ms on a 600-face farm animal, more
# than all the other numba stages together. This hierarchy is built in about 50 µs
# there; its walk is 2× slower than embree's SIMD one (about 0.6 µs a ray), which
# evens out at 400k faces.

@nb.njit(cache=True)
def _expand_bits(x):
    """The 10 low bits of x spread to every third bit (for a 30-bit Morton code)."""
    x &= 0x3FF
    x = (x | (x << 16)) & 0x030000FF
    x = (x | (x << 8)) & 0x0300F00F
    x = (x | (x << 4)) & 0x030C30C3
    x = (x | (x << 2)) & 0x09249249
    return x


@nb.njit(cache=True)
def bvh_keys(V, F, group):
    """The sort keys of `bvh_build`: (group, Morton code of the centroid) packed as
    group · 2³⁰ + code, for the triangles with a group (≥ 0).

    Parameters
    ----------
    V : (n, 3) float64; F : (m, 3) int64; group : (m,) int64, each triangle's group
    (a mesh component), or -1 to leave the triangle out.

    Returns
    -------
    key : (m',) int64; face : (m',) int64, the triangles they belong to.
    """
    m = F.shape[0]
    kept = 0
    for f in range(m):
        if group[f] >= 0:
            kept += 1
    face = np.empty(kept, np.int64)
    cen = np.empty((kept, 3))
    k = 0
    for f in range(m):
        if group[f] >= 0:
            face[k] = f
            for c in range(3):
                cen[k, c] = (V[F[f, 0], c] + V[F[f, 1], c] + V[F[f, 2], c]) / 3.0
            k += 1
    clo, chi = np.full(3, np.inf), np.full(3, -np.inf)
    for k in range(kept):
        for c in range(3):
            clo[c] = min(clo[c], cen[k, c])
            chi[c] = max(chi[c], cen[k, c])
    key = np.empty(kept, np.int64)
    for k in range(kept):
        code = 0
        for c in range(3):
            ext = chi[c] - clo[c]
            q = int((cen[k, c] - clo[c]) / ext * 1023.0) if ext > 0 else 0
            code |= _expand_bits(q) << (2 - c)
        key[k] = (group[face[k]] << 30) | code
    return key, face


@nb.njit(cache=True)
def bvh_build(V, F, key, face, groups, leaf):
    """A bounding-volume hierarchy over triangles, one subtree per group.

    The triangles come sorted by their `bvh_keys` (group, then Morton code of their
    centroid; numpy sorts faster than numba), and every node splits its range where the
    highest bit of that key changes (Karras 2012), at the middle when the keys are all
    equal; ranges of at most ``leaf`` triangles are leaves. The group is the key's top
    bits, so each group gets its own subtree.

    Parameters
    ----------
    V : (n, 3) float64; F : (m, 3) int64; key, face : (m',) int64, the sorted keys and
    their triangles; groups : int, the number of groups; leaf : int, triangles per leaf
    at most.

    Returns
    -------
    box : (N, 6) float64, each node's box (lowest, then highest corner); child : (N,)
        int64, a node's first child (the second is child + 1), or -1 for a leaf;
        start, count : (N,) int64, a leaf's range of sorted triangles; tri : (m', 9)
        float64, per sorted triangle its first corner p0 and the edges p1 − p0, p2 − p0;
        face : (m',) int64, its index in F; root : (groups,) int64, the subtree of each
        group (-1 for a group without triangles).
    """
    kept = key.shape[0]
    tri = np.empty((kept, 9))
    for k in range(kept):
        f = face[k]
        for c in range(3):
            p0 = V[F[f, 0], c]
            tri[k, c] = p0
            tri[k, 3 + c] = V[F[f, 1], c] - p0
            tri[k, 6 + c] = V[F[f, 2], c] - p0
    cap = max(2 * kept, 1)
    child = -np.ones(cap, np.int64)
    start, count = np.zeros(cap, np.int64), np.zeros(cap, np.int64)
    root = -np.ones(groups, np.int64)
    stack_a, stack_b, stack_n = np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64)
    nodes, top = 0, 0
    # One top node per group (its range of sorted triangles), then split top-down.
    a = 0
    while a < kept:
        b = a
        while b < kept and key[b] >> 30 == key[a] >> 30:
            b += 1
        root[key[a] >> 30] = nodes
        stack_a[top], stack_b[top], stack_n[top] = a, b, nodes
        nodes += 1
        top += 1
        a = b
    while top:
        top -= 1
        a, b, node = stack_a[top], stack_b[top], stack_n[top]
        start[node], count[node] = a, b - a
        if b - a <= leaf:
            continue
        diff = key[a] ^ key[b - 1]
        if diff == 0:
            split = (a + b) // 2
        else:
            bit = np.int64(1) << (63 - _leading_zeros(diff))
            lo_i, hi_i = a, b - 1  # the first index whose key has ``bit`` set
            while lo_i < hi_i:
                mid = (lo_i + hi_i) // 2
                if key[mid] & bit:
                    hi_i = mid
                else:
                    lo_i = mid + 1
            split = lo_i
        child[node] = nodes
        stack_a[top], stack_b[top], stack_n[top] = a, split, nodes
        stack_a[top + 1], stack_b[top + 1], stack_n[top + 1] = split, b, nodes + 1
        nodes += 2
        top += 2
    box = np.empty((nodes, 6))
    for node in range(nodes - 1, -1, -1):  # children come after their parent
        if child[node] < 0:
            for c in range(3):
                box[node, c], box[node, 3 + c] = np.inf, -np.inf
            for k in range(start[node], start[node] + count[node]):
                for c in range(3):
                    p0 = tri[k, c]
                    box[node, c] = min(box[node, c], p0, p0 + tri[k, 3 + c], p0 + tri[k, 6 + c])
                    box[node, 3 + c] = max(box[node, 3 + c], p0, p0 + tri[k, 3 + c], p0 + tri[k, 6 + c])
        else:
            l, r = child[node], child[node] + 1
            for c in range(3):
                box[node, c] = min(box[l, c], box[r, c])
                box[node, 3 + c] = max(box[l, 3 + c], box[r, 3 + c])
    return box, child[:nodes].copy(), start[:nodes].copy(), count[:nodes].copy(), tri, face, root


@nb.njit(cache=True)
def _leading_zeros(x):
    """Leading zero bits of a positive int64."""
    n = 0
    while not (x & (np.int64(1) << (63 - n))):
        n += 1
    return n


@nb.njit(cache=True, inline="always")
def _entry(box, node, o0, o1, o2, i0, i1, i2, limit):
    """Where the ray o + t d (i = 1 / d componentwise, finite) enters the box of
    ``node`` within [0, limit], or inf when it misses it."""
    a, b = (box[node, 0] - o0) * i0, (box[node, 3] - o0) * i0
    t0, t1 = max(0.0, min(a, b)), min(limit, max(a, b))
    a, b = (box[node, 1] - o1) * i1, (box[node, 4] - o1) * i1
    t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    a, b = (box[node, 2] - o2) * i2, (box[node, 5] - o2) * i2
    t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return t0 if t0 <= t1 else np.inf


@nb.njit(cache=True)
def _first_hit(box, child, start, count, tri, root, stack, o0, o1, o2, d0, d1, d2, limit):
    """The nearest triangle hit by the ray o + t d, 0 ≤ t ≤ limit, under node ``root``:
    (sorted triangle, t), or (-1, limit). Nearer children are visited first, so most
    far boxes are skipped once a hit is known."""
    # A zero direction component becomes 1e-300: its slab is then all or nothing, and
    # (box − o) · 1e300 is never 0 · inf = NaN.
    i0 = 1.0 / (d0 if d0 != 0 else 1e-300)
    i1 = 1.0 / (d1 if d1 != 0 else 1e-300)
    i2 = 1.0 / (d2 if d2 != 0 else 1e-300)
    best, hit = limit, -1
    stack[0] = root
    top = 1
    while top:
        top -= 1
        node = stack[top]
        c = child[node]
        if c >= 0:
            tl = _entry(box, c, o0, o1, o2, i0, i1, i2, best)
            tr = _entry(box, c + 1, o0, o1, o2, i0, i1, i2, best)
            near, far = c, c + 1
            if tl > tr:
                near, far, tl, tr = far, near, tr, tl
            if tr < np.inf:
                stack[top] = far
                top += 1
            if tl < np.inf:
                stack[top] = near
                top += 1
            continue
        for k in range(start[node], start[node] + count[node]):
            # Möller & Trumbore 1997
            e10, e11, e12 = tri[k, 3], tri[k, 4], tri[k, 5]
            e20, e21, e22 = tri[k, 6], tri[k, 7], tri[k, 8]
            p0, p1, p2 = d1 * e22 - d2 * e21, d2 * e20 - d0 * e22, d0 * e21 - d1 * e20
            det = e10 * p0 + e11 * p1 + e12 * p2
            if det == 0:
                continue
            inv = 1.0 / det
            s0, s1, s2 = o0 - tri[k, 0], o1 - tri[k, 1], o2 - tri[k, 2]
            u = (s0 * p0 + s1 * p1 + s2 * p2) * inv
            if u < 0 or u > 1:
                continue
            q0, q1, q2 = s1 * e12 - s2 * e11, s2 * e10 - s0 * e12, s0 * e11 - s1 * e10
            v = (d0 * q0 + d1 * q1 + d2 * q2) * inv
            if v < 0 or u + v > 1:
                continue
            t = (e20 * q0 + e21 * q1 + e22 * q2) * inv
            if 0 <= t <= best:
                best, hit = t, k
    return hit, best


@nb.njit(cache=True)
def segments_visible(box, child, start, count, tri, face, root, normals, starts, targets, eps, tiny, front, passes):
    """Whether each segment start → target enters no front face of the subtree ``root``
    (see `weights._Occluder.visible`, which does the same with embree).

    The ray leaves the start ``eps`` along the segment and stops ``eps`` short of the
    target; a first hit on a back face is passed (the ray goes on from ``eps`` beyond
    it, at most ``passes`` times), a front face (the cosine between its normal and the
    direction below -``front``) blocks. Segments shorter than ``tiny`` are visible.

    Parameters
    ----------
    box … root : the hierarchy of `bvh_build`; normals : (m, 3) unit face normals of F;
    starts, targets : (k, 3); eps, tiny : float, mesh units; front : float, a cosine;
    passes : int (the solver's constants, passed: numba freezes globals into its cached
    machine code).

    Returns
    -------
    (k,) bool.
    """
    k = starts.shape[0]
    vis = np.ones(k, np.bool_)
    stack = np.empty(max(2 * child.shape[0], 2), np.int64)
    for r in range(k):
        d0, d1, d2 = targets[r, 0] - starts[r, 0], targets[r, 1] - starts[r, 1], targets[r, 2] - starts[r, 2]
        dist = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if not dist > tiny:
            continue
        d0, d1, d2 = d0 / dist, d1 / dist, d2 / dist
        o0, o1, o2 = starts[r, 0] + eps * d0, starts[r, 1] + eps * d1, starts[r, 2] + eps * d2
        left = dist - 2 * eps
        for _ in range(passes):
            if not left > 0:
                break
            hit, t = _first_hit(box, child, start, count, tri, root, stack, o0, o1, o2, d0, d1, d2, left)
            if hit < 0:
                break
            f = face[hit]
            if normals[f, 0] * d0 + normals[f, 1] * d1 + normals[f, 2] * d2 < -front:
                vis[r] = False
                break
            step = t + eps
            o0, o1, o2 = o0 + step * d0, o1 + step * d1, o2 + step * d2
            left -= step
    return vis
