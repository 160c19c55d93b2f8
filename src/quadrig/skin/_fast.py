"""Optional numba kernels for `BoneHeatSolver` (installed with ``pip install quadrig[fast]``).

Why: on the 1–5k-vertex artist models the pure-numpy solver spends most of its time
in about 250 numpy calls of 2–10 µs each (weld, Laplacian assembly, normals, nearest
bones, heat sources, band fill, top 4), not in arithmetic. Each kernel here does one of
those stages in a single compiled loop; embree's ray casts and LAPACK / SuperLU stay
as they are. Same weights as the numpy path (to ~1e-13: only summation orders
differ), same numbering of the welded vertices.

Speed (benchmarks/bench_skin.py, both paths in the same run, best of 5): fox 2.2 →
1.3 ms, the 12 artist models together 49 → 37 ms (3.5× Blender's automatic weights
instead of 2.65×), the 50k koala 0.63 → 0.59 s, 200k vertices 3.1 → 2.8 s (there
CHOLMOD and embree dominate).

Cost: importing numba and loading these kernels from numba's on-disk cache takes
0.35–0.45 s once per process, and the very first run after installing (or after numba
or this file changes) compiles them, 6.5–7 s. That is more than they save on one
mesh, so `BoneHeatSolver` uses them only when asked (``accelerate=True``) or once
they are loaded.

All functions are ``nopython`` with ``cache=True``; arrays are float64 / int64 unless
said otherwise, coordinates in mesh units.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def weld(V, F, tol, lo, mult):
    """Merge vertices that fall in the same cell of a grid of step ``tol``.

    The cells are ordered by a stable sort of the same 40-bit hash as the numpy
    `_weld` (wrapping products with ``mult``), or lexicographically when two cells
    share a hash, so both number the welded vertices alike.

    Parameters
    ----------
    V : (N, 3) float64; F : (M, 3) int64; tol : float; lo : (3,) float64, grid origin;
    mult : (3,) int64, the hash multipliers.

    Returns
    -------
    index : (N,) int64, the cell of every input vertex.
    first : (C,) int64, the lowest-numbered input vertex of each cell (its position).
    faces : (M', 3) int64, faces over the cells, collapsed ones dropped.
    used : (C,) bool, whether a face uses the cell.
    """
    N = V.shape[0]
    key = np.empty((N, 3), np.int64)
    h = np.empty(N, np.int64)
    inv = 1.0 / tol
    for i in range(N):
        for c in range(3):
            key[i, c] = np.int64((V[i, c] - lo[c]) * inv + 0.5)  # ≥ 0, so truncation is floor
        h[i] = ((mult[0] * key[i, 0] + mult[1] * key[i, 1] + mult[2] * key[i, 2]) >> 24) + (1 << 39)
    order = np.argsort(h, kind="mergesort")
    for p in range(N - 1):  # a collision: sort by the cells themselves, as the numpy code does
        u, v = order[p], order[p + 1]
        if h[u] == h[v] and (key[u, 0] != key[v, 0] or key[u, 1] != key[v, 1] or key[u, 2] != key[v, 2]):
            order = np.arange(N)
            for c in range(2, -1, -1):  # stable sorts, last key first: lexicographic
                order = order[np.argsort(key[order, c], kind="mergesort")]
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
            new = key[u, 0] != key[v, 0] or key[u, 1] != key[v, 1] or key[u, 2] != key[v, 2]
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
    # Raw entries row by row (the diagonal first), then each row sorted and summed.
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
    o = 0
    for i in range(n):
        a, b = start[i], fill[i]
        for p in range(a + 1, b):  # insertion sort by column (rows are short)
            c, v = col[p], val[p]
            q = p - 1
            while q >= a and col[q] > c:
                col[q + 1], val[q + 1] = col[q], val[q]
                q -= 1
            col[q + 1], val[q + 1] = c, v
        p = a
        while p < b:
            c, s = col[p], val[p]
            p += 1
            while p < b and col[p] == c:
                s += val[p]
                p += 1
            indices[o] = c
            if c == i:
                diag_pos[i] = o
                s = diag[i]
            data[o] = s
            o += 1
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
def band_order(indices, indptr, start):
    """Breadth-first numbering from ``start`` (see `weights._Band`): (order, inverse, bandwidth)."""
    n = indptr.shape[0] - 1
    order = np.empty(n, np.int64)
    inv = -np.ones(n, np.int64)
    order[0], inv[start] = start, 0
    head, tail = 0, 1
    while head < tail:
        v = order[head]
        head += 1
        for p in range(indptr[v], indptr[v + 1]):
            u = indices[p]
            if inv[u] < 0:
                inv[u], order[tail] = tail, u
                tail += 1
    w = 0
    for v in range(n):
        for p in range(indptr[v], indptr[v + 1]):
            w = max(w, inv[v] - inv[indices[p]])
    return order, inv, w


@nb.njit(cache=True)
def band_matrix(data, indices, indptr, h, inv, w):
    """The buffer `weights._Band.solve` factorises: w (w + 1) zeros, then the (n, w + 1)
    row-major transpose of the lower band of K + diag(h) in the breadth-first numbering."""
    n = indptr.shape[0] - 1
    pad = w * (w + 1)
    buf = np.zeros(pad + n * (w + 1))
    for v in range(n):
        c = inv[v]
        for p in range(indptr[v], indptr[v + 1]):
            r = inv[indices[p]]
            if r >= c:
                buf[pad + c * (w + 1) + r - c] = data[p] + (h[v] if indices[p] == v else 0.0)
    return buf


@nb.njit(cache=True)
def permute_rows(X, order):
    """X[order] as a Fortran-ordered (n, k) array (LAPACK's right-hand side)."""
    n, k = X.shape
    out = np.empty((k, n))
    for i in range(n):
        for c in range(k):
            out[c, i] = X[order[i], c]
    return out.T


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
