"""Splitting a triangle mesh's long edges until none is longer than a length."""

from __future__ import annotations

import numpy as np

__all__ = ["subdivide_to_size"]


def subdivide_to_size(vertices, faces, max_edge: float, max_iter: int = 10):
    """Split every edge longer than ``max_edge`` at one shared midpoint, again and again.

    The output is trimesh's ``remesh.subdivide_to_size`` (trimesh ≥ 5.2) array for array:
    the same rounds, templates and numbering. A face with 1, 2 or 3 edges to split becomes
    2, 3 (the quad cut along its shorter diagonal) or 4 faces; no T-junctions. Faces whose
    edges are all short are final, so each round works on the faces the last one made
    (trimesh sorts every edge of the whole mesh again each round).

    Parameters
    ----------
    vertices : (n, 3) float array-like, any frame and units.
    faces : (m, 3) int array-like, triangles into ``vertices``.
    max_edge : float, the longest edge allowed in the result (same units).
    max_iter : int, the most rounds of splitting.

    Returns
    -------
    (vertices (n', 3) float64, the input's first, then the midpoints of each round;
    faces (m', 3) int64): the faces short from the start come first, in input order, then
    those each round made that are short, round by round.

    Raises
    ------
    ValueError when edges longer than ``max_edge`` remain after ``max_iter`` rounds.
    """
    V = np.array(vertices, dtype=np.float64)
    active = np.array(faces, dtype=np.int64).reshape(-1, 3)
    done = []
    for i in range(max_iter + 1):
        e = np.sort(active[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)  # each face's (v0v1, v1v2, v2v0)
        long_edge = ((V[e[:, 0]] - V[e[:, 1]]) ** 2).sum(axis=1) ** 0.5 > max_edge
        if not long_edge.any():
            break
        if i >= max_iter:
            raise ValueError(f"max_iter: edges longer than max_edge={max_edge!r} remain after {max_iter} rounds")
        # One midpoint per long edge, numbered in the order of trimesh's row hash (by the
        # larger index, then the smaller).
        key, inverse = np.unique((e[long_edge, 1] << 32) | e[long_edge, 0], return_inverse=True)
        V = np.vstack((V, V[np.column_stack([key & 0xFFFFFFFF, key >> 32])].mean(axis=1)))
        face_mid = np.full(len(e), -1, dtype=np.int64)
        face_mid[long_edge] = inverse.reshape(-1) + (len(V) - len(key))
        face_mid = face_mid.reshape(-1, 3)
        split = face_mid >= 0
        count = split.sum(axis=1)
        done.append(active[count == 0])
        # One split edge, rotated to (a, b): [a, p, c], [p, b, c].
        one = count == 1
        j = np.argmax(split[one], axis=1)
        r = np.arange(len(j))
        f1, m1 = active[one], face_mid[one]
        a, b, c = f1[r, j], f1[r, (j + 1) % 3], f1[r, (j + 2) % 3]
        p = m1[r, j]
        faces_one = np.column_stack((a, p, c, p, b, c)).reshape(-1, 3)
        # Two, the unsplit one rotated to (c, a): the corner [p, b, q] and the quad (a, p, q, c)
        # cut along its shorter diagonal.
        two = count == 2
        j = (np.argmin(split[two], axis=1) + 1) % 3
        r = np.arange(len(j))
        f2, m2 = active[two], face_mid[two]
        a, b, c = f2[r, j], f2[r, (j + 1) % 3], f2[r, (j + 2) % 3]
        p, q = m2[r, j], m2[r, (j + 1) % 3]
        use_aq = (((V[a, :3] - V[q, :3]) ** 2).sum(axis=1) <= ((V[p, :3] - V[c, :3]) ** 2).sum(axis=1))[:, None]
        faces_two = np.vstack((np.column_stack((p, b, q)),
                               np.where(use_aq, np.column_stack((a, p, q)), np.column_stack((a, p, c))),
                               np.where(use_aq, np.column_stack((a, q, c)), np.column_stack((p, q, c)))))
        # Three: the regular split into four.
        f3, m3 = active[count == 3], face_mid[count == 3]
        v0, v1, v2 = f3.T
        k0, k1, k2 = m3.T
        faces_three = np.column_stack((v0, k0, k2, k0, v1, k1, k2, k1, v2, k0, k1, k2)).reshape(-1, 3)
        active = np.vstack((faces_one, faces_two, faces_three)).astype(np.int64)
    done.append(active)
    return V, np.vstack(done).astype(np.int64)
